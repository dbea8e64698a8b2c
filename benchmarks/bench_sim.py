"""Benchmark: simulate a 10-minute boulevard survey (target: under 20 s wall on 2 cores).

Prints one line per figure: ``<name> <value> <unit>``: ``simulate_600s_wall`` (the whole
:func:`simulate_project`, seconds of wall clock), ``simulate_600s_cpu`` (CPU seconds of the
process, every thread), the wall and CPU time of each part (the simulator's progress steps:
``sim_part_<step>_wall`` / ``_thread_cpu``; parts overlap, each thread's part timed apart),
the size of the project folder written and the peak resident memory. The machine's load
average is printed too (``load_1min``): on a shared machine the wall time depends on it, the
CPU time much less.

Usage: ``python benchmarks/bench_sim.py [DURATION_S] [SEED]`` (default 600 s, seed 21: the survey
``../shared/checks/10-throughput.sh`` times with ``mobilemap simulate``). Run it twice: the first
run of a new source compiles the numba kernels (cached on disk for the next process).
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run(duration_s: float = 600.0, seed: int = 21) -> list[tuple[str, float, str]]:
    """Simulate a boulevard survey of ``duration_s`` and measure time, parts and peak memory."""
    from mobilemap.sim.project import simulate_project

    parts: dict[str, list[float]] = {}
    # the simulator's parts run in several threads: one current part per thread, timed by the
    # wall clock and by that thread's CPU time (the compiled kernels' worker threads excluded)
    states: dict[int, dict[str, float | str]] = {}
    lock = threading.Lock()

    def progress(name: str, _frac: float) -> None:
        now, cpu = time.perf_counter(), time.thread_time()
        with lock:
            st = states.get(threading.get_ident())
            if st is None:  # a thread's first part starts
                states[threading.get_ident()] = {"name": name, "wall": now, "cpu": cpu}
                return
            if name == st["name"]:
                return
            acc = parts.setdefault(str(st["name"]), [0.0, 0.0])
            acc[0] += now - float(st["wall"])
            acc[1] += cpu - float(st["cpu"])
            st.update(name=name, wall=now, cpu=cpu)

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), _cpu_s()
        simulate_project(
            Path(tmp) / "sim", "boulevard", seed=seed, duration_s=duration_s, progress=progress
        )
        dt, dc = time.perf_counter() - t0, _cpu_s() - c0
        size = sum(p.stat().st_size for p in (Path(tmp) / "sim").rglob("*") if p.is_file())
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    tag = f"{round(duration_s)}s"
    out = [
        (f"simulate_{tag}_wall", dt, "s"),
        (f"simulate_{tag}_cpu", dc, "s"),
        ("load_1min", load, ""),
    ]
    for name, (w, c) in parts.items():
        key = name.replace(" ", "_")
        out.append((f"sim_part_{key}_wall", w, "s"))
        out.append((f"sim_part_{key}_thread_cpu", c, "s"))
    out += [
        (f"simulate_{tag}_size", size / 2**20, "MB"),
        (f"simulate_{tag}_peak_mem", peak_kb / 1024.0, "MB"),
    ]
    return out


if __name__ == "__main__":
    dur = float(sys.argv[1]) if len(sys.argv) > 1 else 600.0
    sd = int(sys.argv[2]) if len(sys.argv) > 2 else 21
    for name, value, unit in run(dur, sd):
        print(f"{name} {value:.2f} {unit}".rstrip())
