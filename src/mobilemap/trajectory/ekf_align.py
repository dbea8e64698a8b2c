"""Alignment helpers of the GNSS/INS filter of :mod:`mobilemap.trajectory.ekf`.

Levelling from the mean specific force at rest and detection of stationary samples from the
IMU alone (used for the initial static period and the zero-velocity updates).
"""

from __future__ import annotations

import numpy as np

from mobilemap.records import ImuSamples

__all__ = ["detect_stationary", "level_from_accel"]


def level_from_accel(f_b_mps2: np.ndarray) -> tuple[float, float]:
    """Roll and pitch from the mean specific force at rest (``f^b = R_n^b (0, 0, -g)``).

    Parameters
    ----------
    f_b_mps2 : (3,) m/s^2, mean accelerometer output over a static period.

    Returns
    -------
    roll_rad, pitch_rad : float
    """
    fx, fy, fz = (float(v) for v in f_b_mps2)
    return float(np.arctan2(-fy, -fz)), float(np.arctan2(fx, np.hypot(fy, fz)))


def _moving_sd(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving standard deviation over ``w`` samples of each column, (N,) summed norm."""
    w = max(int(w), 2)
    c1 = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x * x]), axis=0)
    n = x.shape[0]
    i = np.arange(n)
    lo = np.clip(i - w // 2, 0, n)
    hi = np.clip(lo + w, 0, n)
    lo = np.clip(hi - w, 0, n)
    cnt = (hi - lo)[:, None]
    mean = (c1[hi] - c1[lo]) / cnt
    var = np.maximum((c2[hi] - c2[lo]) / cnt - mean**2, 0.0)
    out: np.ndarray = np.sqrt(var.sum(axis=1))
    return out


def detect_stationary(
    imu: ImuSamples, *, window_s: float = 1.0, gyro_factor: float = 1.6, accel_factor: float = 1.6
) -> np.ndarray:
    """Stationary samples from the IMU alone: low variance of rates and accelerations.

    The noise floor of each sensor is taken as the 5th percentile of its windowed sd (the
    quietest windows of the survey, which is static at least at its start and end, 7.2); a
    sample is stationary when both windowed sds are below ``factor`` times their floor.

    Parameters
    ----------
    imu : ImuSamples
    window_s : float
        Window length, s.

    Returns
    -------
    (N,) bool
    """
    n = len(imu)
    if n < 3:
        return np.zeros(n, dtype=bool)
    dt = float(np.median(np.diff(imu.t_gps_s)))
    w = int(round(window_s / dt))
    sg = _moving_sd(imu.gyro_radps, w)
    sa = _moving_sd(imu.accel_mps2, w)
    fg, fa = np.percentile(sg, 5), np.percentile(sa, 5)
    return np.asarray((sg <= gyro_factor * fg) & (sa <= accel_factor * fa))
