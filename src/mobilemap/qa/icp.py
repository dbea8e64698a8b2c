"""Rigid registration of the assessed cloud onto the reference (thesis 9.2.2, eq. 9.1).

Convention: the transform carries the assessed cloud onto the reference,

    p' = R (p - c) + c + t,      R = Rz(rz) Ry(ry) Rx(rx)

with ``rx, ry, rz`` about the CRS axes east, north, up (right-handed; the composition of
:func:`mobilemap.frames.rpy2dcm`) and ``c`` the centroid of the assessed points used
(``centre_m``). Two estimates:

* the thesis' figure (9.2.2): one step of ICP, each point paired with its nearest reference
  point, ``R, t`` minimising eq. 9.1 in closed form (Horn / Kabsch, SVD). The thesis stopped
  there and read the transform as the accuracy of the mobile cloud;
* a full point-to-plane ICP (Chen and Medioni): residual ``n . (p' - q)`` to the local plane of
  the reference at the partner ``q``, Gauss-Newton on the six parameters, the pairing distance
  shrinking to three robust sigmas. Its covariance is ``s^2 (J^T J)^-1`` with ``s^2`` the residual
  variance; the eigenvector of the translation block with the largest variance is reported,
  since along a straight street lined with facades the along-track shift is constrained only by
  the few surfaces across the street (gables, trunks, balcony ends). The points' errors are
  correlated along the track, so this covariance is a lower bound (the systematic error it
  reports is the transform itself).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.errors import EstimationError

__all__ = ["RigidTransform", "apply_transform", "icp_first_iteration", "icp_point_to_plane"]


@dataclass(frozen=True)
class RigidTransform:
    """``p' = R (p - centre) + centre + t`` with its covariance (see the module docstring).

    Attributes
    ----------
    rotation : ndarray of shape (3, 3)
    translation_m : ndarray of shape (3,), m
    centre_m : ndarray of shape (3,), m
    cov : ndarray of shape (6, 6), optional
        Covariance of (rx, ry, rz [rad], tx, ty, tz [m]); None for the first iteration.
    n_pairs : int
    rms_m : float
        RMS residual of the pairs used (point-to-point or point-to-plane).
    iterations : int
    """

    rotation: np.ndarray
    translation_m: np.ndarray
    centre_m: np.ndarray
    cov: np.ndarray | None = None
    n_pairs: int = 0
    rms_m: float = float("nan")
    iterations: int = 1
    residuals_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def angles_rad(self) -> np.ndarray:
        """(rx, ry, rz), rad, of ``R = Rz Ry Rx``."""
        return np.asarray(frames.dcm2rpy(self.rotation), float)

    def to_dict(self) -> dict[str, Any]:
        """The ``icp`` block of ``assessment.json`` (degrees at the edge)."""
        out: dict[str, Any] = {
            "rotation_deg": np.degrees(self.angles_rad).tolist(),
            "translation_m": self.translation_m.tolist(),
            "centre_m": self.centre_m.tolist(),
            "convention": "p' = R (p - centre_m) + centre_m + t carries the assessed cloud onto"
            " the reference; R = Rz Ry Rx about east, north, up",
            "n_pairs": self.n_pairs,
            "rms_m": self.rms_m,
            "iterations": self.iterations,
        }
        if self.cov is not None:
            sd = np.sqrt(np.clip(np.diag(self.cov), 0.0, None))
            out["sd_rotation_deg"] = np.degrees(sd[:3]).tolist()
            out["sd_translation_m"] = sd[3:].tolist()
            w, v = np.linalg.eigh(self.cov[3:, 3:])
            out["weakest_translation"] = {
                "direction": v[:, -1].tolist(),
                "sd_m": float(np.sqrt(max(w[-1], 0.0))),
                "best_sd_m": float(np.sqrt(max(w[0], 0.0))),
                "ratio": float(np.sqrt(max(w[-1], 0.0) / max(w[0], 1e-30))),
            }
            corr = self.cov / np.outer(np.maximum(sd, 1e-30), np.maximum(sd, 1e-30))
            out["correlation"] = np.round(corr, 4).tolist()
        return out


def apply_transform(xyz_m: np.ndarray, tr: RigidTransform) -> np.ndarray:
    """``R (p - c) + c + t`` for points (N, 3)."""
    p = np.asarray(xyz_m, float)
    return (p - tr.centre_m) @ tr.rotation.T + tr.centre_m + tr.translation_m


def _kabsch(p: np.ndarray, q: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising sum |q - (R (p - c) + c + t)|^2 (eq. 9.1)."""
    pm, qm = p.mean(axis=0), q.mean(axis=0)
    h = (p - pm).T @ (q - qm)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = qm - c - r @ (pm - c)
    return r, t


def icp_first_iteration(
    xyz_m: np.ndarray,
    ref_xyz_m: np.ndarray,
    *,
    max_distance_m: float = 1.0,
    ref_tree: cKDTree | None = None,
) -> RigidTransform:
    """The thesis' one-step ICP: nearest-point pairs within ``max_distance_m``, closed form."""
    p = np.asarray(xyz_m, float)
    tree = ref_tree if ref_tree is not None else cKDTree(ref_xyz_m)
    d, j = tree.query(p, distance_upper_bound=max_distance_m)
    ok = np.isfinite(d)
    if ok.sum() < 6:
        raise EstimationError(f"ICP: {int(ok.sum())} pairs within {max_distance_m} m, need 6")
    q = np.asarray(ref_xyz_m, float)[j[ok]]
    c = p[ok].mean(axis=0)
    r, t = _kabsch(p[ok], q, c)
    res = q - ((p[ok] - c) @ r.T + c + t)
    return RigidTransform(
        r, t, c, n_pairs=int(ok.sum()), rms_m=float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    )


def _ref_normals(
    ref: np.ndarray, tree: cKDTree, at: np.ndarray, k: int, planarity: float
) -> tuple[np.ndarray, np.ndarray]:
    """Normals (n, 3) of the reference's local planes around reference points ``at`` and a
    planarity mask."""
    _, ii = tree.query(ref[at], k=k)
    nb = ref[ii]
    X = nb - nb.mean(axis=1)[:, None, :]
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", X, X))
    return v[:, :, 0], w[:, 0] < planarity * w[:, 1]


def icp_point_to_plane(
    xyz_m: np.ndarray,
    ref_xyz_m: np.ndarray,
    *,
    max_distance_m: float = 1.0,
    min_distance_m: float = 0.05,
    k: int = 12,
    planarity: float = 0.05,
    max_iterations: int = 40,
    ref_tree: cKDTree | None = None,
) -> RigidTransform:
    """Point-to-plane ICP of ``xyz_m`` (N, 3) onto ``ref_xyz_m`` (M, 3), with covariance.

    The pairing distance starts at ``max_distance_m`` and shrinks by 0.7 per iteration down to
    the larger of ``min_distance_m`` and three robust sigmas of the residuals; the iterations stop
    when the update is below 1e-6 rad and 0.1 mm at the final pairing distance.

    Raises
    ------
    EstimationError
        Fewer than 50 pairs on planar reference surfaces.
    """
    p = np.asarray(xyz_m, float)
    ref = np.asarray(ref_xyz_m, float)
    tree = ref_tree if ref_tree is not None else cKDTree(ref)
    c = p.mean(axis=0)
    r_tot = np.eye(3)
    t_tot = np.zeros(3)
    dmax = float(max_distance_m)
    it = 0
    jtj = np.zeros((6, 6))
    resid = np.zeros(0)
    for it in range(1, max_iterations + 1):  # noqa: B007 - the count is reported
        pt = (p - c) @ r_tot.T + c + t_tot
        d, j = tree.query(pt, distance_upper_bound=dmax)
        ok = np.flatnonzero(np.isfinite(d))
        if ok.size < 50:
            raise EstimationError(
                f"ICP: {ok.size} pairs within {dmax:.3f} m of the reference, need 50"
            )
        n, planar = _ref_normals(ref, tree, j[ok], k, planarity)
        ok, n = ok[planar], n[planar]
        if ok.size < 50:
            raise EstimationError(f"ICP: {ok.size} pairs on planar reference surfaces, need 50")
        lever = pt[ok] - c
        rr = np.einsum("ni,ni->n", pt[ok] - ref[j[ok]], n)
        J = np.hstack([np.cross(lever, n), n])
        jtj = J.T @ J
        x = np.linalg.lstsq(jtj, -J.T @ rr, rcond=None)[0]
        r_d = Rotation.from_rotvec(x[:3]).as_matrix()
        r_tot = r_d @ r_tot
        t_tot = r_d @ t_tot + x[3:]
        resid = rr
        sig = 1.4826 * float(np.median(np.abs(rr - np.median(rr))))
        floor = max(min_distance_m, 3.0 * sig)
        small = np.linalg.norm(x[:3]) < 1e-6 and np.linalg.norm(x[3:]) < 1e-4
        if small and dmax <= floor * 1.0001:
            break
        dmax = max(floor, 0.7 * dmax)
    dof = max(resid.size - 6, 1)
    s2 = float(np.sum(resid**2) / dof)
    cov = s2 * np.linalg.pinv(jtj)
    return RigidTransform(
        r_tot,
        t_tot,
        c,
        cov=cov,
        n_pairs=int(resid.size),
        rms_m=float(np.sqrt(np.mean(resid**2))),
        iterations=it,
        residuals_m=resid,
    )
