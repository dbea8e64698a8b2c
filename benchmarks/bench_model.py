"""Segmentation speed of mobilemap.model's weighted adaptive RANSAC beside Open3D.

A street-like cloud of about 700,000 points (the size of a 10-minute survey's cloud) is drawn with
a fixed seed: a ground and a sidewalk, facades with windows and balconies along the track,
profile sampling (0.17 m between profiles), noise, a per-point covariance, and porous tree crowns.
Printed:

    ransac_rate <points/s> points/s     (segment_planes on the whole cloud, normals included)
    ransac_planes <count> planes
    open3d_rate <points/s> points/s     (Open3D segment_plane, sequential, as many planes)

or an ``open3d`` line saying why it did not run (install it with ``pip install -e .[bench]``).
Run: ``python benchmarks/bench_model.py [--points N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def street(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xyz (N, 3), cov6 (N, 6), column_id (N,)) of a synthetic street, about n points."""
    rng = np.random.default_rng(seed)
    prof = 0.17
    length = n / 2000.0 * prof  # 2000 points per profile
    cols = np.arange(0.0, length, prof)
    parts, cid = [], []
    for k, x in enumerate(cols):
        g = np.c_[np.full(500, x), rng.uniform(-6, 4, 500), np.zeros(500)]  # ground
        sw = np.c_[np.full(300, x), rng.uniform(4, 15, 300), np.full(300, 0.14)]  # sidewalk
        fz = rng.uniform(0.14, 14.0, 1000)
        fac = np.c_[np.full(1000, x), np.full(1000, 15.0), fz]  # facade, windows removed
        win = ((fz % 3.0) > 1.0) & ((fz % 3.0) < 2.6) & ((x % 3.0) > 0.9) & ((x % 3.0) < 2.1)
        bal = np.c_[np.full(100, x), np.full(100, 14.0), rng.uniform(3.8, 4.8, 100)]
        pts = np.vstack([g, sw, fac[~win], bal])
        parts.append(pts)
        cid.append(np.full(pts.shape[0], k))
    xyz = np.vstack(parts)
    col = np.concatenate(cid)
    # tree crowns every 12 m along the curb
    for cx in np.arange(5.0, length, 12.0):
        m = 1500
        d = rng.normal(size=(m, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        c = np.array([cx, 5.2, 6.0]) + d * rng.uniform(0, 2.5, (m, 1))
        xyz = np.vstack([xyz, c])
        col = np.concatenate([col, np.full(m, int(cx / prof))])
    xyz = xyz + rng.normal(0.0, 0.005, xyz.shape) + np.array([651_000.0, 6_861_000.0, 150.0])
    cov6 = np.zeros((xyz.shape[0], 6))
    cov6[:, :3] = rng.uniform(0.02, 0.1, (xyz.shape[0], 1)) ** 2
    return xyz, cov6, col


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=700_000)
    args = ap.parse_args()
    from mobilemap.model.normals import local_shape
    from mobilemap.model.ransac import segment_planes
    from mobilemap.model.resolution import local_resolution

    xyz, cov6, col = street(args.points)
    p = xyz - np.floor(xyz.mean(axis=0))
    # warm the numba kernels on a small cloud (compilation is not the rate)
    sm = slice(0, 20_000)
    segment_planes(p[sm], cov6[sm], local_shape(p[sm]), 0.17, column_id=col[sm])
    t0 = time.perf_counter()
    res = local_resolution(p, col).horizontal_m
    shape = local_shape(p)
    seg = segment_planes(p, cov6, shape, res, column_id=col)
    dt = time.perf_counter() - t0
    k = seg.normals.shape[0]
    print(f"ransac_rate {p.shape[0] / dt:.0f} points/s")
    print(f"ransac_planes {k} planes")
    print(f"ransac_seconds {dt:.2f} s")
    try:
        import open3d as o3d
    except ImportError as exc:
        print(f"open3d not run: cannot import open3d ({exc}); pip install open3d")
        return
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    t0 = time.perf_counter()
    rest = pc
    for _ in range(max(k, 1)):
        if len(rest.points) < 200:
            break
        _, inl = rest.segment_plane(distance_threshold=0.08, ransac_n=3, num_iterations=1000)
        rest = rest.select_by_index(inl, invert=True)
    dt_o = time.perf_counter() - t0
    print(
        f"open3d_rate {p.shape[0] / dt_o:.0f} points/s (Open3D {o3d.__version__} segment_plane,"
        f" {k} planes in sequence, 0.08 m, 1000 iterations each; no weights, no connectivity)"
    )


if __name__ == "__main__":
    main()
