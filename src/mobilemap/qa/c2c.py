"""Cloud to cloud: nearest-neighbour distances (thesis 9.2.2), split horizontal / vertical.

Each point of the assessed cloud is paired with its nearest reference point within
``max_distance_m`` (farther points have no partner and are counted, not averaged). The distance
splits into the horizontal norm of the pairing vector and the absolute vertical component.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.qa.nn import VoxelIndex, build_voxel_index

__all__ = ["C2CResult", "cloud2cloud"]


@dataclass(frozen=True)
class C2CResult:
    """Per-point nearest-neighbour distances.

    Attributes
    ----------
    distance_m, h_m, v_m : ndarray of shape (N,), m
        3D distance, horizontal norm and absolute vertical component (``inf``/NaN without a
        partner).
    index : ndarray of shape (N,), int64
        Partner in the reference, -1 when none lies within ``max_distance_m``.
    max_distance_m : float
    """

    distance_m: np.ndarray
    h_m: np.ndarray
    v_m: np.ndarray
    index: np.ndarray
    max_distance_m: float

    @property
    def paired(self) -> np.ndarray:
        """(N,) bool: a partner was found."""
        return self.index >= 0


def cloud2cloud(
    xyz_m: np.ndarray,
    reference: np.ndarray | VoxelIndex,
    *,
    max_distance_m: float = 1.0,
    chunk: int = 2_000_000,
) -> C2CResult:
    """Nearest reference point of every point, within ``max_distance_m``.

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
        Assessed points.
    reference : ndarray of shape (M, 3), m, or VoxelIndex
        Reference points, or an index built once with :func:`build_voxel_index`.
    max_distance_m : float
    chunk : int
        Points per query batch (bounded memory).
    """
    index = (
        reference
        if isinstance(reference, VoxelIndex)
        else build_voxel_index(np.asarray(reference, float))
    )
    p = np.asarray(xyz_m, float)
    n = p.shape[0]
    d = np.full(n, np.inf)
    j = np.full(n, -1, np.int64)
    h = np.full(n, np.nan)
    v = np.full(n, np.nan)
    for a in range(0, n, chunk):
        sl = slice(a, a + chunk)
        d[sl], j[sl], h[sl], v[sl] = index.nearest(p[sl], max_distance_m)
    return C2CResult(d, h, v, j, float(max_distance_m))
