"""EKF+RTS on the simulated trailer survey (10.3, 3.3 m/s, AHRS aided by the RTK): honest attitude.

The inertial data are the AHRS's A1 output (interval means corrected by the AHRS filter's running
bias estimates). At trailer speed the non-holonomic constraint makes the pitch observable, so
the filter must integrate those samples as interval means and let the accelerometer bias wander
(``EkfConfig.ahrs_imu``); treated as raw point samples with a constant bias, the same data give
a pitch NEES of 5-20 per degree of freedom.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.pipeline.evaluate_step import truth_outages, truth_trajectory
from mobilemap.pipeline.trajectory_step import run_trajectory
from mobilemap.sim.motion import Motion
from mobilemap.sim.project import simulate_project
from mobilemap.trajectory.evaluate import errors_vs_truth


def _axis_nees(root: Path, options: dict[str, object] | None) -> dict[str, np.ndarray]:
    """Mean NEES per attitude axis (roll, pitch, yaw), all epochs and moving outside outages."""
    traj, _ = run_trajectory(root, method="ekf-rts", options=options)
    truth = truth_trajectory(root / "truth" / "trajectory.npz")
    e = errors_vs_truth(traj, truth)
    est = traj.select((traj.t_gps_s >= truth.t_gps_s[0]) & (traj.t_gps_s <= truth.t_gps_s[-1]))
    var = np.einsum("nii->ni", est.cov_rpy_rad2)
    z = e.rpy_rad**2 / var
    m = Motion.load(root / "truth" / "trajectory.npz")
    speed = np.interp(e.t_gps_s, m.t_gps_s, np.linalg.norm(m.vel_ned_mps, axis=1))
    inside = np.zeros(e.t_gps_s.size, dtype=bool)
    for a, b in truth_outages(root / "truth"):
        inside |= (e.t_gps_s >= a) & (e.t_gps_s <= b)
    moving = (speed > 0.3) & ~inside
    return {
        "all": z.mean(axis=0),
        "moving": z[moving].mean(axis=0),
        "att": np.array(np.nanmean(e.nees_att) / 3.0),
    }


@pytest.mark.slow
def test_trailer_attitude_nees_is_honest(tmp_path: Path) -> None:
    root = tmp_path / "trl"
    simulate_project(root, "trailer", seed=2, duration_s=200, camera=False, reference=False)
    new = _axis_nees(root, None)
    old = _axis_nees(root, {"ahrs_imu": False})
    print({k: np.round(v, 2) for k, v in new.items()}, {k: np.round(v, 2) for k, v in old.items()})
    # measured: 0.70 per dof (roll 0.38, pitch 1.01, yaw 0.73), moving pitch 1.02; before the
    # change 4.18 (pitch 10.9)
    assert 0.4 < float(new["att"]) < 1.6
    assert np.all(new["all"] < 2.0)
    assert new["moving"][1] < 2.0
    # the A1 samples taken as raw point samples with a constant bias: optimistic pitch
    assert old["all"][1] > 2.0 * new["all"][1]
