"""Static/moving separation of a survey (thesis 8.1.1.1, fig. 8.3).

- :func:`detect_motion`: from the angular rates (the thesis' 0.2 deg/s on the rate about z,
  plus the rate noise of a vibrating platform for the straight stretches);
- :func:`detect_motion_gnss`: from the GNSS track's chord, when no rate is at hand or as a check.
"""

from __future__ import annotations

import numpy as np

from mobilemap.records import ImuSamples

__all__ = ["clean_runs", "detect_motion", "detect_motion_gnss"]


def clean_runs(mask: np.ndarray, min_true: int, min_false: int) -> np.ndarray:
    """``mask`` with its False runs shorter than ``min_false`` and then its True runs shorter
    than ``min_true`` flipped (a short pause is still motion, a blip is still rest)."""
    out = np.asarray(mask, dtype=bool).copy()
    for value, min_n in ((False, min_false), (True, min_true)):
        if out.size == 0:
            break
        cut = np.flatnonzero(np.diff(out.astype(np.int8)) != 0) + 1
        starts = np.concatenate([[0], cut])
        ends = np.concatenate([cut, [out.size]])
        for a, b in zip(starts, ends, strict=True):
            # the runs touching the record's ends are kept: the protocol's static periods
            if out[a] == value and b - a < min_n and a > 0 and b < out.size:
                out[a:b] = not value
    return out


def detect_motion(
    imu: ImuSamples,
    *,
    threshold_dps: float = 0.2,
    window_s: float = 1.0,
    noise_factor: float = 1.5,
    min_static_s: float = 3.0,
    min_moving_s: float = 1.0,
    turns_only: bool = False,
) -> np.ndarray:
    """Moving samples (N,) bool from the angular rates (8.1.1.1, fig. 8.3).

    Two tests on windows of ``window_s``: the mean rate about z departs from its level at rest
    by more than ``threshold_dps`` (the thesis' 0.2 deg/s: turns), or the rate noise of the
    three axes (their windowed sd, root mean square over the axes) exceeds ``noise_factor``
    times its level at rest (the vibration of a moving platform: straight stretches, where the
    turn rate alone sees nothing). The levels at rest are the medians over the first and last
    three windows, which the survey protocol keeps static. Static runs shorter than
    ``min_static_s`` (a wobble of the noise test) count as moving, then moving runs shorter than
    ``min_moving_s`` as static. ``turns_only`` keeps the first test alone (the platform
    turning, whether it moves or not).

    Parameters
    ----------
    imu : ImuSamples, rates in rad/s
    threshold_dps : deg/s
    window_s, min_static_s, min_moving_s : s

    Returns
    -------
    (N,) bool, True while moving
    """
    t = imu.t_gps_s
    n = t.size
    if n < 2:
        return np.zeros(n, dtype=bool)
    dt = float(np.median(np.diff(t)))
    w = max(int(round(window_s / dt)), 1)
    k = np.ones(w) / w
    g = imu.gyro_radps
    wz = np.convolve(g[:, 2], k, mode="same")
    n0 = min(n, w * 3)
    ends = np.concatenate([np.arange(n0), np.arange(n - n0, n)])
    dev = np.abs(wz - np.median(wz[ends]))
    var = np.zeros(n)
    for c in range(3):
        m = np.convolve(g[:, c], k, "same")
        var += np.maximum(np.convolve(g[:, c] ** 2, k, "same") - m**2, 0.0)
    sd = np.sqrt(var / 3.0)
    sd0 = float(np.median(sd[ends]))
    raw = dev > np.radians(threshold_dps)
    if not turns_only:
        raw |= sd > noise_factor * sd0
    return clean_runs(
        raw, max(int(round(min_moving_s / dt)), 1), max(int(round(min_static_s / dt)), 1)
    )


def detect_motion_gnss(
    t_gps_s: np.ndarray,
    pos_ned_m: np.ndarray,
    var_ned_m2: np.ndarray,
    *,
    window_s: float = 2.0,
    k_sigma: float = 3.0,
    min_static_s: float = 3.0,
    min_moving_s: float = 1.0,
) -> np.ndarray:
    """Moving fixes (M,) bool when no angular rate is at hand: the horizontal chord over a
    centred ``window_s`` exceeds ``k_sigma`` times its sd (from the fixes' variances)."""
    t = np.asarray(t_gps_s, dtype=float)
    n = t.size
    if n < 2:
        return np.zeros(n, dtype=bool)
    ia = np.clip(np.searchsorted(t, t - 0.5 * window_s, side="left"), 0, n - 1)
    ib = np.clip(np.searchsorted(t, t + 0.5 * window_s, side="right") - 1, 0, n - 1)
    d = np.hypot(*(pos_ned_m[ib, :2] - pos_ned_m[ia, :2]).T)
    sd = np.sqrt(
        0.5 * (var_ned_m2[ia, 0] + var_ned_m2[ia, 1] + var_ned_m2[ib, 0] + var_ned_m2[ib, 1])
    )
    dt = float(np.median(np.diff(t)))
    return clean_runs(
        d > k_sigma * sd,
        max(int(round(min_moving_s / dt)), 1),
        max(int(round(min_static_s / dt)), 1),
    )
