"""The thesis' polynomial chain (8.1) end to end on simulated boulevard surveys, and bad input.

Seeds: the defaults of :class:`PolynomialSettings` were set while measuring the benchmark's
boulevard seeds 0-9 (``benchmarks/bench_trajectory.py``) and the seeds 13, 16, 26, 30 of
``tests/test_traj_outages.py`` (``gap_piece_s`` came from seed 30); the tests below use seeds
41, 42 and 43, which were not looked at while tuning.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import ConfigError, EstimationError, ValidationError
from mobilemap.project import PolynomialOptions, polynomial_options
from mobilemap.records import FixQuality
from mobilemap.sim.sensor_run import SensorRun, simulate_sensor_run
from mobilemap.trajectory import evaluate
from mobilemap.trajectory.polynomial import (
    PolynomialSettings,
    choose_degree,
    fit_multi_polynomial,
    polynomial_fit,
    split_by_residuals,
    split_track,
)

LEVER = (-0.2, 0.0, -1.1)
TEST_SEEDS = (41, 42)  # not used for tuning (see the module docstring)


@lru_cache(maxsize=2)
def _run(seed: int) -> SensorRun:
    return simulate_sensor_run(
        "boulevard", seed, duration_s=300.0, antenna_lever_arm_b_m=np.asarray(LEVER)
    )


def _h_rmse(tr, run: SensorRun) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    e = evaluate.errors_vs_truth(tr, run.truth)
    ins = evaluate.outage_mask(e.t_gps_s, [run.outage])
    h2 = e.pos_ned_m[:, 0] ** 2 + e.pos_ned_m[:, 1] ** 2
    return float(np.sqrt(h2[ins].mean())), float(np.sqrt(h2[~ins].mean()))


@pytest.mark.slow
@pytest.mark.parametrize("seed", TEST_SEEDS)
def test_chain_accuracy_outside_outages_and_report(seed: int) -> None:
    run = _run(seed)
    tr, rep = polynomial_fit(
        run.rtk.fixes,
        run.ahrs.solution,
        antenna_lever_arm_b_m=LEVER,
        hs=run.hs.fixes,
        imu=run.imu.samples,
    )
    ins, out = _h_rmse(tr, run)
    print(f"seed {seed}: h rmse inside {ins:.3f} m, outside {out:.3f} m; {rep.summary_lines()}")
    assert out <= 0.30  # issue 11 item 7 (measured 0.07-0.14 m)
    # the HS-to-RTK registration filled the outage (8.14), nothing was left unbridged
    assert len(rep.hs_filled) == 1 and rep.hs_filled[0][0] <= run.outage[0] + 0.5
    assert rep.unbridged == [] and rep.motion_source == "imu"
    # the static periods (the first and last minute of the survey) are constant pieces, inside
    # the true static periods
    m = run.motion
    t_mov = m.t_gps_s[m.moving]
    assert len(rep.static_intervals) >= 2
    for a, b in rep.static_intervals:
        assert b <= t_mov[0] + 0.05 or a >= t_mov[-1] - 0.05 or b - a < 30.0
    assert rep.static_intervals[0][1] > t_mov[0] - 10.0
    assert rep.static_intervals[-1][0] < t_mov[-1] + 10.0
    # the straight boulevard is split (one cubic over the moving part fits metres off)
    n_moving_pieces = int(np.sum(rep.degrees[:, 0] > 0))
    assert n_moving_pieces >= 10
    assert np.all(
        (rep.degrees[rep.degrees[:, 0] > 0] >= 3) & (rep.degrees[rep.degrees[:, 0] > 0] <= 5)
    )
    # the dead-reckoning heading is fused while moving (8.15-8.17): the yaw beats the AHRS's
    mov = np.interp(tr.t_gps_s, m.t_gps_s, m.moving.astype(float)) > 0.5
    sd_yaw = np.degrees(np.sqrt(tr.cov_rpy_rad2[:, 2, 2]))
    yt = frames.slerp_rpy(tr.t_gps_s, run.truth.t_gps_s, run.truth.rpy_rad)[:, 2]
    ya = frames.slerp_rpy(tr.t_gps_s, run.ahrs.solution.t_gps_s, run.ahrs.solution.rpy_rad)[:, 2]
    out_mov = mov & ~evaluate.outage_mask(tr.t_gps_s, [run.outage])

    def rms_deg(y: np.ndarray, sel: np.ndarray) -> float:
        return float(np.degrees(np.sqrt(np.mean(frames.wrap_angle(y[sel] - yt[sel]) ** 2))))

    e_fused, e_ahrs = rms_deg(tr.rpy_rad[:, 2], out_mov), rms_deg(ya, out_mov)
    print(f"yaw rmse moving outside the outage: fused {e_fused:.2f}, AHRS {e_ahrs:.2f} deg")
    assert e_fused < 0.7 * e_ahrs and np.median(sd_yaw[out_mov]) < 0.8


@pytest.mark.slow
def test_thesis_steps_each_help() -> None:
    run = _run(TEST_SEEDS[0])
    args = (run.rtk.fixes, run.ahrs.solution)
    full = polynomial_fit(*args, antenna_lever_arm_b_m=LEVER, hs=run.hs.fixes, imu=run.imu.samples)
    no_hs = polynomial_fit(*args, antenna_lever_arm_b_m=LEVER, imu=run.imu.samples)
    # the old chain: eq. 8.7 on the geometry alone, no residual split, one degree
    geometric = polynomial_fit(
        *args,
        antenna_lever_arm_b_m=LEVER,
        hs=run.hs.fixes,
        imu=run.imu.samples,
        settings=PolynomialSettings(residual_split_sigma=1e9, use_yaw_segments=False, max_degree=3),
    )
    e_full, e_nohs, e_geo = (_h_rmse(x[0], run) for x in (full, no_hs, geometric))
    print(f"inside/outside: full {e_full}, no HS {e_nohs}, geometric split only {e_geo}")
    assert no_hs[1].bridged and not no_hs[1].hs_filled  # 8.13 bridge without HS
    assert e_full[1] < 0.5 * e_geo[1]  # the residual split is what follows the speed changes
    assert e_full[0] < 5.0 and e_nohs[0] < 10.0


def test_straight_track_with_stops_is_split() -> None:
    """A straight track with a stop and speed changes: eq. 8.7 on the geometry never splits it,
    the polynomial-of-time version does and fits to the noise."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 120.0, 0.1)
    speed = np.interp(t, [0, 10, 20, 40, 45, 60, 70, 90, 100, 120], [0, 0, 3, 3, 0, 0, 5, 1, 4, 4])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * 0.1)])
    xy = np.stack([s * 0.8, s * 0.6], -1) + rng.normal(0, 0.01, (t.size, 2))
    sd = np.full(t.size, 0.01)
    assert split_track(xy, sd) == [0, t.size - 1]
    brk = split_by_residuals(t, xy, sd, degree=3, threshold=4.0, min_points=10)
    assert len(brk) > 4
    tb = np.append(t[brk[:-1]], t[-1] + 1e-9)
    w = np.full(t.size, 1e4)
    k = choose_degree(t, xy[:, 0], w, 5, min_degree=3, t_breaks=tb)
    coef, tbb, s0 = fit_multi_polynomial(t, xy[:, 0], w, tb, k)
    assert 3 <= k <= 5
    assert s0 < 2.0  # sigma0 of unit weight near 1: the fit is at the noise level
    # a static piece (degree 0) is constant and its neighbour starts at zero slope
    deg = [0] + [3] * (len(tb) - 2)
    coef0, _, _ = fit_multi_polynomial(t, xy[:, 0], w, tb, deg)
    assert np.all(coef0[0, 1:] == 0) and coef0[1, 1] == pytest.approx(0.0, abs=1e-9)


def test_bad_input() -> None:
    run = _run(TEST_SEEDS[0])
    g, a = run.rtk.fixes, run.ahrs.solution
    # a repeated epoch is dropped and counted
    dup = g.concatenate([g.select(slice(0, 1)), g])
    _, rep = polynomial_fit(dup, a, antenna_lever_arm_b_m=LEVER)
    assert rep.n_duplicates == 1
    # non-monotonic times are refused by the container, with the row
    with pytest.raises(ValidationError, match="row"):
        g.replace(t_gps_s=g.t_gps_s[::-1].copy())
    # no overlap of the AHRS with the fixes
    late = a.replace(t_gps_s=a.t_gps_s + 1e4)
    with pytest.raises(EstimationError, match="do not overlap"):
        polynomial_fit(g, late)
    # too few fixes
    with pytest.raises(EstimationError, match="valid GNSS fixes"):
        polynomial_fit(g.select(slice(0, 5)), a)
    # a gap without HS and without AHRS velocities is reported as left to the fit
    no_vel = a.replace(vel_ned_mps=np.full_like(a.vel_ned_mps, np.nan))
    _, rep = polynomial_fit(g, no_vel, antenna_lever_arm_b_m=LEVER)
    assert len(rep.unbridged) == 1 and not rep.bridged
    o = run.outage
    assert rep.unbridged[0][0] <= o[0] + 0.5 and rep.unbridged[0][1] >= o[1] - 0.5
    only_single = g.replace(quality=np.full(len(g), int(FixQuality.SINGLE), dtype=np.int8))
    tr = polynomial_fit(only_single, a)[0]  # no reference fix: runs, all moving
    assert np.all(np.isfinite(tr.lat_rad))


def test_options_mirror_settings_and_refuse_bad_values() -> None:
    s_fields = {f.name: f.default for f in dataclasses.fields(PolynomialSettings)}
    o_fields = {k: v.default for k, v in PolynomialOptions.model_fields.items()}
    assert s_fields == o_fields
    st = PolynomialSettings(**polynomial_options({"max_degree": 4}).model_dump())
    assert st.max_degree == 4 and st.min_degree == 3
    with pytest.raises(ConfigError, match="max_piece"):
        polynomial_options({"max_piece": 10.0})  # unknown key (the name is max_piece_s)
    with pytest.raises(ConfigError, match="residual_split_sigma"):
        polynomial_options({"residual_split_sigma": -1.0})
    with pytest.raises(ConfigError, match="below min_degree"):
        polynomial_options({"min_degree": 4, "max_degree": 3})
    with pytest.raises(ConfigError, match="must be a table"):
        polynomial_options(3)


@pytest.mark.slow
def test_pipeline_reads_polynomial_options(tmp_path: Path) -> None:
    """``[options.trajectory.polynomial]`` reaches the method through run_trajectory; a bad key
    stops it with the key's name; the project's raw/hs.ubx is registered (8.14)."""
    from mobilemap.pipeline.trajectory_step import run_trajectory
    from mobilemap.sim.project import simulate_project

    simulate_project(tmp_path, "boulevard", seed=43, duration_s=120)
    fused, _ = run_trajectory(tmp_path, method="polynomial")
    raw, _ = run_trajectory(
        tmp_path, method="polynomial", options={"polynomial": {"fuse_dr_heading": False}}
    )
    from mobilemap.io.ahrs440 import read_ahrs440
    from mobilemap.project import load_project

    cfg = load_project(tmp_path)
    sol = read_ahrs440(tmp_path / (cfg.raw.ahrs or "raw/ahrs.bin"), week=cfg.gps_week).data
    ya = frames.slerp_rpy(raw.t_gps_s, sol.solution.t_gps_s, sol.solution.rpy_rad)[:, 2]
    assert np.max(np.abs(frames.wrap_angle(raw.rpy_rad[:, 2] - ya))) < 1e-9  # AHRS yaw kept
    assert np.max(np.abs(frames.wrap_angle(fused.rpy_rad[:, 2] - ya))) > np.radians(0.1)
    with pytest.raises(ConfigError, match="polynomial.*max_piece"):
        run_trajectory(tmp_path, method="polynomial", options={"polynomial": {"max_piece": 5}})
