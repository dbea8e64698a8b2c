"""Profiles at fixed intervals along the track (thesis 8.2.4), from the column ids.

The cloud is a sequence of quasi-vertical profiles, one per scanner column. The station of a
column (its distance along the track) is the track length travelled at its median shot time
(the trajectory's cumulative distance, when given; else the column's rank times the horizontal
resolution); the profile nearest every multiple of ``interval_m`` is kept, its points ordered by
shot id (the order of the scan) so that it draws as a section.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Profile", "fixed_interval_profiles"]


@dataclass(frozen=True)
class Profile:
    """One section: column, station (m), median shot time (s), its points (indices, scan order)."""

    profile_id: int
    column_id: int
    station_m: float
    t_gps_s: float
    index: np.ndarray


def fixed_interval_profiles(
    column_id: np.ndarray,
    t_gps_s: np.ndarray | None,
    interval_m: float,
    *,
    shot_id: np.ndarray | None = None,
    track_t_s: np.ndarray | None = None,
    track_station_m: np.ndarray | None = None,
    resolution_m: float = 0.2,
    min_points: int = 10,
) -> list[Profile]:
    """Profiles every ``interval_m`` along the track (module docstring).

    Parameters
    ----------
    column_id : ndarray of shape (N,)
    t_gps_s : ndarray of shape (N,), optional
    interval_m : float
    shot_id : ndarray of shape (N,), optional
        Scan order within a profile (default: the order given).
    track_t_s, track_station_m : ndarray of shape (M,), optional
        Cumulative distance along the trajectory at its epochs.
    resolution_m : float
        Distance between profiles when no trajectory is given.
    """
    col = np.asarray(column_id).astype(np.int64)
    if col.size == 0 or interval_m <= 0:
        return []
    order = np.argsort(col, kind="stable")
    cs = col[order]
    starts = np.r_[0, np.flatnonzero(np.diff(cs)) + 1]
    ends = np.r_[starts[1:], cs.size]
    cols = cs[starts]
    if t_gps_s is not None and np.all(np.isfinite(t_gps_s)):
        ts = np.asarray(t_gps_s, float)[order]
        tc = np.array([float(np.median(ts[a:b])) for a, b in zip(starts, ends, strict=True)])
    else:
        tc = np.full(cols.size, np.nan)
    if track_t_s is not None and track_station_m is not None and np.all(np.isfinite(tc)):
        st = np.interp(tc, track_t_s, track_station_m)
    else:
        st = np.arange(cols.size) * resolution_m
    out: list[Profile] = []
    targets = np.arange(float(st.min()), float(st.max()) + 1e-9, interval_m)
    used: set[int] = set()
    for x in targets:
        k = int(np.argmin(np.abs(st - x)))
        if k in used or ends[k] - starts[k] < min_points:
            continue
        used.add(k)
        idx = order[starts[k] : ends[k]]
        if shot_id is not None:
            idx = idx[np.argsort(np.asarray(shot_id)[idx], kind="stable")]
        out.append(Profile(len(out) + 1, int(cols[k]), float(st[k]), float(tc[k]), idx))
    return out
