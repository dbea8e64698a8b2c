"""Throughput of the Trimble GX reader on a >= 100 MB scan file with a few damaged columns.

Prints ``gx_read <MB/s> MB/s`` and ``gx_peak_mem <MB> MB`` (peak traced Python/numpy
allocations during the read, measured with tracemalloc in a second pass).
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from mobilemap.io.gx import read_gx, write_gx
from mobilemap.records import ScanShots

#: Shots per column in the generated scan (a vertical profile).
COLUMN_SHOTS = 1000


def _block(n_columns: int, rng: np.random.Generator) -> bytes:
    """The columns of one block (no file header), as ``write_gx`` lays them out."""
    n = n_columns * COLUMN_SHOTS
    xyz = rng.normal(0.0, 20.0, (n, 3))
    shots = ScanShots(
        shot_id=np.arange(n),
        column_id=np.repeat(np.arange(n_columns), COLUMN_SHOTS),
        xyz_s_m=xyz,
        h_angle_rad=rng.uniform(-np.pi, np.pi, n),
        v_angle_rad=rng.uniform(-0.7, 0.7, n),
        range_m=np.linalg.norm(xyz, axis=1),
        intensity=rng.integers(0, 256, n),
        flag=np.full(n, 4),
    )
    return write_gx(None, shots)[146:]


def make_file(path: Path, size_mb: float, seed: int = 0) -> int:
    """Write a file of about ``size_mb`` MB: a header, then a tiled block of columns in which
    one column has a bad byte count and one lost its end marker."""
    rng = np.random.default_rng(seed)
    n_columns = 100
    one = _block(n_columns, rng)
    col_len = len(one) // n_columns
    block = bytearray(one)
    # damage column 10: 5 extra record bytes; column 50: end marker overwritten
    c10 = 10 * col_len + col_len - 12
    block[c10:c10] = b"xxxxx"
    c50 = 50 * col_len + 5 + col_len - 12
    block[c50 : c50 + 12] = b"-" * 12
    reps = max(1, int(np.ceil(size_mb * 1e6 / len(block))))
    header = write_gx(None, ScanShots.empty())[:146]
    with path.open("wb") as fh:
        fh.write(header)
        for _ in range(reps):
            fh.write(block)
    return 146 + reps * len(block)


def run(size_mb: float = 120) -> list[tuple[str, float, str]]:
    """Generate a file of ``size_mb`` MB, read it; throughput is the best of 3 reads."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "scan.bin"
        nbytes = make_file(path, size_mb)
        dt = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            res = read_gx(path, on_error="skip")
            dt = min(dt, time.perf_counter() - t0)
            assert res.report.records > 0 and res.report.rejected > 0
            del res
        tracemalloc.start()
        read_gx(path, on_error="skip")
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return [("gx_read", nbytes / 1e6 / dt, "MB/s"), ("gx_peak_mem", peak / 1e6, "MB")]


if __name__ == "__main__":
    for name, value, unit in run():
        print(f"{name} {value:.1f} {unit}")
