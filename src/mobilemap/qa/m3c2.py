"""M3C2, the multiscale model-to-model cloud comparison (Lague et al. 2013), as PDAL computes it.

For each core point: the normal of the first (assessed) cloud from its points within
``normal_radius_m`` (smallest principal axis, turned upward), a cylinder of radius
``cylinder_radius_m`` and half-length ``half_length_m`` along that normal through the core point,
and in each cloud the mean and the (population) variance of the positions along the normal of the
points inside the cylinder. The distance is the mean of the second (reference) cloud minus that of
the first, its level of detection ``1.96 (sqrt(var1/n1 + var2/n2) + registration_error)`` and
the change significant when ``|distance|`` exceeds it (PDAL's ``filters.m3c2`` with the assessed
cloud as first input; CloudCompare's plugin with the same radii agrees to 1 mm on most points).

py4dgeo's M3C2 was tried first: on the autzen-bmx epochs it puts more points in the cylinders of
the first epoch than the cylinder holds (13 instead of 12 around the first core point) and
differs from PDAL by 8 mm in median, so the cylinder is evaluated here with scipy's k-d tree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["M3C2Result", "m3c2", "m3c2_normals"]


@dataclass(frozen=True)
class M3C2Result:
    """Per core point (NaN where a cylinder is empty in either cloud or no normal exists).

    Attributes
    ----------
    core_m : ndarray of shape (C, 3), m
    normal : ndarray of shape (C, 3)
    distance_m : ndarray of shape (C,), m
        Mean of the reference minus mean of the assessed cloud along ``normal``.
    sd_m : ndarray of shape (C,), m
        Standard error of the distance, ``sqrt(var1/n1 + var2/n2)``.
    lod_m : ndarray of shape (C,), m
        Level of detection at 95 %.
    significant : ndarray of shape (C,), bool
    n1, n2 : ndarray of shape (C,), int64
        Points in the cylinder of each cloud.
    sd1_m, sd2_m : ndarray of shape (C,), m
        Spread of each cloud along the normal in its cylinder.
    """

    core_m: np.ndarray
    normal: np.ndarray
    distance_m: np.ndarray
    sd_m: np.ndarray
    lod_m: np.ndarray
    significant: np.ndarray
    n1: np.ndarray
    n2: np.ndarray
    sd1_m: np.ndarray
    sd2_m: np.ndarray


def _flat(lists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner, index) of every neighbour of query_ball_point lists."""
    lens = np.fromiter((len(x) for x in lists), np.int64, len(lists))
    owner = np.repeat(np.arange(len(lists)), lens)
    idx = np.concatenate([np.asarray(x, np.int64) for x in lists]) if lens.sum() else owner[:0]
    return owner, idx


def m3c2_normals(
    core_m: np.ndarray, xyz_m: np.ndarray, radius_m: float, *, tree: cKDTree | None = None
) -> np.ndarray:
    """Unit normals (C, 3), z >= 0, of ``xyz_m`` within ``radius_m`` of each core point (NaN
    with fewer than 3 neighbours)."""
    core = np.asarray(core_m, float)
    pts = np.asarray(xyz_m, float)
    t = tree if tree is not None else cKDTree(pts)
    owner, idx = _flat(t.query_ball_point(core, radius_m, return_sorted=False))
    c = core.shape[0]
    cnt = np.bincount(owner, minlength=c).astype(float)
    X = pts[idx] - core[owner]  # about the core point: no loss of digits
    s1 = np.stack([np.bincount(owner, X[:, i], c) for i in range(3)], axis=1)
    s2 = np.empty((c, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            s2[:, i, j] = s2[:, j, i] = np.bincount(owner, X[:, i] * X[:, j], c)
    out = np.full((c, 3), np.nan)
    ok = cnt >= 3
    mean = s1[ok] / cnt[ok, None]
    cov = s2[ok] / cnt[ok, None, None] - mean[:, :, None] * mean[:, None, :]
    _, v = np.linalg.eigh(cov)
    n = v[:, :, 0]
    n[n[:, 2] < 0] *= -1
    out[ok] = n
    return out


def _cylinder(
    core: np.ndarray,
    normal: np.ndarray,
    pts: np.ndarray,
    tree: cKDTree,
    radius: float,
    half: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Count, mean and population variance along the normal of the points in each cylinder."""
    c = core.shape[0]
    owner, idx = _flat(
        tree.query_ball_point(core, float(np.hypot(radius, half)), return_sorted=False)
    )
    X = pts[idx] - core[owner]
    along = np.einsum("ni,ni->n", X, normal[owner])
    perp2 = np.einsum("ni,ni->n", X, X) - along**2
    m = (perp2 <= radius**2) & (np.abs(along) <= half)
    o, a = owner[m], along[m]
    n = np.bincount(o, minlength=c).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(o, a, c) / n
        var = np.maximum(np.bincount(o, a * a, c) / n - mean**2, 0.0)
    return n, mean, var


def m3c2(
    xyz_m: np.ndarray,
    ref_xyz_m: np.ndarray,
    core_m: np.ndarray,
    *,
    normal_radius_m: float,
    cylinder_radius_m: float,
    half_length_m: float,
    registration_error_m: float = 0.0,
    chunk: int = 20_000,
) -> M3C2Result:
    """M3C2 distances of the reference ``ref_xyz_m`` relative to the assessed ``xyz_m``.

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
        Assessed cloud (first epoch: the normals come from it).
    ref_xyz_m : ndarray of shape (M, 3), m
        Reference cloud (second epoch).
    core_m : ndarray of shape (C, 3), m
        Core points.
    normal_radius_m, cylinder_radius_m, half_length_m, registration_error_m : float, m
    chunk : int
        Core points per batch (bounded memory).
    """
    p1 = np.asarray(xyz_m, float)
    p2 = np.asarray(ref_xyz_m, float)
    core = np.asarray(core_m, float)
    # about a common origin: coordinates of 1e5-1e6 m keep their millimetres in the products
    o = core.mean(axis=0) if core.size else np.zeros(3)
    p1, p2, core = p1 - o, p2 - o, core - o
    t1, t2 = cKDTree(p1), cKDTree(p2)
    c = core.shape[0]
    normal = np.full((c, 3), np.nan)
    n1, n2 = np.zeros(c), np.zeros(c)
    m1, m2 = np.full(c, np.nan), np.full(c, np.nan)
    v1, v2 = np.full(c, np.nan), np.full(c, np.nan)
    for a in range(0, c, chunk):
        sl = slice(a, a + chunk)
        nrm = m3c2_normals(core[sl], p1, normal_radius_m, tree=t1)
        ok = np.all(np.isfinite(nrm), axis=1)
        normal[sl] = nrm
        cs, ns = core[sl][ok], nrm[ok]
        g = np.arange(a, min(a + chunk, c))[ok]
        n1[g], m1[g], v1[g] = _cylinder(cs, ns, p1, t1, cylinder_radius_m, half_length_m)
        n2[g], m2[g], v2[g] = _cylinder(cs, ns, p2, t2, cylinder_radius_m, half_length_m)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where((n1 > 0) & (n2 > 0), m2 - m1, np.nan)
        se = np.sqrt(v1 / n1 + v2 / n2)
    se = np.where(np.isfinite(d), se, np.nan)
    lod = 1.959963984540054 * (se + registration_error_m)
    return M3C2Result(
        core_m=core + o,
        normal=normal,
        distance_m=d,
        sd_m=se,
        lod_m=lod,
        significant=np.isfinite(d) & (np.abs(d) > lod),
        n1=n1.astype(np.int64),
        n2=n2.astype(np.int64),
        sd1_m=np.sqrt(v1),
        sd2_m=np.sqrt(v2),
    )
