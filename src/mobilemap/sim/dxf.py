"""A minimal DXF (R12, ASCII) writer and reader for 2D polygons (a cadastral plan's footprints).

The file holds a HEADER section with ``$ACADVER = AC1009`` (R12) and an ENTITIES section of
closed ``POLYLINE`` entities (group 70 = 1), each followed by its ``VERTEX`` entities and a
``SEQEND``, on one layer. R12 has no LWPOLYLINE (introduced in R14); every CAD program and GDAL
read this form. Coordinates are written with 4 decimals (0.1 mm).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from mobilemap.errors import ParseError

__all__ = ["read_dxf_polygons", "write_dxf_polygons"]


def _pair(code: int, value: str) -> str:
    return f"{code:>3}\n{value}\n"


def write_dxf_polygons(
    path: str | Path, polygons: Iterable[np.ndarray], *, layer: str = "0"
) -> None:
    """Write closed 2D polygons as R12 POLYLINE entities.

    Parameters
    ----------
    path : path
    polygons : iterable of (K, 2) arrays, x y vertices (the closing vertex not repeated).
    layer : str
    """
    parts = [
        _pair(0, "SECTION"),
        _pair(2, "HEADER"),
        _pair(9, "$ACADVER"),
        _pair(1, "AC1009"),
        _pair(0, "ENDSEC"),
        _pair(0, "SECTION"),
        _pair(2, "ENTITIES"),
    ]
    for poly in polygons:
        xy = np.asarray(poly, dtype=float).reshape(-1, 2)
        parts += [
            _pair(0, "POLYLINE"),
            _pair(8, layer),
            _pair(66, "1"),
            _pair(10, "0.0"),
            _pair(20, "0.0"),
            _pair(30, "0.0"),
            _pair(70, "1"),
        ]
        for x, y in xy:
            parts += [
                _pair(0, "VERTEX"),
                _pair(8, layer),
                _pair(10, f"{x:.4f}"),
                _pair(20, f"{y:.4f}"),
                _pair(30, "0.0"),
            ]
        parts += [_pair(0, "SEQEND"), _pair(8, layer)]
    parts += [_pair(0, "ENDSEC"), _pair(0, "EOF")]
    Path(path).write_text("".join(parts), encoding="ascii")


def read_dxf_polygons(path: str | Path) -> list[tuple[str, np.ndarray]]:
    """The POLYLINE entities of an ASCII DXF as (layer, (K, 2) vertices) pairs.

    Reads what :func:`write_dxf_polygons` writes (and the POLYLINE/VERTEX entities of any ASCII
    DXF; other entities are skipped).

    Raises
    ------
    ParseError
        An odd number of lines, a group code that is not an integer (its line named) or a
        vertex coordinate that is not a number.
    """
    p = Path(path)
    lines = p.read_text(encoding="ascii", errors="replace").splitlines()
    if len(lines) % 2:
        raise ParseError(f"{p}: {len(lines)} lines, expected group code/value pairs", source=str(p))
    out: list[tuple[str, np.ndarray]] = []
    layer, verts, cur, in_poly = "0", [], [0.0, 0.0], False
    entity = ""
    for i in range(0, len(lines), 2):
        try:
            code = int(lines[i].strip())
        except ValueError:
            raise ParseError(
                f"{p}: line {i + 1}: group code {lines[i]!r} is not an integer",
                source=str(p),
                line=i + 1,
            ) from None
        val = lines[i + 1].strip()
        if code == 0:
            if entity == "VERTEX" and in_poly:
                verts.append(tuple(cur))
            entity = val
            if val == "POLYLINE":
                in_poly, verts = True, []
            elif val == "SEQEND" and in_poly:
                out.append((layer, np.asarray(verts, dtype=float).reshape(-1, 2)))
                in_poly = False
            cur = [0.0, 0.0]
        elif code == 8 and entity == "POLYLINE":
            layer = val
        elif code in (10, 20) and entity == "VERTEX":
            try:
                cur[0 if code == 10 else 1] = float(val)
            except ValueError:
                raise ParseError(
                    f"{p}: line {i + 2}: coordinate {val!r} is not a number",
                    source=str(p),
                    line=i + 2,
                ) from None
    return out
