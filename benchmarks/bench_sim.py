"""Benchmark: simulate a 10-minute boulevard survey (target: under 60 s on one core, under 500 MB).

Prints one line per figure: ``<name> <value> <unit>``: the wall-clock time, the size of the
project folder written (photos and reference data included) and the peak resident memory.
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
from pathlib import Path


def run(duration_s: float = 600.0) -> list[tuple[str, float, str]]:
    """Simulate a boulevard survey of ``duration_s`` and measure time and peak memory."""
    from mobilemap.sim.project import simulate_project

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        simulate_project(Path(tmp) / "sim", "boulevard", seed=0, duration_s=duration_s)
        dt = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (Path(tmp) / "sim").rglob("*") if p.is_file())
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    minutes = round(duration_s / 60.0)
    return [
        (f"sim_boulevard_{minutes}min_time", dt, "s"),
        (f"sim_boulevard_{minutes}min_size", size / 2**20, "MB"),
        (f"sim_boulevard_{minutes}min_peak_mem", peak_kb / 1024.0, "MB"),
    ]


if __name__ == "__main__":
    dur = float(sys.argv[1]) if len(sys.argv) > 1 else 600.0
    for name, value, unit in run(dur):
        print(f"{name} {value:.2f} {unit}")
