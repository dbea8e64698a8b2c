"""Measurement models of the GNSS/INS filter of :mod:`mobilemap.trajectory.ekf`.

Per-fix GNSS sigmas, the speed at each fix (zero-velocity veto) and the AHRS re-aiding noise;
the measurement models themselves are compiled in :mod:`mobilemap.trajectory.measurements`.
"""

from __future__ import annotations

import numpy as np

from mobilemap import frames
from mobilemap.records import GnssFixes
from mobilemap.trajectory.ekf_config import EkfConfig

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
