"""The chunked, backgrounded and distributed run equals the serial path (issue 13 items 3-5).

One small simulated survey (boulevard, seed 5, 40 s: a fixture, nothing is tuned on it) is run
once through ``run_project``. Against it:

- the time chunks of :mod:`mobilemap.georef.chunks`, each with only its trajectory segment,
  give the same coordinates and covariances to the last bit as one call of
  ``georeference_cloud`` on the whole survey, whatever the chunk size;
- the LAZ file written chunk by chunk holds the same points whatever the chunk size, and the
  run's ``cloud.laz`` is one of them;
- the trajectory built in a child process (``pipeline.background``) is the serial one;
- on a local dask.distributed cluster of 2 worker processes the file is byte for byte the
  in-process one (slow).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import laspy
import numpy as np
import pytest

from mobilemap.errors import ConfigError
from mobilemap.georef import georeference_cloud
from mobilemap.georef.chunks import plan_chunks, run_chunk
from mobilemap.pipeline import products
from mobilemap.pipeline.cluster import chunk_runner
from mobilemap.pipeline.georef_step import scanner_errors, write_georeferenced
from mobilemap.pipeline.run import run_project
from mobilemap.project import load_project
from mobilemap.records import Trajectory
from mobilemap.sim.project import simulate_project


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("chunks")
    simulate_project(out, "boulevard", seed=5, duration_s=40, camera=False, reference=False)
    run_project(out)
    return out


def _inputs(root: Path):
    out = root / "products"
    shots = products.read_shots(out / products.SHOTS)
    traj = products.read_trajectory(out / products.trajectory_names("ekf-rts")[0])
    cal = products.read_calibration(out / products.CALIBRATION)
    return shots, traj, cal, load_project(root).crs.output


def _errors(root: Path):
    return scanner_errors(load_project(root).stage_options("georeference"))


@pytest.mark.parametrize("chunk_points", [1, 4096, 9973, 10**7])
def test_chunks_equal_one_call(project: Path, chunk_points: int) -> None:
    shots, traj, cal, crs = _inputs(project)
    whole, rep = georeference_cloud(shots, traj, cal, crs=crs)
    plan = plan_chunks(shots, traj, cal, crs=crs, chunk_points=chunk_points)
    assert plan.n_points == len(whole) > 10_000
    if chunk_points == 1:  # every 97th point alone: the segment of one time
        chunks = [c for k, c in enumerate(plan.chunks()) if k % 97 == 0]
        assert max(c.table.t.size for c in chunks) <= 3  # its interval and the next one
        parts = [run_chunk(c) for c in chunks]
        rows = np.array([p.a for p in parts])
        xyz = np.concatenate([p.xyz for p in parts])
        cov = np.concatenate([p.cov6 for p in parts])
    else:
        parts = [run_chunk(c) for c in plan.chunks()]
        assert len(parts) == -(-plan.n_points // chunk_points)
        rows = np.arange(plan.n_points)
        xyz = np.concatenate([p.xyz for p in parts])
        cov = np.concatenate([p.cov6 for p in parts])
        clouds = [plan.cloud(p) for p in parts]
        assert np.array_equal(np.concatenate([c.shot_id for c in clouds]), whole.shot_id)
        assert np.array_equal(
            np.concatenate([c.zero_neighbour for c in clouds]), whole.zero_neighbour
        )
        assert np.array_equal(
            np.concatenate([c.sigma_3d_m for c in clouds]), whole.sigma_3d_m, equal_nan=True
        )
    assert np.array_equal(xyz, whole.xyz_m[rows])
    assert np.array_equal(cov, whole.cov6_m2[rows], equal_nan=True)
    parts_rep = plan.report_parts()
    assert parts_rep["n_points"] == rep.n_points
    assert parts_rep["n_columns"] == rep.n_columns
    assert np.array_equal(parts_rep["skipped_shot_id"], rep.skipped_shot_id)  # type: ignore[arg-type]


def test_exact_path_of_a_chunk(project: Path) -> None:
    """A chunk without frame polynomials takes the per-point path (orthometric heights, a frame
    the polynomials do not fit): the same points within the polynomials' stated error."""
    shots, traj, cal, crs = _inputs(project)
    plan = plan_chunks(shots, traj, cal, crs=crs, chunk_points=20_000)
    assert plan.ftab is not None
    c = next(iter(plan.chunks()))
    fast, exact = run_chunk(c), run_chunk(dataclasses.replace(c, ftab=None))
    assert np.abs(fast.xyz - exact.xyz).max() < 1e-6
    scale = np.abs(exact.cov6[:, :3]).max(axis=1, keepdims=True)
    assert np.nanmax(np.abs(fast.cov6 - exact.cov6) / scale) < 1e-9


def _points(path: Path) -> np.ndarray:
    return np.asarray(laspy.read(path).points.array)


def test_chunk_size_does_not_change_the_file(project: Path, tmp_path: Path) -> None:
    shots, traj, cal, crs = _inputs(project)
    a, b = tmp_path / "a.laz", tmp_path / "b.laz"
    se = _errors(project)  # the run's scanner error model
    ra = write_georeferenced(shots, traj, cal, a, crs=crs, scanner_errors=se, chunk_points=5000)
    rb = write_georeferenced(shots, traj, cal, b, crs=crs, scanner_errors=se)
    assert ra.n_points == rb.n_points > 10_000
    pa, pb, run = _points(a), _points(b), _points(project / "products" / "cloud.laz")
    assert np.array_equal(pa, pb) and np.array_equal(pb, run)
    # against the exact coordinates: the quantisation (0.1 mm) is the only difference
    whole, _ = georeference_cloud(shots, traj, cal, crs=crs, scanner_errors=se)
    las = laspy.read(a)
    got = np.c_[np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]
    assert np.abs(got - whole.xyz_m).max() <= 0.5e-4 + 1e-9


def test_background_trajectory_is_the_serial_one(project: Path, tmp_path: Path, monkeypatch):
    # both runs after the fixture's: numba's kernels come from its cache in both (a kernel
    # compiled afresh can differ from its cached build in the last bits of the covariances)
    name = products.trajectory_names("ekf-rts")[0]
    runs = {}
    for serial in ("0", "1"):
        copy = tmp_path / f"serial{serial}"
        shutil.copytree(project, copy)
        monkeypatch.setenv("MOBILEMAP_SERIAL", serial)
        res = run_project(copy, force=True)
        assert [s.stage for s in res.stages if not s.cached] == [
            "calibration", "sync", "trajectory", "georeference"
        ]  # fmt: skip
        runs[serial] = copy / "products"
    ta, tb = Trajectory.load(runs["0"] / name), Trajectory.load(runs["1"] / name)
    pa, pb = _points(runs["0"] / "cloud.laz"), _points(runs["1"] / "cloud.laz")
    if ta == tb:
        assert np.array_equal(pa, pb)
        return
    # On a fresh checkout one of the two may run a kernel compiled afresh while the other
    # loads another worker's cached build (pytest-xdist): the same computation, apart in the
    # last bits (measured: states 5e-13, attitude covariance 1.6e-10 relative), which the
    # filter carries on but does not grow; beyond 1e-7 it is a real change.
    for f in dataclasses.fields(ta):
        a, b = getattr(ta, f.name), getattr(tb, f.name)
        if isinstance(a, np.ndarray) and a.dtype.kind == "f":
            assert np.allclose(a, b, rtol=1e-7, atol=1e-15, equal_nan=True), f.name
        else:
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, f.name
    assert pa.dtype == pb.dtype and pa.shape == pb.shape
    for f in pa.dtype.names or ():
        x, y = pa[f], pb[f]
        if x.dtype.kind == "f":
            assert np.allclose(x, y, rtol=1e-6, atol=0.0, equal_nan=True), f
        else:  # coordinates in 0.1 mm units: one unit at most from a last-bit change
            assert np.abs(x.astype(np.int64) - y.astype(np.int64)).max(initial=0) <= 1, f


def test_shots_read_by_blocks_give_the_same_plan(project: Path) -> None:
    """products/shots.npz walked by blocks of rows (the run's path) plans the chunks of the
    shots in memory: the same points, zero neighbours across block edges, report."""
    shots, traj, cal, crs = _inputs(project)
    mem = plan_chunks(shots, traj, cal, crs=crs, chunk_points=9_000)
    f = products.open_shots(project / "products" / products.SHOTS)
    try:
        assert len(f) == len(shots) and f.block(100, 200) == shots.select(slice(100, 200))
        # block edges between a shot and a zero shot of its column, each way round
        z, col = shots.is_zero, shots.column_id
        edge = (col[1:] == col[:-1]) & (z[1:] != z[:-1]) & (np.arange(1, len(z)) > 1000)
        k = int(np.flatnonzero(edge & z[1:])[0]) + 1
        j = int(np.flatnonzero(edge & z[:-1])[0]) + 1
        by = plan_chunks(f, traj, cal, crs=crs, chunk_points=9_000, block_rows=k)
        by_j = plan_chunks(f, traj, cal, crs=crs, chunk_points=9_000, block_rows=j)
        assert by_j.report_parts()["n_zero_neighbour"] == mem.report_parts()["n_zero_neighbour"]
        pm, pb = list(mem.chunks()), list(by.chunks())
        zj = np.concatenate([by_j.cloud(run_chunk(c)).zero_neighbour for c in by_j.chunks()])
        assert [(c.a, c.b) for c in pm] == [(c.a, c.b) for c in pb] and len(pm) > 2
        for cm, cb in zip(pm, pb, strict=True):
            assert np.array_equal(cm.t_gps_s, cb.t_gps_s) and np.array_equal(cm.xyz_s_m, cb.xyz_s_m)
            assert np.array_equal(cm.sd_t_s, cb.sd_t_s)
            zm, zb = mem.cloud(run_chunk(cm)), by.cloud(run_chunk(cb))
            assert zm == zb
        zm = np.concatenate([mem.cloud(run_chunk(c)).zero_neighbour for c in mem.chunks()])
        assert np.array_equal(zj, zm)
        rm, rb = mem.report_parts(), by.report_parts()
        assert np.array_equal(rm.pop("skipped_shot_id"), rb.pop("skipped_shot_id"))  # type: ignore[arg-type]
        assert rm == rb
        assert np.array_equal(mem.extent(), by.extent())
    finally:
        f.close()


def test_sync_by_parts_equals_the_whole(project: Path) -> None:
    """The run's sync (files decoded, timed and written by parts) writes the shots that
    run_sync keeping them in memory computes, with the same timing and column check."""
    from mobilemap.pipeline.sync_step import run_sync

    whole = run_sync(project, write=False)
    parts = products.read_shots(project / "products" / products.SHOTS)
    assert parts == whole.shots and len(parts) > 50_000
    doc = json.loads((project / "products" / products.SYNC).read_text())  # written by the run
    assert doc == json.loads(json.dumps(whole.timing_doc()))


def test_runner_arguments(project: Path) -> None:
    with pytest.raises(ConfigError, match="at least 1"):
        run_project(project, workers=0)  # refused although every stage is cached
    with pytest.raises(ConfigError, match="not both"), chunk_runner(2, "tcp://127.0.0.1:1"):
        pass
    with pytest.raises(ConfigError, match="at least 1"), chunk_runner(0):
        pass
    with chunk_runner() as run_map:
        assert list(run_map(lambda x: x * 2, range(5))) == [0, 2, 4, 6, 8]


@pytest.mark.slow
def test_local_cluster_equals_in_process(project: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    shots, traj, cal, crs = _inputs(project)
    a, b = tmp_path / "here.laz", tmp_path / "cluster.laz"
    write_georeferenced(shots, traj, cal, a, crs=crs, chunk_points=8000)
    rep = write_georeferenced(shots, traj, cal, b, crs=crs, chunk_points=8000, workers=2)
    assert rep.n_points > 5 * 8000  # several chunks, in flight on both workers
    assert a.read_bytes() == b.read_bytes()
    # the whole run on the cluster: the same cloud.laz as the in-process run
    copy = tmp_path / "p"
    shutil.copytree(project, copy)
    run_project(copy, force=True, workers=2)
    assert (copy / "products" / "cloud.laz").read_bytes() == (
        project / "products" / "cloud.laz"
    ).read_bytes()
