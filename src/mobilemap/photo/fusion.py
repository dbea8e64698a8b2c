"""Photo/INS fusion: the adjusted orientations back into the trajectory (thesis 11.7, eq. 11.29).

The trajectory's errors ``s(t)`` (navigation-centre position, NED m; roll, pitch, yaw, rad) and
the direct orientations' errors ``y_K`` are jointly Gaussian under the model of
:mod:`mobilemap.photo.priors`, the one the strip adjustment used for its priors. The adjustment's
corrections ``d_K`` (adjusted minus direct) with their posterior covariance ``P_K`` estimate
``y_K``; the trajectory's correction at any epoch is then the conditional mean
``E[s(t)] = C_tK C_KK^-1 d_K``, with the covariance
``C_tt - C_tK C_KK^-1 C_Kt + C_tK C_KK^-1 P_K C_KK^-1 C_Kt`` (``C_tt`` with the attitude's
variances only, the model of the priors, so that it is a covariance). This is the decentralised
fusion of eq. 11.29 without its double count: the GNSS/AHRS solution enters once, as the prior of
the adjustment, and the photos once, through the collinearity. At a photo epoch the trajectory
takes the adjusted orientation (through the camera's mounting), between photos the correction
follows the error's correlation, far from them the trajectory keeps its own covariance.

``priors`` may model the position between photos otherwise than the adjustment's priors did
(``[options.photo] fusion_position_order``: a smooth second-order error): the formula needs only
that the adjusted orientations' errors (``P_K``, from the images and the direct orientations) are
independent of the part of ``s(t)`` that ``y_K`` does not predict, which holds whatever prior the
adjustment weighted them with.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.photo.direct import rpy_left_jacobian
from mobilemap.photo.priors import PhotoPriors
from mobilemap.records import Trajectory

__all__ = ["fuse_trajectory"]


def fuse_trajectory(
    traj: Trajectory,
    priors: PhotoPriors,
    corr: np.ndarray,
    cov_corr: np.ndarray,
    *,
    chunk: int = 2048,
) -> Trajectory:
    """The photo-fused trajectory (see the module docstring).

    Parameters
    ----------
    traj : Trajectory
    priors : PhotoPriors
        Of the K adjusted photos, in the frame of ``corr`` (a local NED: its turn from the NED
        at an epoch, below 0.002 deg over a strip, is left out).
    corr : (K, 6) the corrections at those photos: centre (m) and left attitude (rad).
    cov_corr : (6K, 6K) their posterior covariance.
    """
    k = len(priors)
    c_kk = priors.cov()
    c_kk_inv = np.linalg.inv(c_kk + 1e-18 * np.eye(6 * k))
    alpha = c_kk_inv @ np.asarray(corr, float).reshape(-1)
    mid = c_kk_inv @ cov_corr @ c_kk_inv - c_kk_inv
    n = len(traj)
    cov_p = np.nan_to_num(traj.cov_pos_ned_m2)
    var_a = np.clip(np.nan_to_num(np.diagonal(traj.cov_rpy_rad2, axis1=1, axis2=2)), 0.0, None)
    d = np.zeros((n, 6))
    cov = np.zeros((n, 6, 6))
    for s in range(0, n, chunk):
        sl = slice(s, min(s + chunk, n))
        c_tk = priors.cross_traj(traj.t_gps_s[sl], cov_p[sl], var_a[sl])
        d[sl] = c_tk @ alpha
        # the attitude's variances only, as in the priors (:mod:`.direct`): with the filter's
        # correlations kept the conditional covariance is not one (a photo's yaw taken out of a
        # roll-yaw covariance left it indefinite: a NaN sd in the re-georeferenced cloud)
        c_tt = np.zeros((len(c_tk), 6, 6))
        c_tt[:, :3, :3] = cov_p[sl]
        c_tt[:, 3:, 3:] = var_a[sl, :, None] * np.eye(3)
        cov[sl] = c_tt + c_tk @ mid @ np.transpose(c_tk, (0, 2, 1))
    cov = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    # roll, pitch, yaw corrected through the rotation they make (exact for large corrections)
    r_new = Rotation.from_rotvec(
        np.einsum("nij,nj->ni", rpy_left_jacobian(traj.rpy_rad), d[:, 3:])
    ).as_matrix() @ frames.rpy2dcm(traj.rpy_rad)
    lat, lon, h = frames.ned2geodetic(
        d[:, 0], d[:, 1], d[:, 2], traj.lat_rad, traj.lon_rad, traj.h_m
    )
    return replace(
        traj,
        lat_rad=np.asarray(lat, float),
        lon_rad=np.asarray(lon, float),
        h_m=np.asarray(h, float),
        rpy_rad=np.asarray(frames.dcm2rpy(r_new), float),
        cov_pos_ned_m2=cov[:, :3, :3],
        cov_rpy_rad2=cov[:, 3:, 3:],
        method=(traj.method + "-photo") if traj.method else "photo",
    )
