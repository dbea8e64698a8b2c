"""Exact nearest neighbour within a maximum distance on a voxel grid (numba).

A k-d tree (scipy cKDTree) answers the same question, but for tens of millions of points its
build and its queries jump around memory. Here the reference is put in voxel order once by two
counting sorts (by height cell, then by plan column: linear time), every plan column of the
reference's box points directly at its run of occupied voxels, and each query, taken in column
order so that neighbouring queries touch the same memory, scans the shells of voxels around its
own, nearest first, stopping as soon as the best distance found is shorter than the distance to
the next shell (so the answer is exact). The voxel edge is chosen from the reference's density
(a few points per occupied voxel), and widened if the plan grid would be too large.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mobilemap.errors import EstimationError

__all__ = ["VoxelIndex", "build_voxel_index"]

#: most plan columns of the grid (int64 starts: 8 bytes each)
_MAX_COLUMNS = 40_000_000


@dataclass(frozen=True)
class VoxelIndex:
    """Reference points in voxel order, for :meth:`nearest`.

    Attributes
    ----------
    xyz_m : ndarray of shape (M, 3), m
        The reference points in voxel order, relative to ``origin_m``.
    order : ndarray of shape (M,), int64
        Index of each sorted point in the reference as given.
    col_start : ndarray of shape (ni * nj + 1,), int64
        First voxel of each plan column ``i * nj + j`` (and the end).
    vox_k : ndarray of shape (V,), int64
        Height cell of each occupied voxel, ascending within a column.
    vox_start : ndarray of shape (V + 1,), int64
        First point of each voxel in ``xyz_m`` (and the end).
    origin_m : ndarray of shape (3,), m
    cell_m : float
        Voxel edge.
    ni, nj : int
        Plan grid size.
    """

    xyz_m: np.ndarray
    order: np.ndarray
    col_start: np.ndarray
    vox_k: np.ndarray
    vox_start: np.ndarray
    origin_m: np.ndarray
    cell_m: float
    ni: int
    nj: int

    def __len__(self) -> int:
        return int(self.order.size)

    @property
    def n_voxels(self) -> int:
        """Occupied voxels."""
        return int(self.vox_k.size)

    def nearest(
        self, xyz_m: np.ndarray, max_distance_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nearest reference point of each query point within ``max_distance_m``.

        Parameters
        ----------
        xyz_m : ndarray of shape (N, 3), m
        max_distance_m : float

        Returns
        -------
        distance_m : ndarray of shape (N,), m
            ``inf`` where no reference point lies within ``max_distance_m``.
        index : ndarray of shape (N,), int64
            Index into the reference as given to :func:`build_voxel_index`; -1 where none.
        h_m, v_m : ndarray of shape (N,), m
            Horizontal norm and absolute vertical component of the query minus its partner
            (NaN where none).
        """
        q = np.ascontiguousarray(np.asarray(xyz_m, np.float64) - self.origin_m)
        qo = _query_order(q, self.cell_m, self.ni, self.nj)
        out = _nearest(
            q,
            qo,
            self.xyz_m,
            self.order,
            self.col_start,
            self.vox_k,
            self.vox_start,
            self.cell_m,
            self.ni,
            self.nj,
            float(max_distance_m),
        )
        return out[:, 0].copy(), out[:, 1].astype(np.int64), out[:, 2].copy(), out[:, 3].copy()


def build_voxel_index(
    ref_xyz_m: np.ndarray, *, cell_m: float | None = None, points_per_cell: float = 6.0
) -> VoxelIndex:
    """Sort a reference cloud into voxels.

    Parameters
    ----------
    ref_xyz_m : ndarray of shape (M, 3), m
    cell_m : float, optional
        Voxel edge; default chosen so that an occupied voxel holds about ``points_per_cell``
        points (surfaces: the count grows as the square of the edge).
    """
    ref = np.asarray(ref_xyz_m, np.float64)
    if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] == 0:
        raise EstimationError(f"reference of shape {ref.shape}: expected (M > 0, 3) points")
    if not np.isfinite(ref).all():
        raise EstimationError("reference with non-finite coordinates")
    origin, top = _bounds(ref)
    span = top - origin
    if cell_m is None:
        trial = max(float(span.max()) / 200.0, 1e-3)
        sample = ref[:: max(1, ref.shape[0] // 200_000)]
        ijk = np.floor((sample - origin) / trial).astype(np.int64)
        occ = np.unique((ijk[:, 0] * 201 + ijk[:, 1]) * 201 + ijk[:, 2]).size
        per = ref.shape[0] / occ  # points per occupied voxel of the whole reference
        cell_m = trial * float(np.sqrt(points_per_cell / per))
    cell = max(float(cell_m), 1e-6)
    # bounded plan grid
    cols = (span[0] / cell + 1.0) * (span[1] / cell + 1.0)
    if cols > _MAX_COLUMNS:
        cell *= float(np.sqrt(cols / _MAX_COLUMNS)) * 1.01
    ni = int(span[0] // cell) + 1
    nj = int(span[1] // cell) + 1
    nk = int(span[2] // cell) + 1
    xyz, order, col_start, vox_k, vox_start = _build(ref - origin, cell, ni, nj, nk)
    return VoxelIndex(xyz, order, col_start, vox_k, vox_start, origin, cell, ni, nj)


@numba.njit(cache=True)
def _counting_order(key: np.ndarray, nb: int, prev: np.ndarray) -> np.ndarray:
    """Stable order of ``prev`` by ``key[prev]`` (keys in 0..nb-1)."""
    count = np.zeros(nb + 1, np.int64)
    for r in range(prev.size):
        count[key[prev[r]] + 1] += 1
    for b in range(nb):
        count[b + 1] += count[b]
    out = np.empty(prev.size, np.int64)
    for r in range(prev.size):
        kk = key[prev[r]]
        out[count[kk]] = prev[r]
        count[kk] += 1
    return out


@numba.njit(cache=True)
def _build(
    p: np.ndarray, cell: float, ni: int, nj: int, nk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    m = p.shape[0]
    col = np.empty(m, np.int64)
    kc = np.empty(m, np.int64)
    for r in range(m):
        i = min(int(p[r, 0] / cell), ni - 1)
        j = min(int(p[r, 1] / cell), nj - 1)
        col[r] = i * nj + j
        kc[r] = min(int(p[r, 2] / cell), nk - 1)
    # LSD radix: by height cell, then (stable) by column
    order = _counting_order(kc, nk, np.arange(m))
    order = _counting_order(col, ni * nj, order)
    xyz = np.empty((m, 3))
    n_vox = 0
    for r in range(m):
        o = order[r]
        xyz[r, 0], xyz[r, 1], xyz[r, 2] = p[o, 0], p[o, 1], p[o, 2]
        if r == 0 or col[o] != col[order[r - 1]] or kc[o] != kc[order[r - 1]]:
            n_vox += 1
    vox_k = np.empty(n_vox, np.int64)
    vox_start = np.empty(n_vox + 1, np.int64)
    col_count = np.zeros(ni * nj + 1, np.int64)
    v = -1
    for r in range(m):
        o = order[r]
        if r == 0 or col[o] != col[order[r - 1]] or kc[o] != kc[order[r - 1]]:
            v += 1
            vox_k[v] = kc[o]
            vox_start[v] = r
            col_count[col[o] + 1] += 1
    vox_start[n_vox] = m
    for c in range(ni * nj):
        col_count[c + 1] += col_count[c]
    return xyz, order, col_count, vox_k, vox_start


@numba.njit(cache=True)
def _bounds(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis min and max of (N, 3) points in one pass (numpy's axis-0 reduction is slow)."""
    lo = p[0].copy()
    hi = p[0].copy()
    for r in range(1, p.shape[0]):
        for a in range(3):
            v = p[r, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


@numba.njit(cache=True)
def _query_order(q: np.ndarray, cell: float, ni: int, nj: int) -> np.ndarray:
    """Queries in voxel order (plan column clipped into the grid, then height cell)."""
    n = q.shape[0]
    col = np.empty(n, np.int64)
    kc = np.empty(n, np.int64)
    kmin = 0
    kmax = 0
    for r in range(n):
        i = min(max(int(np.floor(q[r, 0] / cell)), 0), ni - 1)
        j = min(max(int(np.floor(q[r, 1] / cell)), 0), nj - 1)
        col[r] = i * nj + j
        kc[r] = int(np.floor(q[r, 2] / cell))
        if r == 0 or kc[r] < kmin:
            kmin = kc[r]
        if r == 0 or kc[r] > kmax:
            kmax = kc[r]
    for r in range(n):
        kc[r] -= kmin
    order = _counting_order(kc, kmax - kmin + 1, np.arange(n))
    return _counting_order(col, ni * nj, order)


@numba.njit(cache=True)
def _first_at_or_above(vox_k: np.ndarray, a: int, b: int, k0: int) -> int:
    if b - a > 8:
        lo, hi = a, b
        while lo < hi:
            mid = (lo + hi) >> 1
            if vox_k[mid] < k0:
                lo = mid + 1
            else:
                hi = mid
        return lo
    while a < b and vox_k[a] < k0:
        a += 1
    return a


@numba.njit(cache=True)
def _nearest(
    q: np.ndarray,
    qo: np.ndarray,
    ref: np.ndarray,
    order: np.ndarray,
    col_start: np.ndarray,
    vox_k: np.ndarray,
    vox_start: np.ndarray,
    cell: float,
    ni: int,
    nj: int,
    dmax: float,
) -> np.ndarray:
    """Queries of one voxel share the points of its 3 x 3 x 3 block (gathered once); a query
    whose answer the block cannot prove goes through the shell search.

    The queries are read in voxel order from a gathered copy and each answer is written as one
    row (distance, index, h, v) at the query's place: one scattered cache line per query.
    """
    n = q.shape[0]
    qs = np.empty((n, 3))
    for t in range(n):
        p = qo[t]
        qs[t, 0], qs[t, 1], qs[t, 2] = q[p, 0], q[p, 1], q[p, 2]
    out = np.empty((n, 4))
    d2max = dmax * dmax
    cap = 1024
    bx = np.empty(cap)
    by = np.empty(cap)
    bz = np.empty(cap)
    bi = np.empty(cap, np.int64)
    t = 0
    while t < n:
        ci = int(np.floor(qs[t, 0] / cell))
        cj = int(np.floor(qs[t, 1] / cell))
        ck = int(np.floor(qs[t, 2] / cell))
        u = t + 1
        while u < n:
            if (
                int(np.floor(qs[u, 0] / cell)) != ci
                or int(np.floor(qs[u, 1] / cell)) != cj
                or int(np.floor(qs[u, 2] / cell)) != ck
            ):
                break
            u += 1
        # the block's points
        m = 0
        for ii in range(max(ci - 1, 0), min(ci + 1, ni - 1) + 1):
            for jj in range(max(cj - 1, 0), min(cj + 1, nj - 1) + 1):
                c = ii * nj + jj
                a = _first_at_or_above(vox_k, col_start[c], col_start[c + 1], ck - 1)
                b = col_start[c + 1]
                while a < b and vox_k[a] <= ck + 1:
                    r0 = vox_start[a]
                    r1 = vox_start[a + 1]
                    if m + r1 - r0 > cap:
                        cap = 2 * (m + r1 - r0)
                        bx2 = np.empty(cap)
                        by2 = np.empty(cap)
                        bz2 = np.empty(cap)
                        bi2 = np.empty(cap, np.int64)
                        bx2[:m] = bx[:m]
                        by2[:m] = by[:m]
                        bz2[:m] = bz[:m]
                        bi2[:m] = bi[:m]
                        bx, by, bz, bi = bx2, by2, bz2, bi2
                    for r in range(r0, r1):
                        bx[m] = ref[r, 0]
                        by[m] = ref[r, 1]
                        bz[m] = ref[r, 2]
                        bi[m] = r
                        m += 1
                    a += 1
        for w in range(t, u):
            x, y, z = qs[w, 0], qs[w, 1], qs[w, 2]
            best = d2max
            bj = -1
            for r in range(m):
                ex = bx[r] - x
                ey = by[r] - y
                ez = bz[r] - z
                d2 = ex * ex + ey * ey + ez * ez
                if d2 <= best:
                    best = d2
                    bj = r
            fx, fy, fz = x / cell - ci, y / cell - cj, z / cell - ck
            covered = cell * (1.0 + min(fx, 1.0 - fx, fy, 1.0 - fy, fz, 1.0 - fz))
            if bj >= 0:
                bj = bi[bj]
            if not (best <= covered * covered or covered >= dmax):
                best, bj = _search(x, y, z, ref, col_start, vox_k, vox_start, cell, ni, nj, dmax)
            row = out[qo[w]]
            if bj >= 0:
                ex = x - ref[bj, 0]
                ey = y - ref[bj, 1]
                row[0] = np.sqrt(best)
                row[1] = order[bj]
                row[2] = np.sqrt(ex * ex + ey * ey)
                row[3] = abs(z - ref[bj, 2])
            else:
                row[0], row[1], row[2], row[3] = np.inf, -1.0, np.nan, np.nan
        t = u
    return out


@numba.njit(cache=True)
def _search(
    x: float,
    y: float,
    z: float,
    ref: np.ndarray,
    col_start: np.ndarray,
    vox_k: np.ndarray,
    vox_start: np.ndarray,
    cell: float,
    ni: int,
    nj: int,
    dmax: float,
) -> tuple[float, int]:
    """Nearest point of one query by shells of voxels, nearest first (exact); (d^2, index)."""
    kmax = int(np.ceil(dmax / cell)) + 1
    ci = int(np.floor(x / cell))
    cj = int(np.floor(y / cell))
    ck = int(np.floor(z / cell))
    best = dmax * dmax
    bj = -1
    # distance from the point to the nearest face of its own voxel
    fx, fy, fz = x / cell - ci, y / cell - cj, z / cell - ck
    off = cell * min(fx, 1.0 - fx, fy, 1.0 - fy, fz, 1.0 - fz)
    for ring in range(kmax + 1):
        if ring > 0:
            # rings 0..ring-1 hold every point closer than `covered`
            covered = (ring - 1) * cell + off
            if best <= covered * covered or covered > dmax:
                break
        k0 = ck - ring
        k1 = ck + ring
        for ii in range(max(ci - ring, 0), min(ci + ring, ni - 1) + 1):
            edge_i = ii == ci - ring or ii == ci + ring
            for jj in range(max(cj - ring, 0), min(cj + ring, nj - 1) + 1):
                # inside the shell's faces only its two caps along k are new
                caps = not (edge_i or jj == cj - ring or jj == cj + ring or ring == 0)
                c = ii * nj + jj
                b = col_start[c + 1]
                a = _first_at_or_above(vox_k, col_start[c], b, k0)
                while a < b and vox_k[a] <= k1:
                    kk = vox_k[a]
                    if caps and kk != k0 and kk != k1:
                        a += 1
                        continue
                    for r in range(vox_start[a], vox_start[a + 1]):
                        ex = ref[r, 0] - x
                        ey = ref[r, 1] - y
                        ez = ref[r, 2] - z
                        d2 = ex * ex + ey * ey + ez * ez
                        if d2 <= best:
                            best = d2
                            bj = r
                    a += 1
    return best, bj
