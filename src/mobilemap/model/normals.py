"""Local normals and shape of a cloud on a voxel grid (the sampling made even first).

A mobile cloud is sampled very unevenly: a few millimetres between the shots of one profile near
the scanner, 10-30 cm between profiles. The k nearest points of a point then often lie on its
own profile, a line, and give no normal. The points are therefore first averaged per voxel
(``cell_m``, about the profile spacing) and the normal of a voxel is the smallest eigenvector of
the scatter of its ``k`` nearest voxel centroids (weighted by their point counts); every point
takes the normal and the shape figures of its voxel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["LocalShape", "local_shape", "voxel_keys"]


@dataclass(frozen=True)
class LocalShape:
    """Per-point local geometry from its voxel's neighbourhood.

    Attributes
    ----------
    normal : ndarray of shape (N, 3)
        Unit normal (sign arbitrary).
    planarity : ndarray of shape (N,)
        ``(l2 - l1) / l3`` of the neighbourhood's eigenvalues ``l1 <= l2 <= l3`` (1: a plane,
        0: a line or a blob).
    scatter : ndarray of shape (N,)
        ``l1 / l3`` (about 1 for a volume such as foliage, 0 for a plane or a line).
    voxel : ndarray of shape (N,), int64
        Voxel of each point (index into the voxel arrays).
    cell_m : float
    """

    normal: np.ndarray
    planarity: np.ndarray
    scatter: np.ndarray
    voxel: np.ndarray
    cell_m: float


def voxel_keys(xyz_m: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel of each point: (inverse (N,) int64 into the unique voxels, unique keys (V,))."""
    ijk = np.floor((xyz_m - xyz_m.min(axis=0)) / cell_m).astype(np.int64)
    key = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    return inv.astype(np.int64), uniq


def local_shape(xyz_m: np.ndarray, *, cell_m: float = 0.15, k: int = 16) -> LocalShape:
    """Normals, planarity and scatter of every point (see the module docstring).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
        Coordinates (any origin; subtract a large one first for precision).
    cell_m : float
        Voxel edge, m.
    k : int
        Voxel centroids of a neighbourhood.
    """
    p = np.asarray(xyz_m, float)
    inv, uniq = voxel_keys(p, cell_m)
    nv = uniq.size
    cnt = np.bincount(inv, minlength=nv).astype(float)
    cen = (
        np.column_stack([np.bincount(inv, p[:, a], minlength=nv) for a in range(3)]) / cnt[:, None]
    )
    kk = min(k, nv)
    if kk < 3:
        z = np.zeros(p.shape[0])
        return LocalShape(np.tile([0.0, 0.0, 1.0], (p.shape[0], 1)), z, z, inv, cell_m)
    _, j = cKDTree(cen).query(cen, k=kk)
    q = cen[j]  # (V, k, 3)
    w = cnt[j][:, :, None]
    m = (q * w).sum(axis=1) / w.sum(axis=1)
    a = q - m[:, None, :]
    cov = np.einsum("vki,vkj->vij", a * w, a) / w.sum(axis=1)[:, :, None]
    val, vec = np.linalg.eigh(cov)  # ascending
    l1, l2, l3 = val[:, 0], val[:, 1], np.maximum(val[:, 2], 1e-18)
    normal_v = vec[:, :, 0]
    plan_v = (l2 - l1) / l3
    scat_v = np.maximum(l1, 0.0) / l3
    return LocalShape(normal_v[inv], plan_v[inv], scat_v[inv], inv, cell_m)
