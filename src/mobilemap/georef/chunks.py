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
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.georef import passes
from mobilemap.georef.direct import georeference_rows
from mobilemap.georef.frame_table import FrameTable, frame_table
from mobilemap.georef.interpolate import PositionMethod, TrajTable, traj_table
from mobilemap.georef.neighbours import resolution_from_starts, zero_neighbours
from mobilemap.georef.output import OutputFrame, ecef2output, resolve_output
from mobilemap.georef.uncertainty import (
    ScannerErrorModel,
    propagate_rows,
    scan_errors,
    sigma_3d,
)
from mobilemap.records import Calibration, Cloud, ScanShots, Trajectory

__all__ = [
    "BLOCK_ROWS",
    "CHUNK_POINTS",
    "ChunkResult",
    "GeorefChunk",
    "GeorefPlan",
    "ShotBlocks",
    "plan_chunks",
    "run_chunk",
]

Float = NDArray[np.float64]
#: points per chunk: about 40 MB of temporaries (inputs, coordinates, covariances, LAS record)
CHUNK_POINTS = 100_000
#: shots read at a time from the source (about 6 MB of a block of ScanShots)
BLOCK_ROWS = 1 << 16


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


class ShotBlocks(Protocol):
    """Shots read by blocks of rows (a product file walked in bounded memory)."""

    def __len__(self) -> int: ...

    def block(self, a: int, b: int) -> ScanShots:
        """Rows ``[a, b)``, clipped to the shots."""
        ...


@dataclass(frozen=True, eq=False)
class _Whole:
    """A :class:`ScanShots` in memory as :class:`ShotBlocks`."""

    shots: ScanShots

    def __len__(self) -> int:
        return len(self.shots)

    def block(self, a: int, b: int) -> ScanShots:
        return self.shots.select(slice(max(a, 0), b))


@dataclass
class _Survey:
    """What the first pass over the shots found (counts, spans, profiles, skipped shots)."""

    counts: dict[str, int]
    n_points: int
    n_fallback: int
    n_zero_neighbour: int
    t_min: float
    t_max: float
    reach_m: float
    columns: NDArray[np.int64]
    starts: Float
    t_max_all: float
    skipped: NDArray[np.uint64]
    sorted_ids: bool


@dataclass(frozen=True, eq=False)
class GeorefPlan:
    """What every chunk shares (see the module docstring); built by :func:`plan_chunks`.

    The shots are walked by blocks of ``block_rows`` rows, twice: once by :func:`plan_chunks`
    (counts, the span of the points, their profiles), once by :meth:`chunks`; the memory is
    that of the trajectory and a few blocks, whatever the number of shots.
    """

    source: ShotBlocks
    traj: Trajectory
    cal: Calibration
    frame: OutputFrame
    table: TrajTable
    ftab: FrameTable | None
    survey: _Survey
    zn_whole: NDArray[np.bool_] | None
    scan_err: Float
    shares: bool
    nan_as_zero: bool
    method: str
    chunk_points: int
    block_rows: int
    _rows: dict[int, tuple[np.ndarray, ...]] = dataclasses.field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return self.survey.n_points

    @property
    def counts(self) -> dict[str, int]:
        return self.survey.counts

    @property
    def n_fallback(self) -> int:
        return self.survey.n_fallback

    def _points(self) -> Iterator[tuple[np.ndarray, ...]]:
        """The georeferenced shots' columns, block by block: t, xyz, range, h, v, sd_t,
        shot_id, column_id, intensity, zero_neighbour."""
        n, br = len(self.source), self.block_rows
        t_lo, t_hi = self.traj.t_gps_s[0], self.traj.t_gps_s[-1]
        sd_fill = self.cal.sd_scanner_latency_s
        for r0 in range(0, n, br):
            r1 = min(r0 + br, n)
            h0 = 1 if r0 > 0 else 0
            blk = self.source.block(r0 - h0, r1 + 1)
            if self.zn_whole is not None:
                zn = self.zn_whole[r0:r1]
            else:  # stream order: a shot's neighbours are the rows beside it (one row of halo)
                zn = zero_neighbours(blk.shot_id, blk.column_id, blk.is_zero)[h0 : h0 + r1 - r0]
            blk = blk.select(slice(h0, h0 + r1 - r0))
            t = blk.t_gps_s
            keep = np.isfinite(t) & (t >= t_lo) & (t <= t_hi) & ~blk.is_zero
            sel = np.flatnonzero(keep)
            if sel.size == 0:
                continue
            sd = blk.sd_t_s[sel]
            yield (
                t[sel], blk.xyz_s_m[sel], blk.range_m[sel], blk.h_angle_rad[sel],
                blk.v_angle_rad[sel], np.where(np.isfinite(sd), sd, sd_fill), blk.shot_id[sel],
                blk.column_id[sel], blk.intensity[sel], zn[sel],
            )  # fmt: skip

    def _pieces(self) -> Iterator[tuple[int, int, tuple[np.ndarray, ...]]]:
        """Chunks of exactly ``chunk_points`` points (the last one shorter), in shot order."""
        pending: list[tuple[np.ndarray, ...]] = []
        have, a = 0, 0
        cp = self.chunk_points
        src = self._points()
        done = False
        while not done:
            while have < cp:
                nxt = next(src, None)
                if nxt is None:
                    done = True
                    break
                pending.append(nxt)
                have += nxt[0].size
            while have >= cp or (done and have > 0):
                take = min(cp, have)
                cols = [np.concatenate([p[j] for p in pending]) if len(pending) > 1
                        else pending[0][j] for j in range(10)]  # fmt: skip
                piece = tuple(c[:take] for c in cols)
                rest = tuple(c[take:] for c in cols)
                pending = [rest] if rest[0].size else []
                have -= take
                yield a, a + take, piece
                a += take

    def chunks(self) -> Iterator[GeorefChunk]:
        """The chunks in shot order, each gathered when asked for (bounded memory)."""
        tt, n_ep = self.table.t, self.table.t.size
        for a, b, p in self._pieces():
            t = p[0]
            # the intervals of the first and last time, and the next one (a time on an epoch)
            lo = int(np.clip(np.searchsorted(tt, t.min(), "right") - 1, 0, n_ep - 2))
            hi = int(np.clip(np.searchsorted(tt, t.max(), "right") - 1, 0, n_ep - 2))
            i1 = min(hi + 2, n_ep - 1)
            ftab = None
            if self.ftab is not None:
                ftab = dataclasses.replace(self.ftab, seg=self.ftab.seg[lo:i1])
            self._rows[a] = (p[0], p[6], p[7], p[8], p[9])  # for cloud(), until it is called
            yield GeorefChunk(
                a, b, _segment(self.table, lo, i1), ftab, self.frame, t, p[1], p[2], p[3],
                p[4], p[5], self.cal, self.scan_err, self.shares, self.nan_as_zero,
            )  # fmt: skip

    def cloud(self, r: ChunkResult) -> Cloud:
        """The cloud rows of a chunk's result (as :func:`georeference_cloud` builds them)."""
        rows = self._rows.pop(r.a, None)
        if rows is None:  # a chunk of another walk: found again
            p = next(p for a, _, p in self._pieces() if a == r.a)
            rows = (p[0], p[6], p[7], p[8], p[9])
        t, sid, col, inten, zn = rows
        return Cloud(
            xyz_m=r.xyz,
            t_gps_s=t,
            shot_id=sid,
            column_id=col,
            intensity=inten.astype(np.uint16),
            cov6_m2=r.cov6,
            sigma_3d_m=sigma_3d(r.cov6),
            zero_neighbour=zn.astype(np.uint8),
            crs_wkt=self.frame.wkt(),
        )

    def extent(self) -> tuple[Float, Float]:
        """A box (lo, hi) in the output frame that holds every point: the trajectory within
        the shots' span widened by the longest range (for the LAS scales and offsets, fixed
        before the first chunk is written)."""
        if self.n_points == 0:
            return np.zeros(3), np.zeros(3)
        sv = self.survey
        k = (self.traj.t_gps_s >= sv.t_min - 1.0) & (self.traj.t_gps_s <= sv.t_max + 1.0)
        tr = self.traj.select(k) if k.sum() >= 1 else self.traj
        xe = np.stack(frames.geodetic2ecef(tr.lat_rad, tr.lon_rad, tr.h_m), axis=-1)
        reach = sv.reach_m + 10.0
        lo, hi = xe.min(axis=0) - reach, xe.max(axis=0) + reach
        corners = np.array([[(lo, hi)[(j >> q) & 1][q] for q in range(3)] for j in range(8)])
        box, _ = ecef2output(np.vstack([corners, xe]), None, self.frame)
        return box.min(axis=0), box.max(axis=0)

    def report_parts(self) -> dict[str, object]:
        """The fields of :class:`~mobilemap.georef.GeorefReport` but ``elapsed_s`` and
        ``shares``."""
        sv = self.survey
        return dict(
            n_shots=sv.counts["n_shots"], n_zero=sv.counts["n_zero"], n_points=sv.n_points,
            n_untimed=sv.counts["n_untimed"], n_outside=sv.counts["n_outside"],
            n_zero_neighbour=sv.n_zero_neighbour, n_sd_t_fallback=sv.n_fallback,
            n_columns=int(sv.columns.size),
            resolution=resolution_from_starts(sv.starts, sv.t_max_all, self.traj),
            method=self.method, frame=self.frame, skipped_shot_id=sv.skipped,
        )  # fmt: skip


def _survey(
    source: ShotBlocks, traj: Trajectory, block_rows: int, zn_whole: NDArray[np.bool_] | None
) -> _Survey:
    """The first pass: what :func:`~.direct.select_shots`, :func:`~.neighbours.profile_starts`
    and the report compute on the whole, accumulated block by block (the same numbers)."""
    counts = {"n_shots": 0, "n_zero": 0, "n_untimed": 0, "n_outside": 0}
    n_pts = n_fb = n_zn = 0
    t_min, t_max, t_all, reach = np.inf, -np.inf, -np.inf, -np.inf
    cols: list[np.ndarray] = [np.zeros(0, np.int64)]
    st_col, st_t = np.zeros(0, np.int64), np.zeros(0)
    skipped: list[np.ndarray] = []
    t_lo, t_hi = traj.t_gps_s[0], traj.t_gps_s[-1]
    ordered = True
    n = len(source)
    for r0 in range(0, n, block_rows):
        r1 = min(r0 + block_rows, n)
        h0 = 1 if r0 > 0 else 0
        blk = source.block(r0 - h0, r1 + 1)
        sid = blk.shot_id.astype(np.int64)
        if sid.size > 1 and np.any(np.diff(sid) <= 0):  # the halo joins it to the last block
            ordered = False
        if zn_whole is not None:
            zn = zn_whole[r0:r1]
        else:
            zn = zero_neighbours(blk.shot_id, blk.column_id, blk.is_zero)[h0 : h0 + r1 - r0]
        blk = blk.select(slice(h0, h0 + r1 - r0))
        t, zero = blk.t_gps_s, blk.is_zero
        timed = np.isfinite(t)
        inside = timed & (t >= t_lo) & (t <= t_hi)
        keep = inside & ~zero
        counts["n_shots"] += len(blk)
        counts["n_zero"] += int(zero.sum())
        counts["n_untimed"] += int((~timed & ~zero).sum())
        counts["n_outside"] += int((timed & ~inside & ~zero).sum())
        skipped.append(blk.shot_id[~zero & ~keep])
        if timed.any():
            t_all = max(t_all, float(np.max(t[timed])))
            uc, inv = np.unique(blk.column_id[timed].astype(np.int64), return_inverse=True)
            m = np.full(uc.size, np.inf)
            np.minimum.at(m, inv, t[timed])
            st_col, st_t = np.concatenate([st_col, uc]), np.concatenate([st_t, m])
            uc, inv = np.unique(st_col, return_inverse=True)
            m = np.full(uc.size, np.inf)
            np.minimum.at(m, inv, st_t)
            st_col, st_t = uc, m
        if not keep.any():
            continue
        n_pts += int(keep.sum())
        n_fb += int((~np.isfinite(blk.sd_t_s[keep])).sum())
        n_zn += int(zn[keep].sum())
        tk = t[keep]
        t_min, t_max = min(t_min, float(tk.min())), max(t_max, float(tk.max()))
        reach = max(reach, float(np.nanmax(np.abs(blk.range_m[keep]))))
        cols = [np.unique(np.concatenate([cols[0], blk.column_id[keep].astype(np.int64)]))]
    return _Survey(
        counts=counts, n_points=n_pts, n_fallback=n_fb, n_zero_neighbour=n_zn, t_min=t_min,
        t_max=t_max, reach_m=reach, columns=cols[0], starts=np.sort(st_t), t_max_all=t_all,
        skipped=np.concatenate(skipped).astype(np.uint64) if skipped else np.zeros(0, np.uint64),
        sorted_ids=ordered,
    )  # fmt: skip


def plan_chunks(
    shots: ScanShots | ShotBlocks,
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
    block_rows: int = BLOCK_ROWS,
) -> GeorefPlan:
    """The chunked form of :func:`~mobilemap.georef.georeference_cloud` (same parameters).

    ``shots`` is a :class:`ScanShots` or shots read by blocks (:class:`ShotBlocks`, e.g.
    :class:`mobilemap.pipeline.products.ShotsFile`), walked ``block_rows`` rows at a time.

    Raises
    ------
    ConfigError
        Output frame problems.
    ValidationError
        ``chunk_points`` or ``block_rows`` below 1.
    """
    if chunk_points < 1 or block_rows < 1:
        raise ValidationError(
            f"chunk_points, block_rows: expected positive integers, got {chunk_points},"
            f" {block_rows}"
        )
    frame = resolve_output(crs, height)
    source: ShotBlocks = _Whole(shots) if isinstance(shots, ScanShots) else shots
    zn_whole = None
    survey = _survey(source, traj, block_rows, None)
    if not survey.sorted_ids:  # shots not in stream order: neighbours by id over the whole
        whole = source.block(0, len(source))
        zn_whole = zero_neighbours(whole.shot_id, whole.column_id, whole.is_zero)
        survey = _survey(source, traj, block_rows, zn_whole)
    table = traj_table(traj, method)
    se = scanner_errors if scanner_errors is not None else ScannerErrorModel()
    return GeorefPlan(
        source=source, traj=traj, cal=cal, frame=frame, table=table,
        ftab=frame_table(table, frame), survey=survey, zn_whole=zn_whole,
        scan_err=np.asarray(scan_errors(se), dtype=np.float64), shares=shares,
        nan_as_zero=missing_cov == "zero", method=method, chunk_points=chunk_points,
        block_rows=block_rows,
    )  # fmt: skip
