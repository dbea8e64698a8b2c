"""Throughput of the AHRS440 reader on a >= 100 MB file of packets with a few damaged ones.

Prints ``ahrs440_read <MB/s> MB/s`` and ``ahrs440_peak_mem <MB> MB`` (peak traced Python/numpy
allocations during the read, measured with tracemalloc in a second pass; the reader memory-maps
the file, so the file itself is in the page cache and not in this figure).
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from mobilemap.io.ahrs440 import read_ahrs440
from mobilemap.io.ahrs440_writer import write_ahrs440
from mobilemap.records import AhrsSolution, ImuSamples


def _block(n: int, rng: np.random.Generator, packet: str) -> bytes:
    """n packets of one type whose times span exactly one week.

    Tiling the block then gives a time of week that wraps once per tile, which the reader
    unwraps: the tiled file is a valid, time-ordered recording.
    """
    t = np.arange(n) * (604_800.0 / n)
    sol = AhrsSolution(
        t_gps_s=t,
        rpy_rad=rng.uniform(-3.0, 3.0, (n, 3)),
        vel_ned_mps=rng.normal(0.0, 3.0, (n, 3)),
        lat_rad=np.full(n, 0.85) + rng.normal(0, 1e-5, n),
        lon_rad=np.full(n, 0.12) + rng.normal(0, 1e-5, n),
        h_m=np.full(n, 300.0),
        status=np.zeros(n),
    )
    imu = ImuSamples(
        t_gps_s=t,
        gyro_radps=rng.normal(0.0, 0.3, (n, 3)),
        accel_mps2=rng.normal([0.0, 0.0, -9.8], 0.5, (n, 3)),
        mag_gauss=rng.uniform(-0.9, 0.9, (n, 3)),
        temp_c=np.full(n, 25.0),
    )
    return write_ahrs440(None, sol, imu, packet=packet, tow_s=t)  # type: ignore[arg-type]


def make_file(path: Path, size_mb: float, seed: int = 0, packet: str = "A1") -> int:
    """Write a file of about ``size_mb`` MB of one packet type (an AHRS440 outputs one type
    continuously): a tiled block with a bad-CRC packet and a run of garbage in every tile."""
    rng = np.random.default_rng(seed)
    n = 20_000
    block = bytearray(_block(n, rng, packet))
    # damage: a flipped payload byte (bad CRC), a run of garbage
    block[1000] ^= 0xFF
    block[50_000:50_010] = b"\x55\x55garbage!"
    reps = max(1, int(np.ceil(size_mb * 1e6 / len(block))))
    with path.open("wb") as fh:
        for _ in range(reps):
            fh.write(block)
    return reps * len(block)


def run(size_mb: float = 120, packet: str = "A1") -> list[tuple[str, float, str]]:
    """Generate a file of ``size_mb`` MB, read it; throughput is the best of 3 reads."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "ahrs.bin"
        nbytes = make_file(path, size_mb, packet=packet)
        read_ahrs440(path.read_bytes()[:100_000], on_error="skip")  # compile / warm up
        dt = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            res = read_ahrs440(path, on_error="skip")
            dt = min(dt, time.perf_counter() - t0)
            assert res.report.records > 0 and res.report.rejected > 0
            del res
        tracemalloc.start()
        read_ahrs440(path, on_error="skip")
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return [
        ("ahrs440_read", nbytes / 1e6 / dt, "MB/s"),
        ("ahrs440_peak_mem", peak / 1e6, "MB"),
    ]


if __name__ == "__main__":
    for name, value, unit in run():
        print(f"{name} {value:.1f} {unit}")
