"""The compiled forward loop of the GNSS/INS filter against the same loop run in Python.

On the first 60 s of motion of the real car drive (``../shared/realdata/gnss-imu-drive``), with
its GNSS velocities, ZUPT at the start and NHC: the numba kernel and its ``py_func`` must give
the same trajectory and covariances to rounding. Also the measurement models' Jacobians
against finite differences of their innovations.
"""

from __future__ import annotations

import numpy as np
import pytest

from drive_fixture import DRIVE, LEVER_ARM_B_M, load_drive
from mobilemap.trajectory import ekf
from mobilemap.trajectory.ekf_kernel import run_forward
from mobilemap.trajectory.measurements.geometry import A0, N_STATES, V0, exp_so3
from mobilemap.trajectory.measurements.gnss_course import gnss_course
from mobilemap.trajectory.measurements.gnss_position import gnss_position
from mobilemap.trajectory.measurements.gnss_velocity import (
    gnss_velocity,
    gnss_velocity_horizontal,
)
from mobilemap.trajectory.measurements.nhc import nhc

needs_real = pytest.mark.skipif(not DRIVE.exists(), reason="realdata not available")


@needs_real
def test_compiled_loop_matches_python() -> None:
    d = load_drive()
    t0 = float(d.gnss.t_gps_s[0])
    imu = d.imu.select(d.imu.t_gps_s < t0 + 70.0)  # 35 s parked, then the pull-away
    gnss = d.gnss.select(d.gnss.t_gps_s < t0 + 70.0)
    cfg = ekf.EkfConfig(antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125)
    prep = ekf._prepare(gnss, imu, None, None, None, cfg)
    fast = ekf._ekf_forward_compiled(prep)
    slow = ekf._ekf_forward_compiled(prep, kernel=run_forward.py_func)
    assert fast.n_updates == slow.n_updates
    assert fast.n_updates["gnss_pos"] > 100 and fast.n_updates["zupt"] > 100
    assert fast.n_updates["nhc"] > 50
    m = 6.4e6
    assert np.max(np.abs(fast.lat_rad - slow.lat_rad)) * m < 1e-6
    assert np.max(np.abs(fast.lon_rad - slow.lon_rad)) * m < 1e-6
    assert np.max(np.abs(fast.vel_ned_mps - slow.vel_ned_mps)) < 1e-8
    assert np.max(np.abs(fast.p_post - slow.p_post)) < 1e-10
    assert np.array_equal(fast.reset, slow.reset)


def _jac(fun, n: int = 19, eps: float = 1e-6) -> np.ndarray:
    """Central differences of ``fun(x)`` over the error state ``x`` (n,)."""
    cols = []
    for k in range(n):
        dx = np.zeros(n)
        dx[k] = eps
        cols.append((fun(dx) - fun(-dx)) / (2 * eps))
    return np.stack(cols, axis=-1)


def test_measurement_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(11)  # any seed: an identity, not a tuning
    r0 = exp_so3(rng.normal(size=3) * 0.5)
    v0 = np.array([8.0, -3.0, 0.2])
    lever = np.array([0.3, -0.2, -0.8])
    rate = np.array([0.1, -0.05, 0.3])
    meas_v = v0 + r0 @ np.cross(rate, lever) + 0.05
    sel = np.r_[V0 : V0 + 3, A0 : A0 + 3]

    # errors are estimate minus truth: v_hat = v + dv, R_hat = (I + [psi x]) R; the rate error
    # is not differentiated here (its column is checked by the position lever-arm identity)
    def r_of(x: np.ndarray) -> np.ndarray:
        return exp_so3(x[A0 : A0 + 3]) @ r0

    models = [
        lambda v, r: gnss_velocity(meas_v, v, r, rate, lever, 0.1, 1.0, np.zeros(3)),
        lambda v, r: gnss_velocity_horizontal(meas_v[:2], v, r, rate, lever, 0.1, np.zeros(3)),
        lambda v, r: nhc(v, r, np.zeros(3), 0.1, 0.1, np.zeros((N_STATES, N_STATES))),
        lambda v, r: gnss_course(meas_v[:2], r, 0.1, 0.0, np.zeros(3), lever, np.zeros(3)),
        lambda v, r: gnss_position(np.ones(3), r, lever, np.zeros(3), np.ones(3), 0.5),
    ]
    for model in models:
        _, h, _ = model(v0, r0)
        num = _jac(lambda x, model=model: model(v0 + x[V0 : V0 + 3], r_of(x))[0])
        np.testing.assert_allclose(num[:, sel], h[:, sel], atol=1e-6)


@needs_real
def test_heading_held_at_rest_and_horizontal_velocities_used() -> None:
    d = load_drive()
    t0 = float(d.gnss.t_gps_s[0])
    imu = d.imu.select(d.imu.t_gps_s < t0 + 70.0)  # 35 s parked, then the pull-away
    gnss = d.gnss.select(d.gnss.t_gps_s < t0 + 70.0)
    # NMEA-like fixes: horizontal velocity only (NaN down) must still be observed
    vel = gnss.vel_ned_mps.copy()
    vel[:, 2] = np.nan
    gnss_h = gnss.replace(vel_ned_mps=vel)
    cfg = ekf.EkfConfig(antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125)
    fwd = ekf.ekf_forward(gnss_h, imu, config=cfg)
    assert fwd.n_updates["gnss_vel"] > 100
    assert fwd.n_updates["zaru"] > 10
    # parked: the yaw does not wander with the gyro noise; its sd does not grow
    yaw = np.arctan2(fwd.r_b_n[:, 1, 0], fwd.r_b_n[:, 0, 0])
    park = (fwd.t_gps_s > t0 + 5.0) & (
        fwd.t_gps_s < t0 + 15.0
    )  # held there (then GNSS speed noise)
    assert np.ptp(yaw[park]) < np.radians(0.01)
    sd_yaw = np.sqrt(fwd.p_post[park, 8, 8])
    assert sd_yaw[-1] <= sd_yaw[0] * 1.01
    free = ekf.ekf_forward(
        gnss_h,
        imu,
        config=ekf.EkfConfig(
            antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125, rest_attitude_hold=False
        ),
    )
    yaw_free = np.arctan2(free.r_b_n[:, 1, 0], free.r_b_n[:, 0, 0])
    assert np.ptp(yaw_free[park]) > np.ptp(yaw[park])  # the hold is what keeps it still
