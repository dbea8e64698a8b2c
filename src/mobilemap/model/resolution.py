"""Resolution of a mobile cloud (thesis 8.2.1, eq. 8.18-8.19), measured on the cloud itself.

The horizontal resolution is the distance between successive profiles (scanner columns): eq. 8.18
writes it ``r_h = v_m / nbp`` from the mean speed and the profiles per second; on a surface the
same figure is the distance from a point to the nearest point of *another* profile, which is what
is measured here, locally, so that it follows the speed and the range (a slow stretch, a near
facade). The vertical resolution is the distance to the nearest point of the same profile. Without
column ids the plain nearest-neighbour distance stands for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["Resolution", "local_resolution"]


@dataclass(frozen=True)
class Resolution:
    """Median point spacings of a set of points, m (NaN when undefined).

    Attributes
    ----------
    horizontal_m : float
        Median distance to the nearest point of another profile (eq. 8.18 measured).
    vertical_m : float
        Median distance to the nearest point of the same profile.
    n_used : int
        Points whose spacing was measured.
    """

    horizontal_m: float
    vertical_m: float
    n_used: int


def local_resolution(
    xyz_m: np.ndarray,
    column_id: np.ndarray | None = None,
    *,
    k: int = 24,
    max_points: int = 20_000,
    seed: int = 0,
) -> Resolution:
    """Spacing of the points ``xyz_m`` (one surface, or a whole cloud).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
    column_id : ndarray of shape (N,), optional
        Profile of each point; without it both spacings are the nearest-neighbour distance.
    k : int
        Neighbours searched for a point of another profile.
    max_points : int
        Spacings are measured at a seeded sample of this many points.
    seed : int

    Returns
    -------
    Resolution
    """
    p = np.asarray(xyz_m, float)
    n = p.shape[0]
    if n < 2:
        return Resolution(float("nan"), float("nan"), 0)
    p = p - p.mean(axis=0)
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)  # built for few queries: faster
    rng = np.random.default_rng(seed)
    q = rng.choice(n, max_points, replace=False) if n > max_points else np.arange(n)
    kk = min(k + 1, n)
    d, j = tree.query(p[q], k=kk)
    d, j = d[:, 1:], j[:, 1:]  # the point itself first
    if column_id is None:
        nn = d[:, 0]
        v = float(np.median(nn))
        return Resolution(v, v, int(q.size))
    col = np.asarray(column_id).astype(np.int64)
    other = col[j] != col[q][:, None]
    same = ~other
    dh = np.where(other, d, np.inf).min(axis=1)
    dv = np.where(same, d, np.inf).min(axis=1)
    dh, dv = dh[np.isfinite(dh)], dv[np.isfinite(dv)]
    h = float(np.median(dh)) if dh.size else float("nan")
    vv = float(np.median(dv)) if dv.size else float("nan")
    return Resolution(h, vv, int(q.size))
