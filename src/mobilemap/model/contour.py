"""Outlines of a plane's points (thesis 12.1.2.2): Delaunay, long edges removed, simplified.

The points of a plane, in its own 2D frame, are triangulated (scipy.spatial.Delaunay); triangles
with an edge longer than ``alpha_m`` are removed (an alpha shape, ``alpha`` a few times the
local horizontal resolution: the thesis keeps edges up to the resolution as the surface). The
edges of a single remaining triangle are the boundary: outer outline and holes (openings). Each
boundary ring is simplified by Douglas-Peucker to straight segments, each segment with the RMS
distance of the boundary points it replaces (its fit residual).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, QhullError

from mobilemap.errors import EstimationError

__all__ = ["Ring", "outline_rings", "simplify_ring"]


@dataclass(frozen=True)
class Ring:
    """One closed outline in the plane's 2D frame.

    Attributes
    ----------
    uv_m : ndarray of shape (V, 2), m
        Vertices (not repeated at the end), boundary points of the plane.
    residual_m : ndarray of shape (V,), m
        RMS distance of the boundary points between vertex i and i+1 to that segment.
    area_m2 : float
        Signed area (positive counter-clockwise).
    hole : bool
        Inside another ring of the plane (an opening).
    """

    uv_m: np.ndarray
    residual_m: np.ndarray
    area_m2: float
    hole: bool


def _area(uv: np.ndarray) -> float:
    x, y = uv[:, 0], uv[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _dp(pts: np.ndarray, tol: float) -> list[int]:
    """Douglas-Peucker on an open polyline: indices kept (iterative)."""
    keep = [0, len(pts) - 1]
    stack = [(0, len(pts) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        seg = pts[b] - pts[a]
        ln = float(np.hypot(*seg))
        q = pts[a + 1 : b] - pts[a]
        dist = (
            np.abs(q[:, 0] * seg[1] - q[:, 1] * seg[0]) / ln
            if ln > 0
            else np.hypot(q[:, 0], q[:, 1])
        )
        k = int(np.argmax(dist))
        if dist[k] > tol:
            m = a + 1 + k
            keep.append(m)
            stack += [(a, m), (m, b)]
    return sorted(set(keep))


def simplify_ring(ring_uv: np.ndarray, tol_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed ring (V, 2) -> simplified vertices and each segment's RMS residual, m.

    The ring is split at its two mutually farthest points (corners for any tolerance) and at its
    points farthest out along the four diagonals of the frame (the corners of a rectangle in the
    plane's own axes: Douglas-Peucker would cut a corner within the tolerance, moving the vertex
    along the edge), each piece simplified by Douglas-Peucker.
    """
    r = np.asarray(ring_uv, float)
    nv = r.shape[0]
    if nv < 4:
        return r.copy(), np.zeros(nv)
    i0 = int(np.argmax(np.hypot(*(r - r[0]).T)))
    i1 = int(np.argmax(np.hypot(*(r - r[i0]).T)))
    c = r.mean(axis=0)
    quad = ((-1, -1), (1, -1), (1, 1), (-1, 1))
    diag = [int(np.argmax((r - c) @ np.array([su, sv]))) for su, sv in quad]
    r = np.roll(r, -i0, axis=0)
    forced = sorted({0, (i1 - i0) % nv, *((d - i0) % nv for d in diag)})
    closed = np.vstack([r, r[:1]])
    idx_set: set[int] = set()
    for a, b in zip(forced, forced[1:] + [nv], strict=True):
        idx_set.update(a + k for k in _dp(closed[a : b + 1], tol_m))
    idx = sorted(idx_set)
    if idx[-1] == nv:
        idx = idx[:-1]
    verts = r[idx]
    res = np.zeros(len(idx))
    bounds = idx + [nv]
    for k in range(len(idx)):
        a, b = bounds[k], bounds[k + 1]
        q = closed[a : b + 1]
        seg = q[-1] - q[0]
        ln = float(np.hypot(*seg))
        if q.shape[0] <= 2 or ln == 0:
            continue
        d = (q[1:-1, 0] - q[0, 0]) * seg[1] - (q[1:-1, 1] - q[0, 1]) * seg[0]
        res[k] = float(np.sqrt(np.mean((d / ln) ** 2)))
    return verts, res


def _boundary_rings(tri: np.ndarray) -> list[list[int]]:
    """Closed rings of the edges used by one triangle only (directed as their triangle)."""
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    b = e[cnt[inv.ravel()] == 1]
    nxt: dict[int, list[int]] = {}
    for a, c in b:
        nxt.setdefault(int(a), []).append(int(c))
    rings: list[list[int]] = []
    while nxt:
        start = next(iter(nxt))
        ring = [start]
        cur = start
        while True:
            outs = nxt.get(cur)
            if not outs:
                break
            nx_ = outs.pop()
            if not outs:
                del nxt[cur]
            if nx_ == start:
                break
            ring.append(nx_)
            cur = nx_
            if len(ring) > b.shape[0]:
                break
        if len(ring) >= 3:
            rings.append(ring)
    return rings


def outline_rings(
    uv_m: np.ndarray,
    alpha_m: float,
    *,
    tolerance_m: float,
    min_area_m2: float = 0.05,
) -> list[Ring]:
    """Boundary rings of the points ``uv_m`` (module docstring).

    Parameters
    ----------
    uv_m : ndarray of shape (N, 2), m
        The plane's points in its 2D frame.
    alpha_m : float
        Longest triangle edge kept.
    tolerance_m : float
        Douglas-Peucker tolerance.
    min_area_m2 : float
        Smaller rings (single gaps between profiles) are dropped.

    Raises
    ------
    EstimationError
        Fewer than 3 points, or all on a line.
    """
    uv = np.asarray(uv_m, float)
    if uv.shape[0] < 3:
        raise EstimationError(f"an outline needs at least 3 points, got {uv.shape[0]}")
    uv_u = np.unique(uv, axis=0)
    try:
        dt = Delaunay(uv_u)
    except QhullError as exc:
        raise EstimationError(
            f"no outline: the {uv.shape[0]} points are collinear ({exc})"
        ) from None
    t = dt.simplices.copy()
    q = uv_u[t]
    a, b = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    cw = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0
    t[cw] = t[cw][:, [0, 2, 1]]  # every triangle counter-clockwise
    q = uv_u[t]
    edge = np.stack([q[:, 1] - q[:, 0], q[:, 2] - q[:, 1], q[:, 0] - q[:, 2]], axis=1)
    longest = np.hypot(edge[..., 0], edge[..., 1]).max(axis=1)
    t = t[longest <= alpha_m]
    if t.shape[0] == 0:
        return []
    rings = []
    for ring in _boundary_rings(t):
        r = uv_u[ring]
        a = _area(r)
        if abs(a) < min_area_m2:
            continue
        verts, res = simplify_ring(r, tolerance_m)
        rings.append((verts, res, a))
    if not rings:
        return []
    # outer rings run counter-clockwise (as their triangles), holes clockwise
    return [Ring(uv_m=v, residual_m=r_, area_m2=a, hole=a < 0) for v, r_, a in rings]
