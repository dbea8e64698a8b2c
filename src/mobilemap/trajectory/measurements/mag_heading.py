"""Magnetic heading with its bias state (uncalibrated iron, declination), thesis 9.4.1.2."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, MB, N_STATES, dcm2rpy, yaw_row

__all__ = ["mag_heading_measurement", "tilt_heading"]


@njit(cache=True, error_model="numpy")
def tilt_heading(m_b: np.ndarray, roll: float, pitch: float, declination_rad: float) -> float:
    """Tilt-compensated heading (eq. 4.5) of the body field ``m_b``, plus the declination, rad."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    hx = m_b[0] * cp + m_b[1] * sr * sp + m_b[2] * cr * sp
    hy = m_b[1] * cr - m_b[2] * sr
    a = math.atan2(-hy, hx) + declination_rad
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy")
def mag_heading_measurement(
    r_b_n: np.ndarray, m_b: np.ndarray, bias_rad: float, declination_rad: float, sd_rad: float
) -> tuple:
    """Innovation (1,) ``yaw + b_mag - psi_mag``, H (1, N_STATES), R (1, 1)."""
    rpy = dcm2rpy(r_b_n)
    psi = tilt_heading(m_b, rpy[0], rpy[1], declination_rad)
    d = rpy[2] + bias_rad - psi
    d = (d + math.pi) % (2.0 * math.pi) - math.pi
    h = np.zeros((1, N_STATES))
    yr = yaw_row(r_b_n)
    for j in range(3):
        h[0, A0 + j] = yr[j]
    h[0, MB] = 1.0
    return np.array([d]), h, np.array([[sd_rad**2]])
