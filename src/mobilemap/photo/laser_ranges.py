"""The sd of the laser ranges of the strip adjustment: what the trajectory's errors leave in them.

A laser range is the distance from a photo's direct centre (the trajectory at the exposure) to
the laser points found along a tie point's ray (:mod:`.ties`). The laser points were scanned at
their own time ``t_s``, from the trajectory at ``t_s``: its position error moves them as it moves
the photo only as far as the two epochs' errors agree (:class:`.priors.ErrorModel`), and its
attitude error at ``t_s`` turns the scanner's ray, which changes the distance where the two rays
part (a point seen off the image centre, or above the scanner under a roll error). Both add to
the laser's own sd (:func:`.ties.approximate_points`), per range, as independent errors.
"""

from __future__ import annotations

import numpy as np

from mobilemap import frames
from mobilemap.photo.direct import rpy_left_jacobian
from mobilemap.photo.frame import StripFrame
from mobilemap.photo.priors import ErrorModel
from mobilemap.photo.ties import ApproxPoints
from mobilemap.records import Trajectory

__all__ = ["range_sd"]


def _interp(t: np.ndarray, tt: np.ndarray, a: np.ndarray) -> np.ndarray:
    flat = np.nan_to_num(a.reshape(len(tt), -1))
    out = np.column_stack([np.interp(t, tt, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((len(t),) + a.shape[1:])


def range_sd(
    ap: ApproxPoints,
    traj: Trajectory,
    t_photo: np.ndarray,
    centre: np.ndarray,
    frame: StripFrame,
    model: ErrorModel,
) -> np.ndarray:
    """(M,) sd of each laser range (NaN: none): ``ap.range_sd`` with the trajectory's part (see
    the module docstring); ``t_photo`` (K,) and ``centre`` (K, 3) the photos' times and direct
    centres in ``frame``."""
    sd = np.asarray(ap.range_sd, float).copy()
    j = np.flatnonzero((ap.range_photo >= 0) & np.isfinite(ap.range_m))
    if not j.size:
        return sd
    tt = traj.t_gps_s
    k = ap.range_photo[j]
    tk = np.asarray(t_photo, float)[k]
    ts = np.clip(np.where(np.isfinite(ap.range_t_s[j]), ap.range_t_s[j], tk), tt[0], tt[-1])
    x = ap.seed_xyz[j]
    ray = x - centre[k]
    n = ray / np.linalg.norm(ray, axis=1)[:, None]
    # the position errors at t_s and at the photo: their difference along the ray
    cs, ck = _interp(ts, tt, traj.cov_pos_ned_m2), _interp(tk, tt, traj.cov_pos_ned_m2)
    f = float(np.asarray(model.fraction, float)[0])
    gm = model.position_correlation(ts - tk)
    ls = np.linalg.cholesky(cs + 1e-16 * np.eye(3))
    lk = np.linalg.cholesky(ck + 1e-16 * np.eye(3))
    cross = (1.0 - f) * gm[:, None, None] * (ls @ np.transpose(lk, (0, 2, 1)))
    stay = np.minimum(np.diagonal(cs, axis1=1, axis2=2), np.diagonal(ck, axis1=1, axis2=2))
    cross += f * stay[:, :, None] * np.eye(3)
    c_diff = cs + ck - cross - np.transpose(cross, (0, 2, 1))
    var_pos = np.einsum("ni,nij,nj->n", n, c_diff, n)
    # the attitude error at t_s turning the scanner's ray (from the trajectory's position)
    lat = np.interp(ts, tt, traj.lat_rad)
    lon = np.interp(ts, tt, np.unwrap(traj.lon_rad))
    h = np.interp(ts, tt, traj.h_m)
    r = x - frame.from_geodetic(lat, lon, h)
    rpy = frames.dcm2rpy(frames.rpy2dcm(frames.slerp_rpy(ts, tt, traj.rpy_rad)))
    m = rpy_left_jacobian(np.asarray(rpy, float))
    var_rpy = np.clip(np.diagonal(_interp(ts, tt, traj.cov_rpy_rad2), axis1=1, axis2=2), 0, None)
    u = np.einsum("nji,nj->ni", m, np.cross(r, n))  # d(range) / d(roll, pitch, yaw)
    var_att = np.sum(u**2 * var_rpy, axis=1)
    sd[j] = np.sqrt(sd[j] ** 2 + np.clip(var_pos, 0.0, None) + var_att)
    return sd
