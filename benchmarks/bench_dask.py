"""Benchmark: georeferencing with covariances on a local dask.distributed cluster against this
process (issue 13 item 5).

Usage: ``python benchmarks/bench_dask.py [PROJECT]``; default the 10-minute boulevard survey of
``bench_run.py`` (simulated once and cached, run once for its products). The shots, trajectory
and calibration products are cut into time chunks (:mod:`mobilemap.georef.chunks`,
``--chunk`` points, default 100 000) and every chunk is georeferenced (coordinates in the output
CRS and full covariance, no file written) in this process, then on a ``LocalCluster`` of 1 and of
2 worker processes (one thread each; the cluster is started and warmed up before the clock
starts). Each chunk travels with its shots and its trajectory segment, and the results come
back in order.

Prints ``<name> <value> <unit>``: ``dask_inprocess_rate``, ``dask_1worker_rate``,
``dask_2worker_rate`` (Mpts/s), ``dask_1worker_overhead`` and ``dask_2worker_overhead`` (% of
time above the in-process time), ``dask_cluster_start`` (s, start and warm-up of 2 workers)
and ``dask_chunks``. The in-process pass uses every core (numba ``prange``); a worker has one
thread, so on 2 cores the 2-worker cluster competes with itself for the same cores.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path


def _load(project: Path):
    from mobilemap.pipeline import products
    from mobilemap.pipeline.georef_step import scanner_errors
    from mobilemap.project import load_project

    out = project / "products"
    if not (out / products.CLOUD).exists():
        exe = Path(sys.executable).with_name("mobilemap")
        subprocess.run([str(exe), "run", str(project)], check=True, capture_output=True)
    cfg = load_project(project)
    return (
        products.read_shots(out / products.SHOTS),
        products.read_trajectory(out / products.trajectory_names("ekf-rts")[0]),
        products.read_calibration(out / products.CALIBRATION),
        cfg.crs.output,
        scanner_errors(cfg.stage_options("georeference")),
    )


def run(project: Path, chunk: int = 100_000) -> list[tuple[str, float, str]]:
    from mobilemap.georef.chunks import plan_chunks, run_chunk
    from mobilemap.pipeline.cluster import chunk_runner

    shots, traj, cal, crs, se = _load(project)
    plan = plan_chunks(shots, traj, cal, crs=crs, scanner_errors=se, chunk_points=chunk)
    n = plan.n_points
    list(map(run_chunk, list(plan.chunks())[:1]))  # compiled code loaded
    t0 = time.perf_counter()
    ref = list(map(run_chunk, plan.chunks()))
    t_in = time.perf_counter() - t0
    figs = [("dask_inprocess_rate", n / t_in / 1e6, "Mpts/s")]
    for workers in (1, 2):
        t0 = time.perf_counter()
        with chunk_runner(workers=workers) as run_map:
            list(run_map(run_chunk, list(plan.chunks())[: 2 * workers]))  # warm every worker
            t_start = time.perf_counter() - t0
            t0 = time.perf_counter()
            got = list(run_map(run_chunk, plan.chunks()))
            t = time.perf_counter() - t0
        same = all(
            (a.xyz == b.xyz).all() and (a.cov6 == b.cov6).all()
            for a, b in zip(ref, got, strict=True)
        )
        if not same or len(got) != len(ref):
            raise SystemExit(f"{workers} workers: results differ from the in-process pass")
        figs.append((f"dask_{workers}worker_rate", n / t / 1e6, "Mpts/s"))
        figs.append((f"dask_{workers}worker_overhead", 100.0 * (t - t_in) / t_in, "%"))
        if workers == 2:
            figs.append(("dask_cluster_start", t_start, "s"))
    figs.append(("dask_chunks", float(len(ref)), "chunks"))
    figs.append(("dask_points", float(n), "pts"))
    return figs


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("project", nargs="?", type=Path)
    ap.add_argument("--chunk", type=int, default=100_000)
    a = ap.parse_args()
    if a.project is None:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_run import _survey

        a.project = _survey()
    for name, value, unit in run(a.project, a.chunk):
        print(f"{name} {value:.3f} {unit}")
