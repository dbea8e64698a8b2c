"""Groups of points for the statistics: range bands and straight or curved track (thesis 10.3).

The thesis separated the straight parts of a track from its bends by the rate of change of the
yaw (fig. 10.20: slow on the straight parts, fast in the turns). Here a point belongs to a bend
when the yaw rate of the trajectory, smoothed over ``window_s``, exceeds ``curved_rate_rad_s`` at
the point's time.
"""

from __future__ import annotations

import numpy as np

from mobilemap.qa.truth import RANGE_BANDS_M

__all__ = ["SEGMENT_NAMES", "range_band_labels", "range_band_names", "segment_labels"]

#: Label -> name of :func:`segment_labels`.
SEGMENT_NAMES = {0: "straight", 1: "curved", -1: "unknown"}


def range_band_names(bands: tuple[tuple[float, float], ...] = RANGE_BANDS_M) -> dict[int, str]:
    """Label -> ``"lo-hi m"`` of :func:`range_band_labels`."""
    return {
        i: (f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">{lo:g} m")
        for i, (lo, hi) in enumerate(bands)
    }


def range_band_labels(
    range_m: np.ndarray, bands: tuple[tuple[float, float], ...] = RANGE_BANDS_M
) -> np.ndarray:
    """Band index of each range (m, NaN for unknown: -1)."""
    r = np.asarray(range_m, float)
    lab = np.full(r.shape, -1, np.int64)
    for i, (lo, hi) in enumerate(bands):
        lab[(r >= lo) & (r < hi)] = i
    return lab


def segment_labels(
    traj_t_s: np.ndarray,
    traj_yaw_rad: np.ndarray,
    t_s: np.ndarray,
    *,
    curved_rate_rad_s: float = np.radians(3.0),
    window_s: float = 2.0,
) -> np.ndarray:
    """0 (straight), 1 (curved) or -1 (time outside the trajectory) for each time ``t_s``.

    Parameters
    ----------
    traj_t_s : ndarray of shape (K,), s
        Trajectory epochs (increasing).
    traj_yaw_rad : ndarray of shape (K,), rad
        Yaw at each epoch (wrapped or not).
    t_s : ndarray of shape (N,), s
        Times of the points.
    """
    tt = np.asarray(traj_t_s, float)
    yaw = np.unwrap(np.asarray(traj_yaw_rad, float))
    t = np.asarray(t_s, float)
    lab = np.full(t.shape, -1, np.int64)
    if tt.size < 3:
        return lab
    dt = float(np.median(np.diff(tt)))
    rate = np.gradient(yaw, tt)
    k = max(1, int(round(window_s / dt)))
    rate = np.convolve(rate, np.ones(k) / k, mode="same")
    ok = np.isfinite(t) & (t >= tt[0]) & (t <= tt[-1])
    r = np.interp(t[ok], tt, np.abs(rate))
    lab[ok] = (r > curved_rate_rad_s).astype(np.int64)
    return lab
