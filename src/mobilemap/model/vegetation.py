"""Vegetation from the zero points (thesis 8.2.3, 12.1.2 "modélisation à l'aide des points zéros").

A shot with a return next to a shot without one in its profile (``zero_neighbour``, flagged by
the georeferencing) borders a break of the scan: foliage, where the beam passes as often as it is
intercepted, or an edge with nothing behind it (a roof line, a window). Region growing on the
points left outside every plane separates the two, as the thesis describes: neighbouring points
are gathered while some lie within ``grow_m`` (a few profile spacings); a region whose share of
zero-point neighbours is high *and* whose points are spread in depth (their local scatter: found
at varied distances, not along a line or a sheet) is foliage. Points within ``behind_m`` of a
building plane and over its extent are echoes seen through its windows, not trees. A plane whose
own points are mostly zero-point neighbours is a porous sheet (a canopy): foliage as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["VegetationSettings", "grow_regions", "vegetation_mask"]


@dataclass(frozen=True)
class VegetationSettings:
    """Settings of :func:`vegetation_mask` (lengths in m)."""

    grow_m: float = 0.5
    min_points: int = 30
    #: dense crowns in front of a facade: 3-4 % (tuned on simulated boulevard seed 51, 300 s; the
    #: check's seeds 41, 43, 45 test); the scatter tells them from solid edges
    min_zero_share: float = 0.02
    min_scatter: float = 0.04
    porous_plane_share: float = 0.15
    behind_m: float = 4.5


def grow_regions(xyz_m: np.ndarray, grow_m: float) -> np.ndarray:
    """(N,) region label of each point: connected components of the points on a voxel grid of
    edge ``grow_m`` (26-connected voxels), i.e. points reachable by steps of about ``grow_m``."""
    p = np.asarray(xyz_m, float)
    if p.shape[0] == 0:
        return np.zeros(0, np.int64)
    ijk = np.floor((p - p.min(axis=0)) / grow_m).astype(np.int64) + 1
    key = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    rows, cols = [], []
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            for c in (-1, 0, 1):
                if (a, b, c) <= (0, 0, 0):
                    continue  # each pair once
                k2 = uniq + (a << 42) + (b << 21) + c
                pos = np.clip(np.searchsorted(uniq, k2), 0, uniq.size - 1)
                hit = uniq[pos] == k2
                rows.append(np.flatnonzero(hit))
                cols.append(pos[hit])
    ri, ci = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(ri.size), (ri, ci)), shape=(uniq.size, uniq.size))
    _, lab = connected_components(g, directed=False)
    return lab[inv].astype(np.int64)


def vegetation_mask(
    xyz_m: np.ndarray,
    labels: np.ndarray,
    zero_neighbour: np.ndarray | None,
    scatter: np.ndarray,
    building_planes: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    settings: VegetationSettings | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Foliage points of a segmented cloud (module docstring).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
    labels : ndarray of shape (N,)
        Plane of each point (-1 for none).
    zero_neighbour : ndarray of shape (N,), optional
        1 for a point next to a zero shot; None: regions are judged by their scatter alone.
    scatter : ndarray of shape (N,)
        Local scatter ``l1 / l3`` (:class:`mobilemap.model.normals.LocalShape`).
    building_planes : list of (normal (3,), centre (3,), axes (2, 3), extent (2, 2))
        Vertical planes whose far side holds window echoes (extent: min/max along the axes).

    Returns
    -------
    vegetation : ndarray of shape (N,), bool
    porous_planes : ndarray of int64
        Labels of the planes judged porous sheets.
    """
    s = settings or VegetationSettings()
    p = np.asarray(xyz_m, float)
    n = p.shape[0]
    zn = np.zeros(n, bool) if zero_neighbour is None else np.asarray(zero_neighbour) > 0
    veg = np.zeros(n, bool)
    porous: list[int] = []
    if zero_neighbour is not None:
        for k in np.unique(labels[labels >= 0]):
            m = labels == k
            if zn[m].mean() >= s.porous_plane_share:
                porous.append(int(k))
                veg |= m
    cand = np.flatnonzero(labels < 0)
    keep = np.ones(cand.size, bool)
    for nrm, cen, axes, ext in building_planes:
        q = p[cand] - cen
        near = np.abs(q @ nrm) < s.behind_m
        uv = q[near] @ axes.T
        inside = np.all((uv >= ext[:, 0]) & (uv <= ext[:, 1]), axis=1)
        idx = np.flatnonzero(near)[inside]
        keep[idx] = False
    cand = cand[keep]
    if cand.size == 0:
        return veg, np.array(porous, np.int64)
    reg = grow_regions(p[cand], s.grow_m)
    nr = int(reg.max()) + 1
    cnt = np.bincount(reg, minlength=nr)
    zshare = np.bincount(reg, zn[cand].astype(float), minlength=nr) / cnt
    scat = np.bincount(reg, scatter[cand], minlength=nr) / cnt
    good = (cnt >= s.min_points) & (scat >= s.min_scatter)
    if zero_neighbour is not None:
        good &= zshare >= s.min_zero_share
    veg[cand[good[reg]]] = True
    return veg, np.array(porous, np.int64)
