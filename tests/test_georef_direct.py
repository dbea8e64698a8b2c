"""Direct georeferencing (eq. 7.14): truth reproduction on a simulated survey, conventions."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.georef import OutputFrame, georeference, georeference_cloud
from mobilemap.georef.direct import georeference_rows
from mobilemap.georef.interpolate import pose_at, traj_table
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.records import Calibration, Motion, ScanShots, Trajectory
from mobilemap.sim.project import simulate_project


@pytest.fixture(scope="module")
def survey(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("georef_survey")
    simulate_project(out, "boulevard", seed=5, duration_s=90)
    m = Motion.load(out / "truth" / "trajectory.npz")
    traj = m.to_trajectory()
    z = np.load(out / "truth" / "shots_scanner.npz")
    shots = ScanShots(
        shot_id=z["shot_id"],
        column_id=z["column_id"],
        xyz_s_m=z["xyz_true_s_m"],
        h_angle_rad=z["h_true_rad"],
        v_angle_rad=z["v_true_rad"],
        range_m=z["range_true_m"],
        intensity=z["intensity"],
        t_gps_s=z["t_gps_s"],
        sd_t_s=np.full(z["shot_id"].size, 0.001),
    )
    with gzip.open(Path(out) / "truth" / "shots.csv.gz", "rt") as f:
        truth = np.loadtxt(f, delimiter=",", skiprows=1, usecols=range(6))
    cal = read_calibration_toml(out / "truth" / "calibration.toml")
    return {"traj": traj, "shots": shots, "truth": truth, "cal": cal, "motion": m}


def test_truth_reproduced_within_1e6_m(survey: dict[str, object]) -> None:
    traj, shots, truth, cal = (survey[k] for k in ("traj", "shots", "truth", "cal"))
    assert isinstance(shots, ScanShots) and isinstance(traj, Trajectory)
    assert isinstance(cal, Calibration) and isinstance(truth, np.ndarray)
    cloud, rep = georeference_cloud(
        shots, traj, cal, crs="EPSG:2154", method="linear", missing_cov="zero", chunk_size=30_000
    )
    assert rep.n_points == int((~shots.is_zero).sum()) == len(cloud)
    assert rep.n_zero == int(truth[:, 5].sum())
    assert rep.n_untimed == rep.n_outside == 0
    row = truth[cloud.shot_id.astype(np.int64)]
    np.testing.assert_array_equal(row[:, 0], cloud.shot_id)
    assert np.all(row[:, 5] == 0)
    err = np.abs(cloud.xyz_m - row[:, 2:5])
    # the truth CSV is written with 1e-7 m: 1e-6 m leaves room for its rounding only
    assert err.max() < 1e-6, err.max(axis=0)
    # Hermite interpolation departs from the linear truth but by micrometres only
    cloud_h, _ = georeference_cloud(shots, traj, cal, crs="EPSG:2154", missing_cov="zero")
    d = np.abs(cloud_h.xyz_m - row[:, 2:5]).max()
    assert 1e-6 < d < 1e-3
    # zero shots are not points, but the shot ids keep them
    assert not np.isin(np.flatnonzero(shots.is_zero), cloud.shot_id.astype(np.int64)).any()
    assert rep.n_zero_neighbour == int(cloud.zero_neighbour.sum()) > 0
    assert rep.resolution.profiles_per_s > 0 and np.isfinite(rep.resolution.r_h_m)


def test_chunking_and_kernel_match_numpy_reference(survey: dict[str, object]) -> None:
    traj, shots, cal = survey["traj"], survey["shots"], survey["cal"]
    assert isinstance(shots, ScanShots) and isinstance(traj, Trajectory)
    assert isinstance(cal, Calibration)
    a = georeference(shots, traj, cal, chunk_size=7_777)
    b = georeference(shots, traj, cal)
    np.testing.assert_array_equal(a.xyz_ecef_m, b.xyz_ecef_m)
    np.testing.assert_array_equal(a.index, np.flatnonzero(~shots.is_zero))
    # numpy reference of eq. 7.14 through pose_at
    sel = a.index[::97]
    pose = pose_at(traj, shots.t_gps_s[sel])
    lb = shots.xyz_s_m[sel] @ frames.boresight2dcm(*cal.boresight_rad).T + np.asarray(
        cal.lever_arm_m
    )
    ln = np.einsum("nij,nj->ni", pose.r_b_n, lb)
    c_n_e = np.swapaxes(frames.dcm_ecef2ned(pose.lat_rad, pose.lon_rad), 1, 2)
    ref = pose.ecef_m() + np.einsum("nij,nj->ni", c_n_e, ln)
    np.testing.assert_allclose(a.xyz_ecef_m[::97], ref, rtol=0, atol=1e-8)


def test_untimed_and_outside_shots_are_counted(survey: dict[str, object]) -> None:
    traj, shots, cal = survey["traj"], survey["shots"], survey["cal"]
    assert isinstance(shots, ScanShots) and isinstance(traj, Trajectory)
    assert isinstance(cal, Calibration)
    t = shots.t_gps_s.copy()
    ret = np.flatnonzero(~shots.is_zero)
    t[ret[:5]] = np.nan
    t[ret[5:8]] = traj.t_gps_s[-1] + 10.0
    s2 = shots.replace(t_gps_s=t)
    res = georeference(s2, traj, cal, include_zero=True)
    assert (res.n_untimed, res.n_outside) == (5, 3)
    assert len(res) == len(shots) - 8
    cloud, rep = georeference_cloud(s2, traj, cal, crs="ecef", missing_cov="zero")
    assert rep.n_points == ret.size - 8
    np.testing.assert_array_equal(np.sort(rep.skipped_shot_id), shots.shot_id[ret[:8]])


def _static_traj(yaw: float) -> Trajectory:
    t = np.array([0.0, 1.0]) + 1.4e9
    lat, lon = np.deg2rad(45.0), np.deg2rad(3.0)
    return Trajectory(
        t_gps_s=t,
        lat_rad=np.full(2, lat),
        lon_rad=np.full(2, lon),
        h_m=np.full(2, 100.0),
        vel_ned_mps=np.zeros((2, 3)),
        rpy_rad=np.tile([0.0, 0.0, yaw], (2, 1)),
    )


def test_yaw_90_forward_lands_east() -> None:
    """Pins R_b^n, the boresight and eq. 7.14 together: body x ahead, heading 90 deg -> East."""
    traj = _static_traj(np.pi / 2)
    cal = Calibration(boresight_rad=(0.0, 0.0, 0.0), lever_arm_m=(0.0, 0.0, 0.0))
    tab = traj_table(traj)
    p = georeference_rows(tab, np.array([1.4e9 + 0.5]), np.array([[10.0, 0.0, 0.0]]), cal)
    enu = OutputFrame.enu(traj.lat_rad[0], traj.lon_rad[0], 100.0)
    from mobilemap.georef.output import ecef2output

    xyz, _ = ecef2output(p, None, enu)
    np.testing.assert_allclose(xyz[0], [10.0, 0.0, 0.0], atol=1e-9)
    # the sim's GX frame has z up: omega = 180 deg turns scanner z up into body z down (up)
    cal_gx = Calibration(boresight_rad=(np.pi, 0.0, 0.0), lever_arm_m=(1.0, 0.0, -2.0))
    p = georeference_rows(tab, np.array([1.4e9]), np.array([[0.0, 5.0, 3.0]]), cal_gx)
    xyz, _ = ecef2output(p, None, enu)
    # scanner (0, 5, 3) -> body (0, -5, -3); lever (1, 0, -2): body (1, -5, -5);
    # yaw 90: body x -> East, body y -> South, body z (down) -> Down
    np.testing.assert_allclose(xyz[0], [1.0, 5.0, 5.0], atol=1e-9)
