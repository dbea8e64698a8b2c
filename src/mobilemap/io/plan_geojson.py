"""Building footprints from GeoJSON: a FeatureCollection of Polygons / MultiPolygons.

The CRS is the legacy ``crs`` member (``{"type": "name", "properties": {"name": URN}}``, which
the simulator and GDAL write); without it, RFC 7946 says longitude, latitude on WGS84
(``OGC:CRS84``). Features of other geometry types are counted as rejected.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mobilemap.errors import ParseError
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.records import Footprints

__all__ = ["read_geojson_plan"]


def _crs_wkt(doc: dict, path: Path, report: ReadReport) -> str:
    import pyproj

    crs = doc.get("crs")
    name = "OGC:CRS84"
    if isinstance(crs, dict):
        name = str((crs.get("properties") or {}).get("name", ""))
        report.extra["crs_source"] = "crs member"
    else:
        report.extra["crs_source"] = "RFC 7946 default (OGC:CRS84)"
    try:
        return str(pyproj.CRS.from_user_input(name).to_wkt())
    except pyproj.exceptions.CRSError as exc:
        raise ParseError(f"crs {name!r} unknown to pyproj ({exc})", source=path) from exc


def read_geojson_plan(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[Footprints]:
    """Read the footprint rings of a GeoJSON file.

    Raises
    ------
    ParseError
        Not JSON, not a FeatureCollection, a ring with fewer than 3 vertices (under ``raise``).
    """
    on_error = check_on_error(on_error)
    path = Path(path)
    report = ReadReport(source=str(path), format="geojson", on_error=on_error)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParseError(f"not a GeoJSON file ({exc})", source=path) from exc
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        found = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise ParseError(f"type {found!r}, expected a FeatureCollection", source=path)
    wkt = _crs_wkt(doc, path, report)
    rings: list[np.ndarray] = []
    ids: list[str] = []
    for i, f in enumerate(doc.get("features") or []):
        g = (f or {}).get("geometry") or {}
        fid = str(((f or {}).get("properties") or {}).get("id", f.get("id", i)))
        if g.get("type") == "Polygon":
            polys = [g.get("coordinates") or []]
        elif g.get("type") == "MultiPolygon":
            polys = g.get("coordinates") or []
        else:
            report.reject(
                "geometry",
                ParseError(
                    f"feature {i}: geometry {g.get('type')!r}, expected Polygon", source=path
                ),
            )
            continue
        for poly in polys:
            for ring in poly:
                r = np.asarray(ring, float)
                if r.ndim != 2 or r.shape[0] < 3 or r.shape[1] < 2:
                    report.reject(
                        "ring", ParseError(f"feature {i}: ring of shape {r.shape}", source=path)
                    )
                    continue
                r = r[:, :2]
                if np.allclose(r[0], r[-1]):
                    r = r[:-1]
                rings.append(r)
                ids.append(fid)
        report.accept("feature")
    report.bytes_read = path.stat().st_size
    report.extra["rings"] = len(rings)
    return ReadResult(Footprints(rings=rings, ids=ids, crs_wkt=wkt), report)
