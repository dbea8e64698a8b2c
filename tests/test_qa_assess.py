"""Accuracy assessment (mobilemap.qa, `mobilemap assess`) against known models and real data."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mobilemap.errors import MobilemapError
from mobilemap.qa.c2c import cloud2cloud
from mobilemap.qa.icp import apply_transform, icp_point_to_plane
from mobilemap.qa.m3c2 import m3c2
from mobilemap.qa.normalised import normalised_distances, normalised_summary
from mobilemap.qa.plan2d import footprint_edges, points2edges
from mobilemap.qa.surface import cloud2surface
from mobilemap.records import Cloud
from realdata import REAL

AUTZEN = REAL / "pdal-autzen-bmx"


def _street(n: int, rng: np.random.Generator) -> np.ndarray:
    """Two facades 20 m apart with gables across the street every 25 m, and the ground."""
    u = rng.uniform(0.0, 100.0, n)
    v = rng.uniform(0.0, 10.0, n)
    side = rng.integers(0, 4, n)
    x = np.where(side == 3, np.round(u / 25.0) * 25.0, u)
    y = np.where(side == 0, 0.0, np.where(side == 1, 20.0, np.where(side == 2, v * 2.0, u / 5)))
    z = np.where(side == 2, 0.0, v)
    return np.column_stack([x, y, z])


def test_c2c_is_the_exact_nearest_neighbour() -> None:
    rng = np.random.default_rng(1)  # test seed
    ref = _street(50_000, rng)
    p = _street(20_000, rng) + rng.normal(0.0, 0.2, (20_000, 3))
    r = cloud2cloud(p, ref, max_distance_m=0.5)
    d0, j0 = cKDTree(ref).query(p, distance_upper_bound=0.5)
    assert np.array_equal(r.paired, np.isfinite(d0))
    np.testing.assert_allclose(r.distance_m[r.paired], d0[np.isfinite(d0)], atol=1e-12)
    np.testing.assert_allclose(np.hypot(r.h_m, r.v_m)[r.paired], d0[np.isfinite(d0)], atol=1e-9)


def test_surface_distances_and_normalised_against_truth() -> None:
    rng = np.random.default_rng(2)  # test seed
    ref = _street(200_000, rng) + rng.normal(0.0, 0.01, (200_000, 3))
    true = _street(20_000, rng)
    sd = rng.uniform(0.02, 0.08, 20_000)
    err = rng.normal(0.0, 1.0, (20_000, 3)) * sd[:, None]
    s = cloud2surface(true + err, ref, ref_sd_m=0.01)
    ok = s.valid
    assert ok.mean() > 0.8
    # the signed distance is the error along the normal, within the reference's noise
    along = np.einsum("ni,ni->n", err[ok], s.normal[ok])
    assert np.sqrt(np.mean((s.distance_m[ok] - along) ** 2)) < 0.01
    cov6 = np.column_stack([sd**2, sd**2, sd**2, np.zeros((20_000, 3))])
    z = normalised_distances(s.distance_m[ok], cov6[ok], s.normal[ok], s.var_ref_m2[ok])
    summ = normalised_summary(z)
    assert 0.9 < summ["mean_square"] < 1.1
    assert abs(summ["coverage_95"] - 0.95) < 0.01
    # a covariance twice too large is seen as over-cautious
    z2 = normalised_distances(s.distance_m[ok], 4 * cov6[ok], s.normal[ok], s.var_ref_m2[ok])
    assert normalised_summary(z2)["mean_square"] < 0.35


def test_icp_recovers_an_injected_transform() -> None:
    rng = np.random.default_rng(3)  # test seed
    ref = _street(300_000, rng) + rng.normal(0.0, 0.005, (300_000, 3))
    p = _street(30_000, rng) + rng.normal(0.0, 0.005, (30_000, 3))
    a = math.radians(0.3)
    c = p.mean(axis=0)
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    moved = (p - c) @ rz.T + c + [0.12, -0.16, 0.05]
    tr = icp_point_to_plane(moved, ref)
    back = apply_transform(moved, tr)
    assert np.sqrt(np.mean(np.sum((back - p) ** 2, axis=1))) < 0.005
    assert abs(math.degrees(tr.angles_rad[2]) + 0.3) < 0.005
    blk = tr.to_dict()
    assert len(blk["sd_translation_m"]) == 3 and all(s > 0 for s in blk["sd_translation_m"])


def test_plan_distances_to_a_rectangle() -> None:
    ring = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [0.0, 5.0]])
    a, b = footprint_edges([ring])
    pts = np.array([[5.0, -0.3, 2.0], [10.2, 2.5, 1.0], [5.0, 2.5, 0.0], [50.0, 50.0, 0.0]])
    r = points2edges(pts, a, b, max_distance_m=1.0)
    np.testing.assert_allclose(r.distance_m[:2], [0.3, 0.2], atol=1e-12)
    np.testing.assert_allclose(r.signed_m[:2], [0.3, 0.2], atol=1e-12)  # outside: positive
    assert r.edge[2] == -1 and r.edge[3] == -1  # 2.5 m inside, and far away


def _table(path):
    with open(path, newline="") as fh:
        rd = csv.reader(fh)
        head = [h.strip().strip('"') for h in next(rd)]
        return head, np.array([[float(v) for v in row] for row in rd if row])


@pytest.mark.skipif(not AUTZEN.exists(), reason="realdata/pdal-autzen-bmx not available")
def test_m3c2_reproduces_pdal_on_autzen() -> None:
    import laspy

    def xyz(name):
        las = laspy.read(AUTZEN / name)
        return np.column_stack([las.x, las.y, las.z]).astype(float)

    _, core = _table(AUTZEN / "autzen-bmx-largersample.txt")
    hp, pd = _table(AUTZEN / "autzen-bmx-m3c2.txt")
    r = m3c2(
        xyz("autzen-bmx-2010.las"),
        xyz("autzen-bmx-2023.las"),
        core[:, :3],
        normal_radius_m=1.390432,
        cylinder_radius_m=2.890432,
        half_length_m=5.5,
    )
    valid = (pd[:, hp.index("m3c2_count1")] > 0) & (pd[:, hp.index("m3c2_count2")] > 0)
    diff = np.abs(r.distance_m[valid] - pd[valid, hp.index("m3c2_distance")])
    assert np.median(diff) <= 0.001
    assert np.mean(diff <= 0.002) >= 0.9
    lod = np.abs(r.lod_m[valid] - pd[valid, hp.index("m3c2_uncertainty")])
    assert np.median(lod) <= 0.001


def test_bad_references_name_the_file(tmp_path) -> None:
    from mobilemap.io.las import write_las
    from mobilemap.pipeline.assess_files import assess_files

    wkt = "EPSG:2154"
    import pyproj

    wkt = pyproj.CRS.from_user_input("EPSG:2154").to_wkt()
    rng = np.random.default_rng(4)  # test seed
    pts = _street(5000, rng) + [1e6, 6.8e6, 0.0]
    cloud = tmp_path / "cloud.laz"
    write_las(cloud, Cloud(xyz_m=pts, crs_wkt=wkt))
    cases = {
        "nocrs.laz": (Cloud(xyz_m=pts), "no CRS"),
        "far.laz": (Cloud(xyz_m=pts + [1e4, 0, 0], crs_wkt=wkt), "overlap"),
        "empty.laz": (Cloud.empty(crs_wkt=wkt), "no point"),
    }
    for name, (c, word) in cases.items():
        write_las(tmp_path / name, c, crs_wkt=c.crs_wkt)
        with pytest.raises(MobilemapError, match=word) as ei:
            assess_files(cloud, [str(tmp_path / name)], methods=("c2c",))
        assert name in str(ei.value)
    junk = tmp_path / "ref.xyzq"
    junk.write_bytes(rng.bytes(4096))
    with pytest.raises(MobilemapError, match="ref.xyzq"):
        assess_files(cloud, [str(junk)], methods=("c2c",))
