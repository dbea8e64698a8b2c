"""Cloud to local surface: signed distance to the reference's local plane, along its normal.

Around each assessed point the ``k`` nearest reference points (all within ``radius_m``) are
fitted with a plane by principal components: centroid ``c``, eigenvalues ``l0 <= l1 <= l2`` of
the scatter matrix with eigenvectors ``n, u1, u2``. The signed distance is ``(p - c) . n`` (the
thesis' 10.2.2 distance to the reference mesh, positive in front). A neighbourhood is a surface
when it is planar (``l0 < planarity * l1``). The plane's own uncertainty at ``p``, from reference
points of noise ``s`` along ``n``, is

    var_ref = s^2 (1/k + ((p - c) . u1)^2 / l1 + ((p - c) . u2)^2 / l2)

(the variance of a fitted plane's offset at a point, the least-squares formula of a line fit),
used by :mod:`mobilemap.qa.normalised` to account for the reference's noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["SurfaceResult", "cloud2surface"]


@dataclass(frozen=True)
class SurfaceResult:
    """Per-point distances to the local reference plane.

    Attributes
    ----------
    distance_m : ndarray of shape (N,), m
        Signed distance along ``normal`` (NaN where no planar neighbourhood was found).
    normal : ndarray of shape (N, 3)
        Unit normal of the local plane, oriented towards ``toward_m`` (NaN where none).
    var_ref_m2 : ndarray of shape (N,), m^2
        Variance of the plane's offset at the point from the reference's noise.
    valid : ndarray of shape (N,), bool
        ``k`` neighbours within ``radius_m``, planar, ``|distance| <= max_distance_m``.
    max_distance_m : float
    """

    distance_m: np.ndarray
    normal: np.ndarray
    var_ref_m2: np.ndarray
    valid: np.ndarray
    max_distance_m: float


def cloud2surface(
    xyz_m: np.ndarray,
    ref_xyz_m: np.ndarray,
    *,
    ref_tree: cKDTree | None = None,
    ref_sd_m: np.ndarray | float = 0.0,
    k: int = 12,
    radius_m: float = 1.0,
    planarity: float = 0.05,
    max_distance_m: float = 0.3,
    toward_m: np.ndarray | None = None,
    chunk: int = 500_000,
) -> SurfaceResult:
    """Signed distance of each point to the local plane of its ``k`` nearest reference points.

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
    ref_xyz_m : ndarray of shape (M, 3), m
    ref_tree : cKDTree, optional
        Built on ``ref_xyz_m`` (reuse it across calls).
    ref_sd_m : float or ndarray of shape (M,), m
        Noise of each reference point along the normal (a scalar for all).
    toward_m : ndarray of shape (N, 3) or (3,), m, optional
        A point in front of each surface (the sensor); default: the centroid of ``xyz_m``
        for steep planes (facades face the street), straight up for the others.
    """
    p = np.asarray(xyz_m, float)
    ref = np.asarray(ref_xyz_m, float)
    tree = ref_tree if ref_tree is not None else cKDTree(ref)
    n = p.shape[0]
    k = int(min(k, ref.shape[0]))
    sd = np.broadcast_to(np.asarray(ref_sd_m, float), (ref.shape[0],))
    dist = np.full(n, np.nan)
    nrm = np.full((n, 3), np.nan)
    var = np.full(n, np.nan)
    valid = np.zeros(n, bool)
    default_toward = p.mean(axis=0) if n else np.zeros(3)
    for a in range(0, n, chunk):
        q = p[a : a + chunk]
        dd, ii = tree.query(q, k=k, distance_upper_bound=radius_m)
        dd = dd.reshape(len(q), k)
        ii = ii.reshape(len(q), k)
        full = np.isfinite(dd[:, -1])
        qi = np.flatnonzero(full)
        if qi.size == 0:
            continue
        nb = ref[ii[qi]]
        c = nb.mean(axis=1)
        X = nb - c[:, None, :]
        w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", X, X))
        normal = v[:, :, 0]
        if toward_m is None:
            steep = np.abs(normal[:, 2]) < 0.5
            to = np.where(steep[:, None], default_toward - c, np.array([0.0, 0.0, 1.0]))
            to[steep, 2] = 0.0
        else:
            t = np.asarray(toward_m, float)
            to = (t[a : a + chunk][qi] if t.ndim == 2 else t) - c
        flip = np.einsum("ni,ni->n", normal, to) < 0
        normal[flip] *= -1
        r = q[qi] - c
        d = np.einsum("ni,ni->n", r, normal)
        s2 = np.mean(sd[ii[qi]] ** 2, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            lever = (
                np.einsum("ni,ni->n", r, v[:, :, 1]) ** 2 / w[:, 1]
                + np.einsum("ni,ni->n", r, v[:, :, 2]) ** 2 / w[:, 2]
            )
        ok = (w[:, 0] < planarity * w[:, 1]) & (np.abs(d) <= max_distance_m)
        g = a + qi
        dist[g] = d
        nrm[g] = normal
        var[g] = s2 * (1.0 / k + lever)
        valid[g] = ok
    return SurfaceResult(dist, nrm, var, valid, float(max_distance_m))
