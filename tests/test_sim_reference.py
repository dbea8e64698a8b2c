"""Reference data of a simulated survey: TLS and ALS clouds, the building plan (GeoJSON, DXF)."""

from __future__ import annotations

import json

import numpy as np
import pyproj
import pytest

from mobilemap import frames
from mobilemap.io.las import read_las
from mobilemap.project import load_project
from mobilemap.records import Motion
from mobilemap.sim.dxf import read_dxf_polygons, write_dxf_polygons
from mobilemap.sim.project import simulate_project
from mobilemap.sim.reference import TLS_MATERIALS
from mobilemap.sim.scenario import ReferenceConfig
from mobilemap.sim.scene import _MID

CRS = "EPSG:2154"
CFG = ReferenceConfig()


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    s = simulate_project(out, "boulevard", seed=5, duration_s=70.0)
    motion = Motion.load(out / "truth" / "trajectory.npz")
    scene = dict(np.load(out / "truth" / "scene.npz"))
    return s, motion, scene


def _crs2ned(motion: Motion, xyz: np.ndarray) -> np.ndarray:
    tr = pyproj.Transformer.from_crs(CRS, "EPSG:4979", always_xy=True)
    lon, lat = tr.transform(xyz[:, 0], xyz[:, 1])
    n, e, d = frames.geodetic2ned(
        np.deg2rad(lat), np.deg2rad(lon), xyz[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    return np.column_stack([n, e, d])


def _rect_distance(p: np.ndarray, scene: dict, mats: list[int], tol: float = 0.05) -> np.ndarray:
    """Distance of each point to the nearest rectangle of ``mats`` it lies over (inf if none)."""
    keep = np.isin(scene["material"], mats)
    p0, u, v = scene["p0"][keep], scene["u"][keep], scene["v"][keep]
    nrm = np.cross(u, v)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    q = p[:, None, :] - p0[None, :, :]
    a = np.einsum("pkj,kj->pk", q, u) / np.einsum("kj,kj->k", u, u)
    b = np.einsum("pkj,kj->pk", q, v) / np.einsum("kj,kj->k", v, v)
    lu, lv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
    inb = (a > -tol / lu) & (a < 1 + tol / lu) & (b > -tol / lv) & (b < 1 + tol / lv)
    dist = np.abs(np.einsum("pkj,kj->pk", q, nrm))
    return np.where(inb, dist, np.inf).min(axis=1)


def test_project_lists_the_reference(sim):
    s, *_ = sim
    cfg = load_project(s.out_dir)
    assert cfg.reference is not None
    for rel in (cfg.reference.tls, cfg.reference.als, cfg.reference.plan, cfg.reference.plan_dxf):
        assert rel is not None and cfg.resolve(rel, s.out_dir).is_file()
    assert cfg.raw.photos == "raw/photos" and cfg.raw.camera == "raw/camera.toml"
    assert cfg.sensors.camera is not None and cfg.sensors.camera.width_px == 546
    assert s.counts["photos"] >= 1 and s.counts["tls_points"] > 10_000


def test_tls_points_lie_on_the_facades(sim):
    s, motion, scene = sim
    r = read_las(s.out_dir / "reference" / "tls.laz")
    c = r.data
    assert r.report.rejected == 0 and len(c) == s.counts["tls_points"]
    assert pyproj.CRS.from_wkt(c.crs_wkt).equals(pyproj.CRS.from_user_input(CRS))
    np.testing.assert_allclose(c.sigma_3d_m, CFG.tls_sd_m * np.sqrt(3), rtol=1e-6)
    assert set(np.unique(c.classification)) <= {5, 6, 11}
    idx = np.random.default_rng(0).choice(len(c), 3000, replace=False)
    p = _crs2ned(motion, c.xyz_m[idx])
    d = _rect_distance(p, scene, [_MID[m] for m in TLS_MATERIALS])
    assert np.isfinite(d).mean() > 0.99
    d = d[np.isfinite(d)]
    # |N(0, 1 cm)|: rms 1 cm, 99.9 % within 3.3 cm
    rms = np.sqrt(np.mean(d**2))
    assert 0.008 < rms < 0.012
    assert np.quantile(d, 0.99) < 0.035
    # no sample on glass, and windows are holes: nothing of the facade behind the glass
    glass = _rect_distance(p, scene, [_MID["glass"]], tol=-0.05)
    assert np.mean(glass < 0.05) < 0.01
    # the 10 cm grid: the nearest neighbour of a facade point is about 10 cm away
    from scipy.spatial import cKDTree

    pp = _crs2ned(motion, c.xyz_m[:20000])
    nn = cKDTree(pp).query(pp, k=2)[0][:, 1]
    assert 0.07 < np.median(nn) < 0.11


def test_als_density_and_noise(sim):
    s, motion, scene = sim
    r = read_las(s.out_dir / "reference" / "als.laz")
    c = r.data
    assert r.report.rejected == 0 and len(c) == s.counts["als_points"]
    p = _crs2ned(motion, c.xyz_m)
    from scipy.spatial import cKDTree

    trk = cKDTree(motion.pos_ned_m[motion.moving][::10, :2])
    inner = CFG.als_margin_m - 12.0  # away from the edge (oblique beams move roof points)
    sel = trk.query(p[:, :2])[0] <= inner
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.5), np.arange(lo[1], hi[1], 0.5))
    area = (trk.query(np.column_stack([gx.ravel(), gy.ravel()]))[0] <= inner).sum() * 0.25
    density = sel.sum() / area
    assert abs(density / CFG.als_density_per_m2 - 1.0) < 0.15
    # open ground far from everything: z = 0 up to the vertical noise
    ground = c.classification == 2
    z = p[ground, 2]
    z = z[np.abs(z) < 0.5]
    assert z.size > 500
    assert abs(np.std(z) / CFG.als_sd_z_m - 1.0) < 0.2 and abs(np.mean(z)) < 0.01
    # roofs and buildings are there too
    assert (c.classification == 6).sum() > 50


def test_plan_polygons_match_the_footprints(sim):
    s, motion, scene = sim
    doc = json.loads((s.out_dir / "reference" / "plan.geojson").read_text())
    assert doc["type"] == "FeatureCollection"
    assert doc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::2154"
    feats = doc["features"]
    fac = np.flatnonzero(scene["material"] == _MID["facade"])
    assert len(feats) == fac.size > 3
    to_crs = pyproj.Transformer.from_crs("EPSG:4979", CRS, always_xy=True)

    def ned2xy(q):
        la, lo, _ = frames.ned2geodetic(
            q[:, 0], q[:, 1], q[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
        )
        return np.column_stack(to_crs.transform(np.rad2deg(lo), np.rad2deg(la)))

    rings = []
    for f in feats:
        assert f["geometry"]["type"] == "Polygon"
        ring = np.asarray(f["geometry"]["coordinates"][0])
        assert ring.shape == (5, 2) and np.array_equal(ring[0], ring[-1])
        x, y = ring[:-1, 0], ring[:-1, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        assert area > 0  # counter-clockwise
        assert area == pytest.approx(f["properties"]["area_m2"], abs=0.01)
        rings.append(ring[:-1])
    # every facade's ground edge is an edge of one polygon, to within the plan's noise
    allv = np.concatenate(rings)
    for k in fac:
        ends = ned2xy(np.stack([scene["p0"][k], scene["p0"][k] + scene["u"][k]]))
        d0 = np.linalg.norm(allv - ends[0], axis=1)
        d1 = np.linalg.norm(allv - ends[1], axis=1)
        assert d0.min() < 5 * CFG.plan_sd_m * np.sqrt(2) and d1.min() < 5 * CFG.plan_sd_m * 1.5
        # both ends on the same building
        assert np.argmin(d0) // 4 == np.argmin(d1) // 4
        depth = np.linalg.norm(rings[np.argmin(d0) // 4][0] - rings[np.argmin(d0) // 4][3])
        assert (
            11.5 < depth < 12.5
            or 11.5
            < np.linalg.norm(rings[np.argmin(d0) // 4][0] - rings[np.argmin(d0) // 4][1])
            < 12.5
        )
    # the DXF holds the same polygons
    dxf = read_dxf_polygons(s.out_dir / "reference" / "plan.dxf")
    assert len(dxf) == len(rings) and all(layer == "BUILDINGS" for layer, _ in dxf)
    for (_, v), ring in zip(dxf, rings, strict=True):
        np.testing.assert_allclose(v, ring, atol=1e-4)


def test_dxf_round_trip_and_errors(tmp_path):
    polys = [np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.5], [0.0, 5.5]]), np.eye(3)[:, :2] * 3]
    write_dxf_polygons(tmp_path / "a.dxf", polys, layer="L1")
    text = (tmp_path / "a.dxf").read_text()
    assert "AC1009" in text and text.rstrip().endswith("EOF")
    got = read_dxf_polygons(tmp_path / "a.dxf")
    assert [g[0] for g in got] == ["L1", "L1"]
    for (_, v), p in zip(got, polys, strict=True):
        np.testing.assert_allclose(v, p)
    (tmp_path / "b.dxf").write_text("  0\nSECTION\nxx\nENTITIES\n")
    from mobilemap.errors import ParseError

    with pytest.raises(ParseError, match="line 3"):
        read_dxf_polygons(tmp_path / "b.dxf")
