"""Attitude observed by an AHRS (its solution as a measurement)."""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, N_STATES, mm3, vee

__all__ = ["attitude"]


@njit(cache=True, error_model="numpy")
def attitude(r_b_n: np.ndarray, r_meas_b_n: np.ndarray, sd_rpy_rad: np.ndarray) -> tuple:
    """Innovation (3,) ``vee(R R_meas^T)``, H (3, N_STATES), R (3, 3) from the rpy sds."""
    y = vee(mm3(r_b_n, r_meas_b_n.T))
    h = np.zeros((3, N_STATES))
    for i in range(3):
        h[i, A0 + i] = 1.0
    r = np.zeros((3, 3))
    for i in range(3):
        r[i, i] = sd_rpy_rad[i] ** 2
    return y, h, r
