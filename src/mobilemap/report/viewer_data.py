"""The viewer's data: the cloud decimated on load, cut into an octree, and the trajectory.

Written under ``<site>/data/`` (:func:`write_static` also copies the page and its assets):

- ``cloud.json``: the offset subtracted from every coordinate, the colourings and their ranges,
  the octree's nodes (name, depth, cell corners, point count), the trajectory, the counts of
  points in the file and kept;
- ``nodes/<name>.bin``: little-endian float32, ``n`` x 3 positions (m, minus the offset), then one
  array of ``n`` values per colouring listed in ``cloud.json`` ``attributes`` (in that order);
  ``cloud.json`` ``gps_time_offset_s`` is what turns the stored ``gps_time`` into GPS seconds
  (1e9 for adjusted standard GPS time, the LAS global encoding bit);
- ``nodes/<name>.pick.bin``: what a click shows, as the LAZ holds it: float64 ``n`` x
  (x, y, z, gps_time, shot_id), then float32 ``n`` x (sigma_x, sigma_y, sigma_z, cov_xy, cov_xz,
  cov_yz, sigma_3d) (m, m^2).

Decimation on load: a cloud of more than ``max_points`` points is read in chunks, each point kept
with probability ``max_points / N`` (seeded), so that 100 million points are opened with a
bounded memory; the page says how many points it shows of how many.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.report.octree import build_octree

__all__ = [
    "ASSETS",
    "DEFAULT_MAX_POINTS",
    "ViewerPoints",
    "read_viewer_points",
    "write_static",
    "write_viewer_data",
]

#: Points kept by default: a 10-minute survey (~700,000 points) whole, bigger ones decimated.
DEFAULT_MAX_POINTS = 3_000_000
#: The page and its assets, copied from the package's ``static/`` folder.
ASSETS = ("three.module.min.js", "OrbitControls.js", "LICENSE-three.txt", "viewer.js", "viewer.css")
_STATIC = Path(__file__).with_name("static")
_FORMAT = 1
_CHUNK = 1_000_000
_PICK64 = ("x", "y", "z", "gps_time", "shot_id")
_PICK32 = ("sigma_x", "sigma_y", "sigma_z", "cov_xy", "cov_xz", "cov_yz", "sigma_3d")


@dataclass
class ViewerPoints:
    """The points the viewer shows (a random subset when the file is decimated).

    ``cols`` holds per-point arrays of the LAZ: ``x, y, z`` (float64, m), ``gps_time`` (s, as
    stored), ``shot_id``, ``intensity``, ``classification``, the covariance extra bytes and,
    when present, ``segment_id``; ``true_error_m`` is the 3D distance to the true shot (simulated
    projects only).
    """

    n_file: int
    cols: dict[str, np.ndarray]
    crs_wkt: str = ""
    true_error_m: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.cols["x"])


def read_viewer_points(
    laz: str | Path, *, max_points: int = DEFAULT_MAX_POINTS, seed: int = 0
) -> ViewerPoints:
    """Read the columns the viewer needs from a LAS/LAZ file, decimated to ~``max_points``.

    The file is read in chunks of a million points; with more than ``max_points`` points, each
    point is kept with probability ``max_points / N`` (a seeded draw).
    """
    import laspy

    want: tuple[str, ...] = ("gps_time", "intensity", "classification", "shot_id", "segment_id")
    want = (*want, "zero_neighbour", *_PICK32)
    with laspy.open(str(laz)) as reader:
        h = reader.header
        n = int(h.point_count)
        names = set(h.point_format.dimension_names)
        keep_frac = 1.0 if n <= max_points else max_points / n
        rng = np.random.default_rng(seed)
        parts: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "y", "z")}
        present = [k for k in want if k in names]
        for k in present:
            parts[k] = []
        for pts in reader.chunk_iterator(_CHUNK):
            m = len(pts)
            sel = slice(None) if keep_frac >= 1.0 else np.flatnonzero(rng.random(m) < keep_frac)
            parts["x"].append(np.asarray(pts.x)[sel])
            parts["y"].append(np.asarray(pts.y)[sel])
            parts["z"].append(np.asarray(pts.z)[sel])
            for k in present:
                parts[k].append(np.asarray(pts[k])[sel])
        try:
            wkt = h.parse_crs().to_wkt() if h.parse_crs() is not None else ""
        except Exception:  # noqa: BLE001 - a CRS pyproj cannot read only loses its name
            wkt = ""
        adjusted = h.global_encoding.gps_time_type == laspy.header.GpsTimeType.STANDARD
    cols = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    # adjusted standard GPS time (GPS s - 1e9, DESIGN.md 7): the page adds the offset back
    extra = {"gps_time_offset_s": 1e9 if adjusted else 0.0}
    return ViewerPoints(n_file=n, cols=cols, crs_wkt=wkt, extra=extra)


def _true_error(points: ViewerPoints, truth_shots: dict[str, np.ndarray]) -> np.ndarray:
    """3D distance of every point to its true shot, joined on ``shot_id`` (NaN if absent)."""
    sid = np.asarray(truth_shots["shot_id"], dtype=np.int64)
    xyz = np.asarray(truth_shots["xyz_m"], dtype=np.float64)
    order = np.argsort(sid)
    sid, xyz = sid[order], xyz[order]
    q = points.cols["shot_id"].astype(np.int64)
    i = np.clip(np.searchsorted(sid, q), 0, max(sid.size - 1, 0))
    ok = sid.size > 0
    hit = (sid[i] == q) if ok else np.zeros(q.size, bool)
    p = np.column_stack([points.cols[k] for k in ("x", "y", "z")])
    err = np.full(q.size, np.nan)
    if ok:
        err[hit] = np.linalg.norm(p[hit] - xyz[i[hit]], axis=1)
    return err


def _range(v: np.ndarray) -> tuple[float, float]:
    f = v[np.isfinite(v)]
    if f.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(f, [2.0, 98.0])
    return float(lo), float(hi if hi > lo else lo + 1e-9)


def _attributes(points: ViewerPoints) -> list[dict[str, Any]]:
    """The colourings offered, with the values' range (2-98 percentiles) or categories."""
    c = points.cols
    out: list[dict[str, Any]] = []
    if "sigma_3d" in c:
        out.append({"name": "sigma_3d", "label": "sigma_3d", "unit": "m", "kind": "ramp"})
    if "intensity" in c:
        out.append({"name": "intensity", "label": "intensity", "unit": "", "kind": "ramp"})
    out.append({"name": "elevation", "label": "elevation", "unit": "m", "kind": "ramp"})
    for k, label in (("classification", "classification"), ("segment_id", "segment")):
        if k in c:
            vals, counts = np.unique(c[k], return_counts=True)
            top = vals[np.argsort(-counts)][:24]
            out.append(
                {
                    "name": k,
                    "label": label,
                    "unit": "",
                    "kind": "category",
                    "categories": sorted(int(v) for v in top),
                }
            )
    if points.true_error_m is not None:
        out.append({"name": "true_error", "label": "true error", "unit": "m", "kind": "ramp"})
    for a in out:
        if a["kind"] == "ramp":
            v = c["z"] if a["name"] == "elevation" else _values(points, a["name"])
            a["min"], a["max"] = _range(np.asarray(v, dtype=np.float64))
    return out


def _values(points: ViewerPoints, name: str) -> np.ndarray:
    if name == "true_error":
        assert points.true_error_m is not None
        return points.true_error_m
    if name == "elevation":
        return points.cols["z"]
    return points.cols[name]


def write_viewer_data(
    points: ViewerPoints,
    out_dir: str | Path,
    *,
    trajectory: dict[str, Any] | None = None,
    truth_shots: dict[str, np.ndarray] | None = None,
    title: str = "",
    capacity: int = 50_000,
    seed: int = 0,
) -> dict[str, Any]:
    """Write ``cloud.json`` and the nodes of ``points`` into ``out_dir``; return the JSON.

    Parameters
    ----------
    points : ViewerPoints
    out_dir : path
        The ``data/`` folder (created; an old ``nodes/`` is replaced).
    trajectory : dict, optional
        ``{"xyz_m": (M, 3), "quality": (M,) class index, "classes": [[label, colour], ...],
        "method": str}`` in the cloud's frame.
    truth_shots : dict, optional
        :func:`mobilemap.io.truth.read_truth_shots` of a simulated project: adds the true error.
    """
    out = Path(out_dir)
    nodes_dir = out / "nodes"
    if nodes_dir.exists():
        shutil.rmtree(nodes_dir)
    nodes_dir.mkdir(parents=True)
    if truth_shots is not None and "shot_id" in points.cols:
        points.true_error_m = _true_error(points, truth_shots)
    c = points.cols
    xyz = np.column_stack([c["x"], c["y"], c["z"]]) if len(points) else np.zeros((0, 3))
    offset = np.round((xyz.min(axis=0) + xyz.max(axis=0)) / 2.0) if len(points) else np.zeros(3)
    attrs = _attributes(points)
    nodes, lo, size = build_octree(xyz, capacity=capacity, seed=seed)
    meta_nodes = []
    zeros32 = np.zeros(len(points), np.float32)
    pick64 = [np.asarray(c[k], np.float64) if k in c else zeros32 for k in _PICK64]
    pick32 = [np.asarray(c[k], np.float32) if k in c else zeros32 for k in _PICK32]
    for nd in nodes:
        i = nd.index
        arrays = [(xyz[i] - offset).astype("<f4").ravel()]
        arrays += [np.asarray(_values(points, a["name"])[i], "<f4") for a in attrs]
        (nodes_dir / f"{nd.name}.bin").write_bytes(b"".join(a.tobytes() for a in arrays))
        p64 = np.column_stack([a[i] for a in pick64]).astype("<f8")
        p32 = np.column_stack([a[i] for a in pick32]).astype("<f4")
        (nodes_dir / f"{nd.name}.pick.bin").write_bytes(p64.tobytes() + p32.tobytes())
        meta_nodes.append(
            {
                "name": nd.name,
                "depth": nd.depth,
                "n": int(i.size),
                "lo": [v - o for v, o in zip(nd.lo_m, offset.tolist(), strict=True)],
                "hi": [v - o for v, o in zip(nd.hi_m, offset.tolist(), strict=True)],
            }
        )
    doc: dict[str, Any] = {
        "format": _FORMAT,
        "title": title,
        "crs_wkt": points.crs_wkt,
        "offset": offset.tolist(),
        "cube_lo": (lo - offset).tolist(),
        "cube_size": size,
        "bbox_lo": ((xyz.min(axis=0) if len(points) else np.zeros(3)) - offset).tolist(),
        "bbox_hi": ((xyz.max(axis=0) if len(points) else np.zeros(3)) - offset).tolist(),
        "n_file": points.n_file,
        "n_points": len(points),
        "attributes": attrs,
        "pick64": list(_PICK64),
        "pick32": list(_PICK32),
        "nodes": meta_nodes,
        "trajectory": None,
        **points.extra,
    }
    if trajectory is not None and len(trajectory["xyz_m"]):
        t = np.asarray(trajectory["xyz_m"], float) - offset
        doc["trajectory"] = {
            "method": trajectory.get("method", ""),
            "xyz": np.round(t, 3).ravel().tolist(),
            "quality": np.asarray(trajectory["quality"], int).tolist(),
            "classes": trajectory["classes"],
        }
    (out / "cloud.json").write_text(json.dumps(doc))
    return doc


def write_static(site: str | Path, page_title: str) -> Path:
    """Write the page ``index.html`` and copy its assets into ``site/static``; return the page."""
    site = Path(site)
    (site / "static").mkdir(parents=True, exist_ok=True)
    for name in ASSETS:
        shutil.copyfile(_STATIC / name, site / "static" / name)
    html = (_STATIC / "viewer.html").read_text(encoding="utf-8")
    html = html.replace("{{title}}", _escape(page_title))
    (site / "index.html").write_text(html, encoding="utf-8")
    return site / "index.html"


def _escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
