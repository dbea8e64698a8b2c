"""Registration of the high-sensitivity GNSS track onto the RTK track (thesis 8.1.2, eq. 8.14).

The u-blox track keeps the shape of the path but carries a slowly varying bias of metres; the
RTK track is centimetric where it is fixed and absent under masks. Fixes of the two receivers
are paired by GPS time and a rigid transform ``P_d = R P_h + T`` (eq. 8.14) is fitted by
weighted least squares over the pairs, then applied to the HS fixes to fill the RTK outages.

Frame and parametrisation. Both tracks are expressed in the local NED frame at a common origin;
the transform is written about the centroid ``c`` of the paired HS points,
``P_d = R (P_h - c) + c + t``, so that the rotation and the translation are uncorrelated and
``t`` is the shift at the centroid. The rotation is perturbed on the left
(``R = exp([dtheta]x) R_hat``).

Modes:

- ``"2d"`` (default): a rotation about the vertical (the local down axis) and a 3D
  translation (4 parameters). A ground track is nearly planar and often nearly straight:
  tilts about horizontal axes are then undetermined (the rotation about the track's own line
  is), and a bias is a translation rather than a tilt, so this is the well-posed choice;
- ``"3d"``: the thesis' six parameters (3 rotations, 3 translations) through
  :func:`mobilemap.calib.rigid.fit_rigid_transform` (eq. 7.4-7.7 then Gauss-Newton); it raises
  on a (nearly) straight track.

The weights are the inverse of the sum of the two receivers' reported variances per axis. The
HS bias varies with time (correlation time of minutes), so the best transform for an outage is
fitted on the pairs near it: :func:`fill_rtk_gaps` fits one registration per gap on the pairs
within ``window_s`` of its ends. The variance of a registered fix is the parameter covariance
propagated to its position plus the a posteriori variance of the residuals per axis (which
contains the HS white noise and the bias change across the window).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.calib.rigid import fit_rigid_transform
from mobilemap.errors import EstimationError
from mobilemap.records import FixQuality, GnssFixes
from mobilemap.trajectory.ahrs import _fix_var

__all__ = [
    "HsFill",
    "Registration",
    "fill_rtk_gaps",
    "match_epochs",
    "register_hs_to_rtk",
    "rtk_gaps",
]

Mode = Literal["2d", "3d"]
REFERENCE_QUALITIES: tuple[int, ...] = (int(FixQuality.RTK_FIXED), int(FixQuality.RTK_FLOAT))


def match_epochs(
    t_a: np.ndarray, t_b: np.ndarray, *, tol_s: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of epochs of two sorted time series closer than ``tol_s``.

    Each epoch of ``t_a`` is paired with the nearest epoch of ``t_b``; pairs further apart
    than ``tol_s`` are dropped (the receivers run at 10 Hz and 4 Hz on the GPS second grid,
    so every HS epoch has an RTK epoch at the same time when both have a fix).

    Returns
    -------
    ia, ib : (K,) int indices into ``t_a`` and ``t_b``
    """
    ta = np.asarray(t_a, dtype=float)
    tb = np.asarray(t_b, dtype=float)
    if ta.size == 0 or tb.size == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    j = np.clip(np.searchsorted(tb, ta), 1, max(tb.size - 1, 1))
    j0 = np.clip(j - 1, 0, tb.size - 1)
    j1 = np.clip(j, 0, tb.size - 1)
    near = np.where(np.abs(tb[j0] - ta) <= np.abs(tb[j1] - ta), j0, j1)
    ok = np.abs(tb[near] - ta) <= tol_s
    return np.flatnonzero(ok), near[ok]


@dataclass(frozen=True, kw_only=True)
class Registration:
    """A fitted ``P_d = R (P_h - c) + c + t`` in the local NED frame (eq. 8.14).

    Attributes
    ----------
    mode : "2d" (yaw about down + 3 translations) or "3d" (6 parameters).
    rotation : (3, 3) R
    centroid_ned_m : (3,) c, weighted centroid of the paired HS points, m
    translation_ned_m : (3,) t, shift at the centroid, m
    cov_params : (P, P) a posteriori covariance of ``(dyaw, t)`` (2d, P = 4) or
        ``(dtheta, t)`` (3d, P = 6); rad and m
    sigma0_sq : a posteriori variance factor of unit weight
    residuals_ned_m : (K, 3) RTK minus registered HS at the pairs, m
    resid_var_ned_m2 : (3,) a posteriori variance of one registered fix per axis, m^2
    t_gps_s : (K,) times of the pairs, s
    origin_rad_m : (lat0, lon0, h0) of the NED frame
    """

    mode: str
    rotation: np.ndarray
    centroid_ned_m: np.ndarray
    translation_ned_m: np.ndarray
    cov_params: np.ndarray
    sigma0_sq: float
    residuals_ned_m: np.ndarray
    resid_var_ned_m2: np.ndarray
    t_gps_s: np.ndarray
    origin_rad_m: tuple[float, float, float]

    @property
    def yaw_rad(self) -> float:
        """Rotation about the down axis, rad."""
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))

    @property
    def rms_ned_m(self) -> np.ndarray:
        """(3,) RMS of the residuals per axis, m."""
        return np.asarray(np.sqrt(np.mean(self.residuals_ned_m**2, axis=0)))

    def apply(self, pos_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Registered positions and their covariance.

        Parameters
        ----------
        pos_ned_m : (N, 3) HS positions in the registration's NED frame, m

        Returns
        -------
        pos : (N, 3) m
        cov : (N, 3, 3) m^2, parameter covariance propagated plus the residual variance
        """
        p = np.asarray(pos_ned_m, dtype=float)
        v = (p - self.centroid_ned_m) @ self.rotation.T
        out = v + self.centroid_ned_m + self.translation_ned_m
        jac = _jacobian(v, self.mode)
        cov = np.einsum("nip,pq,njq->nij", jac, self.cov_params, jac)
        cov[:, [0, 1, 2], [0, 1, 2]] += self.resid_var_ned_m2
        return out, cov


def _jacobian(v: np.ndarray, mode: str) -> np.ndarray:
    """d(registered position)/d(params) at ``v = R (P_h - c)``: (N, 3, P)."""
    rot = -frames.skew(v)  # d/dtheta of exp([dtheta]x) v = -[v]x
    if mode == "2d":
        jac = np.zeros((v.shape[0], 3, 4))
        jac[:, :, 0] = rot[:, :, 2]
        jac[:, :, 1:] = np.eye(3)
    else:
        jac = np.zeros((v.shape[0], 3, 6))
        jac[:, :, :3] = rot
        jac[:, :, 3:] = np.eye(3)
    return jac


def _to_ned(g: GnssFixes, origin: tuple[float, float, float]) -> np.ndarray:
    return np.stack(frames.geodetic2ned(g.lat_rad, g.lon_rad, g.h_m, *origin), axis=-1)


def _valid(g: GnssFixes) -> np.ndarray:
    return np.asarray(np.isfinite(g.lat_rad) & np.isfinite(g.h_m) & (g.quality != 0))


def _fit_2d(
    src: np.ndarray, dst: np.ndarray, var: np.ndarray, max_iter: int = 10
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """Yaw + translation by Gauss-Newton on centred points; returns R, t, cov, s0^2, resid."""
    w = 1.0 / var  # (K, 3) per-axis weights
    # closed form (weighted 2D Procrustes on the horizontal axes) as the starting point
    wh = 2.0 / (var[:, 0] + var[:, 1])
    a = src[:, :2] - np.average(src[:, :2], axis=0, weights=wh)
    b = dst[:, :2] - np.average(dst[:, :2], axis=0, weights=wh)
    h = (a * wh[:, None]).T @ b
    psi = float(np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1]))
    r = Rotation.from_rotvec([0.0, 0.0, psi]).as_matrix()
    t = np.average(dst - src @ r.T, axis=0, weights=None)
    for _ in range(max_iter):
        v = src @ r.T
        res = dst - v - t
        jac = _jacobian(v, "2d")
        normal = np.einsum("nip,ni,niq->pq", jac, w, jac)
        rhs = np.einsum("nip,ni,ni->p", jac, w, res)
        dx = np.linalg.solve(normal, rhs)
        r = Rotation.from_rotvec([0.0, 0.0, dx[0]]).as_matrix() @ r
        t = t + dx[1:]
        if abs(dx[0]) < 1e-12 and np.max(np.abs(dx[1:])) < 1e-9:
            break
    v = src @ r.T
    res = dst - v - t
    jac = _jacobian(v, "2d")
    normal = np.einsum("nip,ni,niq->pq", jac, w, jac)
    dof = max(3 * src.shape[0] - 4, 1)
    s0 = float(np.sum(w * res * res) / dof)
    if np.linalg.cond(normal) > 1e14:
        raise EstimationError("HS registration: singular normal matrix (all pairs coincide?)")
    return r, t, s0 * np.linalg.inv(normal), s0, res


def register_hs_to_rtk(
    rtk: GnssFixes,
    hs: GnssFixes,
    *,
    mode: Mode = "2d",
    tol_s: float = 0.05,
    reference_qualities: Sequence[int] = REFERENCE_QUALITIES,
    intervals: Sequence[tuple[float, float]] | None = None,
    origin_rad_m: tuple[float, float, float] | None = None,
    reject_sigma: float = 4.0,
    min_pairs: int = 8,
) -> Registration:
    """Fit eq. 8.14 on the HS/RTK pairs matched by GPS time.

    Parameters
    ----------
    rtk : GnssFixes
        Precise receiver; only fixes of ``reference_qualities`` (RTK fixed and float by default)
        are paired.
    hs : GnssFixes
        High-sensitivity receiver (u-blox), same antenna or lever arm (the same lever arm
        is assumed for both antennas: the transform absorbs a constant offset only).
    mode : "2d" or "3d", see the module docstring.
    tol_s : pairing tolerance, s.
    intervals : (start, end) GPS times; only pairs inside one of them are used (default all).
    origin_rad_m : (lat0, lon0, h0) of the NED frame (default: the first reference fix).
    reject_sigma : pairs whose normalised residual exceeds this are dropped (one pass).
    min_pairs : fewest pairs accepted.

    Returns
    -------
    Registration

    Raises
    ------
    EstimationError
        Fewer than ``min_pairs`` pairs, or a degenerate geometry (3d on a straight track).
    """
    ref = np.isin(rtk.quality, np.asarray(reference_qualities)) & _valid(rtk)
    d = rtk.select(ref)
    h = hs.select(_valid(hs))
    ia, ib = match_epochs(d.t_gps_s, h.t_gps_s, tol_s=tol_s)
    if intervals is not None:
        tt = d.t_gps_s[ia]
        keep = np.zeros(tt.shape, dtype=bool)
        for a, b in intervals:
            keep |= (tt >= a) & (tt <= b)
        ia, ib = ia[keep], ib[keep]
    if ia.size < min_pairs:
        raise EstimationError(
            f"HS registration: {ia.size} HS/RTK pairs matched within {tol_s} s, expected at"
            f" least {min_pairs}"
        )
    if origin_rad_m is None:
        origin_rad_m = (float(d.lat_rad[0]), float(d.lon_rad[0]), float(d.h_m[0]))
    dst_all = _to_ned(d.select(ia), origin_rad_m)
    src_all = _to_ned(h.select(ib), origin_rad_m)
    var_all = _fix_var(d.select(ia)) + _fix_var(h.select(ib))
    sel = np.ones(ia.size, dtype=bool)
    for _ in range(2):  # fit, reject gross pairs once, refit
        src, dst, var = src_all[sel], dst_all[sel], var_all[sel]
        c = np.average(src, axis=0, weights=1.0 / var.sum(axis=1))
        if mode == "2d":
            r, t, cov, s0, _ = _fit_2d(src - c, dst - c, var)
        elif mode == "3d":
            fit = fit_rigid_transform(src - c, dst - c, dst_cov=_diag(var))
            r, t, cov, s0 = fit.rotation, fit.translation, fit.cov_aposteriori, fit.sigma0_sq
        else:
            raise EstimationError(f"HS registration mode {mode!r}, expected '2d' or '3d'")
        res_all = dst_all - ((src_all - c) @ r.T + c + t)
        z = np.sqrt(np.sum(res_all**2 / (var_all * max(s0, 1e-12)), axis=1) / 3.0)
        new = z < reject_sigma
        if new.sum() < min_pairs or np.array_equal(new, sel):
            break
        sel = new
    res = res_all[sel]
    npar = 4 if mode == "2d" else 6
    dof = max(res.shape[0] - npar / 3.0, 1.0)
    resid_var = np.sum(res**2, axis=0) / dof
    return Registration(
        mode=mode,
        rotation=np.asarray(r),
        centroid_ned_m=np.asarray(c),
        translation_ned_m=np.asarray(t),
        cov_params=np.asarray(cov),
        sigma0_sq=float(s0),
        residuals_ned_m=res,
        resid_var_ned_m2=np.asarray(resid_var),
        t_gps_s=d.t_gps_s[ia][sel],
        origin_rad_m=origin_rad_m,
    )


def _diag(var: np.ndarray) -> np.ndarray:
    out = np.zeros((var.shape[0], 3, 3))
    out[:, [0, 1, 2], [0, 1, 2]] = var
    return out


def rtk_gaps(
    rtk: GnssFixes,
    *,
    min_gap_s: float = 1.0,
    reference_qualities: Sequence[int] = REFERENCE_QUALITIES,
) -> list[tuple[float, float]]:
    """Intervals (s) between successive reference-quality RTK fixes longer than ``min_gap_s``.

    The bounds are the times of the bracketing reference fixes (open interval in between).
    """
    ok = np.isin(rtk.quality, np.asarray(reference_qualities)) & _valid(rtk)
    t = rtk.t_gps_s[ok]
    if t.size < 2:
        return []
    k = np.flatnonzero(np.diff(t) > min_gap_s)
    return [(float(t[i]), float(t[i + 1])) for i in k]


@dataclass(frozen=True, kw_only=True)
class HsFill:
    """RTK fixes with their gaps filled by registered HS fixes.

    Attributes
    ----------
    fixes : GnssFixes
        The RTK fixes (all of them) plus the registered HS fixes inside the gaps, time-sorted;
        filled fixes keep the HS quality (SINGLE) and carry the registration's sigmas.
    filled : (M,) bool, which rows of ``fixes`` are registered HS fixes
    gaps : list of (start, end) s, the gaps filled
    registrations : one :class:`Registration` per gap filled
    """

    fixes: GnssFixes
    filled: np.ndarray
    gaps: list[tuple[float, float]]
    registrations: list[Registration]


def fill_rtk_gaps(
    rtk: GnssFixes,
    hs: GnssFixes,
    *,
    mode: Mode = "2d",
    min_gap_s: float = 1.0,
    window_s: float = 60.0,
    tol_s: float = 0.05,
    reference_qualities: Sequence[int] = REFERENCE_QUALITIES,
    drop_rtk_in_gaps: bool = True,
) -> HsFill:
    """Fill every RTK gap longer than ``min_gap_s`` with HS fixes registered onto the RTK.

    For each gap one registration (eq. 8.14) is fitted on the pairs within ``window_s``
    before its start and after its end (all pairs when that leaves too few), then applied
    to the HS fixes strictly inside the gap. Gaps without HS fixes or without enough pairs
    are left as they are.

    Parameters
    ----------
    drop_rtk_in_gaps : the RTK fixes of non-reference quality (single) inside a filled gap
        are replaced by the registered HS fixes (default) or kept alongside them.
    """
    gaps = rtk_gaps(rtk, min_gap_s=min_gap_s, reference_qualities=reference_qualities)
    ok = _valid(rtk)
    if not ok.any():
        raise EstimationError("HS fill: no valid RTK fix")
    origin = (float(rtk.lat_rad[ok][0]), float(rtk.lon_rad[ok][0]), float(rtk.h_m[ok][0]))
    hv = hs.select(_valid(hs))
    h_ned = _to_ned(hv, origin)
    parts: list[GnssFixes] = []
    regs: list[Registration] = []
    done: list[tuple[float, float]] = []
    drop = np.zeros(len(rtk), dtype=bool)
    for a, b in gaps:
        inside = (hv.t_gps_s > a) & (hv.t_gps_s < b)
        if not inside.any():
            continue
        win = [(a - window_s, a), (b, b + window_s)]
        try:
            reg = register_hs_to_rtk(
                rtk,
                hs,
                mode=mode,
                tol_s=tol_s,
                reference_qualities=reference_qualities,
                intervals=win,
                origin_rad_m=origin,
            )
        except EstimationError:
            try:
                reg = register_hs_to_rtk(
                    rtk,
                    hs,
                    mode=mode,
                    tol_s=tol_s,
                    reference_qualities=reference_qualities,
                    origin_rad_m=origin,
                )
            except EstimationError:
                continue
        pos, cov = reg.apply(h_ned[inside])
        lat, lon, hh = frames.ned2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], *origin)
        sub = hv.select(inside)
        parts.append(
            sub.replace(
                lat_rad=np.asarray(lat),
                lon_rad=np.asarray(lon),
                h_m=np.asarray(hh),
                sd_n_m=np.sqrt(cov[:, 0, 0]),
                sd_e_m=np.sqrt(cov[:, 1, 1]),
                sd_d_m=np.sqrt(cov[:, 2, 2]),
            )
        )
        regs.append(reg)
        done.append((a, b))
        if drop_rtk_in_gaps:
            drop |= (rtk.t_gps_s > a) & (rtk.t_gps_s < b)
    base = rtk.select(~drop)
    if not parts:
        return HsFill(fixes=base, filled=np.zeros(len(base), dtype=bool), gaps=[], registrations=[])
    filled_fixes = GnssFixes.concatenate(parts)
    fields = [f.name for f in GnssFixes._array_fields()]
    merged = {n: np.concatenate([getattr(base, n), getattr(filled_fixes, n)]) for n in fields}
    flag = np.concatenate([np.zeros(len(base), dtype=bool), np.ones(len(filled_fixes), bool)])
    order = np.argsort(merged["t_gps_s"], kind="stable")
    fixes = GnssFixes(**{n: v[order] for n, v in merged.items()}, source=rtk.source)
    return HsFill(fixes=fixes, filled=flag[order], gaps=done, registrations=regs)
