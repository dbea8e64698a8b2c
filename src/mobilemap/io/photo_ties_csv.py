"""A manual tie list for the strip adjustment (``[options.photo] ties``, thesis 11.6).

Header ``point, file, col_px, row_px``: the tie point's label, the photo's file name and the
pixel position (column, row, from the centre of the upper left pixel) of one observation per
row. A point is the same object point in every photo that lists its label. Blank lines and
lines starting with ``#`` are ignored.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from mobilemap.errors import ConfigError, ParseError
from mobilemap.records import TieObservations

__all__ = ["TIE_COLUMNS", "read_ties_csv"]

TIE_COLUMNS = ("point", "file", "col_px", "row_px")


def read_ties_csv(path: str | Path) -> TieObservations:
    """Read a tie list (see the module docstring).

    Raises
    ------
    ConfigError
        The file cannot be read.
    ParseError
        A missing column, a wrong field count, an empty label or file, a bad or negative pixel,
        a point listed twice in one photo (with the line number); no observation at all.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: tie list cannot be read ({exc})") from None
    rows = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    rows = [(i, ln) for i, ln in rows if not ln.lstrip().startswith("#")]
    if not rows:
        raise ParseError("tie list is empty", source=str(p))
    head_no, head = rows[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    missing = [c for c in TIE_COLUMNS if c not in header]
    if missing:
        raise ParseError(
            f"tie list header lacks {', '.join(missing)}; found {', '.join(header)},"
            f" expected {', '.join(TIE_COLUMNS)}",
            source=str(p),
            line=head_no,
        )
    col = {c: header.index(c) for c in TIE_COLUMNS}
    points: list[str] = []
    files: list[str] = []
    px: list[tuple[float, float]] = []
    seen: set[tuple[str, str]] = set()
    for no, line in rows[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise ParseError(
                f"{len(cells)} fields, expected {len(header)} like the header",
                source=str(p),
                line=no,
            )
        pt, f = cells[col["point"]], cells[col["file"]]
        if not pt or not f:
            raise ParseError("empty point or file", source=str(p), line=no)
        if (pt, f) in seen:
            raise ParseError(f"point {pt!r} listed twice in {f}", source=str(p), line=no)
        seen.add((pt, f))
        xy = []
        for c in ("col_px", "row_px"):
            try:
                v = float(cells[col[c]])
            except ValueError:
                v = math.nan
            if not math.isfinite(v) or v < -0.5:
                raise ParseError(
                    f"{c} {cells[col[c]]!r}: expected a pixel position >= -0.5",
                    source=str(p),
                    line=no,
                )
            xy.append(v)
        points.append(pt)
        files.append(f)
        px.append((xy[0], xy[1]))
    if not files:
        raise ParseError("tie list has a header and no observation", source=str(p))
    return TieObservations(tuple(points), tuple(files), np.asarray(px, float).reshape(-1, 2))
