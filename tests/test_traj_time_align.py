"""IMU-to-GNSS time offset from the data (trajectory.time_align): simulated truth, real drive."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from mobilemap.errors import EstimationError
from mobilemap.records import GnssFixes, ImuSamples
from mobilemap.sim.gnss import simulate_rtk
from mobilemap.sim.imu import simulate_imu
from mobilemap.sim.platform import build_motion
from mobilemap.sim.scenario import get_scenario
from mobilemap.trajectory.time_align import (
    apply_time_offset,
    estimate_imu_time_offset,
    retime_gnss_velocity,
)
from realdata import REAL

LEVER = (-0.2, 0.0, -1.0)


@lru_cache(maxsize=2)
def _winding_run(seed: int) -> tuple[ImuSamples, GnssFixes]:
    """A trailer on a winding road (20-60 m straights, 30-90 deg curves of 15 m radius), 240 s."""
    sc = get_scenario("trailer", duration_s=240.0)
    motion_cfg = dataclasses.replace(
        sc.motion,
        static_start_s=20.0,
        static_end_s=10.0,
        straight_length_m=(20.0, 60.0),
        curve_radius_m=15.0,
    )
    sc = dataclasses.replace(sc, motion=motion_cfg)
    rng = np.random.default_rng(seed)
    m = build_motion(sc, rng)
    imu = simulate_imu(m, rng).samples
    rtk = simulate_rtk(m, rng, rate_hz=10.0, antenna_lever_arm_b_m=np.array(LEVER))
    return imu, rtk.fixes


# seeds 1 and 2 test the estimator; nothing was tuned on them (the defaults were set on the
# real drive)
@pytest.mark.parametrize(("seed", "late_s"), [(1, 0.137), (2, -0.31)])
def test_offset_recovered_on_simulated_data(seed: int, late_s: float) -> None:
    imu, gnss = _winding_run(seed)
    late = dataclasses.replace(imu, t_gps_s=imu.t_gps_s + late_s)
    est = estimate_imu_time_offset(late, gnss, lever_arm_b_m=LEVER)
    err = est.offset_s + late_s
    # the IMU stamped late_s late needs -late_s; the sd must cover the error
    assert abs(err) < 0.015, est.summary()
    assert 0 < est.sd_s < 0.02
    assert abs(err) < 4.0 * est.sd_s + 1e-3, est.summary()
    assert est.correlation > 0.9
    assert not est.drift_applied
    fixed = apply_time_offset(late, est)
    np.testing.assert_allclose(fixed.t_gps_s - imu.t_gps_s, err, atol=1e-6)


def test_drift_recovered_on_simulated_data() -> None:
    """A clock 1000 ppm fast (an IMU counter not scaled to GPS): 60 ms late at the start,
    300 ms after 240 s."""
    imu, gnss = _winding_run(1)
    t0 = imu.t_gps_s[0]
    stamped = imu.t_gps_s + 0.06 + 1000e-6 * (imu.t_gps_s - t0)
    est = estimate_imu_time_offset(
        dataclasses.replace(imu, t_gps_s=stamped), gnss, drift_window_s=40.0, lever_arm_b_m=LEVER
    )
    assert est.drift_applied, est.summary()
    assert est.drift == pytest.approx(-1000e-6, abs=300e-6)
    back = est.correct(stamped)
    assert np.max(np.abs(back - imu.t_gps_s)) < 0.04


def test_no_turns_is_an_error() -> None:
    imu, gnss = _winding_run(1)
    straight = imu.t_gps_s < imu.t_gps_s[0] + 25.0  # the static start and the ramp
    part = imu.select(straight)
    with pytest.raises(EstimationError, match="heading-change intervals"):
        estimate_imu_time_offset(part, gnss)


def test_velocity_lag_retimed() -> None:
    """Velocities averaged over the last 2 lag: the one reported at t + lag is that of t."""
    t = np.arange(0.0, 10.0, 0.25)
    v_true = np.column_stack([np.sin(t), np.cos(t), 0.1 * t])
    lag = 0.125
    reported = np.column_stack([np.sin(t - lag), np.cos(t - lag), 0.1 * (t - lag)])
    g = GnssFixes(
        t_gps_s=t,
        lat_rad=np.zeros_like(t),
        lon_rad=np.zeros_like(t),
        h_m=np.zeros_like(t),
        vel_ned_mps=reported,
    )
    out = retime_gnss_velocity(g, lag)
    ok = np.all(np.isfinite(out.vel_ned_mps), axis=1)
    assert ok[:-1].all() and not ok[-1]  # nothing after the last fix to re-time from
    # linear interpolation of a sine sampled at 4 Hz: within 0.01
    np.testing.assert_allclose(out.vel_ned_mps[ok], v_true[ok], atol=0.01)
    assert np.abs(reported[ok] - v_true[ok]).max() > 0.1  # the lag mattered


@pytest.mark.slow
def test_real_drive_offset() -> None:
    """The car drive: the IMU stamps are about 0.26 s late in our time base (0.138 s of
    stamping after the tag opens plus the published 0.125 s logging delay)."""
    from mobilemap.io.rtklib import read_imu_csv_rtklib, read_rtklib_pos
    from mobilemap.trajectory.mounting import imu2body, transposed_mounting_deg

    d = REAL / "gnss-imu-drive"
    gnss = read_rtklib_pos(d / "gnss_1934_sf.pos").data
    raw = read_imu_csv_rtklib(d / "imu_1934.csv").data
    imu = imu2body(raw, transposed_mounting_deg([180.0, -6.79, 185.35]))
    est = estimate_imu_time_offset(imu, gnss, lever_arm_b_m=(0.0, -0.05, 0.0))
    # measured: -0.256 s, sd 0.003 s, correlation 0.999, drift not significant
    assert -0.28 < est.offset_s < -0.23, est.summary()
    assert est.sd_s < 0.01
    assert est.correlation > 0.95
    # the vertical is levelled from the data: the raw IMU axes (upside down) match as well
    raw_est = estimate_imu_time_offset(raw, gnss, lever_arm_b_m=(0.0, -0.05, 0.0))
    assert raw_est.offset_s == pytest.approx(est.offset_s, abs=0.01)
