"""Trajectory stage: GNSS + AHRS/IMU -> pose with covariance (thesis 8.1, 9.4.1, 5.4, 13.1).

Methods: ``ahrs`` (:func:`ahrs.ahrs_trajectory`), ``polynomial``
(:func:`polynomial.polynomial_trajectory`), ``ekf`` and ``ekf-rts``
(:func:`ekf.ekf_trajectory`). :mod:`evaluate` compares a trajectory with a truth.
"""

from mobilemap.trajectory.ahrs import ahrs_trajectory
from mobilemap.trajectory.ekf import EkfConfig, ekf_forward, ekf_trajectory
from mobilemap.trajectory.evaluate import compare_trajectories
from mobilemap.trajectory.polynomial import polynomial_trajectory
from mobilemap.trajectory.rts import rts_smooth

__all__ = [
    "EkfConfig",
    "ahrs_trajectory",
    "compare_trajectories",
    "ekf_forward",
    "ekf_trajectory",
    "polynomial_trajectory",
    "rts_smooth",
]
