"""One platform run with its sensors, in memory: motion, RTK, HS receiver, IMU, AHRS, truth.

What the trajectory tests and benchmarks need without writing a project folder. The draws follow
one generator in a fixed order (motion, outage, RTK, HS, IMU, AHRS), so a seed names one run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.records import Motion, Trajectory
from mobilemap.sim.ahrs_filter import AhrsSim, simulate_ahrs
from mobilemap.sim.gnss import GnssSim, simulate_hs, simulate_rtk
from mobilemap.sim.imu import ImuSim, simulate_imu
from mobilemap.sim.platform import build_motion
from mobilemap.sim.scenario import get_scenario

__all__ = ["SensorRun", "simulate_sensor_run"]


@dataclass(frozen=True)
class SensorRun:
    """A simulated run: the true motion, each sensor's simulation and the RTK outage."""

    motion: Motion
    rtk: GnssSim
    hs: GnssSim
    imu: ImuSim
    ahrs: AhrsSim
    truth: Trajectory
    outage: tuple[float, float]


def simulate_sensor_run(
    scenario_name: str,
    seed: int,
    *,
    duration_s: float,
    antenna_lever_arm_b_m: np.ndarray,
    outage_offsets_s: tuple[float, float] | None = None,
    outage_range_s: tuple[float, float] = (20.0, 90.0),
    imu_rate_hz: float = 100.0,
) -> SensorRun:
    """Simulate a run with one RTK outage.

    Parameters
    ----------
    scenario_name : "boulevard" or "trailer"
    seed : int
    duration_s : float, s, static periods included
    antenna_lever_arm_b_m : (3,) m
    outage_offsets_s : (start, end), optional
        Outage in seconds after the first epoch; default: a length drawn uniformly in
        ``outage_range_s`` (at most half the moving span), placed at random in the moving part.
    imu_rate_hz : raw IMU rate, Hz
    """
    sc = get_scenario(scenario_name, duration_s=duration_s)
    rng = np.random.default_rng(seed)
    m = build_motion(sc, rng)
    if outage_offsets_s is None:
        mov_t = m.t_gps_s[m.moving]
        length = float(rng.uniform(*outage_range_s))
        length = min(length, 0.5 * float(mov_t[-1] - mov_t[0]))
        lo, hi = mov_t[0] + 10.0, max(mov_t[-1] - length - 10.0, mov_t[0] + 10.0)
        start = float(rng.uniform(lo, hi))
        outage = (start, start + length)
    else:
        t0 = float(m.t_gps_s[0])
        outage = (t0 + outage_offsets_s[0], t0 + outage_offsets_s[1])
    masked = (m.t_gps_s >= outage[0]) & (m.t_gps_s <= outage[1])
    rtk = simulate_rtk(m, rng, masked=masked, antenna_lever_arm_b_m=antenna_lever_arm_b_m)
    hs = simulate_hs(m, rng, antenna_lever_arm_b_m=antenna_lever_arm_b_m)
    raw = simulate_imu(m, rng, rate_hz=imu_rate_hz)
    ah = simulate_ahrs(m, raw, hs, rng)
    return SensorRun(m, rtk, hs, raw, ah, m.to_trajectory(), outage)
