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


def _fix_speed(fixes: GnssFixes, half_window_s: float = 0.5) -> np.ndarray:
    """(N,) m/s, speed at each fix for the zero-velocity veto.

    The fix's own velocity where it has one: its norm, or its horizontal norm when only the
    down component is missing (NMEA VTG gives course and speed over ground). Otherwise the
    displacement between the fixes ``half_window_s`` before and after it (RTK noise of 1-2 cm
    over 1 s stays well below the 0.1 m/s of the veto). NaN where neither exists.
    """
    vel = fixes.vel_ned_mps
    h_ok = np.all(np.isfinite(vel[:, :2]), axis=1)
    v_ok = np.isfinite(vel[:, 2])
    out = np.full(len(fixes), np.nan)
    out[h_ok] = np.hypot(vel[h_ok, 0], vel[h_ok, 1])
    full = h_ok & v_ok
    out[full] = np.linalg.norm(vel[full], axis=1)
    miss = np.nonzero(~h_ok)[0]
    if miss.size and len(fixes) > 1:
        t = fixes.t_gps_s
        last = len(fixes) - 1
        lo = np.clip(np.searchsorted(t, t[miss] - half_window_s), 0, last)
        hi = np.clip(np.searchsorted(t, t[miss] + half_window_s, side="right") - 1, 0, last)
        ok = hi > lo
        a, b = lo[ok], hi[ok]
        lat0 = float(fixes.lat_rad[0])
        m, n = frames.radii_of_curvature(lat0)
        dn = (fixes.lat_rad[b] - fixes.lat_rad[a]) * m
        de = frames.wrap_angle(fixes.lon_rad[b] - fixes.lon_rad[a]) * n * np.cos(lat0)
        dd = fixes.h_m[b] - fixes.h_m[a]
        out[miss[ok]] = np.sqrt(dn**2 + de**2 + dd**2) / (t[b] - t[a])
    return out


def _reaid_rate(aid_t: np.ndarray, ev_t: np.ndarray, cfg: EkfConfig) -> np.ndarray:
    """(M,) mg^2/s: horizontal accelerometer bias noise of AHRS output samples at ``ev_t``.

    After each gap longer than ``cfg.ahrs_imu_gap_s`` in the AHRS's GNSS aiding (fix times
    ``aid_t``), its velocity filter re-estimates its nav-frame bias within
    ``cfg.ahrs_imu_reaid_s``, by about ``cfg.ahrs_imu_reaid_mgps`` per second of gap (its tilt
    drifted while coasting): that variance, ``(k gap)^2``, spread over the re-aiding window.
    """
    out = np.zeros(ev_t.size)
    if aid_t.size < 2:
        return out
    gaps = np.diff(aid_t)
    for k in np.nonzero(gaps > cfg.ahrs_imu_gap_s)[0]:
        t1 = float(aid_t[k + 1])
        sel = (ev_t > t1) & (ev_t <= t1 + cfg.ahrs_imu_reaid_s)
        out[sel] += (cfg.ahrs_imu_reaid_mgps * float(gaps[k])) ** 2 / cfg.ahrs_imu_reaid_s
    return out
