"""Speed of the accuracy assessment: cloud to cloud and M3C2 (points per second, one core).

Two synthetic street clouds (two facades 20 m apart, 1 km long, and the ground), 10 M points
each; ``c2c_rate`` counts the index build and the queries. ``m3c2_rate`` is in core points per
second on 200 k-point clouds with the default settings (0.5 m normals, 0.25 m cylinder).
The ``*_rate`` lines are wall-clock; ``c2c_cpu_*`` are this process' CPU time
(``time.process_time``), the figure that holds on a machine shared with other jobs.
"""

from __future__ import annotations

import time

import numpy as np

from mobilemap.qa.c2c import cloud2cloud
from mobilemap.qa.m3c2 import m3c2
from mobilemap.qa.nn import build_voxel_index


def street(n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.uniform(0.0, 1000.0, n)
    v = rng.uniform(0.0, 12.0, n)
    side = rng.integers(0, 3, n)
    y = np.where(side == 0, 0.0, np.where(side == 1, 20.0, v * 20.0 / 12.0))
    z = np.where(side == 2, 0.0, v)
    return np.column_stack([u, y, z]) + rng.normal(0.0, 0.01, (n, 3))


def main() -> None:
    rng = np.random.default_rng(7)
    n = 10_000_000
    ref = street(n, rng)
    cloud = street(n, rng) + rng.normal(0.0, 0.05, (n, 3))
    cloud2cloud(cloud[:1000], ref[:100_000], max_distance_m=1.0)  # compile the kernel
    t0, c0 = time.perf_counter(), time.process_time()
    index = build_voxel_index(ref)
    c1 = time.process_time()
    r = cloud2cloud(cloud, index, max_distance_m=1.0)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    print(f"c2c_points {n} points")
    print(f"c2c_seconds {dt:.2f} s")
    print(f"c2c_rate {n / dt:.0f} points/s")
    print(f"c2c_cpu_seconds {dc:.2f} s")
    print(f"c2c_cpu_build_seconds {c1 - c0:.2f} s")
    print(f"c2c_cpu_rate {n / dc:.0f} points/s")
    print(f"c2c_paired {100 * r.paired.mean():.2f} %")
    del ref, cloud, index, r
    m = 200_000
    a, b = street(m, rng), street(m, rng)
    core = a[::20]
    t0 = time.perf_counter()
    m3c2(a, b, core, normal_radius_m=0.5, cylinder_radius_m=0.25, half_length_m=1.0)
    dt = time.perf_counter() - t0
    print(f"m3c2_rate {core.shape[0] / dt:.0f} points/s")


if __name__ == "__main__":
    main()
