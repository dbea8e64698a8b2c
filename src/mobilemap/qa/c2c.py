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
    ref_xyz_m: np.ndarray | None = None,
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
        Reference points, or an index built once with :func:`build_voxel_index` (then give
        ``ref_xyz_m`` too, for the components).
    max_distance_m : float
    chunk : int
        Points per query batch (bounded memory).
    """
    if isinstance(reference, VoxelIndex):
        index = reference
        if ref_xyz_m is None:
            raise ValueError("ref_xyz_m is needed with a prebuilt VoxelIndex")
        ref = np.asarray(ref_xyz_m, float)
    else:
        ref = np.asarray(reference, float)
        index = build_voxel_index(ref)
    p = np.asarray(xyz_m, float)
    n = p.shape[0]
    d = np.full(n, np.inf)
    j = np.full(n, -1, np.int64)
    for a in range(0, n, chunk):
        d[a : a + chunk], j[a : a + chunk] = index.nearest(p[a : a + chunk], max_distance_m)
    h = np.full(n, np.nan)
    v = np.full(n, np.nan)
    ok = j >= 0
    e = p[ok] - ref[j[ok]]
    h[ok] = np.hypot(e[:, 0], e[:, 1])
    v[ok] = np.abs(e[:, 2])
    return C2CResult(d, h, v, j, float(max_distance_m))
