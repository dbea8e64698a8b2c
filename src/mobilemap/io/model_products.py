"""Products of ``mobilemap model``: planes (CSV, GeoJSON), contours (GeoJSON, DXF via ezdxf),
profiles (CSV).

Coordinates and plane parameters are in the cloud's output CRS. ``nx, ny, nz, d_m`` are written
with 17 significant digits (``repr``): the coordinates are of order 10^6 m, and 1e-9 on a normal
component moves the plane by millimetres. GeoJSON holds 3D coordinates in that CRS (named in a
``crs`` member, as GeoJSON 2008 did; RFC 7946 readers ignore it).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.io.atomic import commit, temporary_for

__all__ = [
    "PLANE_COLUMNS",
    "write_contours_dxf",
    "write_contours_geojson",
    "write_planes_csv",
    "write_planes_geojson",
    "write_profiles_csv",
]

#: Columns of products/planes.csv (cov_*: the covariance of (nx, ny, nz, d)).
PLANE_COLUMNS = [
    "plane_id", "nx", "ny", "nz", "d_m", "cx_m", "cy_m", "cz_m", "n_points", "area_m2", "rms_m",
    "sd_angle_deg", "sd_d_m", "sd_angle_independent_deg", "sd_d_independent_m", "class",
    "porous", "resolution_m",
    "cov_nx_nx", "cov_nx_ny", "cov_nx_nz", "cov_ny_ny", "cov_ny_nz", "cov_nz_nz",
    "cov_nx_d", "cov_ny_d", "cov_nz_d", "cov_d_d",
]  # fmt: skip


def _row(p: Any) -> dict[str, Any]:
    f = p.fit
    c = f.cov_nd()
    iu = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2), (0, 3), (1, 3), (2, 3), (3, 3)]
    row: dict[str, Any] = {
        "plane_id": p.plane_id,
        "nx": repr(float(f.normal[0])),
        "ny": repr(float(f.normal[1])),
        "nz": repr(float(f.normal[2])),
        "d_m": repr(float(f.d_m)),
        "cx_m": f"{f.centre_m[0]:.4f}",
        "cy_m": f"{f.centre_m[1]:.4f}",
        "cz_m": f"{f.centre_m[2]:.4f}",
        "n_points": f.n,
        "area_m2": f"{p.area_m2:.3f}",
        "rms_m": f"{f.rms_m:.5f}",
        "sd_angle_deg": f"{math.degrees(f.sd_angle_rad):.6g}",
        "sd_d_m": f"{f.sd_offset_m:.6g}",
        "sd_angle_independent_deg": f"{math.degrees(f.sd_angle_independent_rad):.6g}",
        "sd_d_independent_m": f"{f.sd_offset_independent_m:.6g}",
        "class": p.classification,
        "porous": int(p.porous),
        "resolution_m": f"{p.resolution_m:.4f}",
    }
    for name, (i, j) in zip(PLANE_COLUMNS[-10:], iu, strict=True):
        row[name] = f"{c[i, j]:.9g}"
    return row


def write_planes_csv(path: str | Path, planes: list[Any]) -> None:
    """products/planes.csv: one row per plane (:data:`PLANE_COLUMNS`)."""
    path = Path(path)
    tmp = temporary_for(path)
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=PLANE_COLUMNS)
        w.writeheader()
        for p in planes:
            w.writerow(_row(p))
    commit(tmp, path)


def _ring3d(p: Any, uv: np.ndarray) -> list[list[float]]:
    f = p.fit
    xyz = f.centre_m + uv[:, :1] * f.axes[0] + uv[:, 1:2] * f.axes[1]
    pts = [[round(float(a), 4) for a in q] for q in xyz]
    return pts + pts[:1]


def _polygons(p: Any) -> list[list[list[list[float]]]]:
    """Outer rings with their holes (a hole goes to the smallest outer ring holding it)."""
    from matplotlib.path import Path as MplPath

    outers = [r for r in p.rings if not r.hole]
    holes = [r for r in p.rings if r.hole]
    polys: list[list[Any]] = [[_ring3d(p, r.uv_m)] for r in outers]
    paths = [MplPath(r.uv_m) for r in outers]
    for h in holes:
        best, area = -1, math.inf
        for k, (r, pa) in enumerate(zip(outers, paths, strict=True)):
            if pa.contains_point(tuple(h.uv_m[0])) and r.area_m2 < area:
                best, area = k, r.area_m2
        if best >= 0:
            polys[best].append(_ring3d(p, h.uv_m))
        else:
            polys.append([_ring3d(p, h.uv_m)])
    return polys


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    tmp = temporary_for(path)
    tmp.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    commit(tmp, path)


def _crs_member(crs_name: str) -> dict[str, Any]:
    return {"type": "name", "properties": {"name": crs_name}} if crs_name else {}


def write_contours_geojson(path: str | Path, planes: list[Any], crs_name: str = "") -> None:
    """products/contours.geojson: a MultiPolygon Z per plane (outline and openings), with
    ``plane_id`` and the RMS residual of each ring's segments."""
    feats = []
    for p in planes:
        if not p.rings:
            continue
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "MultiPolygon", "coordinates": _polygons(p)},
                "properties": {
                    "plane_id": p.plane_id,
                    "n_rings": len(p.rings),
                    "segment_rms_m": [[round(float(x), 4) for x in r.residual_m] for r in p.rings],
                },
            }
        )
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": feats}
    if crs_name:
        doc["crs"] = _crs_member(crs_name)
    _write_json(Path(path), doc)


def write_planes_geojson(path: str | Path, planes: list[Any], crs_name: str = "") -> None:
    """products/planes.geojson: each plane's barycentre (Point Z) with every planes.csv field."""
    feats = []
    for p in planes:
        row = _row(p)
        props = {k: (float(v) if isinstance(v, str) else v) for k, v in row.items()}
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [float(x) for x in p.fit.centre_m]},
                "properties": props,
            }
        )
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": feats}
    if crs_name:
        doc["crs"] = _crs_member(crs_name)
    _write_json(Path(path), doc)


def write_contours_dxf(path: str | Path, planes: list[Any]) -> None:
    """products/contours.dxf: closed 3D polylines, one layer per plane (``PLANE_<id>``)."""
    import ezdxf

    doc = ezdxf.new("R2010")
    msp = doc.modelspace()
    for p in planes:
        layer = f"PLANE_{p.plane_id}"
        doc.layers.add(layer)
        for r in p.rings:
            pts = _ring3d(p, r.uv_m)[:-1]
            msp.add_polyline3d(pts, close=True, dxfattribs={"layer": layer})
    path = Path(path)
    tmp = temporary_for(path)
    doc.saveas(tmp)
    commit(tmp, path)


def write_profiles_csv(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """products/profiles.csv: profile_id, column_id, station_m, t_gps_s, n_points, x/y/z_m."""
    path = Path(path)
    cols = ["profile_id", "column_id", "station_m", "t_gps_s", "n_points", "x_m", "y_m", "z_m"]
    tmp = temporary_for(path)
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    commit(tmp, path)
