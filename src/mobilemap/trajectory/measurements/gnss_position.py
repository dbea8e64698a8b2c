"""GNSS antenna position: ``r_ant = r + R a^b`` plus the time-correlated GNSS error state."""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, GE0, N_STATES, P0, mv3, skew

__all__ = ["gnss_position"]


@njit(cache=True, error_model="numpy")
def gnss_position(
    meas_ned_m: np.ndarray,
    r_b_n: np.ndarray,
    lever_b_m: np.ndarray,
    ge_m: np.ndarray,
    sd_m: np.ndarray,
    correlated_fraction: float,
) -> tuple:
    """Innovation, H (3, N_STATES), R (3, 3) of one position fix.

    Parameters
    ----------
    meas_ned_m : (3,) m, the fix's NED offset from the nominal navigation-centre position
    r_b_n : (3, 3) attitude; lever_b_m : (3,) antenna in the body frame, m
    ge_m : (3,) m, current estimate of the correlated GNSS error
    sd_m : (3,) m, the fix's NED sigmas; correlated_fraction : share of their variance that
        the correlated state carries (the rest is white)
    """
    cl = mv3(r_b_n, lever_b_m)
    y = cl + ge_m - meas_ned_m
    h = np.zeros((3, N_STATES))
    sk = skew(cl)
    for i in range(3):
        h[i, P0 + i] = 1.0
        h[i, GE0 + i] = 1.0
        for j in range(3):
            h[i, A0 + j] = -sk[i, j]
    r = np.zeros((3, 3))
    for i in range(3):
        r[i, i] = (1.0 - correlated_fraction) * sd_m[i] ** 2 + 1e-6
    return y, h, r
