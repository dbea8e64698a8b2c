"""Course over ground as a measurement of the heading of a wheeled platform (thesis 8.15-8.17).

The thesis computes the dead-reckoning heading ``theta = atan(dy / dx)`` of successive
positions (eq. 8.15) with its propagated error (8.16) and fuses it with the AHRS yaw weighted by
the variances (8.17). In the filter the same information is a measurement: the course of the
horizontal antenna velocity ``atan2(v_E, v_N)`` is the yaw of the body (no crab), with the sd of
the course ``sd_v / speed`` plus a crab allowance; the weighting of 8.17 is the Kalman gain.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, N_STATES, yaw_row

__all__ = ["gnss_course"]


@njit(cache=True, error_model="numpy")
def gnss_course(
    meas_ne_mps: np.ndarray, r_b_n: np.ndarray, sd_mps: float, crab_sd_rad: float
) -> tuple:
    """Innovation (1,), H (1, N_STATES), R (1, 1): body yaw minus the GNSS course.

    Parameters
    ----------
    meas_ne_mps : (2,) north, east velocity, m/s (speed well above its sd)
    r_b_n : (3, 3) attitude
    sd_mps : sd of one horizontal velocity component
    crab_sd_rad : sd of the angle between the body x axis and the track (sideslip, mounting)
    """
    speed = math.hypot(meas_ne_mps[0], meas_ne_mps[1])
    course = math.atan2(meas_ne_mps[1], meas_ne_mps[0])
    yaw = math.atan2(r_b_n[1, 0], r_b_n[0, 0])
    d = yaw - course
    d = (d + math.pi) % (2.0 * math.pi) - math.pi
    y = np.array([d])
    h = np.zeros((1, N_STATES))
    yr = yaw_row(r_b_n)
    for j in range(3):
        h[0, A0 + j] = yr[j]
    r = np.array([[(sd_mps / speed) ** 2 + crab_sd_rad**2]])
    return y, h, r
