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

from mobilemap.io.truth import truth_outages, truth_trajectory
from mobilemap.pipeline.trajectory_step import run_trajectory
from mobilemap.records import Motion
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


def _pooled_nees(roots: list[Path], method: str) -> tuple[float, float]:
    """NEES per degree of freedom of position and attitude pooled over the projects."""
    pos, att = [], []
    for root in roots:
        traj, _ = run_trajectory(root, method=method)  # type: ignore[arg-type]
        e = errors_vs_truth(traj, truth_trajectory(root / "truth" / "trajectory.npz"))
        pos.append(e.nees_pos)
        att.append(e.nees_att)
    return (
        float(np.nanmean(np.concatenate(pos)) / 3.0),
        float(np.nanmean(np.concatenate(att)) / 3.0),
    )


@pytest.mark.slow
def test_trailer_nees_pooled_over_seeds(tmp_path: Path) -> None:
    """Honest covariance over canopy outages, pooled over three short trailer surveys.

    Seeds 1, 5 and 6 (one 24-38 s RTK outage each): before the AHRS re-aiding noise and the
    GNSS-speed ZUPT veto the smoothed position NEES was 2.4, 2.6 and 2.1 per dof (pooled 2.35),
    the attitude 1.2, 1.5 and 1.5; measured after: position 0.95, 1.40, 1.31, attitude 0.97,
    1.29, 0.79 (forward filter 0.8-1.8 and 0.8-1.2).
    """
    roots = []
    for seed in (1, 5, 6):
        root = tmp_path / f"trl{seed}"
        simulate_project(root, "trailer", seed=seed, duration_s=200, camera=False, reference=False)
        roots.append(root)
    for method, hi in (("ekf-rts", 1.7), ("ekf", 1.8)):
        pos, att = _pooled_nees(roots, method)
        print(method, round(pos, 2), round(att, 2))
        assert 0.5 < pos < hi, (method, pos)
        assert 0.5 < att < 1.6, (method, att)


def test_fix_speed_for_the_zupt_veto() -> None:
    """VTG-only horizontal velocity is used; without velocity, the fixes' displacement."""
    from mobilemap.records import GnssFixes
    from mobilemap.trajectory.ekf_measurements import _fix_speed

    t = 1.0e9 + np.arange(50) * 0.1
    north_m = 0.3 * (t - t[0])  # 0.3 m/s due north
    lat = np.radians(48.58) + north_m / 6.366e6
    vel = np.full((50, 3), np.nan)
    vel[:, 0], vel[:, 1] = 0.3, 0.0
    fixes = GnssFixes(t_gps_s=t, lat_rad=lat, lon_rad=np.full(50, 0.13), h_m=np.full(50, 190.0))
    with_vtg = GnssFixes(
        t_gps_s=t, lat_rad=lat, lon_rad=np.full(50, 0.13), h_m=np.full(50, 190.0), vel_ned_mps=vel
    )
    assert np.allclose(_fix_speed(with_vtg), 0.3)
    sp = _fix_speed(fixes)
    assert np.all(np.isfinite(sp)) and np.allclose(sp, 0.3, rtol=0.01)
