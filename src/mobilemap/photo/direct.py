"""Direct georeferencing of the photos (thesis 11.4, eq. 11.3 and 11.6).

At the exposure time ``t`` the projection centre is ``r(t) + R_b^n(t) a_c^b`` and the camera
attitude ``R_c^n = R_b^n(t) R_c^b`` (``a_c^b``, ``R_c^b``: the camera lever arm and boresight of
the calibration, eq. 7.5 convention). The covariance of (centre, attitude) propagates, to first
order and as independent sources, the trajectory's position and attitude covariance at ``t``, the
lever arm's and boresight's sds and the photo time's sd (through the velocity and the angular
rate). Attitude errors are small rotations on the left, in the local NED frame:
``R_true = exp([e]x) R``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.errors import ConfigError, ValidationError
from mobilemap.photo.priors import ErrorModel, PhotoPriors
from mobilemap.records import Calibration, Trajectory

__all__ = ["DirectEO", "direct_orientations", "opk_sd", "rpy_left_jacobian"]


@dataclass(frozen=True, eq=False)
class DirectEO:
    """Exterior orientation of K photos from the trajectory.

    Attributes
    ----------
    t_gps_s : (K,) s
    lat_rad, lon_rad, h_m : (K,) projection centre, WGS84.
    r_c_n : (K, 3, 3) camera to the local NED at the projection centre.
    r_b_n : (K, 3, 3) body to the same frame (the trajectory's attitude at ``t``).
    cov6 : (K, 6, 6) covariance of (centre N, E, D in m; attitude error e in rad).
    cov_traj6 : (K, 6, 6) the trajectory's own part of ``cov6`` (position, body attitude).
    priors : PhotoPriors
        The errors' sources (trajectory, calibration) for their correlation between photos.
    """

    t_gps_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    r_c_n: np.ndarray
    r_b_n: np.ndarray
    cov6: np.ndarray
    cov_traj6: np.ndarray
    priors: PhotoPriors


def rpy_left_jacobian(rpy: np.ndarray) -> np.ndarray:
    """(K, 3, 3) ``M`` with ``R(rpy + d) = exp([M d]x) R(rpy)`` to first order."""
    r = np.atleast_2d(rpy)
    m = np.zeros((len(r), 3, 3))
    cy, sy = np.cos(r[:, 2]), np.sin(r[:, 2])
    cp, sp = np.cos(r[:, 1]), np.sin(r[:, 1])
    m[:, :, 0] = np.stack([cp * cy, cp * sy, -sp], axis=-1)  # Rz Ry e_x
    m[:, :, 1] = np.stack([-sy, cy, np.zeros_like(cy)], axis=-1)  # Rz e_y
    m[:, 2, 2] = 1.0
    return m


def _boresight_jacobian(bore: np.ndarray) -> np.ndarray:
    """(3, 3) ``B`` with ``R_c^b(bore + d) = exp([B d]x) R_c^b(bore)`` (body frame)."""
    w, p, _ = bore
    ex, ey, ez = np.eye(3)
    rx = frames.boresight2dcm(w, 0.0, 0.0)
    rxy = frames.boresight2dcm(w, p, 0.0)
    return np.column_stack([ex, rx @ ey, rxy @ ez])


def _interp(t: np.ndarray, tt: np.ndarray, a: np.ndarray) -> np.ndarray:
    flat = a.reshape(len(tt), -1)
    out = np.column_stack([np.interp(t, tt, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((len(t),) + a.shape[1:])


def direct_orientations(
    traj: Trajectory,
    t_gps_s: np.ndarray,
    sd_t_s: np.ndarray,
    cal: Calibration,
    model: ErrorModel,
    *,
    lever_arm_attitude: bool = True,
) -> DirectEO:
    """Each photo's exterior orientation from the trajectory (see the module docstring).

    Only the variances of roll, pitch and yaw are kept (a filter's correlations between them can
    be far from its errors' and would let a photo's yaw correction steer the roll); ``model``
    correlates the trajectory's errors between photos (:mod:`.priors`).
    ``lever_arm_attitude=False`` leaves out the centre's error that an attitude error makes
    through the camera lever arm (its correlation with the attitude lets a centre correction
    steer the attitude).

    Raises
    ------
    ConfigError
        The calibration has no camera boresight or lever arm.
    ValidationError
        A time outside the trajectory, or a trajectory without covariance at a photo.
    """
    if cal.camera_boresight_rad is None or cal.camera_lever_arm_m is None:
        raise ConfigError(
            "calibration.toml: no [camera_boresight] or [camera_lever_arm]: the camera's"
            " mounting is needed to georeference the photos"
        )
    t = np.asarray(t_gps_s, float)
    tt = traj.t_gps_s
    if t.size and (t.min() < tt[0] or t.max() > tt[-1]):
        raise ValidationError(
            f"photo times {t.min():.3f}-{t.max():.3f} s outside the trajectory"
            f" {tt[0]:.3f}-{tt[-1]:.3f} s"
        )
    lat = np.interp(t, tt, traj.lat_rad)
    lon = np.interp(t, tt, np.unwrap(traj.lon_rad))
    h = np.interp(t, tt, traj.h_m)
    r_b_n = frames.rpy2dcm(frames.slerp_rpy(t, tt, traj.rpy_rad))
    rpy = frames.dcm2rpy(r_b_n)
    cov_p = _interp(t, tt, traj.cov_pos_ned_m2)
    cov_a = _interp(t, tt, traj.cov_rpy_rad2)
    cov_a = cov_a * np.eye(3)
    if not (np.isfinite(cov_p).all() and np.isfinite(cov_a).all()):
        raise ValidationError("the trajectory has no position or attitude covariance at a photo")
    vel = _interp(t, tt, np.nan_to_num(traj.vel_ned_mps))
    # angular rate (NED) from the attitude a few epochs apart
    dt = 0.05
    t0, t1 = np.clip(t - dt, tt[0], tt[-1]), np.clip(t + dt, tt[0], tt[-1])
    ra, rb = (
        frames.rpy2dcm(frames.slerp_rpy(t0, tt, traj.rpy_rad)),
        frames.rpy2dcm(frames.slerp_rpy(t1, tt, traj.rpy_rad)),
    )
    w_n = _rotvec(rb @ np.transpose(ra, (0, 2, 1))) / np.maximum(t1 - t0, 1e-9)[:, None]
    lever = np.asarray(cal.camera_lever_arm_m, float)
    bore = np.asarray(cal.camera_boresight_rad, float)
    r_c_b = frames.boresight2dcm(*bore)
    arm_n = r_b_n @ lever
    # the centre's geodetic position: the lever arm in the local NED at the navigation centre
    cl, cn, ch = frames.ned2geodetic(arm_n[:, 0], arm_n[:, 1], arm_n[:, 2], lat, lon, h)
    cl, cn, ch = (np.atleast_1d(np.asarray(a, float)) for a in (cl, cn, ch))
    # R_c^n at the centre: the NED frames at the two points differ by a tiny rotation
    turn = np.einsum(
        "kij,kjl->kil",
        frames.dcm_ecef2ned(cl, cn),
        np.transpose(frames.dcm_ecef2ned(lat, lon), (0, 2, 1)),
    )
    r_c_n = turn @ r_b_n @ r_c_b
    m = rpy_left_jacobian(rpy)
    sd_l = np.asarray(cal.sd_camera_lever_arm_m or (0.0,) * 3, float)
    sd_b = np.asarray(cal.sd_camera_boresight_rad or (0.0,) * 3, float)
    b_n = r_b_n @ _boresight_jacobian(bore)
    k = len(t)
    cov6 = np.zeros((k, 6, 6))
    cov_tr = np.zeros((k, 6, 6))
    jac = np.zeros((k, 6, 13))
    ax = frames.skew(arm_n)
    for i in range(k):
        # sources: position (3), body attitude rpy (3), lever (3), boresight (3), time (1)
        j = np.zeros((6, 13))
        j[:3, :3] = np.eye(3)
        j[:3, 3:6] = -ax[i] @ m[i] if lever_arm_attitude else 0.0
        j[3:, 3:6] = m[i]
        j[:3, 6:9] = r_b_n[i]
        j[3:, 9:12] = b_n[i]
        j[:3, 12] = vel[i]
        j[3:, 12] = w_n[i]
        s = np.zeros((13, 13))
        s[:3, :3], s[3:6, 3:6] = cov_p[i], cov_a[i]
        s[6:9, 6:9], s[9:12, 9:12] = np.diag(sd_l**2), np.diag(sd_b**2)
        s[12, 12] = float(np.asarray(sd_t_s, float)[i]) ** 2
        cov6[i] = j @ s @ j.T
        jac[i] = j
        jt = np.zeros((6, 6))
        jt[:3, :3], jt[3:, 3:] = np.eye(3), m[i]
        cov_tr[i] = jt @ s[:6, :6] @ jt.T
    # the calibration's errors and the camera clock's are one draw for the survey
    sd_t = np.asarray(sd_t_s, float).reshape(-1, 1, 1)
    jc = np.concatenate(
        [jac[:, :, 6:9] * sd_l, jac[:, :, 9:12] * sd_b, jac[:, :, 12:13] * sd_t], axis=2
    )
    var_rpy = np.diagonal(cov_a, axis1=1, axis2=2)
    priors = PhotoPriors(t, jac[:, :, :6], jc, cov_p, var_rpy, model)
    return DirectEO(t, cl, cn, ch, r_c_n, r_b_n, cov6, cov_tr, priors)


def _rotvec(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(r).as_rotvec())


def opk_sd(r_c_n: np.ndarray, cov_att: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """(K, 3) sd of omega, phi, kappa (rad) of ``R = Rx Ry Rz`` for a left attitude error of
    covariance ``cov_att`` (K, 3, 3), by a numerical Jacobian."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(r_c_n).reshape(-1, 3, 3)
    base = np.stack(frames.dcm2boresight(r), axis=-1).reshape(-1, 3)
    j = np.zeros((len(r), 3, 3))
    for c in range(3):
        e = np.zeros(3)
        e[c] = eps
        rr = Rotation.from_rotvec(e).as_matrix() @ r
        d = np.stack(frames.dcm2boresight(rr), axis=-1).reshape(-1, 3) - base
        j[:, :, c] = frames.wrap_angle(d) / eps
    cov = j @ np.asarray(cov_att).reshape(-1, 3, 3) @ np.transpose(j, (0, 2, 1))
    return np.asarray(np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None)))
