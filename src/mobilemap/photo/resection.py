"""Space resection and the camera boresight (thesis 11.3, eq. 11.1-11.2).

A photo of targets with known object coordinates gives the camera's exterior orientation by
least squares on the collinearity equations (distortion of ``camera.toml`` included), started
from the approximate values of eq. 11.1 (the platform's pose and the nominal mounting). With the
platform's pose ``r, R_b^n`` at the station (GNSS and averaged AHRS), the camera boresight and
lever arm follow: ``R_c^b = R_b^n^T R_c^n`` (eq. 11.2) and ``a^b = R_b^n^T (C - r)``, their
covariance propagated from the resection's and the pose's. Several stations combine by weighted
mean of the boresight's small-angle corrections.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.photo.collinearity import pixel2image, project, project_jacobian
from mobilemap.records import CameraInterior

__all__ = ["Resection", "StationBoresight", "camera_boresight", "combine_stations", "resect"]


@dataclass(frozen=True, eq=False)
class Resection:
    """Exterior orientation of one photo: centre (3,), R_c^o (3, 3), cov6 (centre; left
    attitude error), sigma0, dof, residuals (N, 2) px."""

    centre: np.ndarray
    r_c_o: np.ndarray
    cov6: np.ndarray
    sigma0: float
    dof: int
    residual_px: np.ndarray


@dataclass(frozen=True, eq=False)
class StationBoresight:
    """Camera boresight (omega, phi, kappa, rad; eq. 7.5) and lever arm (m, body) with the
    covariance of (left boresight error in the body frame, lever arm)."""

    boresight_rad: np.ndarray
    lever_arm_m: np.ndarray
    cov6: np.ndarray


def resect(
    cam: CameraInterior,
    xyz: np.ndarray,
    px: np.ndarray,
    centre0: np.ndarray,
    r_c_o0: np.ndarray,
    *,
    sigma_px: float = 0.5,
    max_iter: int = 20,
) -> Resection:
    """Resection from N >= 4 targets ``xyz`` (N, 3) seen at pixels ``px`` (N, 2).

    Raises
    ------
    EstimationError
        Fewer than 4 targets, a singular geometry, or no convergence.
    """
    from scipy.spatial.transform import Rotation

    n = len(xyz)
    if n < 4:
        raise EstimationError(f"resection: {n} targets, at least 4 needed")
    obs = pixel2image(cam, px[:, 0], px[:, 1])
    c, r = np.asarray(centre0, float).copy(), np.asarray(r_c_o0, float).copy()
    p = cam.params
    s = sigma_px * cam.pixel_mm
    for _ in range(max_iter):
        pred, front = project(p, np.broadcast_to(c, (n, 3)), np.broadcast_to(r, (n, 3, 3)), xyz)
        jc, ja, _, _ = project_jacobian(
            p, np.broadcast_to(c, (n, 3)), np.broadcast_to(r, (n, 3, 3)), xyz
        )
        j = np.concatenate([jc, ja], axis=2).reshape(2 * n, 6)
        v = (obs - pred).reshape(-1)
        try:
            dx = np.linalg.solve(j.T @ j, j.T @ v)
        except np.linalg.LinAlgError:
            raise EstimationError("resection: singular geometry (targets on a line?)") from None
        c = c + dx[:3]
        r = Rotation.from_rotvec(dx[3:]).as_matrix() @ r
        if np.max(np.abs(dx[3:])) < 1e-10 and np.max(np.abs(dx[:3])) < 1e-7:
            break
    else:
        raise EstimationError("resection: no convergence")
    pred, front = project(p, np.broadcast_to(c, (n, 3)), np.broadcast_to(r, (n, 3, 3)), xyz)
    if not front.all():
        raise EstimationError("resection: a target behind the camera (wrong start values)")
    v = obs - pred
    dof = 2 * n - 6
    s0 = float(np.sqrt(np.sum(v**2) / s**2 / max(dof, 1)))
    # the a priori image sd, or sigma0 when the fit says it is worse
    cov = np.linalg.inv(j.T @ j) * s**2 * max(s0, 1.0) ** 2
    return Resection(c, r, cov, s0, dof, v / cam.pixel_mm)


def camera_boresight(
    res: Resection, pos_o: np.ndarray, r_b_o: np.ndarray, cov_pos: np.ndarray, cov_att: np.ndarray
) -> StationBoresight:
    """Boresight and lever arm at one station from the platform's pose (eq. 11.2).

    ``pos_o`` (3,), ``r_b_o`` (3, 3): navigation centre and attitude in the resection's frame,
    ``cov_pos``, ``cov_att`` (3, 3) their covariance (attitude: left error, object frame)."""
    r_c_b = r_b_o.T @ res.r_c_o
    arm = r_b_o.T @ (res.centre - pos_o)
    # left errors: camera e_c, body e_b (object frame) -> boresight error in the body frame
    # d_bore = R_b^T (e_c - e_b); d_arm = R_b^T (dC - dr + [C - r]x e_b)
    rt = r_b_o.T
    j = np.zeros((6, 12))
    j[:3, 3:6] = rt  # e_c
    j[:3, 9:12] = -rt  # e_b
    j[3:, 0:3] = rt  # dC
    j[3:, 6:9] = -rt  # dr
    j[3:, 9:12] = rt @ frames.skew(res.centre - pos_o)
    s = np.zeros((12, 12))
    s[:6, :6] = res.cov6
    s[6:9, 6:9] = cov_pos
    s[9:12, 9:12] = cov_att
    w, ph, k = frames.dcm2boresight(r_c_b)
    return StationBoresight(np.array([float(w), float(ph), float(k)]), arm, j @ s @ j.T)


def combine_stations(stations: list[StationBoresight]) -> StationBoresight:
    """Weighted mean of several stations' boresights (small rotations about the first) and
    lever arms, with its covariance."""
    from scipy.spatial.transform import Rotation

    if not stations:
        raise EstimationError("camera boresight: no station")
    r0 = frames.boresight2dcm(*stations[0].boresight_rad)
    info = np.zeros((6, 6))
    acc = np.zeros(6)
    for st in stations:
        d = Rotation.from_matrix(frames.boresight2dcm(*st.boresight_rad) @ r0.T).as_rotvec()
        w = np.linalg.inv(st.cov6)
        info += w
        acc += w @ np.r_[d, st.lever_arm_m]
    cov = np.linalg.inv(info)
    x = cov @ acc
    r = Rotation.from_rotvec(x[:3]).as_matrix() @ r0
    w_, p_, k_ = frames.dcm2boresight(r)
    return StationBoresight(np.array([float(w_), float(p_), float(k_)]), x[3:], cov)
