"""The GX files of a scanner capture decoded as one stream of shots (thesis 7.5).

The scanner link announces each ``.bin`` file and then transfers it
(:func:`mobilemap.io.pcap.read_scanner_capture`); :func:`decode_capture_files` decodes the files
in announcement order with ``shot_id`` running across them, reserves the ids of what is missing
(files not transferred, columns lost between files, records whose bytes were never captured) so
that every shot keeps its index in the scanner's stream, and returns each file's announcement
time and last shot and column for the timing of :mod:`mobilemap.sync.shots`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobilemap.errors import CaptureGapError, EstimationError, ParseError
from mobilemap.io.gx import GxFile, GxLayout, read_gx
from mobilemap.io.report import OnError, ReadReport
from mobilemap.records import ScanShots

__all__ = ["GxStream", "column_structure", "decode_capture_files"]


@dataclass(frozen=True, eq=False)
class GxStream:
    """The shots of every ``.bin`` file of a capture, in stream order.

    Attributes
    ----------
    shots : ScanShots
        Every decoded shot (``shot_id`` the index in the stream, ``file_index`` the file's).
    t_ann_pc_s : ndarray of shape (F,), s
        Announcement of each file on the laptop clock (NaN: transferred without one).
    file_last_shot_id, file_last_column_id : ndarray of shape (F,), int64
        Last shot id and column of each file (reserved ids included).
    names : list of str
        The files, in stream order.
    report : ReadReport
        The GX records read and rejected, summed over the files.
    warnings : list of str
        What was missing and how it was accounted for.
    """

    shots: ScanShots
    t_ann_pc_s: np.ndarray
    file_last_shot_id: np.ndarray
    file_last_column_id: np.ndarray
    names: list[str]
    report: ReadReport
    warnings: list[str] = field(default_factory=list)


def decode_capture_files(
    cap: Any,
    on_error: OnError,
    scan_name: str,
    sink: Callable[[ScanShots], None] | None = None,
) -> GxStream:
    """Decode the ``.bin`` files of a scanner capture in scan order; shot ids run across files.

    Parameters
    ----------
    cap : ScannerCapture
        What :func:`mobilemap.io.pcap.read_scanner_capture` read.
    on_error : {"raise", "warn", "skip"}
        Under "warn"/"skip" a file announced but not transferred, incomplete, or columns missing
        between two files are warnings (their shot ids reserved) instead of errors.
    scan_name : str
        The capture's name, for the messages.
    sink : callable(ScanShots), optional
        Receives each file's shots as it is decoded, in stream order, instead of
        :attr:`GxStream.shots` (then empty): a capture decoded in bounded memory.

    Returns
    -------
    GxStream

    Raises
    ------
    CaptureGapError
        A file incomplete in the capture or announced and not transferred (under "raise").
    EstimationError
        Columns missing between two files (under "raise", or at the start), no shot decoded.
    """
    warnings: list[str] = []
    ann = cap.announcements
    items: list[tuple[float, str, int, float]] = []  # (order key, name, file idx, t_ann)
    for k in range(len(ann)):
        fidx = int(ann.file_index[k])
        items.append((float(ann.t_pc_s[k]), str(ann.name[k]), fidx, float(ann.t_pc_s[k])))
    announced = {int(i) for i in ann.file_index.tolist() if i >= 0}
    for i, f in enumerate(cap.files):
        if i not in announced and f.name.lower().endswith(".bin"):
            # already rejected by the reader ("unmatched_transfer") unless on_error allows it
            warnings.append(f"{f.name}: transferred without an announcement; timed from its run")
            items.append((float(f.t_first_pc_s), f.name, i, float("nan")))
    items.sort(key=lambda x: x[0])
    gx_report = ReadReport(source=scan_name, format="gx", on_error=on_error)
    parts: list[ScanShots] = []
    n_parts = 0
    t_ann: list[float] = []
    last_sid: list[int] = []
    last_col: list[int] = []
    names: list[str] = []
    next_id = 0
    prev_col: int | None = None
    col_len: list[int] = []
    for k, (_, name, fidx, ta) in enumerate(items):
        if fidx < 0:
            msg = f"{scan_name}: {name} is announced but its transfer is not in the capture"
            if on_error == "raise":
                raise CaptureGapError(msg, source=scan_name)
            warnings.append(msg + "; its shots are missing")
            gx = None
        else:
            f = cap.files[fidx]
            if not f.complete:
                msg = (
                    f"{scan_name}: {name} is incomplete in the capture (missing bytes"
                    f" {list(f.gaps)[:3]}; the data connection's start or end not captured)"
                )
                if on_error == "raise":
                    raise CaptureGapError(msg, source=scan_name)
                warnings.append(msg)
            res = read_gx(f.data, first_shot_id=next_id, file_index=k, on_error=on_error)
            if f.gaps and res.data.columns:
                res = type(res)(_drop_gap_shots(res.data, f.gaps, name, warnings), res.report)
            r = res.report
            gx_report.records += r.records
            gx_report.rejected_by_reason.update(r.rejected_by_reason)
            gx_report.bytes_read += r.bytes_read
            gx_report.bytes_skipped += r.bytes_skipped
            gx = res.data
        if gx is not None and gx.columns:
            c0 = gx.columns[0].index
            if prev_col is not None and c0 != prev_col + 1:
                gap = c0 - prev_col - 1
                msg = (
                    f"{scan_name}: {name} starts at column {c0} but the previous file ended at"
                    f" column {prev_col}: {gap} column(s) missing from the capture"
                )
                if on_error == "raise" or gap < 0 or not col_len:
                    raise EstimationError(msg)
                # keep the ids of what follows their index in the stream: reserve the missing
                # columns at the median column length (flagged)
                n_res = gap * int(np.median(col_len))
                warnings.append(msg + f"; {n_res} shot ids reserved for them")
                res = read_gx(f.data, first_shot_id=next_id + n_res, file_index=k, on_error="skip")
                gx = res.data
            col_len += [c.n_records for c in gx.columns]
            prev_col = gx.columns[-1].index
            n_parts += 1
            if sink is None:
                parts.append(gx.shots)
            else:
                sink(gx.shots)
            last_sid.append(gx.next_shot_id - 1)
            last_col.append(gx.columns[-1].index)
            next_id = gx.next_shot_id
        else:
            if gx is None and col_len:
                # a whole file lost: reserve two median columns so later ids stay stream ids
                n_res = 2 * int(np.median(col_len))
                next_id += n_res
                if prev_col is not None:
                    prev_col += 2
                warnings.append(f"{name}: {n_res} shot ids reserved for the missing file")
            last_sid.append(next_id - 1)
            last_col.append(prev_col if prev_col is not None else 0)
        t_ann.append(ta)
        names.append(name)
    if not n_parts:
        raise EstimationError(f"{scan_name}: no shot decoded from the {len(items)} .bin files")
    return GxStream(
        shots=ScanShots.concatenate(parts) if sink is None else ScanShots.empty(),
        t_ann_pc_s=np.asarray(t_ann),
        file_last_shot_id=np.asarray(last_sid, np.int64),
        file_last_column_id=np.asarray(last_col, np.int64),
        names=names,
        report=gx_report,
        warnings=warnings,
    )


def _drop_gap_shots(
    gx: GxFile, gaps: tuple[tuple[int, int], ...], name: str, warnings: list[str]
) -> GxFile:
    """Leave out the shots whose record bytes were never captured (zero-filled by the reader).

    Their ids stay reserved: the shots that remain keep their index in the stream.
    """
    lay = GxLayout()
    rs = int(gx.header.get("record_size", lay.record_sizes[0]))
    offs = np.concatenate(
        [
            c.byte_offset + len(lay.begin_marker) + lay.column_header_size
            + rs * np.arange(c.n_records, dtype=np.int64)
            for c in gx.columns
        ]
    )  # fmt: skip
    bad = np.zeros(offs.size, bool)
    for a, b in gaps:
        bad |= (offs < b) & (offs + rs > a)
    if not bad.any():
        return gx
    warnings.append(
        f"{name}: {int(bad.sum())} shots fall in bytes missing from the capture; left out"
        " (their shot ids stay reserved)"
    )
    return dataclasses.replace(gx, shots=gx.shots.select(~bad))


def column_structure(cap: Any, warnings: list[str]) -> tuple[int, int] | None:
    """(shots per column, columns per file) from the first complete transferred ``.bin`` files.

    The most frequent counts of the first five files that decode; files that do not decode are
    named in ``warnings``. None when none decodes.
    """

    n_col: list[int] = []
    n_shot: list[int] = []
    for f in cap.files:
        if not f.complete or not f.name.lower().endswith(".bin"):
            continue
        try:
            gx = read_gx(f.data, on_error="raise").data
        except ParseError as exc:
            warnings.append(f"bench file {f.name} not decoded: {exc}")
            continue
        n_col.append(len(gx.columns))
        n_shot.extend(c.n_records for c in gx.columns)
        if len(n_col) >= 5:
            break
    if not n_col:
        return None
    vals, cnt = np.unique(np.asarray(n_shot), return_counts=True)
    cvals, ccnt = np.unique(np.asarray(n_col), return_counts=True)
    return int(vals[np.argmax(cnt)]), int(cvals[np.argmax(ccnt)])
