"""The photos' times: the file-time table of a project and ``products/photos.csv``.

- ``[raw] photo_times`` (:func:`read_file_times`): ``file, t_pc_s``, the laptop-clock file time
  of every photo (Unix seconds), header line;
- ``products/photos.csv`` (:func:`write_photos_csv`, :func:`read_photos_csv`): one row per photo,
  header ``file, t_gps_s, sd_t_s, source, resolution_s``; times with 6 decimals, sd with 7.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ParseError
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.records import PhotoTimes

__all__ = [
    "PHOTOS_CSV_COLUMNS",
    "PHOTO_SOURCES",
    "read_file_times",
    "read_photos_csv",
    "write_photos_csv",
]

PHOTOS_CSV_COLUMNS = ("file", "t_gps_s", "sd_t_s", "source", "resolution_s")
#: How a photo's time was stamped: the file's creation time, or the camera's EXIF.
PHOTO_SOURCES = ("file_time", "exif")


def read_file_times(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[Any]:
    """The photos' file times, ``file, t_pc_s`` (header line; laptop clock, Unix seconds).

    Returns
    -------
    ReadResult of (tuple of str, ndarray of shape (N,))
        The names and the stamps, in file order; rows rejected as ``malformed`` (not two
        fields), ``non_numeric`` (a stamp that is not a finite number) or ``duplicate`` (a file
        already listed), each with its line number.

    Raises
    ------
    ParseError
        No such file, a header without ``file`` and ``t_pc_s``; any bad row under "raise".
    """
    policy = check_on_error(on_error)
    p = Path(path)
    report = ReadReport(source=str(p), format="photo-times-csv", on_error=policy)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParseError("no such photo-times file", source=str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParseError(f"cannot be read as UTF-8 text ({exc})", source=str(p)) from None
    report.bytes_read = len(text.encode("utf-8"))
    rows = list(csv.reader(text.splitlines()))
    if not rows or "file" not in rows[0] or "t_pc_s" not in rows[0]:
        head = rows[0] if rows else []
        raise ParseError(
            f"header {head} lacks columns file and t_pc_s; expected 'file,t_pc_s'",
            source=str(p),
            line=1,
        )
    i_f, i_t = rows[0].index("file"), rows[0].index("t_pc_s")
    names: list[str] = []
    stamps: list[float] = []
    seen: dict[str, int] = {}
    for ln, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(rows[0]):
            report.reject(
                "malformed",
                ParseError(
                    f"{len(row)} fields, expected {len(rows[0])} ({rows[0]})",
                    source=str(p),
                    line=ln,
                ),
            )
            continue
        name = row[i_f].strip()
        try:
            t = float(row[i_t])
            if not math.isfinite(t):
                raise ValueError(row[i_t])
        except ValueError:
            report.reject(
                "non_numeric",
                ParseError(
                    f"t_pc_s {row[i_t]!r} of {name} is not a finite number", source=str(p), line=ln
                ),
            )
            continue
        if name in seen:
            report.reject(
                "duplicate",
                ParseError(f"{name} already listed on line {seen[name]}", source=str(p), line=ln),
            )
            continue
        seen[name] = ln
        names.append(name)
        stamps.append(t)
        report.accept("file_time")
    return ReadResult((tuple(names), np.asarray(stamps, dtype=np.float64)), report)


def write_photos_csv(path: str | Path, result: PhotoTimes) -> Path:
    """Write ``products/photos.csv`` (columns :data:`PHOTOS_CSV_COLUMNS`; see the module
    docstring). Creates the folder; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(PHOTOS_CSV_COLUMNS)
        for k in range(len(result)):
            w.writerow(
                [
                    result.names[k],
                    f"{result.t_gps_s[k]:.6f}",
                    f"{result.sd_t_s[k]:.7f}",
                    result.source[k],
                    f"{result.resolution_s[k]:.9g}",
                ]
            )
    return p


def read_photos_csv(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[PhotoTimes]:
    """Read :func:`write_photos_csv`'s file (``resolution_s`` optional: NaN when absent).

    Rows rejected as ``malformed`` (field count), ``non_numeric`` (a time or sd that is not a
    finite number, a negative sd) or ``bad_source`` (not ``file_time`` / ``exif``), with their
    line number, under ``on_error``.

    Raises
    ------
    ParseError
        No such file, a header lacking a required column; any bad row under "raise".
    """
    policy = check_on_error(on_error)
    p = Path(path)
    report = ReadReport(source=str(p), format="photos-csv", on_error=policy)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParseError("no such photos file", source=str(p)) from None
    report.bytes_read = len(text.encode("utf-8"))
    rows = list(csv.reader(text.splitlines()))
    head = rows[0] if rows else []
    need = PHOTOS_CSV_COLUMNS[:4]
    missing = [c for c in need if c not in head]
    if missing:
        raise ParseError(
            f"header {head} lacks columns {missing}; expected {','.join(PHOTOS_CSV_COLUMNS)}",
            source=str(p),
            line=1,
        )
    ix = {c: head.index(c) for c in PHOTOS_CSV_COLUMNS if c in head}
    cols: dict[str, list[Any]] = {c: [] for c in PHOTOS_CSV_COLUMNS}
    for ln, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(head):
            report.reject(
                "malformed",
                ParseError(f"{len(row)} fields, expected {len(head)}", source=str(p), line=ln),
            )
            continue
        src = row[ix["source"]].strip()
        if src not in PHOTO_SOURCES:
            report.reject(
                "bad_source",
                ParseError(
                    f"source {src!r}, expected one of {PHOTO_SOURCES}", source=str(p), line=ln
                ),
            )
            continue
        try:
            vals = [float(row[ix[c]]) for c in ("t_gps_s", "sd_t_s")]
            res = float(row[ix["resolution_s"]]) if "resolution_s" in ix else math.nan
            if not all(math.isfinite(v) for v in vals) or vals[1] < 0:
                raise ValueError(vals)
        except ValueError:
            report.reject(
                "non_numeric",
                ParseError(
                    f"t_gps_s, sd_t_s {row[ix['t_gps_s']]!r}, {row[ix['sd_t_s']]!r}: expected"
                    " finite numbers, sd >= 0",
                    source=str(p),
                    line=ln,
                ),
            )
            continue
        cols["file"].append(row[ix["file"]])
        cols["t_gps_s"].append(vals[0])
        cols["sd_t_s"].append(vals[1])
        cols["source"].append(src)
        cols["resolution_s"].append(res)
        report.accept(src)
    times = PhotoTimes(
        names=tuple(cols["file"]),
        t_gps_s=np.asarray(cols["t_gps_s"], dtype=np.float64),
        sd_t_s=np.asarray(cols["sd_t_s"], dtype=np.float64),
        source=tuple(cols["source"]),
        resolution_s=np.asarray(cols["resolution_s"], dtype=np.float64),
    )
    return ReadResult(times, report)
