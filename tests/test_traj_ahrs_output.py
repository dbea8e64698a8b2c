"""The error model of the AHRS's own output (A1 packets) that the filter assumes (issue 11.3/11.5).

The simulated AHRS440 corrects its A1 rates with its running gyro bias estimate, which its
compass and course updates move about; :class:`~mobilemap.trajectory.ekf_config.EkfConfig`
models the excess heading wander as ``ahrs_imu_yaw_rw_dpsqrts`` on top of the angle random walk.
It was sized on ``simulate_project`` surveys (see that attribute's docstring); checked here on
``simulate_sensor_run`` boulevard runs 51 and 54, other realisations (that generator draws the
motion and the sensors in another order), against the simulator's truth: the integrated z-rate
error over 10 s scatters more than the angle random walk alone allows, and about as much as the
two together (run 51: 0.35 deg, against 0.24 deg of angle random walk and 0.47 modelled).
"""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory.ekf_config import EkfConfig

LEVER = np.array([-0.2, 0.0, -1.1])


def _z_rate_error(seed: int) -> tuple[np.ndarray, float]:
    """A1 z-rate minus the true rate averaged over each output interval, (M,) rad/s; dt, s."""
    run = simulate_sensor_run("boulevard", seed, duration_s=150.0, antenna_lever_arm_b_m=LEVER)
    a1, m = run.ahrs.imu, run.motion
    t, tm = a1.t_gps_s, m.t_gps_s
    dt = float(np.median(np.diff(t)))
    w = m.omega_ib_b_radps[:, 2]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(tm))])
    ok = (t - dt > tm[0]) & (t < tm[-1])
    true_mean = (np.interp(t[ok], tm, cum) - np.interp(t[ok] - dt, tm, cum)) / dt
    return a1.gyro_radps[ok, 2] - true_mean, dt


@pytest.mark.parametrize("seed", [51, 54])
def test_a1_heading_wander_matches_the_filter_model(seed: int) -> None:
    err, dt = _z_rate_error(seed)
    ang = np.cumsum(err) * dt
    n = int(round(10.0 / dt))
    sd10 = float(np.std(ang[n:] - ang[:-n]))
    cfg = EkfConfig()
    arw = np.radians(cfg.gyro_arw_dpsh / 60.0)
    rw = np.radians(cfg.ahrs_imu_yaw_rw_dpsqrts)
    model_arw = arw * np.sqrt(10.0)
    model_all = np.hypot(arw, rw) * np.sqrt(10.0)
    # more than the angle random walk explains, about as much as the modelled total
    assert sd10 > 1.3 * model_arw, (np.degrees(sd10), np.degrees(model_arw))
    assert 0.6 * model_all < sd10 < 1.5 * model_all, (np.degrees(sd10), np.degrees(model_all))
