"""A level-of-detail octree of a point cloud: each node a random sample of its cell.

The points are ranked by a seeded random permutation. At depth ``d`` the bounding cube is cut
in ``2^d`` cells per axis; every cell keeps, among the points no shallower node took, the
``capacity`` of lowest rank, and the rest go down one level (the deepest level keeps all that
remain). A node is therefore a uniform sample of what its cell holds beyond its ancestors, and
drawing the nodes down to some depth shows the cloud at a density that grows with the depth,
the way Potree's and COPC's hierarchies are read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OctreeNode", "build_octree"]


@dataclass(frozen=True)
class OctreeNode:
    """One node: its depth, integer cell (ix, iy, iz) at that depth and its points.

    ``index`` are row indices into the points given to :func:`build_octree`; ``lo_m`` and
    ``hi_m`` the node's cell corners (same frame as the points).
    """

    depth: int
    cell: tuple[int, int, int]
    index: np.ndarray
    lo_m: tuple[float, float, float]
    hi_m: tuple[float, float, float]

    @property
    def name(self) -> str:
        return f"{self.depth}-{self.cell[0]}-{self.cell[1]}-{self.cell[2]}"


def build_octree(
    xyz_m: np.ndarray, *, capacity: int = 50_000, max_depth: int = 12, seed: int = 0
) -> tuple[list[OctreeNode], np.ndarray, float]:
    """Split points into octree nodes of at most ``capacity`` points (but the deepest).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
    capacity : int
        Points kept per node above the deepest level.
    max_depth : int
        Deepest level; its nodes keep every point left.
    seed : int
        Seed of the random ranking (the same seed gives the same nodes).

    Returns
    -------
    nodes : list of OctreeNode, by depth then cell
    lo_m : ndarray of shape (3,), the cube's lower corner, m
    size_m : float, the cube's side, m
    """
    p = np.asarray(xyz_m, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"xyz_m of shape {p.shape}, expected (N, 3)")
    if capacity < 1:
        raise ValueError(f"capacity {capacity}, expected >= 1")
    lo = p.min(axis=0) if len(p) else np.zeros(3)
    hi = p.max(axis=0) if len(p) else np.ones(3)
    size = float(max(np.max(hi - lo), 1e-3)) * (1.0 + 1e-9)
    rank = np.random.default_rng(seed).permutation(len(p))
    order = np.argsort(rank, kind="stable")  # points by rank: a group's first are its sample
    left = order
    nodes: list[OctreeNode] = []
    for depth in range(max_depth + 1):
        if left.size == 0:
            break
        n_cells = 1 << depth
        cell = np.floor((p[left] - lo) / (size / n_cells)).astype(np.int64)
        np.clip(cell, 0, n_cells - 1, out=cell)
        key = (cell[:, 0] * n_cells + cell[:, 1]) * n_cells + cell[:, 2]
        srt = np.argsort(key, kind="stable")  # stable: rank order kept inside a cell
        key_s = key[srt]
        starts = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
        pos = np.arange(key_s.size) - np.repeat(starts, np.diff(np.r_[starts, key_s.size]))
        take = np.ones(key_s.size, bool) if depth == max_depth else pos < capacity
        bounds = np.r_[starts, key_s.size]
        step = size / n_cells
        for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
            sel = srt[a:b][take[a:b]]
            c = cell[sel[0]]
            cx, cy, cz = (int(v) for v in c)
            c_lo = lo + step * np.array([cx, cy, cz], float)
            nodes.append(
                OctreeNode(
                    depth,
                    (cx, cy, cz),
                    left[sel],
                    tuple(float(v) for v in c_lo),  # type: ignore[arg-type]
                    tuple(float(v) for v in c_lo + step),  # type: ignore[arg-type]
                )
            )
        left = left[srt[~take]]
        left = left[np.argsort(rank[left], kind="stable")]
    return nodes, lo, size
