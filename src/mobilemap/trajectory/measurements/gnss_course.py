"""Course over ground as a measurement of the heading of a wheeled platform (thesis 8.15-8.17).

The thesis computes the dead-reckoning heading ``theta = atan(dy / dx)`` of successive
positions (eq. 8.15) with its propagated error (8.16) and fuses it with the AHRS yaw weighted by
the variances (8.17). In the filter the same information is a measurement: the course of the
horizontal antenna velocity ``atan2(v_E, v_N)`` is the yaw of the body (no crab), with the sd of
the course ``sd_v / speed`` plus a crab allowance; the weighting of 8.17 is the Kalman gain.
The antenna's velocity is first moved to the navigation centre (minus ``R (omega x a)``): on
the simulated cart the roll vibration times the 1.1 m antenna height gives 0.07 m/s rms of
lateral antenna velocity, some 6 deg of course at 0.6 m/s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, N_STATES, mm3, mv3, skew, yaw_row

__all__ = ["gnss_course"]


@njit(cache=True, error_model="numpy")
def gnss_course(
    meas_ne_mps: np.ndarray,
    r_b_n: np.ndarray,
    sd_mps: float,
    crab_sd_rad: float,
    rate_b_radps: np.ndarray,
    lever_b_m: np.ndarray,
    sd_rate_b_radps: np.ndarray,
) -> tuple:
    """Innovation (1,), H (1, N_STATES), R (1, 1): body yaw minus the GNSS course.

    Parameters
    ----------
    meas_ne_mps : (2,) north, east antenna velocity, m/s (speed well above its sd)
    r_b_n : (3, 3) attitude
    sd_mps : sd of one horizontal velocity component
    crab_sd_rad : sd of the angle between the body x axis and the track (sideslip, mounting)
    rate_b_radps, lever_b_m, sd_rate_b_radps : (3,) bias-corrected body rate at the fix, rad/s,
        antenna lever arm, m, sd of that rate per axis, rad/s (its error reaches the course
        through the lever arm, as in :func:`~.gnss_velocity.gnss_velocity`)
    """
    rwl = mv3(r_b_n, np.cross(rate_b_radps, lever_b_m))
    vn = meas_ne_mps[0] - rwl[0]
    ve = meas_ne_mps[1] - rwl[1]
    speed = math.hypot(vn, ve)
    course = math.atan2(ve, vn)
    # the rate error through the lever arm, across the track
    rl = mm3(r_b_n, skew(lever_b_m))
    cn, ce = -ve / speed, vn / speed
    var_lever = 0.0
    for k in range(3):
        var_lever += ((cn * rl[0, k] + ce * rl[1, k]) * sd_rate_b_radps[k]) ** 2
    yaw = math.atan2(r_b_n[1, 0], r_b_n[0, 0])
    d = yaw - course
    d = (d + math.pi) % (2.0 * math.pi) - math.pi
    y = np.array([d])
    h = np.zeros((1, N_STATES))
    yr = yaw_row(r_b_n)
    for j in range(3):
        h[0, A0 + j] = yr[j]
    r = np.array([[(sd_mps**2 + var_lever) / speed**2 + crab_sd_rad**2]])
    return y, h, r
