"""Zero-point neighbours, profiles and horizontal resolution of the cloud (thesis 8.2).

- **Zero-point neighbours** (8.2.3): a zero shot (no return, range 0) keeps its index; a shot with
  a return whose previous or next shot *in the same profile* (column) is a zero shot borders a
  break of the scan: foliage, an edge with nothing behind it, glass. The flag feeds the
  vegetation/edge separation of chapter 12.
- **Profiles** (8.2.4): the cloud is a set of quasi-vertical profiles, one per scanner column;
  ``column_id`` (from the scanner's records or :mod:`mobilemap.sync.columns`) is carried to every
  point.
- **Horizontal resolution** (eq. 8.18): ``r_h = v_m / nbp``, ``nbp`` the profiles scanned per
  second and ``v_m`` the mean speed. Eq. 8.19 prints ``v_m = sqrt(sum(v_N^2 + v_E^2 + v_D^2)) / n``,
  which is not a mean speed (it is the RMS speed over sqrt(n)); the mean of the epoch speeds
  ``|v|`` over the scanning span is used. ``nbp`` is the inverse of the median interval between
  the starts of successive profiles, so that the scanner's pauses do not dilute it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobilemap.errors import ValidationError
from mobilemap.records import ScanShots, Trajectory

__all__ = [
    "Resolution",
    "horizontal_resolution",
    "profile_starts",
    "resolution_from_starts",
    "zero_neighbours",
]


def zero_neighbours(
    shot_id: NDArray[np.integer], column_id: NDArray[np.integer], is_zero: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """Flag the shots with a return next to a zero shot in the same profile.

    Parameters
    ----------
    shot_id : (S,) shot index in the scanner's stream (any order; unique).
    column_id : (S,) profile of each shot.
    is_zero : (S,) bool, no return.

    Returns
    -------
    (S,) bool, in the input order: True for a shot with a return whose previous or next shot
    (by shot id, present in the input and in the same column) is a zero shot. False for zero
    shots themselves.
    """
    sid = np.asarray(shot_id)
    col = np.asarray(column_id)
    zero = np.asarray(is_zero, dtype=bool)
    n = sid.size
    if col.shape != (n,) or zero.shape != (n,):
        raise ValidationError(
            f"shot_id, column_id and is_zero must have the same length, got {n}, "
            f"{col.shape}, {zero.shape}"
        )
    order = np.argsort(sid, kind="stable")
    s, c, z = sid[order], col[order], zero[order]
    if n > 1 and np.any(s[1:] == s[:-1]):
        raise ValidationError("shot_id: duplicated ids, expected one row per shot")
    flag = np.zeros(n, dtype=bool)
    # consecutive shots of the same profile (a missing id breaks the adjacency)
    adj = (c[1:] == c[:-1]) & (s[1:] - s[:-1] == 1)
    prev_zero = adj & z[:-1]  # shot k+1 follows a zero shot
    next_zero = adj & z[1:]  # shot k precedes a zero shot
    flag[1:] |= prev_zero
    flag[:-1] |= next_zero
    flag &= ~z
    out = np.empty(n, dtype=bool)
    out[order] = flag
    return out


def profile_starts(shots: ScanShots) -> NDArray[np.float64]:
    """(C,) s, time of the first timed shot of every profile (column), sorted."""
    t = shots.t_gps_s
    ok = np.isfinite(t)
    if not ok.any():
        return np.zeros(0)
    col = shots.column_id[ok].astype(np.int64)
    tt = t[ok]
    uniq, inv = np.unique(col, return_inverse=True)
    start = np.full(uniq.size, np.inf)
    np.minimum.at(start, inv, tt)
    return np.sort(start)


@dataclass(frozen=True)
class Resolution:
    """Eq. 8.18: ``r_h_m = mean_speed_mps / profiles_per_s`` (NaN if undefined)."""

    r_h_m: float
    mean_speed_mps: float
    profiles_per_s: float
    n_profiles: int


def horizontal_resolution(shots: ScanShots, traj: Trajectory) -> Resolution:
    """Mean horizontal resolution of the cloud (eq. 8.18, see the module docstring).

    The speed is the mean of ``|v|`` over the trajectory epochs inside the scanning span
    (epochs without velocity are skipped; NaN when none has one).
    """
    t_max = float(np.nanmax(shots.t_gps_s)) if np.isfinite(shots.t_gps_s).any() else np.nan
    return resolution_from_starts(profile_starts(shots), t_max, traj)


def resolution_from_starts(
    starts: NDArray[np.float64], t_max_s: float, traj: Trajectory
) -> Resolution:
    """Eq. 8.18 from the sorted profile starts (:func:`profile_starts`, s) and the last shot
    time ``t_max_s`` (what :func:`horizontal_resolution` computes from the shots)."""
    if starts.size < 2:
        return Resolution(float("nan"), float("nan"), float("nan"), int(starts.size))
    d = np.diff(starts)
    d = d[d > 0]
    nbp = 1.0 / float(np.median(d)) if d.size else float("nan")
    t0, t1 = starts[0], float(t_max_s)
    sel = (traj.t_gps_s >= t0) & (traj.t_gps_s <= t1)
    speed = np.linalg.norm(traj.vel_ned_mps[sel], axis=-1)
    speed = speed[np.isfinite(speed)]
    vm = float(speed.mean()) if speed.size else float("nan")
    return Resolution(vm / nbp, vm, nbp, int(starts.size))
