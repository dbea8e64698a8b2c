"""Reference data for assessing a simulated survey (thesis 9.2, 10.1.3, 10.2.2, 10.3).

Three products, as the case studies had, written to ``reference/`` in the project folder:

``reference/tls.laz``
    A static terrestrial-laser cloud of the street (10.2.2: the scanner used on a tripod,
    "precision a priori of the order of a centimetre"). The facade, gable, balcony, roof,
    arcade, curb and trunk rectangles of the scene near the travelled track are sampled on a
    regular grid of ``tls_spacing_m``; a sample is kept when one of its two nearest stations
    (on the track every ``tls_station_spacing_m``, ``tls_station_height_m`` above the road)
    sees it: nothing in front of it (glass 2 cm before a facade hides the facade, so windows
    are holes as in a real scan), within ``tls_max_range_m`` and not at grazing incidence.
    Glass itself is not sampled. Gaussian noise of ``tls_sd_m`` per axis.
``reference/als.laz``
    An airborne-lidar-like cloud (10.1.3: about 1.3 pts/m^2): the first return of one ray per
    random position (uniform, ``als_density_per_m2`` per m^2 of horizontal area) within
    ``als_margin_m`` of the travelled track, cast from ``als_altitude_m`` above at an off-nadir
    angle up to ``als_half_angle_deg`` across a north-south flight line; foliage returns with
    the scene's porosity. Noise ``als_sd_z_m`` vertical, ``als_sd_xy_m`` horizontal.
``reference/plan.geojson``, ``reference/plan.dxf``
    The building footprints (9.2.1: a 1/1000 cadastral plan): per building the rectangle under
    its facade and gable walls, each vertex displaced by ``plan_sd_m`` per axis. GeoJSON: a
    FeatureCollection of Polygons (closed, counter-clockwise exterior rings) in the output CRS,
    named in a ``crs`` member, properties ``id``, ``eave_height_m`` (facade height above the
    ground, m), ``area_m2``. DXF: closed R12 POLYLINEs on layer ``BUILDINGS``
    (:mod:`mobilemap.sim.dxf`).

Both clouds are LAS 1.4 (:func:`mobilemap.io.las.write_las`) in the output CRS (WKT in the
header, ellipsoidal heights), with ASPRS classes (2 ground, 5 high vegetation, 6 building,
11 road surface), an intensity from the material's reflectivity and the incidence, and the
reference noise as the per-point covariance (``sigma_x`` ... ``sigma_3d``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.records import Cloud, Motion
from mobilemap.sim.scenario import ReferenceConfig
from mobilemap.sim.scene import _MID, MATERIALS, REFLECTIVITY, Scene

__all__ = [
    "ASPRS_CLASS",
    "TLS_MATERIALS",
    "building_footprints",
    "iter_tls",
    "sample_als",
    "sample_tls",
    "write_reference",
]

#: ASPRS LAS class of each scene material (index: material id).
ASPRS_CLASS = np.array(
    [
        {
            "ground": 2,
            "sidewalk": 11,
            "curb": 11,
            "trunk": 5,
            "crown": 5,
            "canopy": 5,
        }.get(m.name, 6)
        for m in MATERIALS
    ],
    dtype=np.uint8,
)

#: Materials a static scan of the street samples.
TLS_MATERIALS = ("facade", "gable", "balcony", "roof", "arcade", "curb", "trunk")


def _travelled(motion: Motion) -> np.ndarray:
    """(N, 3) NED positions of the navigation centre while moving (all when never moving)."""
    p = motion.pos_ned_m[motion.moving]
    return p if p.shape[0] else motion.pos_ned_m


def _stations(motion: Motion, spacing_m: float, height_above_nav_m: float) -> np.ndarray:
    """Static stations on the travelled track every ``spacing_m`` of path length, (S, 3)."""
    p = _travelled(motion)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])
    at = np.arange(0.0, s[-1] + 1e-9, spacing_m) if s[-1] > 0 else np.zeros(1)
    st = np.stack([np.interp(at, s, p[:, i]) for i in range(3)], axis=-1)
    st[:, 2] -= height_above_nav_m
    return st


def iter_tls(
    scene: Scene,
    motion: Motion,
    cfg: ReferenceConfig,
    rng: np.random.Generator,
    *,
    nav_height_m: float = 1.2,
    batch: int = 200_000,
) -> Iterator[dict[str, np.ndarray]]:
    """The static TLS cloud of :func:`sample_tls`, in batches of about ``batch`` samples
    (bounded memory); same keys as :func:`sample_tls`."""
    from scipy.spatial import cKDTree

    stations = _stations(motion, cfg.tls_station_spacing_m, cfg.tls_station_height_m - nav_height_m)
    track_tree = cKDTree(_travelled(motion)[::10, :2])
    want = np.isin(scene.material, [_MID[m] for m in TLS_MATERIALS])
    centre = scene.p0 + 0.5 * (scene.u + scene.v)
    half = 0.5 * np.hypot(np.linalg.norm(scene.u, axis=1), np.linalg.norm(scene.v, axis=1))
    near = track_tree.query(centre[:, :2])[0] - half < cfg.tls_max_range_m
    rect_ids = np.flatnonzero(want & near)
    st_tree = cKDTree(stations[:, :2])
    k_st = min(2, stations.shape[0])
    sp = cfg.tls_spacing_m

    def visible(pts: np.ndarray, rid: np.ndarray) -> dict[str, np.ndarray]:
        """The samples one of their two nearest stations sees, with noise."""
        _, nn = st_tree.query(pts[:, :2], k=k_st)
        nn = np.asarray(nn).reshape(pts.shape[0], -1)
        seen = np.zeros(pts.shape[0], dtype=bool)
        best = np.zeros(pts.shape[0])
        for j in range(nn.shape[1]):
            o = stations[nn[:, j]]
            v = pts - o
            dist = np.linalg.norm(v, axis=1)
            d = v / np.maximum(dist, 1e-9)[:, None]
            hits = scene.cast(o, d, opaque=True, max_range_m=cfg.tls_max_range_m)
            # the sample is the first surface on the ray (to within 5 mm) and not grazing
            ok = (
                (dist < cfg.tls_max_range_m)
                & (hits.range_m > dist - 0.005)
                & (hits.cos_incidence > 0.1)
            )
            seen |= ok
            best = np.where(ok, np.maximum(best, hits.cos_incidence), best)
        true = pts[seen]
        r = rid[seen]
        return {
            "xyz_ned_m": true + rng.normal(0.0, cfg.tls_sd_m, true.shape),
            "true_ned_m": true,
            "rect": r,
            "material": scene.material[r],
            "cos_incidence": best[seen],
        }

    batch_p: list[np.ndarray] = []
    batch_r: list[np.ndarray] = []
    n_batch = 0
    for k in rect_ids:
        lu, lv = np.linalg.norm(scene.u[k]), np.linalg.norm(scene.v[k])
        na, nb = max(int(round(lu / sp)), 1), max(int(round(lv / sp)), 1)
        # big rectangles in strips along v so that a batch stays bounded
        rows = max(1, batch // na)
        for b0 in range(0, nb, rows):
            jb = np.arange(b0, min(b0 + rows, nb))
            a, b = np.meshgrid((np.arange(na) + 0.5) / na, (jb + 0.5) / nb, indexing="ij")
            batch_p.append(
                scene.p0[k] + a.reshape(-1, 1) * scene.u[k] + b.reshape(-1, 1) * scene.v[k]
            )
            batch_r.append(np.full(a.size, k, dtype=np.int64))
            n_batch += a.size
            if n_batch >= batch:
                yield visible(np.concatenate(batch_p), np.concatenate(batch_r))
                batch_p, batch_r, n_batch = [], [], 0
    if batch_p:
        yield visible(np.concatenate(batch_p), np.concatenate(batch_r))


def sample_tls(
    scene: Scene,
    motion: Motion,
    cfg: ReferenceConfig,
    rng: np.random.Generator,
    *,
    nav_height_m: float = 1.2,
) -> dict[str, np.ndarray]:
    """A static TLS cloud of the street (see the module docstring).

    Parameters
    ----------
    scene, motion : the simulated scene and true motion.
    cfg : ReferenceConfig
    rng : numpy Generator
    nav_height_m : float
        Height of the navigation centre above the road, m (the stations stand on the road).

    Returns
    -------
    dict with ``xyz_ned_m`` (P, 3) noisy points in the scene frame, ``true_ned_m`` (P, 3) the
    sampled surface points, ``rect`` (P,) the rectangle index, ``material`` (P,),
    ``cos_incidence`` (P,) (the best of the stations that see the point).
    """
    parts = list(iter_tls(scene, motion, cfg, rng, nav_height_m=nav_height_m))
    keys = ("xyz_ned_m", "true_ned_m", "rect", "material", "cos_incidence")
    if not parts:
        return {
            "xyz_ned_m": np.zeros((0, 3)),
            "true_ned_m": np.zeros((0, 3)),
            "rect": np.zeros(0, dtype=np.int64),
            "material": np.zeros(0, dtype=np.int64),
            "cos_incidence": np.zeros(0),
        }
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def sample_als(
    scene: Scene, motion: Motion, cfg: ReferenceConfig, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """An airborne-lidar-like cloud (see the module docstring).

    Returns
    -------
    dict with ``xyz_ned_m`` (P, 3) noisy points, ``true_ned_m`` (P, 3), ``material`` (P,),
    ``cos_incidence`` (P,), and ``area_m2`` (float: the horizontal area covered).
    """
    from scipy.spatial import cKDTree

    trk = _travelled(motion)[::10, :2]
    tree = cKDTree(trk)
    m = cfg.als_margin_m
    lo, hi = trk.min(axis=0) - m, trk.max(axis=0) + m
    box = float(np.prod(hi - lo))
    n_box = int(rng.poisson(cfg.als_density_per_m2 * box))
    xy = lo + rng.random((n_box, 2)) * (hi - lo)
    # a search bounded just past the margin: the same distances up to it, inf beyond (fast)
    ub = m * (1.0 + 1e-9) + 1e-9
    inside = tree.query(xy, distance_upper_bound=ub, workers=-1)[0] <= m
    xy = xy[inside]
    # the covered area, by the same test on a fine grid (0.5 m)
    g = 0.5
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], g) + g / 2, np.arange(lo[1], hi[1], g) + g / 2)
    d_grid = tree.query(
        np.column_stack([gx.ravel(), gy.ravel()]), distance_upper_bound=ub, workers=-1
    )[0]
    area = float((d_grid <= m).sum() * g * g)
    n = xy.shape[0]
    # a north-south flight line: the beam tilts east or west by up to the half angle
    ang = np.deg2rad(cfg.als_half_angle_deg) * (2.0 * rng.random(n) - 1.0)
    d = np.stack([np.zeros(n), np.sin(ang), np.cos(ang)], axis=-1)  # down, towards +/- east
    target = np.column_stack([xy, np.full(n, scene.ground_z_m)])
    o = target - cfg.als_altitude_m * d / d[:, 2:3]
    hits = scene.cast(o, d, rng.random((n, 2)), max_range_m=cfg.als_altitude_m * 2.0)
    ok = np.isfinite(hits.range_m)
    true = o[ok] + hits.range_m[ok, None] * d[ok]
    noise = np.column_stack(
        [
            rng.normal(0.0, cfg.als_sd_xy_m, (true.shape[0], 2)),
            rng.normal(0.0, cfg.als_sd_z_m, true.shape[0]),
        ]
    )
    return {
        "xyz_ned_m": true + noise,
        "true_ned_m": true,
        "material": hits.material[ok],
        "cos_incidence": hits.cos_incidence[ok],
        "area_m2": np.asarray(area),
    }


def building_footprints(scene: Scene) -> list[dict[str, Any]]:
    """The true footprint of every building of the scene, in the scene frame.

    A building is a facade rectangle and the gable wall that starts at the same corner (see
    :func:`mobilemap.sim.scene.build_scene`): its footprint is the rectangle spanned by the
    facade's horizontal edge and the gable's.

    Returns
    -------
    list of dict: ``ring_ne_m`` (4, 2) north, east corners, counter-clockwise seen from above
    in an east-north plot; ``eave_height_m``; ``base_d_m`` (the down coordinate of the base);
    ``facade`` (index of the facade rectangle).
    """
    fac = np.flatnonzero(scene.material == _MID["facade"])
    gab = np.flatnonzero(scene.material == _MID["gable"])
    out: list[dict[str, Any]] = []
    for k in fac:
        same = gab[np.all(np.abs(scene.p0[gab] - scene.p0[k]) < 1e-9, axis=1)]
        if same.size == 0:
            continue
        g = int(same[0])
        p0 = scene.p0[k, :2]
        u, w = scene.u[k, :2], scene.u[g, :2]
        ring = np.array([p0, p0 + u, p0 + u + w, p0 + w])
        # counter-clockwise in (east, north): positive shoelace area on (e, n)
        e, nn = ring[:, 1], ring[:, 0]
        if np.sum(e * np.roll(nn, -1) - np.roll(e, -1) * nn) < 0:
            ring = ring[::-1]
        out.append(
            {
                "ring_ne_m": ring,
                "eave_height_m": float(np.linalg.norm(scene.v[k])),
                "base_d_m": float(scene.p0[k, 2]),
                "facade": int(k),
            }
        )
    return out


def _ned2crs(motion: Motion, p: np.ndarray, crs: str) -> np.ndarray:
    from mobilemap.sim.project_common import to_output_crs

    lat, lon, h = frames.ned2geodetic(
        p[:, 0], p[:, 1], p[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    return np.column_stack(to_output_crs(crs, lat, lon, h))


def _cloud(
    xyz: np.ndarray, material: np.ndarray, cos_i: np.ndarray, sd: np.ndarray, wkt: str
) -> Cloud:
    n = xyz.shape[0]
    inten = 65535.0 * REFLECTIVITY[material] * (0.35 + 0.65 * np.clip(cos_i, 0.0, 1.0))
    cov = np.zeros((n, 6))
    cov[:, :3] = np.asarray(sd, dtype=float) ** 2
    return Cloud(
        xyz_m=xyz,
        intensity=np.round(inten).astype(np.uint16),
        classification=ASPRS_CLASS[material],
        cov6_m2=cov,
        sigma_3d_m=np.full(n, float(np.sqrt(np.sum(np.asarray(sd, dtype=float) ** 2)))),
        crs_wkt=wkt,
    )


def _write_cloud(
    path: Path,
    motion: Motion,
    crs: str,
    wkt: str,
    parts: Iterable[dict[str, np.ndarray]],
    sd: np.ndarray,
    centre_ned_m: np.ndarray,
    chunk: int = 200_000,
) -> int:
    """Write point batches as LAZ (bounded memory), one quantisation for the file (offsets:
    ``centre_ned_m`` in the output CRS rounded to 1 m, 0.1 mm scale). Returns the count."""
    from mobilemap.io.las import LasChunkWriter
    from mobilemap.timebase import gps2datetime

    offsets = np.round(_ned2crs(motion, np.asarray(centre_ned_m, dtype=float)[None, :], crs)[0])
    n_all = 0
    # the survey's date, not today's: same seed, same bytes
    survey_date = gps2datetime(float(motion.t_gps_s[0])).date()
    with LasChunkWriter(
        path, crs_wkt=wkt, scales=np.full(3, 1e-4), offsets=offsets, creation_date=survey_date
    ) as w:
        for pts in parts:
            xyz = pts["xyz_ned_m"]
            n = xyz.shape[0]
            for a in range(0, n, chunk):
                sl = slice(a, min(a + chunk, n))
                w.write(
                    _cloud(
                        _ned2crs(motion, xyz[sl], crs),
                        pts["material"][sl],
                        pts["cos_incidence"][sl],
                        sd,
                        wkt,
                    )
                )
            n_all += n
    return n_all


def write_reference(
    out_dir: str | Path,
    cfg: ReferenceConfig,
    scene: Scene,
    motion: Motion,
    crs: str,
    rng: np.random.Generator,
    *,
    nav_height_m: float = 1.2,
) -> dict[str, Any]:
    """Write ``reference/tls.laz``, ``als.laz``, ``plan.geojson`` and ``plan.dxf``.

    Parameters
    ----------
    out_dir : path, the project folder.
    cfg : ReferenceConfig
    scene, motion : the simulated scene and true motion.
    crs : str, the output CRS (pyproj string).
    rng : numpy Generator, the reference's own stream.

    Returns
    -------
    dict with "files" (role -> Path: "tls", "als", "plan", "plan_dxf") and "counts"
    (tls_points, als_points, buildings) and "als_area_m2".
    """
    import pyproj

    from mobilemap.sim.dxf import write_dxf_polygons

    out = Path(out_dir) / "reference"
    out.mkdir(parents=True, exist_ok=True)
    r_tls, r_als, r_plan = rng.spawn(3)
    wkt = pyproj.CRS.from_user_input(crs).to_wkt()
    files: dict[str, Path] = {}
    centre = 0.5 * (_travelled(motion).min(axis=0) + _travelled(motion).max(axis=0))
    files["tls"] = out / "tls.laz"
    n_tls = _write_cloud(
        files["tls"],
        motion,
        crs,
        wkt,
        iter_tls(scene, motion, cfg, r_tls, nav_height_m=nav_height_m),
        np.full(3, cfg.tls_sd_m),
        centre,
    )
    als = sample_als(scene, motion, cfg, r_als)
    files["als"] = out / "als.laz"
    sd_a = np.array([cfg.als_sd_xy_m, cfg.als_sd_xy_m, cfg.als_sd_z_m])
    n_als = _write_cloud(files["als"], motion, crs, wkt, [als], sd_a, centre)
    als_area = float(als["area_m2"])
    # plan: footprints with digitising noise, in the output CRS (2D)
    feats: list[dict[str, Any]] = []
    rings: list[np.ndarray] = []
    for i, b in enumerate(building_footprints(scene)):
        ring = b["ring_ne_m"] + r_plan.normal(0.0, cfg.plan_sd_m, (4, 2))
        p = np.column_stack([ring, np.full(4, b["base_d_m"])])
        xy = _ned2crs(motion, p, crs)[:, :2]
        rings.append(xy)
        x, y = xy[:, 0], xy[:, 1]
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if area < 0:  # keep counter-clockwise in the map's (x, y)
            xy, area = xy[::-1], -area
            rings[-1] = xy
        coords = [[round(float(a), 4), round(float(c), 4)] for a, c in xy]
        feats.append(
            {
                "type": "Feature",
                "properties": {
                    "id": i + 1,
                    "eave_height_m": round(b["eave_height_m"], 3),
                    "area_m2": round(area, 3),
                },
                "geometry": {"type": "Polygon", "coordinates": [coords + [coords[0]]]},
            }
        )
    crs_obj = pyproj.CRS.from_user_input(crs)
    auth = crs_obj.to_authority()
    crs_name = f"urn:ogc:def:crs:{auth[0]}::{auth[1]}" if auth else crs_obj.name
    doc = {
        "type": "FeatureCollection",
        "name": "buildings",
        "crs": {"type": "name", "properties": {"name": crs_name}},
        "features": feats,
    }
    files["plan"] = out / "plan.geojson"
    files["plan"].write_text(json.dumps(doc) + "\n", encoding="utf-8")
    files["plan_dxf"] = out / "plan.dxf"
    write_dxf_polygons(files["plan_dxf"], rings, layer="BUILDINGS")
    return {
        "files": files,
        "counts": {"tls_points": n_tls, "als_points": n_als, "buildings": len(feats)},
        "als_area_m2": als_area,
    }
