"""IMU-to-GNSS time offset from the data (trajectory.time_align): simulated truth, real drive."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import GnssFixes, ImuSamples
from mobilemap.sim.gnss import simulate_rtk
from mobilemap.sim.imu import simulate_imu
from mobilemap.sim.platform import build_motion
from mobilemap.sim.scenario import get_scenario
from mobilemap.trajectory.time_align import (
    apply_time_offset,
    estimate_imu_time_offset,
    estimate_velocity_lag,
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


def _track_fixes(lag_s: float, seed: int) -> GnssFixes:
    """4 Hz fixes of a winding track (1 cm noise) whose velocities lag by ``lag_s``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 300.0, 0.25)

    def pos(tt: np.ndarray) -> np.ndarray:  # m north, east
        return np.column_stack([60.0 * np.sin(tt / 20.0), 5.0 * tt + 30.0 * np.cos(tt / 13.0)])

    def vel(tt: np.ndarray) -> np.ndarray:
        return np.column_stack([3.0 * np.cos(tt / 20.0), 5.0 - 30.0 / 13.0 * np.sin(tt / 13.0)])

    p = pos(t) + rng.normal(0.0, 0.01, (t.size, 2))
    v = vel(t - lag_s) + rng.normal(0.0, 0.02, (t.size, 2))
    lat0 = 0.7
    m, n = frames.radii_of_curvature(lat0)
    return GnssFixes(
        t_gps_s=1e9 + t,
        lat_rad=lat0 + p[:, 0] / m,
        lon_rad=p[:, 1] / (n * np.cos(lat0)),
        h_m=np.zeros_like(t),
        vel_ned_mps=np.column_stack([v, np.zeros_like(t)]),
    )


@pytest.mark.parametrize(("lag", "seed"), [(0.125, 1), (0.0, 2), (0.3, 3)])
def test_velocity_lag_recovered(lag: float, seed: int) -> None:
    """The lag of averaged velocities is found from the positions, within 3 sd and 5 ms."""
    est = estimate_velocity_lag(_track_fixes(lag, seed))
    assert abs(est.lag_s - lag) < max(3.0 * est.sd_s, 0.002), est.summary()
    assert est.sd_s < 0.005
    assert est.significant() == (lag > 0)


def test_velocity_lag_needs_motion() -> None:
    """A platform at rest: nothing dates the velocities, a clear error."""
    g = _track_fixes(0.1, 4)
    still = dataclasses.replace(
        g,
        lat_rad=np.full(len(g), g.lat_rad[0]),
        lon_rad=np.full(len(g), g.lon_rad[0]),
        vel_ned_mps=np.zeros_like(g.vel_ned_mps),
    )
    with pytest.raises(EstimationError, match="moving windows"):
        estimate_velocity_lag(still)


@pytest.mark.slow
def test_real_drive_velocity_lag() -> None:
    """The drive's .pos velocities average the previous 0.25 s (realdata README): 0.125 s."""
    from mobilemap.io.rtklib import read_rtklib_pos

    est = estimate_velocity_lag(read_rtklib_pos(REAL / "gnss-imu-drive" / "gnss_1934_sf.pos").data)
    # measured: 127.7 ms, sd 0.4 ms
    assert 0.115 < est.lag_s < 0.14 and est.sd_s < 0.005, est.summary()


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
