"""Reference data for the accuracy assessment: one entry point whatever the file's format.

Clouds in LAS/LAZ (:mod:`mobilemap.io.las`), E57 (:mod:`mobilemap.io.e57`, every scan merged)
and PLY (:mod:`mobilemap.io.ply`); plans in GeoJSON (:mod:`mobilemap.io.plan_geojson`) and DXF
(:mod:`mobilemap.io.plan_dxf`). The format is recognised from the first bytes, not the suffix.
Core points for M3C2 may also come as an x, y, z text table (:func:`read_points_text`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap.errors import FormatNotSupported, ParseError
from mobilemap.io.report import ReadReport, ReadResult
from mobilemap.records import Cloud, Footprints

__all__ = ["reference_format", "read_reference", "read_points_text"]

CLOUD_FORMATS = ("las", "e57", "ply")
PLAN_FORMATS = ("geojson", "dxf")


def reference_format(path: str | Path) -> str:
    """``las``, ``e57``, ``ply``, ``geojson`` or ``dxf`` from the file's first bytes.

    Raises
    ------
    FormatNotSupported
        Anything else (naming the file and the formats accepted).
    """
    path = Path(path)
    with path.open("rb") as fh:
        head = fh.read(512)
    if head[:4] == b"LASF":
        return "las"
    if head[:8] == b"ASTM-E57":
        return "e57"
    if head[:4] in (b"ply\n", b"ply\r"):
        return "ply"
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if text[:1] == b"{":
        return "geojson"
    lines = [x.strip() for x in text.splitlines()[:2]]
    if len(lines) == 2 and lines[0] == b"0" and lines[1] in (b"SECTION", b"section"):
        return "dxf"
    raise FormatNotSupported(
        f"{path}: not a reference format mobilemap reads (expected LAS/LAZ, E57 or PLY clouds,"
        f" GeoJSON or DXF plans; first bytes {head[:8]!r})"
    )


def read_reference(
    path: str | Path, *, plan_crs_wkt: str = ""
) -> ReadResult[Cloud] | ReadResult[Footprints]:
    """Read a reference cloud or plan.

    Parameters
    ----------
    plan_crs_wkt : str
        CRS of a DXF plan (DXF carries none).

    Raises
    ------
    FormatNotSupported, ParseError
        Unknown format; unreadable, or holding no point / no footprint.
    """
    path = Path(path)
    fmt = reference_format(path)
    if fmt == "las":
        from mobilemap.io.las import read_las

        res = read_las(path)
    elif fmt == "ply":
        from mobilemap.io.ply import read_ply

        res = read_ply(path)
    elif fmt == "e57":
        from mobilemap.io.e57 import read_e57

        scans = read_e57(path)
        merged = Cloud.concatenate([c for c in scans.data if len(c)]) if scans.data else None
        res = ReadResult(merged if merged is not None else Cloud.empty(), scans.report)
    elif fmt == "geojson":
        from mobilemap.io.plan_geojson import read_geojson_plan

        plan = read_geojson_plan(path)
        if len(plan.data) == 0:
            raise ParseError("holds no footprint polygon", source=path)
        return plan
    else:
        from mobilemap.io.plan_dxf import read_dxf_plan

        plan = read_dxf_plan(path, crs_wkt=plan_crs_wkt)
        if len(plan.data) == 0:
            raise ParseError("holds no closed polyline (no footprint)", source=path)
        return plan
    if len(res.data) == 0:
        raise ParseError(f"holds no point ({fmt} file of {path.stat().st_size} bytes)", source=path)
    return res


def read_points_text(path: str | Path) -> ReadResult[np.ndarray]:
    """x, y, z (first three columns, comma or blank separated, an optional header line).

    Raises
    ------
    ParseError
        A line whose first three fields are not numbers (with its line number), or no point.
    """
    path = Path(path)
    report = ReadReport(source=str(path), format="xyz-text")
    rows: list[tuple[float, float, float]] = []
    with path.open(encoding="utf-8", errors="replace") as fh:
        for i, line in enumerate(fh, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            f = s.replace(",", " ").split()
            try:
                rows.append((float(f[0]), float(f[1]), float(f[2])))
            except (ValueError, IndexError):
                if i == 1 and not rows:
                    report.extra["header"] = s
                    continue
                raise ParseError(
                    f"expected x, y, z numbers, found {s[:60]!r}", source=path, line=i
                ) from None
            report.accept("point")
    if not rows:
        raise ParseError("holds no point", source=path)
    report.bytes_read = path.stat().st_size
    return ReadResult(np.asarray(rows, float), report)
