"""Measurement models of the GNSS/INS filter of :mod:`mobilemap.trajectory.ekf`.

Per-fix GNSS sigmas, the NED offset of a fix from the nominal position, the yaw row of the
compass observation matrix, the attitude-error vector of an AHRS observation, the inertial rate
interpolated at a fix (lever-arm velocity) and the heading reset from the GNSS course.
"""

from __future__ import annotations

import numpy as np

from mobilemap import frames
from mobilemap.records import GnssFixes
from mobilemap.trajectory.ekf_config import EkfConfig
from mobilemap.trajectory.mechanization import NavState, exp_so3

__all__: list[str] = []


def _fix_sd(fixes: GnssFixes, cfg: EkfConfig) -> np.ndarray:
    """Per-fix (N, 3) position sigma, NED, m: the receiver's own or the quality default."""
    sd = np.stack([fixes.sd_n_m, fixes.sd_e_m, fixes.sd_d_m], axis=-1).astype(float)
    q = fixes.quality.astype(int)
    for qi in np.unique(q):
        h, v = cfg.default_sd_m.get(int(qi), (5.0, 8.0))
        sel = q == qi
        for k, dflt in enumerate((h, h, v)):
            col = sd[sel, k]
            col[~np.isfinite(col) | (col <= 0)] = dflt
            sd[sel, k] = col
    return np.asarray(sd * cfg.gnss_sd_scale)


def _yaw_row(r: np.ndarray) -> np.ndarray:
    """Row of H mapping the attitude error psi to the yaw error (derivative of atan2(R10, R00))."""
    d = r[0, 0] ** 2 + r[1, 0] ** 2
    return np.array([-r[0, 0] * r[2, 0] / d, -r[1, 0] * r[2, 0] / d, 1.0])


def _interp_row(t: np.ndarray, a: np.ndarray, tq: float) -> np.ndarray:
    """Row of ``a`` (N, 3) linearly interpolated at ``tq`` (clamped to the ends)."""
    j = int(np.clip(np.searchsorted(t, tq), 1, t.size - 1))
    w = float(np.clip((tq - t[j - 1]) / (t[j] - t[j - 1]), 0.0, 1.0))
    out: np.ndarray = (1.0 - w) * a[j - 1] + w * a[j]
    return out


def _vee(a: np.ndarray) -> np.ndarray:
    return 0.5 * np.array([a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1]])


def _offset_ned(nav: NavState, lat: float, lon: float, h: float) -> np.ndarray:
    """NED offset (m) of a geodetic point from the nominal position (first order, < 1 mm/km)."""
    m, n = frames.radii_of_curvature(nav.lat_rad)
    return np.array(
        [
            (lat - nav.lat_rad) * (m + nav.h_m),
            frames.wrap_angle(lon - nav.lon_rad) * (n + nav.h_m) * np.cos(nav.lat_rad),
            -(h - nav.h_m),
        ]
    )


def _rotate_yaw(r_b_n: np.ndarray, dyaw: float) -> np.ndarray:
    out: np.ndarray = exp_so3(np.array([0.0, 0.0, dyaw])) @ r_b_n
    return out
