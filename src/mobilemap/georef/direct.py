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

The per-point work is one compiled loop (numba) over chunks of ``chunk_size`` shots, so the
temporary memory is bounded by the chunk, not the cloud.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.georef.interpolate import (
    PositionMethod,
    TrajTable,
    interp_attitude,
    interp_position,
    locate,
    traj_table,
)
from mobilemap.records import Calibration, ScanShots, Trajectory

__all__ = ["DirectResult", "ProgressFn", "georeference", "select_shots"]

ProgressFn = Callable[[str, float], None]
Float = NDArray[np.float64]
_A = frames.WGS84_A
_E2 = frames.WGS84_E2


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


@njit(cache=True)
def _georef_kernel(
    idx: NDArray[np.int64],
    w: Float,
    xyz_s: Float,
    t: Float,
    pos: Float,
    rate: Float,
    dcm: Float,
    phi: Float,
    hermite: bool,
    rsb: Float,
    lever: Float,
    out: Float,
) -> None:
    a = _A
    e2 = _E2
    p = np.empty(3)
    r = np.empty((3, 3))
    for m in range(idx.size):
        i = idx[m]
        interp_position(i, w[m], t, pos, rate, hermite, p)
        interp_attitude(i, w[m], dcm, phi, r)
        # lever + boresight: l^b = R_s^b r^s + a^b
        lb0 = rsb[0, 0] * xyz_s[m, 0] + rsb[0, 1] * xyz_s[m, 1] + rsb[0, 2] * xyz_s[m, 2]
        lb1 = rsb[1, 0] * xyz_s[m, 0] + rsb[1, 1] * xyz_s[m, 1] + rsb[1, 2] * xyz_s[m, 2]
        lb2 = rsb[2, 0] * xyz_s[m, 0] + rsb[2, 1] * xyz_s[m, 1] + rsb[2, 2] * xyz_s[m, 2]
        lb0 += lever[0]
        lb1 += lever[1]
        lb2 += lever[2]
        # to NED: l^n = R_b^n l^b
        ln = r[0, 0] * lb0 + r[0, 1] * lb1 + r[0, 2] * lb2
        le = r[1, 0] * lb0 + r[1, 1] * lb1 + r[1, 2] * lb2
        ld = r[2, 0] * lb0 + r[2, 1] * lb1 + r[2, 2] * lb2
        sl, cl = np.sin(p[0]), np.cos(p[0])
        so, co = np.sin(p[1]), np.cos(p[1])
        nn = a / np.sqrt(1.0 - e2 * sl * sl)  # prime-vertical radius
        # r_nav^e + R_n^e l^n, R_n^e columns: north, east, down at the navigation centre
        out[m, 0] = (nn + p[2]) * cl * co - sl * co * ln - so * le - cl * co * ld
        out[m, 1] = (nn + p[2]) * cl * so - sl * so * ln + co * le - cl * so * ld
        out[m, 2] = (nn * (1.0 - e2) + p[2]) * sl + cl * ln - sl * ld


def georeference_rows(
    table: TrajTable,
    t_gps_s: Float,
    xyz_s_m: Float,
    cal: Calibration,
    out: Float | None = None,
) -> Float:
    """Eq. 7.14 for arbitrary times and scanner-frame vectors (one compiled pass, no chunking).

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
    i, w = locate(table.t, t_gps_s)
    xyz = np.ascontiguousarray(xyz_s_m, dtype=np.float64)
    if xyz.shape != (i.size, 3):
        raise ValidationError(f"xyz_s_m: expected shape ({i.size}, 3), got {xyz.shape}")
    if out is None:
        out = np.empty((i.size, 3))
    rsb = np.ascontiguousarray(frames.boresight2dcm(*cal.boresight_rad))
    lever = np.asarray(cal.lever_arm_m, dtype=np.float64)
    _georef_kernel(
        i, w, xyz, table.t, table.pos, table.rate, table.dcm, table.phi, table.hermite,
        rsb, lever, out,
    )  # fmt: skip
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
