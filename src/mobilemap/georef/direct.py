"""Direct georeferencing of laser shots, thesis eq. 7.14 / 7.15.

For every shot with a return, at its own time ``t`` (the shot's ``t_gps_s``):

    r_p^e = r_nav^e(t) + R_n^e(t) R_b^n(t) [R_s^b r_p^s + a^b]

with ``r_nav`` and ``R_b^n`` interpolated from the trajectory (:mod:`.interpolate`), ``R_n^e``
the NED-to-ECEF rotation at the navigation centre, ``R_s^b`` the boresight
(:func:`mobilemap.frames.boresight2dcm`), ``a^b`` the scanner lever arm and ``r_p^s`` the
scanner-frame measurement ``xyz_s_m`` (eq. 6.3, as recorded by the scanner).

**Time**: the shot times are final. The synchronisation stage (:mod:`mobilemap.sync.shots`)
removes the announcement latency when it time-stamps the shots, so ``Calibration.
scanner_latency_s`` is *not* applied again here; the latency's uncertainty is part of the
shots' ``sd_t_s``.

The per-point work is one compiled, parallel pass (:mod:`.kernel`) over chunks of
``chunk_size`` shots, so the temporary memory is bounded by the chunk, not the cloud.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobilemap.errors import ValidationError
from mobilemap.georef import passes
from mobilemap.georef.interpolate import PositionMethod, TrajTable, check_times, traj_table
from mobilemap.records import Calibration, ScanShots, Trajectory

__all__ = ["DirectResult", "ProgressFn", "georeference", "select_shots"]

ProgressFn = Callable[[str, float], None]
Float = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class DirectResult:
    """Georeferenced points and the accounting of every shot.

    Attributes
    ----------
    index : (P,) int64, row in the input ``ScanShots`` of each point (ascending).
    xyz_ecef_m : (P, 3) m, ECEF WGS84.
    n_shots : int, shots given.
    n_zero : int, zero shots (no return): kept in ``ScanShots`` by index, not points unless
        ``include_zero``.
    n_untimed : int, shots with a return but no time (``t_gps_s`` NaN): not georeferenced.
    n_outside : int, timed shots with a return outside the trajectory span: not georeferenced.
    """

    index: NDArray[np.int64]
    xyz_ecef_m: Float
    n_shots: int
    n_zero: int
    n_untimed: int
    n_outside: int

    def __len__(self) -> int:
        return int(self.index.size)


def select_shots(
    shots: ScanShots, traj: Trajectory, *, include_zero: bool = False
) -> tuple[NDArray[np.int64], dict[str, int]]:
    """Rows of ``shots`` that can be georeferenced, and the counts of those that cannot.

    Returns
    -------
    index : (P,) int64, ascending.
    counts : dict with ``n_shots``, ``n_zero``, ``n_untimed``, ``n_outside``.
    """
    t = shots.t_gps_s
    zero = shots.is_zero
    timed = np.isfinite(t)
    inside = timed & (t >= traj.t_gps_s[0]) & (t <= traj.t_gps_s[-1])
    keep = inside if include_zero else inside & ~zero
    counts = {
        "n_shots": len(shots),
        "n_zero": int(zero.sum()),
        "n_untimed": int((~timed & ~zero).sum()),
        "n_outside": int((timed & ~inside & ~zero).sum()),
    }
    return np.flatnonzero(keep).astype(np.int64), counts


def georeference_rows(
    table: TrajTable,
    t_gps_s: Float,
    xyz_s_m: Float,
    cal: Calibration,
    out: Float | None = None,
) -> Float:
    """Eq. 7.14 for arbitrary times and scanner-frame vectors (one compiled pass, no chunking).

    Fastest on time-ordered shots (the interval is found by walking forward).

    Parameters
    ----------
    table : TrajTable from :func:`mobilemap.georef.interpolate.traj_table`.
    t_gps_s : (M,) s, inside the trajectory span.
    xyz_s_m : (M, 3) m, scanner frame.
    cal : Calibration (boresight and lever arm).
    out : (M, 3) float64, optional output buffer.

    Returns
    -------
    (M, 3) m, ECEF.
    """
    t = np.ascontiguousarray(t_gps_s, dtype=np.float64)
    check_times(table.t, t)
    xyz = np.ascontiguousarray(xyz_s_m, dtype=np.float64)
    if xyz.shape != (t.size, 3):
        raise ValidationError(f"xyz_s_m: expected shape ({t.size}, 3), got {xyz.shape}")
    res, _, _ = passes.run(table, t, cal=cal, xyz_s_m=xyz)
    if out is None:
        return res
    out[...] = res
    return out


def georeference(
    shots: ScanShots,
    traj: Trajectory,
    cal: Calibration,
    *,
    method: PositionMethod = "hermite",
    chunk_size: int = 1_000_000,
    include_zero: bool = False,
    progress: ProgressFn | None = None,
) -> DirectResult:
    """Georeference every shot with a return at its own time (eq. 7.14), in ECEF.

    Parameters
    ----------
    shots : ScanShots
        Time-stamped by the synchronisation stage (``t_gps_s`` final, see the module docstring).
    traj : Trajectory
        Pose of the navigation centre.
    cal : Calibration
        ``boresight_rad`` and ``lever_arm_m`` (the latency is already in the shot times).
    method : {"hermite", "linear"}
        Position interpolation (:func:`mobilemap.georef.interpolate.pose_at`).
    chunk_size : int
        Shots per compiled pass; bounds the temporary memory.
    include_zero : bool
        Also return the zero shots, at the scanner centre (their range is 0).
    progress : callable(stage: str, fraction: float), optional

    Returns
    -------
    DirectResult
        Shots without a time or outside the trajectory span are counted, never silently lost.
    """
    if chunk_size < 1:
        raise ValidationError(f"chunk_size: expected a positive integer, got {chunk_size}")
    index, counts = select_shots(shots, traj, include_zero=include_zero)
    table = traj_table(traj, method)
    out = np.empty((index.size, 3))
    for a in range(0, index.size, chunk_size):
        sel = index[a : a + chunk_size]
        georeference_rows(
            table, shots.t_gps_s[sel], shots.xyz_s_m[sel], cal, out=out[a : a + sel.size]
        )
        if progress is not None:
            progress("georeference", min(1.0, (a + sel.size) / max(index.size, 1)))
    return DirectResult(index=index, xyz_ecef_m=out, **counts)
