"""The viewer's data: the octree's nodes, the decimation on load, the files the page reads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mobilemap.io.las import write_las
from mobilemap.records import Cloud
from mobilemap.report.octree import build_octree
from mobilemap.report.viewer_data import read_viewer_points, write_viewer_data


def _cloud(n: int, seed: int) -> Cloud:
    """A street-like cloud: a ground strip and a facade, with a covariance per point."""
    rng = np.random.default_rng(seed)  # test data only
    x = rng.uniform(0, 200, n)
    wall = rng.random(n) < 0.4
    y = np.where(wall, 8.0 + rng.normal(0, 0.01, n), rng.uniform(-8, 8, n))
    z = np.where(wall, rng.uniform(0, 15, n), rng.normal(0, 0.02, n)) + 40.0
    xyz = np.column_stack([x + 651000.0, y + 6861000.0, z])
    sig = rng.uniform(0.005, 0.05, (n, 3))
    rho = rng.uniform(-0.5, 0.5, (n, 3))
    cov6 = np.column_stack(
        [
            sig**2,
            rho[:, 0] * sig[:, 0] * sig[:, 1],
            rho[:, 1] * sig[:, 0] * sig[:, 2],
            rho[:, 2] * sig[:, 1] * sig[:, 2],
        ]
    )
    return Cloud(
        xyz_m=xyz,
        t_gps_s=1.0e9 + np.sort(rng.uniform(0, 600, n)),
        shot_id=np.arange(n, dtype=np.uint32) * 3,
        column_id=np.arange(n, dtype=np.uint32) // 600,
        intensity=rng.integers(0, 60000, n).astype(np.uint16),
        cov6_m2=cov6,
        sigma_3d_m=np.sqrt(sig[:, 0] ** 2 + sig[:, 1] ** 2 + sig[:, 2] ** 2),
        zero_neighbour=(rng.random(n) < 0.05).astype(np.uint8),
        classification=np.where(wall, 6, 2).astype(np.uint8),
        crs_wkt="",
    )


def test_octree_partitions_the_points_within_capacity() -> None:
    rng = np.random.default_rng(3)  # test data only
    p = np.column_stack(
        [rng.uniform(0, 500, 120_000), rng.normal(0, 3, 120_000), rng.uniform(0, 10, 120_000)]
    )
    nodes, lo, size = build_octree(p, capacity=5000, max_depth=10, seed=1)
    idx = np.concatenate([n.index for n in nodes])
    assert idx.size == len(p) and np.unique(idx).size == len(p)  # each point in one node
    assert all(n.index.size <= 5000 for n in nodes if n.depth < 10)
    for n in nodes:
        q = p[n.index]
        assert np.all(q >= np.array(n.lo_m) - 1e-9) and np.all(q <= np.array(n.hi_m) + 1e-9)
        if n.depth:  # the parent of every node exists
            parent = (n.depth - 1, tuple(c >> 1 for c in n.cell))
            assert parent in {(m.depth, m.cell) for m in nodes}
    # the root is a uniform sample: its points spread over x like the cloud does
    root = next(n for n in nodes if n.depth == 0)
    counts = np.histogram(p[root.index, 0], bins=5, range=(0, 500))[0]
    assert counts.min() > 0.8 * root.index.size / 5
    again, _, _ = build_octree(p, capacity=5000, max_depth=10, seed=1)
    assert [n.name for n in again] == [n.name for n in nodes]
    assert all(np.array_equal(a.index, b.index) for a, b in zip(again, nodes, strict=True))


def test_decimation_on_load_keeps_a_random_share(tmp_path) -> None:
    cloud = _cloud(60_000, seed=5)
    laz = tmp_path / "c.laz"
    write_las(laz, cloud)
    pts = read_viewer_points(laz, max_points=15_000, seed=0)
    assert pts.n_file == 60_000
    # binomial draw: 15000 +/- 4 sigma
    assert abs(len(pts) - 15_000) < 4 * np.sqrt(60_000 * 0.25 * 0.75)
    sid = pts.cols["shot_id"].astype(np.int64)
    assert np.all(np.isin(sid, cloud.shot_id.astype(np.int64)))
    i = sid // 3  # the row of each kept point in the written cloud
    assert np.allclose(pts.cols["x"], cloud.xyz_m[i, 0], atol=1e-4)
    assert np.allclose(pts.cols["sigma_x"], np.sqrt(cloud.cov6_m2[i, 0]), rtol=1e-6)
    whole = read_viewer_points(laz, max_points=10**6)
    assert len(whole) == 60_000


def test_written_nodes_hold_what_the_laz_holds(tmp_path) -> None:
    cloud = _cloud(30_000, seed=6)
    laz = tmp_path / "c.laz"
    write_las(laz, cloud)
    pts = read_viewer_points(laz)
    truth = {"shot_id": cloud.shot_id.astype(np.int64), "xyz_m": cloud.xyz_m + [0.01, 0.0, 0.0]}
    doc = write_viewer_data(pts, tmp_path / "data", truth_shots=truth, capacity=4000)
    meta = json.loads((tmp_path / "data" / "cloud.json").read_text())
    assert meta["n_points"] == meta["n_file"] == 30_000 == doc["n_points"]
    names = [a["name"] for a in meta["attributes"]]
    assert names[:3] == ["sigma_3d", "intensity", "elevation"] and "true_error" in names
    off = np.array(meta["offset"])
    seen = 0
    for nd in meta["nodes"]:
        n = nd["n"]
        raw = np.frombuffer((tmp_path / "data" / "nodes" / f"{nd['name']}.bin").read_bytes(), "<f4")
        assert raw.size == n * (3 + len(names))
        pos = raw[: 3 * n].reshape(n, 3) + off
        pick = (tmp_path / "data" / "nodes" / f"{nd['name']}.pick.bin").read_bytes()
        p64 = np.frombuffer(pick[: 40 * n], "<f8").reshape(n, 5)
        p32 = np.frombuffer(pick[40 * n :], "<f4").reshape(n, 7)
        i = (p64[:, 4].astype(np.int64)) // 3
        assert np.allclose(p64[:, :3], cloud.xyz_m[i], atol=1e-4)
        assert np.allclose(pos, cloud.xyz_m[i], atol=2e-3)  # float32 about the offset
        assert np.allclose(p32[:, 0] ** 2, cloud.cov6_m2[i, 0], rtol=1e-5)
        assert np.allclose(p32[:, 3], cloud.cov6_m2[i, 3], rtol=1e-5, atol=1e-12)
        err = raw[(3 + names.index("true_error")) * n : (4 + names.index("true_error")) * n]
        assert np.allclose(err, 0.01, atol=2e-4)
        seen += n
    assert seen == 30_000
    cls = next(a for a in meta["attributes"] if a["name"] == "classification")
    assert cls["categories"] == [2, 6]


@pytest.mark.parametrize("bad", [np.zeros((3, 2)), np.zeros(5)])
def test_octree_refuses_bad_shapes(bad) -> None:
    with pytest.raises(ValueError, match="expected"):
        build_octree(bad)


def test_real_airborne_strip_without_covariance(tmp_path) -> None:
    """leeward's points.las (real, LAS 1.2 format 3, no extra bytes): the colourings it allows."""
    las = Path(__file__).parents[1] / "../shared/realdata/leeward/points.las"
    if not las.exists():
        pytest.skip("no ../shared/realdata/leeward/points.las")
    pts = read_viewer_points(las)
    assert pts.n_file == len(pts) == 1325
    doc = write_viewer_data(pts, tmp_path / "data")
    names = [a["name"] for a in doc["attributes"]]
    assert names == ["intensity", "elevation", "classification"]
    assert sum(n["n"] for n in doc["nodes"]) == 1325
    assert doc["gps_time_offset_s"] == 0.0  # LAS 1.2 GPS week time
    z = np.frombuffer((tmp_path / "data/nodes/0-0-0-0.bin").read_bytes(), "<f4")
    assert z.size == 1325 * 6
