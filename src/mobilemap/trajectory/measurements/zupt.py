"""Zero-velocity update at rest."""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import N_STATES, V0

__all__ = ["zupt"]


@njit(cache=True, error_model="numpy")
def zupt(vel_ned_mps: np.ndarray, sd_mps: float) -> tuple:
    """Innovation (3,) = the velocity, H (3, N_STATES), R (3, 3) = ``sd_mps^2 I``."""
    h = np.zeros((3, N_STATES))
    for i in range(3):
        h[i, V0 + i] = 1.0
    return vel_ned_mps.copy(), h, np.eye(3) * sd_mps**2
