"""The sync step's decoding and time-stamping of the shots, in memory or by parts.

By parts (:func:`decode_and_time` with a path), each decoded file goes to ``products/shots.npz``
as it comes (:class:`~mobilemap.pipeline.shots_file.ShotsWriter`), the shot clock is fitted from
the per-file slots, then the shots are time-stamped block by block from the file: the same
numbers as :func:`~mobilemap.sync.shots.estimate_shot_times` on the whole, in memory bounded but
for the shot times.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.io.gx_stream import GxStream, decode_capture_files
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.shots_file import ShotsWriter
from mobilemap.pipeline.sync_result import ShotStats
from mobilemap.records import ScanShots
from mobilemap.sync.columns import ColumnCheckByBlocks
from mobilemap.sync.shots import ShotTiming, StreamSlots, estimate_shot_times, fit_shot_clock

__all__ = ["decode_and_time"]


def decode_and_time(
    inputs: ProjectInputs,
    caps: list[Any],
    scan_name: str,
    timing_kw: dict[str, Any],
    res_rad: float | None,
    by_parts: Path | None,
) -> tuple[GxStream, ShotTiming, ShotStats | None, ColumnCheckByBlocks | None]:
    """Decode the capture's files and time-stamp every shot.

    Parameters
    ----------
    caps : list
        The capture, alone in a list that this function empties (so that the caller holds no
        reference to it: its bytes are freed once every file is decoded).
    by_parts : path, optional
        Write the shots there by parts (``products/shots.npz``); None: in memory.

    Returns
    -------
    (stream, timing, stats, column check by blocks)
        By parts, the stream's and the timing's shots are empty, ``stats`` has their counts and
        the column check by blocks has seen every file; in memory the last two are None.
    """
    if by_parts is None:
        stream = decode_capture_files(caps.pop(), inputs.on_error, scan_name)
        timing = estimate_shot_times(
            stream.shots, stream.t_ann_pc_s, file_last_shot_id=stream.file_last_shot_id,
            file_last_column_id=stream.file_last_column_id, **timing_kw,
        )  # fmt: skip
        return stream, timing, None, None
    # the angle split can put a change one or two shots off where the noise is large
    col_check = ColumnCheckByBlocks(resolution_rad=res_rad, tolerance=2)
    with ShotsWriter(by_parts) as sw:
        stream, timing, stats = _stream_shots(inputs, caps, scan_name, sw, timing_kw, col_check)
    return stream, timing, stats, col_check


#: shots time-stamped at a time when they go through the file by parts
_BLOCK_ROWS = 1 << 18


def _stream_shots(
    inputs: ProjectInputs,
    caps: list[Any],
    scan_name: str,
    sw: ShotsWriter,
    timing_kw: dict[str, Any],
    col_check: ColumnCheckByBlocks,
) -> tuple[GxStream, ShotTiming, ShotStats]:
    """Decode the capture's files into ``sw`` (their per-file slots kept), fit the shot clock,
    then time-stamp the shots block by block from what ``sw`` holds (the same numbers as
    :func:`~mobilemap.sync.shots.estimate_shot_times` on the whole).

    Each file's angles, zero flags and columns go to ``col_check``. Returns the stream (its
    shots empty), the timing and the shots' counts.
    """
    slots = StreamSlots()
    n_zero = 0

    def sink(part: ScanShots) -> None:
        nonlocal n_zero
        slots.add(part)
        sw.add(part)
        zero = part.is_zero
        n_zero += int(zero.sum())
        col_check.add(part.h_angle_rad, zero, part.column_id)

    cap = caps.pop()  # the last reference but the inputs' memo
    stream = decode_capture_files(cap, inputs.on_error, scan_name, sink=sink)
    inputs.forget("scanner")  # the capture's bytes: every file is decoded
    del cap  # now freed (the caller handed its reference over in ``caps``)
    timing, sclock = fit_shot_clock(
        slots.summary(), stream.t_ann_pc_s, file_last_shot_id=stream.file_last_shot_id,
        file_last_column_id=stream.file_last_column_id, **timing_kw,
    )  # fmt: skip
    ords = sclock.ordinals()
    n_timed, sds = 0, []
    for a in range(0, len(sw), _BLOCK_ROWS):
        b = a + _BLOCK_ROWS
        t, sd = sclock.times(
            sw.rows("shot_id", a, b), sw.rows("column_id", a, b), sw.rows("file_index", a, b), ords
        )
        sw.add_times(t, sd)
        n_timed += int(np.isfinite(t).sum())
        sds.append(sd)  # for their median: the one array of every shot kept
    stats = ShotStats.from_sd(len(sw), n_timed, np.concatenate(sds), n_zero)
    return stream, timing, stats
