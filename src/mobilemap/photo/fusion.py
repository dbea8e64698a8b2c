"""Photo/INS fusion: the adjusted orientations back into the trajectory (thesis 11.7, eq. 11.29).

The trajectory's error ``e(t)`` (navigation-centre position, NED m; attitude, a left small
rotation in NED, rad) is modelled as a slow process: at each epoch the covariance the
trajectory reports, ``S(t) S(t)^T``, and between epochs ``C(t, t') = S(t) rho(t - t') S(t')^T``
with ``rho`` a constant part plus a first-order Gauss-Markov part
(:func:`mobilemap.photo.bundle.error_correlation`). The strip adjustment used the same
model for its priors, so its corrections at the photo epochs ``d_K`` (adjusted minus direct, with
their posterior covariance ``P_K``) are the state of the decentralised fusion at those epochs:
the GPS/AHRS solution enters once, as the prior, and the photo information once, through the
collinearity (eq. 11.29 without the double count the thesis' feedback-free form avoids). Between
and beyond the photos the correction is the conditional mean of the process,
``d(t) = C_tK C_KK^-1 d_K``, with the covariance
``C_tt - C_tK C_KK^-1 C_Kt + C_tK C_KK^-1 P_K C_KK^-1 C_Kt``: at a photo epoch it is the
adjusted orientation, far from the photos the trajectory with its own covariance.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mobilemap import frames
from mobilemap.photo.bundle import error_correlation
from mobilemap.photo.direct import rpy_left_jacobian
from mobilemap.records import Trajectory

__all__ = ["fuse_trajectory", "trajectory_sqrt_cov"]


def trajectory_sqrt_cov(traj: Trajectory) -> np.ndarray:
    """(N, 6, 6) lower Cholesky factors of the trajectory's (position, attitude) covariance."""
    m = rpy_left_jacobian(traj.rpy_rad)
    cov = np.zeros((len(traj), 6, 6))
    cov[:, :3, :3] = traj.cov_pos_ned_m2
    cov[:, 3:, 3:] = m @ traj.cov_rpy_rad2 @ np.transpose(m, (0, 2, 1))
    cov = np.nan_to_num(cov) + 1e-16 * np.eye(6)
    return np.asarray(np.linalg.cholesky(cov))


def fuse_trajectory(
    traj: Trajectory,
    t_photo_s: np.ndarray,
    corr_ned: np.ndarray,
    cov_corr: np.ndarray,
    sq_photo: np.ndarray,
    tau_s: float,
    fraction: float | tuple[float, ...] = 0.0,
    *,
    chunk: int = 4096,
) -> Trajectory:
    """The photo-fused trajectory (see the module docstring).

    Parameters
    ----------
    traj : Trajectory
    t_photo_s : (K,) s, the adjusted photos' epochs.
    corr_ned : (K, 6) corrections at those epochs: position (m, NED) and attitude (rad).
    cov_corr : (6K, 6K) their posterior covariance.
    sq_photo : (K, 6, 6) Cholesky factors of the prior covariance at the photo epochs.
    tau_s, fraction : float
        The trajectory's error correlation (:func:`mobilemap.photo.bundle.error_correlation`).
    """
    k = len(t_photo_s)
    sq = trajectory_sqrt_cov(traj)
    rho_kk = error_correlation(t_photo_s[:, None] - t_photo_s[None, :], tau_s, fraction)
    c_kk = np.einsum("iab,ijb,jcb->iajc", sq_photo, rho_kk, sq_photo).reshape(6 * k, 6 * k)
    c_kk_inv = np.linalg.inv(c_kk + 1e-18 * np.eye(6 * k))
    alpha = c_kk_inv @ corr_ned.reshape(-1)
    mid = c_kk_inv @ cov_corr @ c_kk_inv - c_kk_inv
    n = len(traj)
    d = np.zeros((n, 6))
    cov = np.zeros((n, 6, 6))
    for s in range(0, n, chunk):
        sl = slice(s, min(s + chunk, n))
        rho = error_correlation(traj.t_gps_s[sl, None] - t_photo_s[None, :], tau_s, fraction)
        c_tk = np.einsum("tab,tjb,jcb->tajc", sq[sl], rho, sq_photo).reshape(-1, 6, 6 * k)
        d[sl] = c_tk @ alpha
        c_tt = sq[sl] @ np.transpose(sq[sl], (0, 2, 1))
        cov[sl] = c_tt + c_tk @ mid @ np.transpose(c_tk, (0, 2, 1))
    cov = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    from scipy.spatial.transform import Rotation

    r_b_n = frames.rpy2dcm(traj.rpy_rad)
    r_new = Rotation.from_rotvec(d[:, 3:]).as_matrix() @ r_b_n
    rpy = frames.dcm2rpy(r_new)
    lat, lon, h = frames.ned2geodetic(
        d[:, 0], d[:, 1], d[:, 2], traj.lat_rad, traj.lon_rad, traj.h_m
    )
    m_inv = np.linalg.inv(rpy_left_jacobian(rpy))
    cov_rpy = m_inv @ cov[:, 3:, 3:] @ np.transpose(m_inv, (0, 2, 1))
    return replace(
        traj,
        lat_rad=np.asarray(lat, float),
        lon_rad=np.asarray(lon, float),
        h_m=np.asarray(h, float),
        rpy_rad=np.asarray(rpy, float),
        cov_pos_ned_m2=cov[:, :3, :3],
        cov_rpy_rad2=cov_rpy,
        method=(traj.method + "-photo") if traj.method else "photo",
    )
