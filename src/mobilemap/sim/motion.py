"""The true motion of the platform's navigation centre, sampled densely: the simulator's spine.

Every sensor model of :mod:`mobilemap.sim` samples this one container, so that all recorded
logs describe the same motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.records import ArrayContainer, Trajectory, column


@dataclass(frozen=True, eq=False, kw_only=True)
class Motion(ArrayContainer):
    """True kinematics of the navigation centre (the AHRS/IMU), on a uniform time grid.

    Attributes
    ----------
    t_gps_s : (N,) s, GPS time.
    lat_rad, lon_rad, h_m : (N,) geodetic WGS84 position, ellipsoidal height.
    pos_ned_m : (N, 3) m, position in the local NED frame at (lat0, lon0, h0).
    vel_ned_mps : (N, 3) m/s, velocity in the local navigation frame at the current position.
    acc_ned_mps2 : (N, 3) m/s^2, kinematic acceleration in NED.
    rpy_rad : (N, 3) rad, roll, pitch, yaw; ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)``.
    omega_ib_b_radps : (N, 3) rad/s, angular rate of the body w.r.t. inertial space, body axes
        (what an ideal gyro reads; includes Earth rate and transport rate).
    f_b_mps2 : (N, 3) m/s^2, specific force in body axes (what an ideal accelerometer reads).
    moving : (N,) bool, whether the platform is in motion (False in static periods).
    """

    t_gps_s: np.ndarray = column(np.float64, unit="s")
    lat_rad: np.ndarray = column(np.float64, unit="rad")
    lon_rad: np.ndarray = column(np.float64, unit="rad")
    h_m: np.ndarray = column(np.float64, unit="m")
    pos_ned_m: np.ndarray = column(np.float64, (3,), "m")
    vel_ned_mps: np.ndarray = column(np.float64, (3,), "m/s")
    acc_ned_mps2: np.ndarray = column(np.float64, (3,), "m/s^2")
    rpy_rad: np.ndarray = column(np.float64, (3,), "rad")
    omega_ib_b_radps: np.ndarray = column(np.float64, (3,), "rad/s")
    f_b_mps2: np.ndarray = column(np.float64, (3,), "m/s^2")
    moving: np.ndarray = column(np.bool_)
    lat0_rad: float = 0.0
    lon0_rad: float = 0.0
    h0_m: float = 0.0

    def to_trajectory(self, method: str = "truth") -> Trajectory:
        """The motion as a :class:`~mobilemap.records.Trajectory` (no covariance: it is exact)."""
        return Trajectory(
            t_gps_s=self.t_gps_s,
            lat_rad=self.lat_rad,
            lon_rad=self.lon_rad,
            h_m=self.h_m,
            vel_ned_mps=self.vel_ned_mps,
            rpy_rad=self.rpy_rad,
            method=method,
        )
