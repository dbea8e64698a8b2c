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

__all__ = [
    "CameraStation",
    "Resection",
    "StationBoresight",
    "calibrate_camera_station",
    "camera_boresight",
    "combine_stations",
    "resect",
    "resect_photos",
    "start_pose",
]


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


def start_pose(
    cam: CameraInterior, xyz: np.ndarray, px: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Approximate projection centre (3,) and ``R_c^o`` (3, 3) without a prior pose.

    The centre is the null vector of the direct linear transform of N >= 6 targets (not all on
    a plane), the attitude the rotation that best aligns the undistorted rays with the
    directions to the targets (Wahba's problem); :func:`resect` refines both.

    Raises
    ------
    EstimationError
        Fewer than 6 targets or a degenerate (planar) configuration.
    """
    from scipy.spatial.transform import Rotation

    from mobilemap.photo.collinearity import ray_directions

    n = len(xyz)
    if n < 6:
        raise EstimationError(f"resection start values: {n} targets, at least 6 needed (DLT)")
    ray = ray_directions(cam.params, pixel2image(cam, px[:, 0], px[:, 1]))
    # the DLT on centred, scaled coordinates (conditioning)
    m = xyz.mean(axis=0)
    sc = float(np.sqrt(np.mean(np.sum((xyz - m) ** 2, axis=1)))) or 1.0
    xh = np.column_stack([(xyz - m) / sc, np.ones(n)])
    u, v = ray[:, 0] / -ray[:, 2], ray[:, 1] / -ray[:, 2]  # normalised image coordinates
    a = np.zeros((2 * n, 12))
    a[0::2, 0:4] = xh
    a[0::2, 8:12] = -u[:, None] * xh
    a[1::2, 4:8] = xh
    a[1::2, 8:12] = -v[:, None] * xh
    _, sv, vt = np.linalg.svd(a)
    if sv[-2] < 1e-9 * sv[0]:
        raise EstimationError("resection start values: degenerate targets (all on a plane?)")
    pm = vt[-1].reshape(3, 4)
    _, _, vt2 = np.linalg.svd(pm)
    ch = vt2[-1]
    if abs(ch[3]) < 1e-12:
        raise EstimationError("resection start values: projection centre at infinity")
    centre = m + sc * ch[:3] / ch[3]
    d = xyz - centre
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rot, _ = Rotation.align_vectors(d, ray)
    return centre, rot.as_matrix()


def resect_photos(
    cam: CameraInterior,
    photos: list[tuple[np.ndarray, np.ndarray]],
    *,
    sigma_px: float = 0.5,
) -> Resection:
    """Resect each photo of one station (``(xyz (N, 3), px (N, 2))`` each) and combine them.

    The platform stands still, so the photos share one exterior orientation: their resections
    are averaged with their inverse covariances (small rotations about the first).
    """
    from scipy.spatial.transform import Rotation

    if not photos:
        raise EstimationError("camera resection: no photo of targets")
    res = [resect(cam, x, p, *start_pose(cam, x, p), sigma_px=sigma_px) for x, p in photos]
    if len(res) == 1:
        return res[0]
    r0 = res[0].r_c_o
    info, acc = np.zeros((6, 6)), np.zeros(6)
    for r in res:
        w = np.linalg.inv(r.cov6)
        info += w
        acc += w @ np.r_[r.centre, Rotation.from_matrix(r.r_c_o @ r0.T).as_rotvec()]
    cov = np.linalg.inv(info)
    x = cov @ acc
    dof = sum(r.dof for r in res)
    s0 = float(np.sqrt(sum(r.sigma0**2 * r.dof for r in res) / max(dof, 1)))
    return Resection(
        x[:3],
        Rotation.from_rotvec(x[3:]).as_matrix() @ r0,
        cov,
        s0,
        dof,
        np.concatenate([r.residual_px for r in res]),
    )


def _rpy2left_jacobian(rpy: np.ndarray) -> np.ndarray:
    """(3, 3) d(left rotation error, object frame) / d(roll, pitch, yaw) at ``rpy``."""
    from scipy.spatial.transform import Rotation

    r0 = frames.rpy2dcm(rpy)
    h = 1e-7
    j = np.zeros((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        j[:, i] = Rotation.from_matrix(frames.rpy2dcm(rpy + d) @ r0.T).as_rotvec() / h
    return j


@dataclass(frozen=True, eq=False)
class CameraStation:
    """The camera mounting from a calibration station (11.3): ``result`` (boresight, lever arm
    from the navigation centre, covariance), the combined ``resection``, targets and photos."""

    result: StationBoresight
    resection: Resection
    n_targets: int
    n_photos: int

    def summary_lines(self) -> list[str]:
        """Lines for the CLI and the report."""
        b = np.rad2deg(self.result.boresight_rad)
        sb = np.rad2deg(np.sqrt(np.diag(self.result.cov6)[:3]))
        a = self.result.lever_arm_m * 1e3
        sa = np.sqrt(np.diag(self.result.cov6)[3:]) * 1e3
        rms = float(np.sqrt(np.mean(self.resection.residual_px**2)))
        return [
            f"camera (11.3): {self.n_photos} photo(s), {self.n_targets} targets, resection "
            f"sigma0 {self.resection.sigma0:.2f}, residual RMS {rms:.2f} px",
            f"camera boresight omega {b[0]:.4f} +/- {sb[0]:.4f}, phi {b[1]:.4f} +/- "
            f"{sb[1]:.4f}, kappa {b[2]:.4f} +/- {sb[2]:.4f} deg",
            "camera lever arm "
            + ", ".join(f"{v:.1f} +/- {s_:.1f}" for v, s_ in zip(a, sa, strict=True))
            + " mm (body x y z)",
        ]


def calibrate_camera_station(
    cam: CameraInterior,
    photos: list[tuple[np.ndarray, np.ndarray]],
    rpy_nav_rad: np.ndarray,
    cov_rpy_nav: np.ndarray,
    cov_origin_m2: np.ndarray,
    antenna_lever_arm_m: np.ndarray,
    cov_antenna_lever_arm_m2: np.ndarray,
    *,
    sigma_px: float = 0.5,
) -> CameraStation:
    """Camera boresight and lever arm at a calibration station (thesis 11.3, eq. 11.2).

    Parameters
    ----------
    cam : CameraInterior
    photos : list of (xyz (N, 3) m, px (N, 2) pixels)
        Targets of each photo in the station's NED frame (origin: the mean GNSS antenna
        position, :func:`mobilemap.calib.station.calibrate_station`) and their image positions.
    rpy_nav_rad, cov_rpy_nav : (3,) rad, (3, 3) rad^2
        Body attitude at the station (averaged AHRS runs) and its covariance.
    cov_origin_m2 : (3, 3) m^2
        Covariance of the mean antenna position (the frame's origin).
    antenna_lever_arm_m, cov_antenna_lever_arm_m2 : (3,) m, (3, 3) m^2
        The antenna lever arm (body) and its covariance: the navigation centre is
        ``-R_b^n a_ant``, so the camera lever arm is ``R_b^n^T C + a_ant``.
    sigma_px : float
        sd of a target's image coordinate, pixels.
    """
    res = resect_photos(cam, photos, sigma_px=sigma_px)
    r_b_n = frames.rpy2dcm(rpy_nav_rad)
    j = _rpy2left_jacobian(np.asarray(rpy_nav_rad, float))
    st = camera_boresight(res, np.zeros(3), r_b_n, cov_origin_m2, j @ cov_rpy_nav @ j.T)
    cov = st.cov6.copy()
    cov[3:, 3:] += cov_antenna_lever_arm_m2
    st = StationBoresight(st.boresight_rad, st.lever_arm_m + antenna_lever_arm_m, cov)
    return CameraStation(st, res, sum(len(x) for x, _ in photos), len(photos))
