"""GNSS antenna velocity ``v_ant = v + R (omega x a^b)``, 3D or horizontal only."""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, BG0, N_STATES, V0, mm3, mv3, skew

__all__ = ["gnss_velocity", "gnss_velocity_horizontal"]


@njit(cache=True, error_model="numpy")
def gnss_velocity(
    meas_ned_mps: np.ndarray,
    vel_ned_mps: np.ndarray,
    r_b_n: np.ndarray,
    rate_b_radps: np.ndarray,
    lever_b_m: np.ndarray,
    sd_mps: float,
    vertical_factor: float,
    sd_rate_b_radps: np.ndarray,
) -> tuple:
    """Innovation (3,), H (3, N_STATES), R (3, 3) of a 3D velocity (GNSS or HS receiver).

    ``rate_b_radps`` is the bias-corrected rate interpolated at the fix (vibration makes
    ``omega x a`` reach dm/s); its error, sd ``sd_rate_b_radps`` (3,) per body axis (sample
    noise and the interpolation error of a 2-8 Hz vibration between samples), enters R through
    the lever arm: ``(R [a x]) diag(sd^2) (R [a x])^T``. The vertical sd is
    ``vertical_factor * sd_mps``.
    """
    wl = np.cross(rate_b_radps, lever_b_m)
    rwl = mv3(r_b_n, wl)
    y = vel_ned_mps + rwl - meas_ned_mps
    h = np.zeros((3, N_STATES))
    sk = skew(rwl)
    rl = mm3(r_b_n, skew(lever_b_m))
    for i in range(3):
        h[i, V0 + i] = 1.0
        for j in range(3):
            h[i, A0 + j] = -sk[i, j]
            h[i, BG0 + j] = rl[i, j]
    r = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += rl[i, k] * rl[j, k] * sd_rate_b_radps[k] ** 2
            r[i, j] = acc
    r[0, 0] += sd_mps**2
    r[1, 1] += sd_mps**2
    r[2, 2] += (vertical_factor * sd_mps) ** 2
    return y, h, r


@njit(cache=True, error_model="numpy")
def gnss_velocity_horizontal(
    meas_ne_mps: np.ndarray,
    vel_ned_mps: np.ndarray,
    r_b_n: np.ndarray,
    rate_b_radps: np.ndarray,
    lever_b_m: np.ndarray,
    sd_mps: float,
    sd_rate_b_radps: np.ndarray,
) -> tuple:
    """Innovation (2,), H (2, N_STATES), R (2, 2) of a horizontal velocity (north, east).

    NMEA VTG gives course and speed over ground, no down component: the horizontal rows of
    :func:`gnss_velocity`. With the platform moving, the east/north split of the velocity
    observes the heading through the NHC and the velocity-attitude coupling.
    """
    y3, h3, r3 = gnss_velocity(
        np.array([meas_ne_mps[0], meas_ne_mps[1], 0.0]),
        vel_ned_mps,
        r_b_n,
        rate_b_radps,
        lever_b_m,
        sd_mps,
        1.0,
        sd_rate_b_radps,
    )
    return y3[:2].copy(), h3[:2].copy(), r3[:2, :2].copy()
