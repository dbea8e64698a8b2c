"""Planes and lines of two clouds (mobilemap.qa.planes; thesis tables 10.1-10.3), the
[options.assess] table, and the facade selection of the plan's normalised distances."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import ConfigError
from mobilemap.project import AssessOptions, load_project
from mobilemap.qa.plan2d import height_above_ground
from mobilemap.qa.planes import (
    fit_plane,
    match_lines,
    match_planes,
    planes_block,
    segment_planes,
)

E0 = np.array([651_000.0, 6_861_000.0, 150.0])  # projected coordinates: large numbers


def _corner(n: int, rng: np.random.Generator) -> np.ndarray:
    """Ground z = 0 (x 0-10, y 0-30), a facade x = 10 (y 0-30, z 0-12), a gable y = 0."""
    k = rng.integers(0, 3, n)
    a, b = rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    p = np.empty((n, 3))
    p[k == 0] = np.c_[10 * a, 30 * b, 0 * a][k == 0]
    p[k == 1] = np.c_[10 + 0 * a, 30 * a, 12 * b][k == 1]
    p[k == 2] = np.c_[10 * a, 0 * a, 12 * b][k == 2]
    return p


def _yaw(p: np.ndarray, deg: float, about: np.ndarray) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return (p - about) @ r.T + about


def test_offsets_angles_and_lines_of_a_shifted_corner() -> None:
    rng = np.random.default_rng(11)  # test seed
    ref = E0 + _corner(120_000, rng) + rng.normal(0.0, 0.01, (120_000, 3))
    shift = np.array([0.06, -0.04, 0.03])
    yaw_deg = 0.2
    cl = E0 + _corner(90_000, rng)
    cl = _yaw(cl, yaw_deg, E0 + [5.0, 15.0, 0.0]) + shift + rng.normal(0.0, 0.03, cl.shape)
    pa = segment_planes(cl, distance_m=0.1)
    pr = segment_planes(ref, distance_m=0.05)
    assert len(pa) == 3 and len(pr) == 3
    m = match_planes(pa, pr, cl)
    assert len(m) == 3
    about = E0 + [5.0, 15.0, 0.0]
    for x in m:
        a, r = pa[x.assessed], pr[x.reference]
        # the true position of the assessed centroid lies on the true plane: the offset is the
        # injected motion of that point along the normal
        truth_c = _yaw(a.centre_m - shift, -yaw_deg, about)
        assert x.offset_m == pytest.approx(float((a.centre_m - truth_c) @ r.normal), abs=0.003)
        ground = abs(r.normal[2]) > 0.9
        assert x.angle_deg == pytest.approx(0.0 if ground else yaw_deg, abs=0.03)
        assert r.sd_m == pytest.approx(0.01, rel=0.1)
        assert a.sd_m == pytest.approx(0.03, rel=0.1)
    lines = match_lines(pa, pr, m, cl, ref)
    assert len(lines) == 3
    for ln in lines:
        # the line moves with the shift (the yaw's share at the line's middle added)
        truth_mid = _yaw(ln.assessed.point_m - shift, -yaw_deg, E0 + [5.0, 15.0, 0.0])
        move = ln.assessed.point_m - truth_mid
        u = ln.reference.direction
        want = move - (move @ u) * u
        assert np.allclose(ln.offset_m, want, atol=0.004), (ln.offset_m, want)
        # a horizontal line turns with the yaw, the vertical corner does not
        assert ln.angle_deg == pytest.approx(0.0 if abs(u[2]) > 0.9 else yaw_deg, abs=0.03)
    blk = planes_block(pa, pr, m, lines)
    assert blk["n_matched"] == 3 and blk["lines"]["n"] == 3


def test_weights_favour_the_precise_points() -> None:
    rng = np.random.default_rng(12)  # test seed
    errs_w, errs_u = [], []
    for _ in range(30):
        xy = rng.uniform(-5.0, 5.0, (400, 2))
        sd = np.where(np.arange(400) < 200, 0.005, 0.2)
        p = np.c_[xy, rng.normal(0.0, sd)]
        n_w, c_w, _, _ = fit_plane(p, 1.0 / sd**2)
        n_u, c_u, _, _ = fit_plane(p)
        errs_w.append(c_w[2])
        errs_u.append(c_u[2])
    # inverse-variance weights: the offset error is that of the 200 precise points
    assert np.std(errs_w) < 3 * 0.005 / math.sqrt(200)
    assert np.std(errs_u) > 3 * np.std(errs_w)


def test_coplanar_walls_apart_are_two_planes_and_only_overlapping_ones_match() -> None:
    rng = np.random.default_rng(13)  # test seed
    n = 40_000
    y = np.where(rng.random(n) < 0.5, rng.uniform(0.0, 10.0, n), rng.uniform(20.0, 30.0, n))
    wall = E0 + np.c_[np.zeros(n), y, rng.uniform(0.0, 8.0, n)]
    pa = segment_planes(wall + rng.normal(0.0, 0.02, wall.shape), distance_m=0.08)
    assert len(pa) == 2
    spans = sorted(float(p.centre_m[1] - E0[1]) for p in pa)
    assert spans == pytest.approx([5.0, 25.0], abs=0.2)
    # a reference of the first wall only: one match, with the right one
    first = wall[y < 15.0]
    pr = segment_planes(first + rng.normal(0.0, 0.01, first.shape), distance_m=0.05)
    m = match_planes(pa, pr, wall)
    assert len(m) == 1 and pa[m[0].assessed].centre_m[1] - E0[1] < 15.0


def test_facade_points_above_the_ground() -> None:
    rng = np.random.default_rng(14)  # test seed
    ground = np.c_[rng.uniform(0, 20, 5000), rng.uniform(0, 10, 5000), rng.normal(0, 0.02, 5000)]
    wall = np.c_[rng.uniform(0, 20, 5000), np.full(5000, 10.0), rng.uniform(0, 10, 5000)]
    p = E0 + np.vstack([ground, wall])
    h = height_above_ground(p)
    assert np.all(np.abs(h[:5000]) < 0.15)
    assert np.allclose(h[5000:], wall[:, 2], atol=0.15)


def test_assess_table_is_strict(tmp_path: Path) -> None:
    base = "version = 1\ngps_week = 1580\nleap_seconds = 15\n"
    (tmp_path / "project.toml").write_text(base + "[options.assess]\nplane_distance_m = 0.05\n")
    opts = AssessOptions.model_validate(load_project(tmp_path).stage_options("assess"))
    assert opts.plane_distance_m == 0.05 and opts.max_distance_m == 1.0
    (tmp_path / "project.toml").write_text(base + "[options.assess]\nplane_distanse_m = 0.05\n")
    with pytest.raises(ConfigError, match=r"plane_distanse_m: unknown key \(did you mean"):
        load_project(tmp_path)
    (tmp_path / "project.toml").write_text(base + '[options.assess]\nmax_distance_m = "1"\n')
    with pytest.raises(ConfigError, match="max_distance_m"):
        load_project(tmp_path)
    (tmp_path / "project.toml").write_text(base + "[options.assess]\nc2m_k = 2\n")
    with pytest.raises(ConfigError, match="c2m_k"):
        load_project(tmp_path)


@pytest.mark.slow
def test_boulevard_facades_against_tls_agree_with_the_truth(tmp_path: Path) -> None:
    """Simulated survey: each matched plane's offset from the TLS plane is the mean true error
    of its points along the normal, weighted as the fit weights them (the offset is taken at
    the weighted centroid; the TLS is 1 cm noise on the true surfaces)."""
    from mobilemap.pipeline.assess_common import read_cloud as _read_cloud
    from mobilemap.pipeline.evaluate_step import read_truth_shots
    from mobilemap.pipeline.run import run_project
    from mobilemap.qa.assess import _inverse_variance
    from mobilemap.qa.overlap import crop_to_overlap
    from mobilemap.sim.project import simulate_project

    simulate_project(tmp_path, "boulevard", seed=9, duration_s=100)  # test seed
    run_project(tmp_path, method="ekf-rts")
    cloud = _read_cloud(tmp_path / "products" / "cloud.laz")
    tls = _read_cloud(tmp_path / "reference" / "tls.laz")
    truth = read_truth_shots(tmp_path / "truth" / "shots.csv.gz")
    o = np.argsort(truth["shot_id"])
    tid, txyz = truth["shot_id"][o], truth["xyz_m"][o]
    ov = crop_to_overlap(cloud.xyz_m, tls.xyz_m, margin_m=1.0)
    ip = np.flatnonzero(ov.cloud)
    p, q = cloud.xyz_m[ip], tls.xyz_m[ov.reference]
    pos = np.searchsorted(tid, cloud.shot_id[ip].astype(np.int64))
    assert np.array_equal(tid[pos], cloud.shot_id[ip].astype(np.int64))
    true_p = txyz[pos]
    view = p.mean(axis=0)
    w = _inverse_variance(cloud.cov6_m2[ip])
    assert w is not None
    pa = segment_planes(p, w, viewpoint_m=view)
    pr = segment_planes(q, viewpoint_m=view)
    m = match_planes(pa, pr, p)
    facades = [x for x in m if abs(pr[x.reference].normal[2]) < 0.1]
    assert len(facades) >= 2 and len(m) >= 3
    for x in m:
        a, r = pa[x.assessed], pr[x.reference]
        err = (p[a.inliers] - true_p[a.inliers]) @ r.normal
        want = float(np.average(err, weights=w[a.inliers]))
        assert x.offset_m == pytest.approx(want, abs=0.005), (x, want)
    lines = match_lines(pa, pr, m, p, q)
    assert lines, "no line between matched planes"
    # the cloud with per-reference distances as extra bytes, named per reference
    import laspy
    from scipy.spatial import cKDTree

    from mobilemap.pipeline.assess_step import assess_project

    doc = assess_project(tmp_path, references=["tls", "als"], methods=("c2c",), write_cloud=True)
    las = laspy.read(doc["cloud_with_distances"])
    assert {"c2c_tls_m", "c2c_als_m"} <= set(las.point_format.extra_dimension_names)
    for name, ref in (("tls", tls), ("als", _read_cloud(tmp_path / "reference" / "als.laz"))):
        got = np.asarray(las[f"c2c_{name}_m"], float)
        want, _ = cKDTree(ref.xyz_m).query(cloud.xyz_m, distance_upper_bound=1.0)
        both = np.isfinite(got) & np.isfinite(want)
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        assert np.allclose(got[both], want[both], atol=1e-5)  # float32 storage
