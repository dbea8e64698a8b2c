"""Georeferencing by time chunks, for bounded memory and for other processes or machines.

:func:`plan_chunks` digests the trajectory once (:class:`~.interpolate.TrajTable`, the output
frame's :class:`~.frame_table.FrameTable`) and cuts the georeferenced shots, in shot order, into
chunks of at most ``chunk_points``. Each :class:`GeorefChunk` carries its shots and only the
trajectory segment under them (the epochs from the interval of its first time to one past the
interval of its last), so :func:`run_chunk` needs nothing else: it can run in this process or
on a dask.distributed worker and gives the same numbers, because every point depends only on
its own interval (the kernels locate a time by the same ``searchsorted(t, 'right') - 1`` in a
segment that holds its interval and the next one).

:meth:`GeorefPlan.cloud` turns a chunk's result into the :class:`~mobilemap.records.Cloud` rows
of :func:`~mobilemap.georef.georeference_cloud` (same points, same order, same values), and
:meth:`GeorefPlan.report` the :class:`~mobilemap.georef.GeorefReport` of the whole cloud.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.georef import passes
from mobilemap.georef.direct import georeference_rows, select_shots
from mobilemap.georef.frame_table import FrameTable, frame_table
from mobilemap.georef.interpolate import PositionMethod, TrajTable, traj_table
from mobilemap.georef.neighbours import horizontal_resolution, zero_neighbours
from mobilemap.georef.output import OutputFrame, ecef2output, resolve_output
from mobilemap.georef.uncertainty import (
    ScannerErrorModel,
    propagate_rows,
    scan_errors,
    sigma_3d,
)
from mobilemap.records import Calibration, Cloud, ScanShots, Trajectory

__all__ = ["CHUNK_POINTS", "ChunkResult", "GeorefChunk", "GeorefPlan", "plan_chunks", "run_chunk"]

Float = NDArray[np.float64]
#: points per chunk: about 100 MB of temporaries (inputs, coordinates, covariances, LAS record)
CHUNK_POINTS = 250_000


@dataclass(frozen=True, eq=False)
class GeorefChunk:
    """One time chunk: rows ``[a, b)`` of the georeferenced shots and what their pass needs.

    Attributes
    ----------
    a, b : int, rows of the plan's point index.
    table : TrajTable, the trajectory segment under the chunk.  ftab : FrameTable or None, its
        ``seg`` cut to the same intervals.  frame : OutputFrame.
    t_gps_s, range_m, h_angle_rad, v_angle_rad, sd_t_s : (M,).  xyz_s_m : (M, 3) m.
    cal : Calibration.  scan_err : (4,) the scanner's error model.
    shares, nan_as_zero : bool.
    """

    a: int
    b: int
    table: TrajTable
    ftab: FrameTable | None
    frame: OutputFrame
    t_gps_s: Float
    xyz_s_m: Float
    range_m: Float
    h_angle_rad: Float
    v_angle_rad: Float
    sd_t_s: Float
    cal: Calibration
    scan_err: Float
    shares: bool
    nan_as_zero: bool


@dataclass(frozen=True, eq=False)
class ChunkResult:
    """Output of :func:`run_chunk`: xyz (M, 3), cov6 (M, 6), shares (M, 9) or None."""

    a: int
    b: int
    xyz: Float
    cov6: Float
    shares: Float | None


def run_chunk(c: GeorefChunk) -> ChunkResult:
    """Georeference one chunk with its covariances (the pass of ``georeference_cloud``)."""
    if c.ftab is not None or c.frame.kind == "ecef":
        xyz, cov6, sh = passes.run(
            c.table, c.t_gps_s, cal=c.cal, xyz_s_m=c.xyz_s_m, range_m=c.range_m,
            h_angle_rad=c.h_angle_rad, v_angle_rad=c.v_angle_rad, sd_t_s=c.sd_t_s,
            scan_err=c.scan_err, ftab=c.ftab, want_cov=True, want_share=c.shares,
            nan_as_zero=c.nan_as_zero,
        )  # fmt: skip
        return ChunkResult(c.a, c.b, xyz, cov6, sh if c.shares else None)
    pe = georeference_rows(c.table, c.t_gps_s, c.xyz_s_m, c.cal)
    se = ScannerErrorModel(*(float(v) for v in c.scan_err))  # the fields in scan_errors' order
    ce, shp = propagate_rows(
        c.table, c.t_gps_s, c.range_m, c.h_angle_rad, c.v_angle_rad, c.sd_t_s, c.cal, se,
        shares=c.shares, missing_cov="zero" if c.nan_as_zero else "nan",
    )  # fmt: skip
    xyz, co = ecef2output(pe, ce, c.frame)
    assert co is not None
    return ChunkResult(c.a, c.b, xyz, co, shp)


def _segment(table: TrajTable, i0: int, i1: int) -> TrajTable:
    """Epochs ``[i0, i1]`` (inclusive) and the intervals between them."""
    ep, iv = slice(i0, i1 + 1), slice(i0, i1)
    return dataclasses.replace(
        table, t=table.t[ep], pos=table.pos[ep], rate=table.rate[ep], vel=table.vel[ep],
        dcm=table.dcm[ep], phi=table.phi[iv], cov_pos=table.cov_pos[ep],
        cov_rpy=table.cov_rpy[ep], cpos=table.cpos[iv], trig=table.trig[ep],
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class GeorefPlan:
    """What every chunk shares (see the module docstring); built by :func:`plan_chunks`."""

    shots: ScanShots
    traj: Trajectory
    cal: Calibration
    frame: OutputFrame
    table: TrajTable
    ftab: FrameTable | None
    index: NDArray[np.int64]
    counts: dict[str, int]
    sd_t_s: Float
    n_fallback: int
    zero_neighbour: NDArray[np.bool_]
    scan_err: Float
    shares: bool
    nan_as_zero: bool
    method: str
    chunk_points: int

    @property
    def n_points(self) -> int:
        return int(self.index.size)

    def chunks(self) -> Iterator[GeorefChunk]:
        """The chunks in shot order, each gathered when asked for (bounded memory)."""
        tt, n_ep = self.table.t, self.table.t.size
        for a in range(0, self.n_points, self.chunk_points):
            b = min(a + self.chunk_points, self.n_points)
            sel = self.index[a:b]
            t = self.shots.t_gps_s[sel]
            # the intervals of the first and last time, and the next one (a time on an epoch)
            lo = int(np.clip(np.searchsorted(tt, t.min(), "right") - 1, 0, n_ep - 2))
            hi = int(np.clip(np.searchsorted(tt, t.max(), "right") - 1, 0, n_ep - 2))
            i1 = min(hi + 2, n_ep - 1)
            ftab = None
            if self.ftab is not None:
                ftab = dataclasses.replace(self.ftab, seg=self.ftab.seg[lo:i1])
            yield GeorefChunk(
                a, b, _segment(self.table, lo, i1), ftab, self.frame, t,
                self.shots.xyz_s_m[sel], self.shots.range_m[sel], self.shots.h_angle_rad[sel],
                self.shots.v_angle_rad[sel], self.sd_t_s[a:b], self.cal, self.scan_err,
                self.shares, self.nan_as_zero,
            )  # fmt: skip

    def cloud(self, r: ChunkResult) -> Cloud:
        """The cloud rows of a chunk's result (as :func:`georeference_cloud` builds them)."""
        sel = self.index[r.a : r.b]
        return Cloud(
            xyz_m=r.xyz,
            t_gps_s=self.shots.t_gps_s[sel],
            shot_id=self.shots.shot_id[sel],
            column_id=self.shots.column_id[sel],
            intensity=self.shots.intensity[sel].astype(np.uint16),
            cov6_m2=r.cov6,
            sigma_3d_m=sigma_3d(r.cov6),
            zero_neighbour=self.zero_neighbour[sel].astype(np.uint8),
            crs_wkt=self.frame.wkt(),
        )

    def extent(self) -> tuple[Float, Float]:
        """A box (lo, hi) in the output frame that holds every point: the trajectory within
        the shots' span widened by the longest range (for the LAS scales and offsets, fixed
        before the first chunk is written)."""
        if self.n_points == 0:
            return np.zeros(3), np.zeros(3)
        t = self.shots.t_gps_s[self.index]
        k = (self.traj.t_gps_s >= t.min() - 1.0) & (self.traj.t_gps_s <= t.max() + 1.0)
        tr = self.traj.select(k) if k.sum() >= 1 else self.traj
        xe = np.stack(frames.geodetic2ecef(tr.lat_rad, tr.lon_rad, tr.h_m), axis=-1)
        reach = float(np.nanmax(np.abs(self.shots.range_m[self.index]))) + 10.0
        lo, hi = xe.min(axis=0) - reach, xe.max(axis=0) + reach
        corners = np.array([[(lo, hi)[(j >> q) & 1][q] for q in range(3)] for j in range(8)])
        box, _ = ecef2output(np.vstack([corners, xe]), None, self.frame)
        return box.min(axis=0), box.max(axis=0)

    def report_parts(self) -> dict[str, object]:
        """The fields of :class:`~mobilemap.georef.GeorefReport` but ``elapsed_s`` and
        ``shares``."""
        skipped = np.setdiff1d(np.flatnonzero(~self.shots.is_zero), self.index, assume_unique=True)
        return dict(
            n_shots=self.counts["n_shots"], n_zero=self.counts["n_zero"], n_points=self.n_points,
            n_untimed=self.counts["n_untimed"], n_outside=self.counts["n_outside"],
            n_zero_neighbour=int(self.zero_neighbour[self.index].sum()),
            n_sd_t_fallback=self.n_fallback,
            n_columns=int(np.unique(self.shots.column_id[self.index]).size),
            resolution=horizontal_resolution(self.shots, self.traj), method=self.method,
            frame=self.frame, skipped_shot_id=self.shots.shot_id[skipped],
        )  # fmt: skip


def plan_chunks(
    shots: ScanShots,
    traj: Trajectory,
    cal: Calibration,
    *,
    crs: str | OutputFrame,
    height: Literal["ellipsoidal", "orthometric"] = "ellipsoidal",
    scanner_errors: ScannerErrorModel | None = None,
    shares: bool = False,
    method: PositionMethod = "hermite",
    missing_cov: Literal["nan", "zero"] = "nan",
    chunk_points: int = CHUNK_POINTS,
) -> GeorefPlan:
    """The chunked form of :func:`~mobilemap.georef.georeference_cloud` (same parameters).

    Raises
    ------
    ConfigError
        Output frame problems.
    ValidationError
        ``chunk_points`` below 1.
    """
    if chunk_points < 1:
        raise ValidationError(f"chunk_points: expected a positive integer, got {chunk_points}")
    frame = resolve_output(crs, height)
    index, counts = select_shots(shots, traj)
    table = traj_table(traj, method)
    sd_t = shots.sd_t_s[index]
    fallback = ~np.isfinite(sd_t)
    se = scanner_errors if scanner_errors is not None else ScannerErrorModel()
    return GeorefPlan(
        shots=shots, traj=traj, cal=cal, frame=frame, table=table,
        ftab=frame_table(table, frame), index=index, counts=counts,
        sd_t_s=np.where(fallback, cal.sd_scanner_latency_s, sd_t), n_fallback=int(fallback.sum()),
        zero_neighbour=zero_neighbours(shots.shot_id, shots.column_id, shots.is_zero),
        scan_err=np.asarray(scan_errors(se), dtype=np.float64), shares=shares,
        nan_as_zero=missing_cov == "zero", method=method, chunk_points=chunk_points,
    )  # fmt: skip
