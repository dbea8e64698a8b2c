"""End to end: run_trajectory on a simulated project, every method against the truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.pipeline.trajectory_step import METHODS, run_trajectory
from mobilemap.records import Trajectory
from mobilemap.trajectory import evaluate


@pytest.mark.slow
def test_project_methods_against_truth(tmp_path: Path) -> None:
    from mobilemap.sim.project import simulate_project

    simulate_project(tmp_path, "boulevard", seed=1, duration_s=150)
    tz = np.load(tmp_path / "truth" / "trajectory.npz")
    truth = Trajectory(
        t_gps_s=tz["t_gps_s"],
        lat_rad=tz["lat_rad"],
        lon_rad=tz["lon_rad"],
        h_m=tz["h_m"],
        rpy_rad=tz["rpy_rad"],
        vel_ned_mps=tz["vel_ned_mps"],
    )
    res = {}
    for method in METHODS:
        traj, csv_path = run_trajectory(tmp_path, method=method)
        assert csv_path.exists() and csv_path.name == f"trajectory-{method}.csv"
        assert (tmp_path / "products" / f"trajectory-{method}.npz").exists()
        res[method] = evaluate.compare_trajectories(traj, truth)["all"]
    print({k: (round(v["rmse_h_m"], 3), round(v["nees_pos"], 2)) for k, v in res.items()})
    # the smoothed GNSS/INS solution beats the AHRS-only method by a margin, in position and
    # heading, and its position covariance is honest
    assert res["ekf-rts"]["rmse_h_m"] < 0.6 * res["ahrs"]["rmse_h_m"]
    assert res["ekf-rts"]["rmse_v_m"] < 0.2 * res["ahrs"]["rmse_v_m"]
    assert res["ekf-rts"]["rmse_yaw_deg"] < res["ahrs"]["rmse_yaw_deg"]
    # raw/hs.ubx aids the filter through the 35 s RTK outage of this project (without it:
    # 3.4 m forward, 0.43 m smoothed); the smoother ties the outage to the fixes after it,
    # which are RTK single then float for 35 s (errors ~0.3 m): here it is within a few cm of
    # the forward filter rather than better
    assert res["ekf"]["rmse_h_m"] < 0.4
    assert res["ekf-rts"]["rmse_h_m"] < 0.3
    assert res["ekf-rts"]["rmse_h_m"] < 1.25 * res["ekf"]["rmse_h_m"]
    assert 0.3 < res["ekf-rts"]["nees_pos"] < 3.0
