"""Exact nearest neighbour within a maximum distance on a sorted voxel grid (numba).

A k-d tree (scipy cKDTree) answers the same question, but for tens of millions of points its
queries jump around memory; here the reference is sorted once by voxel key and each query scans
the shells of voxels around its own, nearest first, stopping as soon as the best distance found
is shorter than the distance to the next shell (so the answer is exact). The voxel size is chosen
from the reference's density (a few points per occupied voxel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mobilemap.errors import EstimationError

__all__ = ["VoxelIndex", "build_voxel_index"]

_BITS = 21
_LIM = (1 << _BITS) - 1


@dataclass(frozen=True)
class VoxelIndex:
    """Reference points sorted by voxel, for :meth:`nearest`.

    Attributes
    ----------
    xyz_m : ndarray of shape (M, 3), m
        The reference points in voxel order, relative to ``origin_m``.
    order : ndarray of shape (M,), int64
        Index of each sorted point in the reference as given.
    keys, starts : ndarray of int64
        Sorted unique voxel keys and the start of each voxel's run in ``xyz_m`` (``starts`` has
        one more entry, the end).
    origin_m : ndarray of shape (3,), m
    cell_m : float
        Voxel edge.
    """

    xyz_m: np.ndarray
    order: np.ndarray
    keys: np.ndarray
    starts: np.ndarray
    origin_m: np.ndarray
    cell_m: float

    def __len__(self) -> int:
        return int(self.order.size)

    def nearest(self, xyz_m: np.ndarray, max_distance_m: float) -> tuple[np.ndarray, np.ndarray]:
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
        """
        q = np.asarray(xyz_m, np.float64) - self.origin_m
        # queries in voxel order: neighbouring queries touch the same memory
        ijk = np.clip(np.floor(q / self.cell_m), 0, _LIM).astype(np.int64)
        qo = np.argsort(_keys(ijk))
        ds, js = _nearest(
            np.ascontiguousarray(q[qo]),
            self.xyz_m,
            self.keys,
            self.starts,
            self.cell_m,
            float(max_distance_m),
        )
        d = np.empty_like(ds)
        j = np.empty_like(js)
        d[qo], j[qo] = ds, js
        idx = np.where(j >= 0, self.order[np.maximum(j, 0)], -1)
        return d, idx


def _keys(ijk: np.ndarray) -> np.ndarray:
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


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
    origin = ref.min(axis=0)
    span = float(np.max(ref.max(axis=0) - origin))
    if cell_m is None:
        trial = max(span / 200.0, 1e-3)
        sample = ref[:: max(1, ref.shape[0] // 200_000)]
        occ = np.unique(_keys(np.floor((sample - origin) / trial).astype(np.int64))).size
        per = ref.shape[0] / occ  # points per occupied voxel of the whole reference
        cell_m = trial * float(np.sqrt(points_per_cell / per))
    cell_m = max(float(cell_m), span / _LIM * 1.001, 1e-6)
    ijk = np.floor((ref - origin) / cell_m).astype(np.int64)
    keys = _keys(ijk)
    order = np.argsort(keys)
    ks = keys[order]
    first = np.flatnonzero(np.diff(ks, prepend=ks[0] - 1))
    uniq = ks[first]
    starts = np.append(first, ks.size).astype(np.int64)
    xyz = np.ascontiguousarray((ref - origin)[order])
    return VoxelIndex(xyz, order.astype(np.int64), uniq, starts, origin, float(cell_m))


@numba.njit(cache=True)
def _nearest(
    q: np.ndarray,
    ref: np.ndarray,
    keys: np.ndarray,
    starts: np.ndarray,
    cell: float,
    dmax: float,
) -> tuple[np.ndarray, np.ndarray]:
    n = q.shape[0]
    out_d = np.full(n, np.inf)
    out_j = np.full(n, -1, np.int64)
    kmax = int(np.ceil(dmax / cell)) + 1
    d2max = dmax * dmax
    for p in range(n):
        x, y, z = q[p, 0], q[p, 1], q[p, 2]
        ci = int(np.floor(x / cell))
        cj = int(np.floor(y / cell))
        ck = int(np.floor(z / cell))
        best = d2max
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
            for di in range(-ring, ring + 1):
                ii = ci + di
                if ii < 0 or ii > _LIM:
                    continue
                edge_i = di == -ring or di == ring
                for dj in range(-ring, ring + 1):
                    jj = cj + dj
                    if jj < 0 or jj > _LIM:
                        continue
                    # inside the shell's faces only its two caps along k are new
                    caps = not (edge_i or dj == -ring or dj == ring or ring == 0)
                    # the voxels of one (i, j) column are one run of consecutive keys
                    base = (np.int64(ii) << 42) | (np.int64(jj) << 21)
                    k0 = max(ck - ring, 0)
                    k1 = min(ck + ring, _LIM)
                    if k0 > k1:
                        continue
                    c = np.searchsorted(keys, base | np.int64(k0))
                    kend = base | np.int64(k1)
                    while c < keys.size and keys[c] <= kend:
                        kk = keys[c] & _LIM
                        if caps and kk != ck - ring and kk != ck + ring:
                            c += 1
                            continue
                        for r in range(starts[c], starts[c + 1]):
                            ex = ref[r, 0] - x
                            ey = ref[r, 1] - y
                            ez = ref[r, 2] - z
                            d2 = ex * ex + ey * ey + ez * ez
                            if d2 <= best:
                                best = d2
                                bj = r
                        c += 1
        if bj >= 0:
            out_d[p] = np.sqrt(best)
            out_j[p] = bj
    return out_d, out_j
