"""The simulated embedded filter of the AHRS (9.4.1, 10.1.2) and the "ahrs" method's covariance."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import EstimationError, ValidationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples
from mobilemap.trajectory.ahrs import ahrs_attitude_cov, ahrs_trajectory
from mobilemap.trajectory.embedded import compass_offset


def _static_inputs(
    yaw_rad: float, decl_rad: float, n: int = 400
) -> tuple[ImuSamples, AhrsSolution, GnssFixes]:
    """A static AHRS at 20 Hz, levelled, with a field whose magnetic heading is yaw - decl."""
    rng = np.random.default_rng(3)
    t = 1.0e9 + np.arange(n) * 0.05
    rpy = np.tile([0.01, -0.02, yaw_rad], (n, 1))
    # Earth field in NED (dip 64 deg), magnetic north at azimuth decl (east positive)
    dip = np.radians(64.0)
    b_n = 0.47 * np.array(
        [np.cos(dip) * np.cos(decl_rad), np.cos(dip) * np.sin(decl_rad), np.sin(dip)]
    )
    r = frames.rpy2dcm(rpy)
    mag = np.einsum("nji,j->ni", r, b_n) + rng.normal(0, 2e-3, (n, 3))
    acc = np.einsum("nji,j->ni", r, [0.0, 0.0, -9.81]) + rng.normal(0, 0.01, (n, 3))
    imu = ImuSamples(
        t_gps_s=t, gyro_radps=rng.normal(0, 1e-3, (n, 3)), accel_mps2=acc, mag_gauss=mag
    )
    ahrs = AhrsSolution(t_gps_s=t, rpy_rad=rpy)
    tg = t[::5]
    m = tg.size
    gnss = GnssFixes(
        t_gps_s=tg,
        lat_rad=np.full(m, np.radians(48.58)),
        lon_rad=np.full(m, np.radians(7.75)),
        h_m=np.full(m, 190.0),
        quality=np.full(m, int(FixQuality.RTK_FIXED), dtype=np.uint8),
    )
    return imu, ahrs, gnss


@pytest.mark.parametrize("yaw_deg, decl_deg", [(30.0, 2.0), (-170.0, -3.0), (179.0, 4.0)])
def test_compass_offset_recovers_declination(yaw_deg: float, decl_deg: float) -> None:
    imu, ahrs, _ = _static_inputs(np.radians(yaw_deg), np.radians(decl_deg))
    off = compass_offset(imu, ahrs)
    assert off is not None
    assert abs(np.degrees(frames.wrap_angle(off - np.radians(decl_deg)))) < 0.3


def test_compass_offset_without_field() -> None:
    imu, ahrs, _ = _static_inputs(0.3, 0.0)
    no_mag = ImuSamples(t_gps_s=imu.t_gps_s, gyro_radps=imu.gyro_radps, accel_mps2=imu.accel_mps2)
    assert compass_offset(no_mag, ahrs) is None


def test_attitude_cov_option_selection() -> None:
    imu, ahrs, gnss = _static_inputs(0.5, 0.0)
    # no raw inputs: "auto" falls back to the model
    tr = ahrs_trajectory(gnss, ahrs)
    np.testing.assert_allclose(tr.cov_rpy_rad2, ahrs_attitude_cov(tr.t_gps_s, gnss.t_gps_s))
    with pytest.raises(EstimationError, match="needs the AHRS's raw rates"):
        ahrs_trajectory(gnss, ahrs, attitude_cov="embedded")
    with pytest.raises(EstimationError, match="needs the AHRS's raw rates"):
        ahrs_trajectory(gnss, ahrs, imu=imu, attitude_cov="embedded")
    with pytest.raises(ValidationError, match="attitude_cov"):
        ahrs_trajectory(gnss, ahrs, attitude_cov="kalman")  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def boulevard(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mobilemap.sim.project import simulate_project

    root = tmp_path_factory.mktemp("embedded")
    simulate_project(root, "boulevard", seed=2, duration_s=150)
    return root


@pytest.mark.slow
def test_embedded_covariance_on_boulevard(boulevard: Path) -> None:
    from mobilemap.io.ahrs440 import read_ahrs440
    from mobilemap.io.truth import truth_trajectory
    from mobilemap.io.ubx import read_ubx
    from mobilemap.pipeline.trajectory_step import run_trajectory
    from mobilemap.trajectory.embedded import simulate_embedded_filter
    from mobilemap.trajectory.evaluate import compare_trajectories

    truth = truth_trajectory(boulevard / "truth" / "trajectory.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # no disagreement warning
        traj, _ = run_trajectory(boulevard, method="ahrs")
    model, _ = run_trajectory(boulevard, method="ahrs", options={"attitude_cov": "model"})
    np.testing.assert_array_equal(traj.rpy_rad, model.rpy_rad)
    assert not np.allclose(traj.cov_rpy_rad2, model.cov_rpy_rad2)
    emb_stats = compare_trajectories(traj, truth)["all"]
    # measured over seeds 1, 2, 3: 1.59, 0.83, 1.46 (the model: 0.76, 0.50, 0.86)
    assert 0.3 < emb_stats["nees_att"] < 3.0, emb_stats

    a = read_ahrs440(boulevard / "raw" / "ahrs.bin", week=1580, on_error="warn").data
    hs = read_ubx(boulevard / "raw" / "hs.ubx", week=1580, on_error="warn").data
    res = simulate_embedded_filter(a.imu, hs, a.solution)
    # seeds 1-3: rms roll/pitch 0.19-0.29 deg, yaw 0.59-0.76 deg
    assert res.agrees, res.summary()
    assert np.all(res.rms_diff_deg[:2] < 0.5) and res.rms_diff_deg[2] < 1.0
    assert np.all(res.max_diff_deg >= res.rms_diff_deg)
    # the covariance is that of the filter through time, not a constant
    sd_yaw = np.degrees(np.sqrt(res.cov_rpy_rad2[:, 2, 2]))
    spd = np.linalg.norm(
        np.stack([np.interp(res.t_gps_s, truth.t_gps_s, truth.vel_ned_mps[:, k]) for k in (0, 1)]),
        axis=0,
    )
    moving = spd > 0.3
    static_start = ~moving & (res.t_gps_s < res.t_gps_s[np.argmax(moving)])
    assert moving.sum() > 100 and static_start.sum() > 100
    assert abs(sd_yaw[moving].mean() - sd_yaw[static_start].mean()) > 0.01
    assert np.ptp(sd_yaw) / np.median(sd_yaw) > 0.05
    # yaw sigma bounded by the compass (10.1.2: never above 1.2 deg there), tilt below yaw
    assert 0.3 < np.median(sd_yaw) < 2.5
    sd_rp = np.degrees(np.sqrt(res.cov_rpy_rad2[:, [0, 1], [0, 1]]))
    assert np.all(np.median(sd_rp, axis=0) < np.median(sd_yaw))
    # the trajectory carries the simulated filter's covariance at the epochs it reached
    j = np.searchsorted(traj.t_gps_s, res.t_gps_s)
    ok = (j < len(traj)) & (traj.t_gps_s[np.clip(j, 0, len(traj) - 1)] == res.t_gps_s)
    assert ok.sum() > 0.9 * len(traj)
    np.testing.assert_allclose(traj.cov_rpy_rad2[j[ok]], res.cov_rpy_rad2[ok])


def test_trajectory_imu_selection(tmp_path: Path) -> None:
    """[raw] imu read as [sensors.imu] says: "csv" with a column map; errors for missing pieces."""
    from mobilemap.errors import ConfigError
    from mobilemap.pipeline.trajectory_logs import read_imu_log
    from mobilemap.project import ImuSensor

    imu, _, _ = _static_inputs(0.2, 0.0, n=50)
    table = np.column_stack([imu.t_gps_s, np.degrees(imu.gyro_radps), imu.accel_mps2 / 9.80665])
    (tmp_path / "raw").mkdir()
    np.savetxt(
        tmp_path / "raw" / "imu.csv",
        table,
        delimiter=",",
        fmt="%.9f",
        header="time,wx,wy,wz,fx,fy,fz",
        comments="",
    )
    cols = {"t": "time", "gx": "wx", "gy": "wy", "gz": "wz", "ax": "fx", "ay": "fy", "az": "fz"}
    units = {k: "deg/s" for k in ("gx", "gy", "gz")} | {k: "g" for k in ("ax", "ay", "az")}
    sensor = ImuSensor(format="csv", columns=cols, units=units)
    path = tmp_path / "raw" / "imu.csv"
    got = read_imu_log(path, None, sensor, "csv", 0.25, 1580)
    assert len(got) == 50
    np.testing.assert_allclose(got.t_gps_s, imu.t_gps_s + 0.25, atol=1e-6)
    np.testing.assert_allclose(got.gyro_radps, imu.gyro_radps, atol=1e-8)
    np.testing.assert_allclose(got.accel_mps2, imu.accel_mps2, atol=1e-7)
    with pytest.raises(ConfigError, match="columns"):
        read_imu_log(path, None, ImuSensor(), "csv", 0.0, 1580)
    with pytest.raises(ConfigError, match="not found"):
        read_imu_log(tmp_path / "raw" / "none.csv", None, sensor, "csv", 0.0, 1580)
    with pytest.raises(ConfigError, match="time tag"):
        read_imu_log(path, tmp_path / "x.tag", sensor, "rtklib-csv", 0.0, 1580)
    with pytest.raises(ConfigError, match="time tag"):
        read_imu_log(path, None, sensor, "rtklib-csv", 0.0, 1580)
    # the schema: "csv" without columns, columns with another format
    with pytest.raises(ValueError, match="columns"):
        ImuSensor(format="csv")
    with pytest.raises(ValueError, match="csv"):
        ImuSensor(format="rtklib-csv", columns=cols)


def test_imu_mounting_rotation_convention(tmp_path: Path) -> None:
    """mounting_rpy_deg: v^b = Rz(yaw) Ry(pitch) Rx(roll) v^imu, pinned on two mountings."""
    from mobilemap.records import ImuSamples
    from mobilemap.trajectory.mounting import imu2body, transposed_mounting_deg

    g = 9.80665
    imu = ImuSamples(
        t_gps_s=np.array([0.0, 0.01]),
        gyro_radps=np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.2]]),
        accel_mps2=np.array([[0.0, 0.0, g], [1.0, 0.0, g]]),
    )
    # z-up IMU at rest (specific force +g on its z) mounted upside down: body z down sees -g
    up = imu2body(imu, [180.0, 0.0, 0.0])
    np.testing.assert_allclose(up.accel_mps2[0], [0.0, 0.0, -g], atol=1e-12)
    np.testing.assert_allclose(up.gyro_radps[1], [0.0, 0.0, -0.2], atol=1e-12)
    # IMU x pointing to the body's right (yaw +90 deg): its x reading is the body's y
    right = imu2body(imu, [0.0, 0.0, 90.0])
    np.testing.assert_allclose(right.gyro_radps[0], [0.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(right.accel_mps2[1], [0.0, 1.0, g], atol=1e-12)
    np.testing.assert_array_equal(right.t_gps_s, imu.t_gps_s)
    with pytest.raises(ValidationError, match="3 finite angles"):
        imu2body(imu, [0.0, 90.0])
    # a mounting published as v^b = R(angles)^T v^imu (Groves' Euler_to_CTM): the realdata drive
    conv = transposed_mounting_deg([180.0, -6.79, 185.35])
    np.testing.assert_allclose(conv, [-179.36394952, 6.76028246, -174.61243248], atol=1e-7)
    groves = frames.rpy2dcm(np.deg2rad([180.0, -6.79, 185.35])).T
    np.testing.assert_allclose(frames.rpy2dcm(np.deg2rad(conv)), groves, atol=1e-12)
