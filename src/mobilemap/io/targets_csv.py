"""Targets of a calibration station, ``raw/targets.csv`` (thesis 7.4).

Columns ``target_id, x_s_m, y_s_m, z_s_m`` (observed in the scanner frame, m) and ``x_m, y_m,
z_m`` (known coordinates in the project's output CRS, m), optional ``sd_s_m`` and ``sd_m`` (the
per-target sd of a scanner-frame and of a known coordinate, m). Blank lines and lines starting
with ``#`` are ignored.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from mobilemap.errors import ConfigError, ParseError
from mobilemap.records import TargetObservations

__all__ = ["TARGET_COLUMNS", "read_targets_csv"]

TARGET_COLUMNS = ("target_id", "x_s_m", "y_s_m", "z_s_m", "x_m", "y_m", "z_m")


def read_targets_csv(path: str | Path) -> TargetObservations:
    """Read a targets file (see the module docstring).

    Blank lines and lines starting with ``#`` are ignored. Every other row must have all
    columns, finite numbers and a target id not seen before.

    Raises
    ------
    ParseError
        Missing columns, a bad number, a duplicate id (with the line number).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: targets file cannot be read ({exc})") from None
    rows = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip()]
    rows = [(i, line) for i, line in rows if not line.lstrip().startswith("#")]
    if not rows:
        raise ParseError("targets file is empty", source=str(path))
    head_no, head = rows[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    missing = [c for c in TARGET_COLUMNS if c not in header]
    if missing:
        raise ParseError(
            f"targets header lacks {', '.join(missing)}; found {', '.join(header)}, expected "
            f"{', '.join(TARGET_COLUMNS)} (optional sd_s_m, sd_m)",
            source=str(path),
            line=head_no,
        )
    col = {c: header.index(c) for c in header}
    ids: list[str] = []
    vals: list[list[float]] = []
    lines: list[int] = []
    for no, line in rows[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise ParseError(
                f"{len(cells)} fields, expected {len(header)} like the header",
                source=str(path),
                line=no,
            )
        tid = cells[col["target_id"]]
        if not tid:
            raise ParseError("empty target_id", source=str(path), line=no)
        if tid in ids:
            raise ParseError(f"target {tid!r} appears twice", source=str(path), line=no)
        row = []
        for c in (*TARGET_COLUMNS[1:], "sd_s_m", "sd_m"):
            if c not in col:
                row.append(math.nan)
                continue
            try:
                v = float(cells[col[c]])
            except ValueError:
                raise ParseError(
                    f"{c} = {cells[col[c]]!r} of target {tid!r} is not a number",
                    source=str(path),
                    line=no,
                ) from None
            if not math.isfinite(v) or (c.startswith("sd") and v <= 0):
                raise ParseError(
                    f"{c} = {v!r} of target {tid!r}, expected a finite"
                    f"{' positive' if c.startswith('sd') else ''} number",
                    source=str(path),
                    line=no,
                )
            row.append(v)
        ids.append(tid)
        vals.append(row)
        lines.append(no)
    a = np.asarray(vals, dtype=np.float64).reshape(-1, 8)
    return TargetObservations(
        target_id=ids,
        xyz_s_m=a[:, 0:3].copy(),
        xyz_crs_m=a[:, 3:6].copy(),
        sd_s_m=a[:, 6].copy(),
        sd_known_m=a[:, 7].copy(),
        line=np.asarray(lines, dtype=np.int64),
        source=str(path),
    )
