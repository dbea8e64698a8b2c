"""Trimble GX scan files (the ``.bin`` files the scanner sends, thesis 7.5.3 and annex C).

What the thesis establishes about the instrument's files: the first 146 bytes are a file header;
columns of points are delimited by ASCII begin and end words ("en-tête", "fin de trame"); a column
header holds information on the column and the scan date and time to the second; each point is a
fixed-size little-endian record of 36 bytes (39 with colour): float32 x, y, z (m, scanner frame),
horizontal angle, vertical angle (rad), slope range (m), then an int32 and the intensity (uint8),
then, for colour scans, red, green, blue. A shot with no return has range and x, y, z set to zero.
A file normally carries a pair of columns (7.5.2); this reader accepts any number.

The exact header contents are not published. ``mobilemap`` therefore reads and writes **its own
documented variant** (format version 1), and every offset is configurable through
:class:`GxLayout` so that a user can match an instrument's files.

Variant 1 (all multi-byte values little-endian)
-----------------------------------------------
File header, 146 bytes (table :data:`GX_FILE_HEADER`):

======  =============  ======  ===========================================================
offset  name           type    content
======  =============  ======  ===========================================================
0       magic          S8      ``b"MMGXSCAN"`` (:data:`MAGIC`)
8       version        u2      1
10      record_size    u2      36 (no colour) or 39 (RGB)
12      n_columns      u4      columns in the file
16      year .. second u2, 5u1 scan date and time (UTC) of the first column, to the second
23      (reserved)     u1      0
24      file_index     u4      sequence number of the ``.bin`` file in the scan
28      text           S118    free ASCII text, NUL padded
======  =============  ======  ===========================================================

Then, for each column::

    b"EN-TETE"  column header (24 bytes)  n_records * record_size bytes  b"FIN DE TRAME"

Column header, 24 bytes (:data:`GX_COLUMN_HEADER`): ``column_index`` u4 (index of the column in
the scan), ``n_records`` u4, ``h_angle`` f4 (rad, the column's horizontal angle), the column's scan
date and time (``year`` u2, ``month`` .. ``second`` u1), one reserved byte, 4 reserved bytes.

Records (:data:`GX_RECORD_36`, :data:`GX_RECORD_39`): ``x, y, z, h_angle, v_angle, range`` f4 at
offsets 0, 4, .., 20; ``flag`` i4 at 24; ``intensity`` u1 at 28; for 39-byte records ``rgb``
3 x u1 at 29; the remaining bytes (7 in both cases) are reserved zeros. Offsets 0-28 are those of
the annex C example record.

Reading rules
-------------
- A column is accepted when its end marker sits right after the ``n_records`` records its header
  announces. Otherwise the next end marker is searched: a byte count between the header and that
  marker that is not a whole number of records, or a count that disagrees with the header, is a
  ``"bad_column"``; no end marker before the next begin marker is ``"missing_end_marker"``; a column
  cut by the end of the file is ``"truncated"``. Bytes outside the header and columns are
  ``"garbage"``; an unreadable file header is ``"bad_header"`` (reading goes on with the layout's
  first record table). Rejections are counted per column (or per garbage run); ``report.records``
  counts shots.
- ``shot_id`` runs from ``first_shot_id`` over the shots in file order, zero shots included. A
  rejected column whose header could be read still reserves its announced ``n_records`` ids, so
  that the ids of the following shots stay their index in the scanner's stream
  (``report.extra["shot_ids_reserved"]``); :attr:`GxFile.next_shot_id` is the id the next file
  starts from.
- Records are decoded with one ``np.frombuffer`` per column on the record table's structured dtype
  and one vectorised scaling pass; there is no per-record Python.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError, ParseError, TruncatedRecordError, ValidationError
from mobilemap.io.atomic import atomic_write_bytes
from mobilemap.io.binlayout import BinField, FieldTable
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_not_empty,
    check_on_error,
    source_name,
)
from mobilemap.records import ScanShots

__all__ = [
    "GX_COLUMN_HEADER",
    "GX_FILE_HEADER",
    "GX_RECORD_36",
    "GX_RECORD_39",
    "MAGIC",
    "GxColumn",
    "GxFile",
    "GxLayout",
    "encode_gx_records",
    "read_gx",
    "write_gx",
]

MAGIC = b"MMGXSCAN"
FORMAT_VERSION = 1
BEGIN_MARKER = b"EN-TETE"
END_MARKER = b"FIN DE TRAME"
#: Scan date written when none is given: the GPS epoch.
DEFAULT_DATETIME = _dt.datetime(1980, 1, 6, 0, 0, 0)

_DATE_FIELDS = (
    BinField("year", "<u2", None, "", "scan date: year"),
    BinField("month", "u1", None, "", "scan date: month"),
    BinField("day", "u1", None, "", "scan date: day"),
    BinField("hour", "u1", None, "", "scan time (UTC): hour"),
    BinField("minute", "u1", None, "", "scan time (UTC): minute"),
    BinField("second", "u1", None, "", "scan time (UTC): second"),
)

GX_FILE_HEADER = FieldTable(
    "gx-file-header",
    (
        BinField("magic", "S8", None, "", "b'MMGXSCAN'"),
        BinField("version", "<u2", None, "", "format version (1)"),
        BinField("record_size", "<u2", None, "byte", "36, or 39 with RGB"),
        BinField("n_columns", "<u4", None, "", "columns in the file"),
        *_DATE_FIELDS,
        BinField("file_index", "<u4", None, "", "sequence number of the .bin file", offset=24),
        BinField("text", "S118", None, "", "free ASCII text, NUL padded"),
    ),
)

GX_COLUMN_HEADER = FieldTable(
    "gx-column-header",
    (
        BinField("column_index", "<u4", None, "", "index of the column in the scan"),
        BinField("n_records", "<u4", None, "", "records in the column"),
        BinField("h_angle", "<f4", None, "rad", "horizontal angle of the column"),
        *_DATE_FIELDS,
    ),
    itemsize=24,
)

_SHOT_FIELDS = (
    BinField("x", "<f4", None, "m", "x, scanner frame"),
    BinField("y", "<f4", None, "m", "y, scanner frame"),
    BinField("z", "<f4", None, "m", "z, scanner frame"),
    BinField("h_angle", "<f4", None, "rad", "horizontal angle phi"),
    BinField("v_angle", "<f4", None, "rad", "vertical angle gamma above the horizontal"),
    BinField("range", "<f4", None, "m", "slope range, 0 for no return"),
    BinField("flag", "<i4", None, "", "int32 of unknown meaning (4 in annex C)"),
    BinField("intensity", "u1", None, "", "return intensity"),
)
GX_RECORD_36 = FieldTable("gx-record-36", _SHOT_FIELDS, itemsize=36)
GX_RECORD_39 = FieldTable(
    "gx-record-39",
    (*_SHOT_FIELDS, BinField("rgb", "u1", None, "", "red, green, blue", shape=(3,))),
    itemsize=39,
)
_REQUIRED_RECORD_FIELDS = ("x", "y", "z", "h_angle", "v_angle", "range")

assert GX_FILE_HEADER.size == 146 and GX_COLUMN_HEADER.size == 24


@dataclass(frozen=True)
class GxLayout:
    """Where things are in a GX file; the defaults are mobilemap's variant 1 (module docstring).

    Parameters
    ----------
    header_size : int
        Bytes of the file header (146 in the thesis).
    file_header : FieldTable or None
        Table of the file header (its size must equal ``header_size``); None: the header bytes are
        skipped unread.
    magic : bytes or None
        Expected start of the file (None: not checked).
    record_size : int or None
        Record size in bytes; None: from the file header's ``record_size`` field, else the first
        of ``record_tables``.
    record_tables : tuple of FieldTable
        Record tables, chosen by size. Fields ``x, y, z, h_angle, v_angle, range`` are required;
        ``flag``, ``intensity``, ``rgb`` are optional (zeros when absent).
    begin_marker, end_marker : bytes
        ASCII words that open and close a column.
    column_header_size : int
        Bytes between the begin marker and the first record.
    column_header : FieldTable or None
        Table of the column header (size ``column_header_size``); fields ``column_index``,
        ``n_records``, ``h_angle`` and the date fields are used when present. Without
        ``n_records`` the column extends to the next end marker.
    little_endian : bool
        Byte order of every multi-byte field (the tables are converted when False).
    """

    header_size: int = 146
    file_header: FieldTable | None = GX_FILE_HEADER
    magic: bytes | None = MAGIC
    record_size: int | None = None
    record_tables: tuple[FieldTable, ...] = (GX_RECORD_36, GX_RECORD_39)
    begin_marker: bytes = BEGIN_MARKER
    end_marker: bytes = END_MARKER
    column_header_size: int = 24
    column_header: FieldTable | None = GX_COLUMN_HEADER
    little_endian: bool = True

    def __post_init__(self) -> None:
        if self.file_header is not None and self.file_header.size != self.header_size:
            raise ConfigError(
                f"GxLayout: file_header table is {self.file_header.size} bytes,"
                f" header_size is {self.header_size}"
            )
        if self.column_header is not None and self.column_header.size != self.column_header_size:
            raise ConfigError(
                f"GxLayout: column_header table is {self.column_header.size} bytes,"
                f" column_header_size is {self.column_header_size}"
            )
        if not self.begin_marker or not self.end_marker:
            raise ConfigError("GxLayout: begin_marker and end_marker must not be empty")
        if not self.record_tables:
            raise ConfigError("GxLayout: at least one record table is needed")
        for t in self.record_tables:
            missing = [f for f in _REQUIRED_RECORD_FIELDS if f not in t]
            if missing:
                raise ConfigError(f"GxLayout: record table {t.name} lacks fields {missing}")
        if self.record_size is not None and self.record_size not in self.record_sizes:
            raise ConfigError(
                f"GxLayout: record_size {self.record_size} has no table; tables have sizes"
                f" {self.record_sizes}"
            )
        if self.magic is not None and len(self.magic) > self.header_size:
            raise ConfigError("GxLayout: magic longer than the file header")

    @property
    def record_sizes(self) -> tuple[int, ...]:
        return tuple(t.size for t in self.record_tables)

    def _order(self, t: FieldTable) -> FieldTable:
        return t if self.little_endian else t.with_byteorder(">")

    def record_table(self, size: int | None = None) -> FieldTable:
        """The record table of ``size`` bytes (default: ``record_size`` or the first table)."""
        size = self.record_size if size is None else size
        if size is None:
            return self._order(self.record_tables[0])
        for t in self.record_tables:
            if t.size == size:
                return self._order(t)
        raise ConfigError(f"GxLayout: no record table of {size} bytes")

    @property
    def file_header_table(self) -> FieldTable | None:
        return None if self.file_header is None else self._order(self.file_header)

    @property
    def column_header_table(self) -> FieldTable | None:
        return None if self.column_header is None else self._order(self.column_header)


@dataclass(frozen=True)
class GxColumn:
    """One column of a GX file.

    Attributes
    ----------
    index : int
        Column index in the scan (from the column header).
    n_records : int
        Shots in the column, zero shots included.
    byte_offset : int
        Offset of the column's begin marker in the file.
    h_angle_rad : float
        Horizontal angle from the column header (NaN without one).
    scan_datetime : datetime or None
        Date and time of the column (UTC, to the second).
    first_shot_id : int
        ``shot_id`` of the column's first shot.
    """

    index: int
    n_records: int
    byte_offset: int
    h_angle_rad: float
    scan_datetime: _dt.datetime | None
    first_shot_id: int


@dataclass(frozen=True, eq=False)
class GxFile:
    """What :func:`read_gx` returns.

    Attributes
    ----------
    shots : ScanShots
        Every shot of the accepted columns, in file order, zero shots included.
    columns : tuple of GxColumn
        The accepted columns, in file order.
    header : dict
        Decoded file header fields (``version``, ``record_size``, ``n_columns``,
        ``scan_datetime``, ``file_index``, ``text``), empty when unreadable or absent.
    next_shot_id : int
        ``first_shot_id`` for the next file of the scan.
    """

    shots: ScanShots
    columns: tuple[GxColumn, ...]
    header: dict[str, Any] = field(default_factory=dict)
    next_shot_id: int = 0


def _datetime(vals: dict[str, Any]) -> _dt.datetime | None:
    """datetime from year..second fields; None when the table has no date; ValueError if bad."""
    if "year" not in vals:
        return None
    return _dt.datetime(
        int(vals["year"]),
        int(vals["month"]),
        int(vals["day"]),
        int(vals["hour"]),
        int(vals["minute"]),
        int(vals["second"]),
    )


def _one(table: FieldTable, data: bytes, offset: int) -> dict[str, Any]:
    rec = table.frombuffer(data, offset=offset, count=1)
    out: dict[str, Any] = {}
    for name in table.names:
        v = rec[name][0]
        out[name] = bytes(v) if isinstance(v, bytes | np.bytes_) else v.item()
    return out


def _load(source: str | Path | bytes | bytearray | memoryview) -> tuple[bytes, str]:
    if isinstance(source, bytes):
        return source, "<bytes>"
    if isinstance(source, bytearray | memoryview):
        return bytes(source), "<bytes>"
    data = Path(source).read_bytes()
    check_not_empty(len(data), source, "a GX scanner file")
    return data, source_name(source)


def read_gx(
    source: str | Path | bytes | bytearray | memoryview,
    *,
    layout: GxLayout | None = None,
    on_error: OnError = "raise",
    first_shot_id: int = 0,
    file_index: int = 0,
) -> ReadResult[GxFile]:
    """Read a GX scan file (see the module docstring for the layout and the rules).

    Parameters
    ----------
    source : path or bytes
    layout : GxLayout, optional
        Default: ``GxLayout()``, mobilemap's variant 1.
    on_error : {"raise", "warn", "skip"}
    first_shot_id : int
        ``shot_id`` of the file's first shot (the count of shots in the scan's earlier files).
    file_index : int
        Written to ``shots.file_index``.

    Returns
    -------
    ReadResult of GxFile

    Raises
    ------
    ParseError, TruncatedRecordError
        Under ``on_error="raise"``, at the first problem, with its byte offset.
    """
    layout = GxLayout() if layout is None else layout
    policy = check_on_error(on_error)
    data, name = _load(source)
    size = len(data)
    report = ReadReport(source=name, format="gx", on_error=policy)
    report.bytes_read = size
    accepted_bytes = 0

    def reject(reason: str, exc: ParseError) -> None:
        report.reject(reason, exc)

    # -- file header
    header: dict[str, Any] = {}
    rec_size = layout.record_size
    pos = 0
    if layout.header_size > 0:
        if size < layout.header_size:
            reject(
                "truncated",
                TruncatedRecordError(
                    f"file of {size} bytes, shorter than the {layout.header_size}-byte header",
                    source=name,
                    offset=0,
                ),
            )
            pos = size
        else:
            problem = None
            if layout.magic is not None and not data.startswith(layout.magic):
                problem = (
                    f"file starts with {data[: len(layout.magic)]!r}, expected {layout.magic!r}"
                )
            fh = layout.file_header_table
            if problem is None and fh is not None:
                vals = _one(fh, data, 0)
                try:
                    vals["scan_datetime"] = _datetime(vals)
                except ValueError as exc:
                    problem = f"file header date/time is invalid ({exc})"
                hdr_rs = vals.get("record_size")
                if problem is None and rec_size is None and hdr_rs is not None:
                    if hdr_rs in layout.record_sizes:
                        rec_size = int(hdr_rs)
                    else:
                        problem = (
                            f"record size {hdr_rs} in the file header, expected one of"
                            f" {layout.record_sizes}"
                        )
                if problem is None:
                    header = {
                        k: v
                        for k, v in vals.items()
                        if k not in ("year", "month", "day", "hour", "minute", "second", "magic")
                    }
                    if isinstance(header.get("text"), bytes):
                        header["text"] = header["text"].rstrip(b"\0").decode("ascii", "replace")
            if problem is None:
                accepted_bytes += layout.header_size
            else:
                reject("bad_header", ParseError(problem, source=name, offset=0))
            pos = layout.header_size
    table = layout.record_table(rec_size)
    rs = table.size
    ch = layout.column_header_table
    chs = layout.column_header_size
    bm, em = layout.begin_marker, layout.end_marker

    # -- columns
    columns: list[GxColumn] = []
    parts: list[np.ndarray] = []
    col_ids: list[int] = []
    next_id = first_shot_id
    reserved = 0
    running_index = 0
    while pos < size:
        b = data.find(bm, pos)
        if b < 0:
            reject(
                "garbage",
                ParseError(
                    f"{size - pos} bytes after the last column, expected a {bm!r} marker or"
                    " the end of the file",
                    source=name,
                    offset=pos,
                ),
            )
            break
        if b > pos:
            reject(
                "garbage",
                ParseError(
                    f"{b - pos} bytes before a column, expected the {bm!r} marker",
                    source=name,
                    offset=pos,
                ),
            )
        hstart = b + len(bm)
        dstart = hstart + chs
        if dstart > size:
            reject(
                "truncated",
                TruncatedRecordError(
                    f"column header cut at end of file: needs {chs} bytes, {size - hstart} remain",
                    source=name,
                    offset=b,
                ),
            )
            break
        cvals = _one(ch, data, hstart) if ch is not None else {}
        n_hdr = cvals.get("n_records")
        idx = int(cvals.get("column_index", running_index))
        running_index = idx + 1
        bad_date: str | None = None
        try:
            cdt = _datetime(cvals)
        except ValueError as exc:
            cdt = None
            bad_date = f"column header date/time is invalid ({exc})"
        if cdt is None and bad_date is None:
            cdt = header.get("scan_datetime")
        nb = data.find(bm, dstart)
        col_problem: tuple[str, ParseError] | None = None
        col_end = -1
        n_rec = -1
        exp_end = dstart + int(n_hdr) * rs if n_hdr is not None else -1
        if n_hdr is not None and data.startswith(em, exp_end):
            n_rec, col_end = int(n_hdr), exp_end + len(em)
        else:
            e = data.find(em, dstart)
            if e < 0 or (0 <= nb < e):
                if nb < 0 and (n_hdr is None or exp_end + len(em) > size):
                    need = f"{int(n_hdr) * rs} record bytes" if n_hdr is not None else "records"
                    col_problem = (
                        "truncated",
                        TruncatedRecordError(
                            f"column {idx} cut at end of file: needs {need} and {em!r},"
                            f" {size - dstart} bytes remain",
                            source=name,
                            offset=b,
                        ),
                    )
                    col_end = size
                else:
                    col_problem = (
                        "missing_end_marker",
                        ParseError(
                            f"column {idx}: no {em!r} marker before the next column",
                            source=name,
                            offset=b,
                        ),
                    )
                    col_end = nb if nb >= 0 else size
            else:
                nbytes = e - dstart
                col_end = e + len(em)
                if nbytes % rs:
                    col_problem = (
                        "bad_column",
                        ParseError(
                            f"column {idx}: {nbytes} record bytes between header and {em!r},"
                            f" not a multiple of the {rs}-byte record",
                            source=name,
                            offset=b,
                        ),
                    )
                elif n_hdr is not None:
                    col_problem = (
                        "bad_column",
                        ParseError(
                            f"column {idx}: {nbytes // rs} records between header and {em!r},"
                            f" the header announces {n_hdr}",
                            source=name,
                            offset=b,
                        ),
                    )
                else:
                    n_rec = nbytes // rs
        if col_problem is None and bad_date is not None:
            col_problem = (
                "bad_column",
                ParseError(f"column {idx}: {bad_date}", source=name, offset=b),
            )
        if col_problem is not None:
            reject(*col_problem)
            if n_hdr is not None:
                next_id += int(n_hdr)
                reserved += int(n_hdr)
            pos = col_end
            continue
        recs = np.frombuffer(data, dtype=table.dtype, count=n_rec, offset=dstart)
        parts.append(recs)
        col_ids.append(idx)
        h = float(cvals["h_angle"]) if "h_angle" in cvals else float("nan")
        columns.append(GxColumn(idx, n_rec, b, h, cdt, next_id))
        next_id += n_rec
        accepted_bytes += col_end - b
        report.accept("shot", n_rec)
        pos = col_end

    n_hdr_cols = header.get("n_columns")
    if n_hdr_cols is not None and len(columns) + sum(
        report.rejected_by_reason[r] for r in ("truncated", "bad_column", "missing_end_marker")
    ) < int(n_hdr_cols):
        found = len(columns)
        reject(
            "missing_columns",
            TruncatedRecordError(
                f"the file header announces {n_hdr_cols} columns, found {found}",
                source=name,
                offset=size,
            ),
        )
    report.bytes_skipped = size - accepted_bytes
    report.extra["columns_read"] = len(columns)
    report.extra["shot_ids_reserved"] = reserved

    shots = _shots(table, parts, columns, col_ids, file_index, name)
    return ReadResult(GxFile(shots, tuple(columns), header, next_id), report)


def _shots(
    table: FieldTable,
    parts: list[np.ndarray],
    columns: list[GxColumn],
    col_ids: list[int],
    file_index: int,
    name: str,
) -> ScanShots:
    rec = np.concatenate(parts) if parts else np.zeros(0, dtype=table.dtype)
    n = rec.size
    counts = np.array([c.n_records for c in columns], dtype=np.int64)
    firsts = np.array([c.first_shot_id for c in columns], dtype=np.int64)
    # shot ids: consecutive within a column, starting at the column's first id
    within = np.arange(n, dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    shot_id = (np.repeat(firsts, counts) + within).astype(np.uint64)
    xyz = np.empty((n, 3))
    for j, c in enumerate("xyz"):
        xyz[:, j] = rec[c]
    return ScanShots(
        shot_id=shot_id,
        column_id=np.repeat(np.asarray(col_ids, dtype=np.uint32), counts),
        xyz_s_m=xyz,
        h_angle_rad=rec["h_angle"].astype(np.float64),
        v_angle_rad=rec["v_angle"].astype(np.float64),
        range_m=rec["range"].astype(np.float64),
        intensity=rec["intensity"] if "intensity" in table else np.zeros(n, np.uint8),
        rgb=rec["rgb"] if "rgb" in table else None,  # type: ignore[arg-type]
        flag=rec["flag"] if "flag" in table else None,  # type: ignore[arg-type]
        file_index=np.full(n, file_index, dtype=np.uint32),
        source=name,
    )


def encode_gx_records(shots: ScanShots, layout: GxLayout | None = None) -> np.ndarray:
    """The shots as GX point records: a structured array (N,) of the layout's record table.

    Parameters
    ----------
    shots : ScanShots
    layout : GxLayout, optional
        Default ``GxLayout()``; its ``record_size`` (default 36) picks the record table.

    Returns
    -------
    ndarray of the record table's dtype, shape (N,): ``.tobytes()`` is what :func:`write_gx`
    writes between a column's markers.
    """
    layout = GxLayout() if layout is None else layout
    rs = layout.record_size if layout.record_size is not None else layout.record_sizes[0]
    table = layout.record_table(rs)
    if "rgb" not in table and np.any(shots.rgb):
        raise ValidationError(
            f"encode_gx_records: shots have colours but {rs}-byte records hold none; use a"
            " layout with record_size=39"
        )
    values: dict[str, Any] = {
        "x": shots.xyz_s_m[:, 0],
        "y": shots.xyz_s_m[:, 1],
        "z": shots.xyz_s_m[:, 2],
        "h_angle": shots.h_angle_rad,
        "v_angle": shots.v_angle_rad,
        "range": shots.range_m,
        "flag": shots.flag,
        "intensity": shots.intensity,
        "rgb": shots.rgb,
    }
    recs, _ = table.encode({k: v for k, v in values.items() if k in table}, len(shots))
    return recs


def write_gx(
    dest: str | Path | None,
    shots: ScanShots,
    *,
    layout: GxLayout | None = None,
    scan_datetime: _dt.datetime | Sequence[_dt.datetime] | None = None,
    file_index: int | None = None,
    text: str = "",
    records: np.ndarray | None = None,
) -> bytes:
    """Write shots as one GX file, one column per run of equal ``column_id``.

    Coordinates, angles and ranges are stored as float32, so reading the file back gives the
    float32-rounded values (and a second write/read cycle is exact).

    Parameters
    ----------
    dest : path or None
        File to write; None only returns the bytes.
    shots : ScanShots
        All shots of the file's columns, grouped by ``column_id`` in scan order.
    layout : GxLayout, optional
        Default ``GxLayout()``; its ``record_size`` (default 36) picks the record table.
    scan_datetime : datetime or sequence of datetime, optional
        Scan time of every column (one value for all, or one per column), UTC, to the second.
        Default: the GPS epoch 1980-01-06 00:00:00.
    file_index : int, optional
        Written in the file header; default ``shots.file_index[0]`` (0 when empty).
    text : str
        ASCII text for the file header's free area.
    records : ndarray, optional
        The shots' records already encoded (:func:`encode_gx_records` of ``shots``, or a slice
        of it for a larger set of shots: one encoding for many files); default: encoded here.

    Returns
    -------
    bytes
        The file content (also written to ``dest`` when given).

    Raises
    ------
    ValidationError
        Colours that the record table cannot hold, or the wrong number of datetimes.
    """
    layout = GxLayout() if layout is None else layout
    rs = layout.record_size if layout.record_size is not None else layout.record_sizes[0]
    table = layout.record_table(rs)
    n = len(shots)
    if "rgb" not in table and np.any(shots.rgb):
        raise ValidationError(
            f"write_gx: shots have colours but {rs}-byte records hold none; use a layout with"
            " record_size=39"
        )
    cid = shots.column_id.astype(np.int64)
    starts = (
        np.flatnonzero(np.concatenate([[True], cid[1:] != cid[:-1]])) if n else np.zeros(0, int)
    )
    bounds = np.append(starts, n).astype(np.int64)
    ncol = starts.size
    if scan_datetime is None:
        dts: list[_dt.datetime] = [DEFAULT_DATETIME] * ncol
    elif isinstance(scan_datetime, _dt.datetime):
        dts = [scan_datetime] * ncol
    else:
        dts = list(scan_datetime)
        if len(dts) != ncol:
            raise ValidationError(
                f"write_gx: {len(dts)} scan datetimes for {ncol} columns; expected one per column"
            )
    if records is None:
        records = encode_gx_records(shots, layout)
    elif records.dtype != table.dtype or records.shape != (n,):
        raise ValidationError(
            f"write_gx: {records.shape} records of {records.dtype} given for {n} shots of"
            f" {table.dtype}"
        )
    rec_bytes = records.tobytes()

    def date_vals(d: _dt.datetime) -> dict[str, int]:
        return {
            "year": d.year,
            "month": d.month,
            "day": d.day,
            "hour": d.hour,
            "minute": d.minute,
            "second": d.second,
        }

    out: list[bytes] = []
    fh = layout.file_header_table
    if layout.header_size:
        if fh is None:
            head = bytearray(layout.header_size)
        else:
            fidx = file_index if file_index is not None else (int(shots.file_index[0]) if n else 0)
            hv: dict[str, Any] = {
                "magic": layout.magic or b"",
                "version": FORMAT_VERSION,
                "record_size": rs,
                "n_columns": ncol,
                "file_index": fidx,
                "text": text.encode("ascii"),
                **date_vals(dts[0] if dts else DEFAULT_DATETIME),
            }
            rec, _ = fh.encode({k: [v] for k, v in hv.items() if k in fh}, 1)
            head = bytearray(rec.tobytes())
        if layout.magic is not None:
            head[: len(layout.magic)] = layout.magic
        out.append(bytes(head))
    ch = layout.column_header_table
    col_heads: list[bytes] = [bytes(layout.column_header_size)] * ncol
    if ch is not None and ncol:
        # every column header in one encoding (record by record, the same bytes)
        cv: dict[str, Any] = {
            "column_index": cid[bounds[:-1]],
            "n_records": np.diff(bounds),
            "h_angle": [
                float(np.median(shots.h_angle_rad[int(bounds[k]) : int(bounds[k + 1])]))
                for k in range(ncol)
            ],
            **{f: [date_vals(d)[f] for d in dts] for f in date_vals(DEFAULT_DATETIME)},
        }
        crecs, _ = ch.encode({kk: v for kk, v in cv.items() if kk in ch}, ncol)
        col_heads = [crecs[k : k + 1].tobytes() for k in range(ncol)]
    for k in range(ncol):
        a, b = int(bounds[k]), int(bounds[k + 1])
        out.append(layout.begin_marker)
        out.append(col_heads[k])
        out.append(rec_bytes[a * rs : b * rs])
        out.append(layout.end_marker)
    blob = b"".join(out)
    if dest is not None:
        atomic_write_bytes(dest, blob)
    return blob
