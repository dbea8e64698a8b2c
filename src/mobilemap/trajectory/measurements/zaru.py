"""Zero angular rate at rest: the window-mean gyro reading is the bias plus the Earth rate."""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import BG0, N_STATES, mtv3

__all__ = ["zaru"]


@njit(cache=True, error_model="numpy")
def zaru(
    bias_b_radps: np.ndarray,
    mean_rate_b_radps: np.ndarray,
    r_b_n: np.ndarray,
    w_ie_n_radps: np.ndarray,
    sd_radps: float,
) -> tuple:
    """Innovation (3,) ``b_g - (mean rate - R^T omega_ie)``, H (3, N_STATES), R (3, 3).

    ``mean_rate_b_radps`` is the raw rate averaged over a window at rest and ``sd_radps`` the
    sd of that mean (the angle random walk over the window's length). The attitude term of the
    Earth rate (15 deg/h times the attitude error) is negligible beside it.
    """
    y = bias_b_radps - (mean_rate_b_radps - mtv3(r_b_n, w_ie_n_radps))
    h = np.zeros((3, N_STATES))
    for i in range(3):
        h[i, BG0 + i] = 1.0
    return y, h, np.eye(3) * sd_radps**2
