"""Trajectory stage: GNSS + AHRS/IMU -> pose with covariance (thesis 8.1, 9.4.1, 5.4, 13.1).

Methods: ``ahrs`` (:func:`ahrs.ahrs_trajectory`), ``polynomial``
(:func:`polynomial.polynomial_trajectory`), ``ekf`` and ``ekf-rts``
(:func:`ekf.ekf_trajectory`). :mod:`evaluate` compares a trajectory with a truth.

Each function has one import path, its module's; the package imports none of them, so that a
command loads only the methods it runs.
"""
