"""Cloud against a 2D plan (thesis 9.2.1, 10.2): distance of points to building footprint edges.

Each point is paired, in plan view, with its nearest footprint edge (shapely's STRtree) within
``max_distance_m``; statistics per edge and overall. A point near a facade lies, in plan, on
the footprint edge under that facade, so the distance is the horizontal error of the cloud
across the facade plus the plan's own digitising error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.errors import EstimationError

__all__ = ["PlanResult", "footprint_edges", "height_above_ground", "points2edges"]


@dataclass(frozen=True)
class PlanResult:
    """Per-point distances to the nearest edge (``inf`` and -1 beyond ``max_distance_m``).

    Attributes
    ----------
    distance_m : ndarray of shape (N,), m
    edge : ndarray of shape (N,), int64
    normal : ndarray of shape (N, 3)
        Horizontal unit normal of the paired edge (NaN where none).
    signed_m : ndarray of shape (N,), m
        Distance with the sign of the side: positive outside the footprint.
    max_distance_m : float
    """

    distance_m: np.ndarray
    edge: np.ndarray
    normal: np.ndarray
    signed_m: np.ndarray
    max_distance_m: float


def footprint_edges(rings: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (E, 2) of every edge of closed rings (each (K, 2), m; closing vertex
    optional), the interior on the left (counter-clockwise exteriors)."""
    a, b = [], []
    for r in rings:
        r = np.asarray(r, float)[:, :2]
        if r.shape[0] >= 2 and np.allclose(r[0], r[-1]):
            r = r[:-1]
        if r.shape[0] < 2:
            continue
        # counter-clockwise, so that the outside is on the right of each edge
        area2 = np.sum(r[:, 0] * np.roll(r[:, 1], -1) - np.roll(r[:, 0], -1) * r[:, 1])
        if area2 < 0:
            r = r[::-1]
        a.append(r)
        b.append(np.roll(r, -1, axis=0))
    if not a:
        raise EstimationError("plan without a footprint edge")
    return np.vstack(a), np.vstack(b)


def points2edges(
    xy_m: np.ndarray, start_m: np.ndarray, end_m: np.ndarray, *, max_distance_m: float = 1.0
) -> PlanResult:
    """Horizontal distance of each point (N, 2 or 3) to its nearest edge (E, 2) within
    ``max_distance_m``."""
    import shapely

    p = np.asarray(xy_m, float)[:, :2]
    a = np.asarray(start_m, float)
    b = np.asarray(end_m, float)
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    tree = shapely.STRtree(lines)
    n = p.shape[0]
    dist = np.full(n, np.inf)
    edge = np.full(n, -1, np.int64)
    chunk = 500_000
    for s in range(0, n, chunk):
        pts = shapely.points(p[s : s + chunk])
        (qi, ei), dd = tree.query_nearest(
            pts, max_distance=max_distance_m, return_distance=True, all_matches=False
        )
        dist[s + qi] = dd
        edge[s + qi] = ei
    nrm = np.full((n, 3), np.nan)
    signed = np.full(n, np.nan)
    ok = edge >= 0
    ab = b[edge[ok]] - a[edge[ok]]
    # outward normal of a counter-clockwise ring: the edge direction turned clockwise
    out = np.column_stack([ab[:, 1], -ab[:, 0]]) / np.linalg.norm(ab, axis=1)[:, None]
    nrm[ok, :2] = out
    nrm[ok, 2] = 0.0
    side = np.sign(np.einsum("ni,ni->n", p[ok] - a[edge[ok]], out))
    signed[ok] = np.where(side == 0, 1.0, side) * dist[ok]
    return PlanResult(dist, edge, nrm, signed, float(max_distance_m))


def height_above_ground(
    xyz_m: np.ndarray, *, cell_m: float = 2.0, quantile: float = 0.05
) -> np.ndarray:
    """Height of each point above the ground under it, m (facade points against ground points).

    The ground of a ``cell_m`` grid cell in plan is the ``quantile`` of its points' heights,
    lowered to the lowest of its 3 x 3 neighbours (a cell on a wall also holds the ground at its
    foot or next to it).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m

    Returns
    -------
    ndarray of shape (N,), m
    """
    p = np.asarray(xyz_m, float)
    if p.shape[0] == 0:
        return np.zeros(0)
    ij = np.floor((p[:, :2] - p[:, :2].min(axis=0)) / cell_m).astype(np.int64) + 1
    ni = int(ij[:, 1].max()) + 2
    key = ij[:, 0] * ni + ij[:, 1]
    order = np.lexsort((p[:, 2], key))
    ks = key[order]
    first = np.flatnonzero(np.diff(ks, prepend=ks[0] - 1))
    count = np.diff(np.append(first, ks.size))
    uniq = ks[first]
    low = p[order[first + np.floor(quantile * (count - 1)).astype(np.int64)], 2]
    ground = low.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            nb = uniq + di * ni + dj
            pos = np.clip(np.searchsorted(uniq, nb), 0, uniq.size - 1)
            hit = uniq[pos] == nb
            ground[hit] = np.minimum(ground[hit], low[pos[hit]])
    cell_of = np.searchsorted(uniq, key)
    return p[:, 2] - ground[cell_of]
