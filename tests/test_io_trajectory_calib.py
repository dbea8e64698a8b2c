"""Trajectory CSV and calibration TOML: exact contract and round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import ConfigError, ParseError
from mobilemap.io.calibration_toml import read_calibration_toml, write_calibration_toml
from mobilemap.io.trajectory_csv import (
    TRAJECTORY_COLUMNS,
    read_trajectory_csv,
    write_trajectory_csv,
)
from mobilemap.records import Calibration, Trajectory

HEADER = (
    "t_gps_s,lat_deg,lon_deg,h_m,vn_mps,ve_mps,vd_mps,roll_deg,pitch_deg,yaw_deg,"
    "sd_n_m,sd_e_m,sd_d_m,sd_roll_deg,sd_pitch_deg,sd_yaw_deg,cov_ne_m2"
)


def _traj(n: int = 40, with_cov: bool = True) -> Trajectory:
    rng = np.random.default_rng(2)
    yaw = np.linspace(-np.pi, 3 * np.pi, n)  # crosses the wrap several times
    yaw[1] = np.deg2rad(179.999999999)  # rounds to 180.00000000 -> must be written as -180
    sd = rng.uniform(0.01, 0.1, (n, 3))
    cov = np.zeros((n, 3, 3))
    cov[:, [0, 1, 2], [0, 1, 2]] = sd**2
    # north-east correlation (a track along a diagonal): the CSV's cov_ne_m2
    rho = rng.uniform(-0.9, 0.9, n)
    cov[:, 0, 1] = cov[:, 1, 0] = rho * sd[:, 0] * sd[:, 1]
    sda = np.deg2rad(rng.uniform(0.01, 0.5, (n, 3)))
    cova = np.zeros((n, 3, 3))
    cova[:, [0, 1, 2], [0, 1, 2]] = sda**2
    return Trajectory(
        t_gps_s=1.4e9 + np.arange(n) * 0.01,
        lat_rad=np.deg2rad(48.8 + rng.normal(0, 1e-4, n)),
        lon_rad=np.deg2rad(2.3 + rng.normal(0, 1e-4, n)),
        h_m=rng.normal(80, 1, n),
        vel_ned_mps=rng.normal(0, 3, (n, 3)),
        rpy_rad=np.column_stack([rng.normal(0, 0.05, (n, 2)), yaw]),
        cov_pos_ned_m2=cov if with_cov else None,
        cov_rpy_rad2=cova if with_cov else None,
        method="rts",
    )


def test_trajectory_csv_header_and_round_trip(tmp_path: Path) -> None:
    tr = _traj()
    p = tmp_path / "trajectory-rts.csv"
    write_trajectory_csv(p, tr)
    lines = p.read_text().splitlines()
    assert lines[0] == HEADER and ",".join(TRAJECTORY_COLUMNS) == HEADER
    assert len(lines) == 41
    yaw_col = np.array([float(r.split(",")[9]) for r in lines[1:]])
    assert np.all((yaw_col >= -180.0) & (yaw_col < 180.0))
    assert lines[2].split(",")[9] == "-180.00000000"
    assert len(lines[1].split(",")[1].split(".")[1]) == 12
    res = read_trajectory_csv(p)
    back = res.data
    assert back.method == "rts" and res.report.records == 40
    np.testing.assert_allclose(back.t_gps_s, tr.t_gps_s, rtol=0, atol=5e-7)
    np.testing.assert_allclose(back.lat_rad, tr.lat_rad, rtol=0, atol=np.deg2rad(5e-11))
    np.testing.assert_allclose(back.vel_ned_mps, tr.vel_ned_mps, atol=5e-6)
    dyaw = np.angle(np.exp(1j * (back.rpy_rad[:, 2] - tr.rpy_rad[:, 2])))
    assert np.abs(dyaw).max() < np.deg2rad(1e-8)
    np.testing.assert_allclose(back.cov_pos_ned_m2, tr.cov_pos_ned_m2, rtol=2e-5, atol=0)
    np.testing.assert_allclose(back.cov_rpy_rad2, tr.cov_rpy_rad2, rtol=2e-5, atol=0)
    # the text is a fixed point of read/write
    write_trajectory_csv(tmp_path / "again.csv", back)
    assert (tmp_path / "again.csv").read_text() == p.read_text()


def test_trajectory_csv_empty_sd_is_nan(tmp_path: Path) -> None:
    p = tmp_path / "truth.csv"
    write_trajectory_csv(p, _traj(5, with_cov=False))
    row = p.read_text().splitlines()[1].split(",")
    assert row[10:] == [""] * 7
    back = read_trajectory_csv(p).data
    assert np.isnan(back.cov_pos_ned_m2).all() and np.isnan(back.cov_rpy_rad2).all()


def test_trajectory_csv_horizontal_ellipse(tmp_path: Path) -> None:
    """cov_ne_m2 alone gives the horizontal ellipse; a file written before it reads as 0."""
    tr = _traj(12)
    p = tmp_path / "t.csv"
    write_trajectory_csv(p, tr)
    back = read_trajectory_csv(p).data
    c2 = back.cov_pos_ned_m2[:, :2, :2]
    np.testing.assert_allclose(c2, tr.cov_pos_ned_m2[:, :2, :2], rtol=2e-5, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(c2) > 0)  # a valid ellipse, correlated
    assert np.abs(back.cov_pos_ned_m2[:, 0, 1]).max() > 1e-4
    # the same file without the column (older writer): diagonal, no error
    old = tmp_path / "old.csv"
    old.write_text("\n".join(r.rsplit(",", 1)[0] for r in p.read_text().splitlines()) + "\n")
    back_old = read_trajectory_csv(old).data
    assert np.all(back_old.cov_pos_ned_m2[:, 0, 1] == 0.0)
    np.testing.assert_allclose(
        np.diagonal(back_old.cov_pos_ned_m2, axis1=1, axis2=2),
        np.diagonal(tr.cov_pos_ned_m2, axis1=1, axis2=2),
        rtol=2e-5,
    )
    # an empty cov_ne_m2 beside known sigmas: the position covariance is unknown
    rows = p.read_text().splitlines()
    rows[1] = rows[1].rsplit(",", 1)[0] + ","
    (tmp_path / "hole.csv").write_text("\n".join(rows) + "\n")
    hole = read_trajectory_csv(tmp_path / "hole.csv").data
    assert np.isnan(hole.cov_pos_ned_m2[0]).all() and np.isfinite(hole.cov_pos_ned_m2[1]).all()


@pytest.mark.parametrize("with_cov", [True, False])
def test_trajectory_csv_fields_as_formatted_one_by_one(tmp_path: Path, with_cov: bool) -> None:
    """Each field is its column's ``%`` format of the value alone (``np.char.mod``, the writer's
    earlier way), empty where the value is not finite: NaN, infinities, -0.0 mixed in."""
    from mobilemap.io import trajectory_csv as tc

    tr = _traj(30, with_cov=with_cov)
    tr.vel_ned_mps[3] = [np.nan, np.inf, -np.inf]
    tr.vel_ned_mps[4, 0] = -0.0
    tr.h_m[5] = -1e-9  # rounds to -0.000000
    p = tmp_path / "t.csv"
    write_trajectory_csv(p, tr)
    rows = p.read_text(encoding="ascii").splitlines()[1:]
    cols = [
        tr.t_gps_s,
        np.rad2deg(tr.lat_rad),
        np.rad2deg(tr.lon_rad),
        tr.h_m,
        *tr.vel_ned_mps.T,
        np.rad2deg(tr.rpy_rad[:, 0]),
        np.rad2deg(tr.rpy_rad[:, 1]),
        tc._yaw_deg(tr.rpy_rad[:, 2]),
        *tc._diag_sd(tr.cov_pos_ned_m2).T,
        *np.rad2deg(tc._diag_sd(tr.cov_rpy_rad2)).T,
        tr.cov_pos_ned_m2[:, 0, 1],
    ]
    expected = [
        np.where(np.isfinite(c), np.char.mod(f, np.asarray(c, dtype=float)), "")
        for f, c in zip(tc._FORMATS, cols, strict=True)
    ]
    assert rows == [",".join(r) for r in zip(*expected, strict=True)]
    assert rows[3].split(",")[4:7] == ["", "", ""]
    assert rows[4].split(",")[4].startswith("-0.0")
    assert rows[5].split(",")[3] == "-0.000000"


def test_trajectory_csv_missing_column(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(HEADER.replace(",sd_yaw_deg", "") + "\n")
    with pytest.raises(ParseError, match="sd_yaw_deg"):
        read_trajectory_csv(p)


def _cal(camera: bool) -> Calibration:
    return Calibration(
        boresight_rad=(np.deg2rad(0.12), np.deg2rad(-0.4), np.deg2rad(179.9)),
        sd_boresight_rad=(np.deg2rad(0.01), np.deg2rad(0.01), np.deg2rad(0.02)),
        lever_arm_m=(0.31, -0.02, -0.75),
        sd_lever_arm_m=(0.005, 0.005, 0.01),
        antenna_lever_arm_m=(0.0, -0.05, -0.65),
        sd_antenna_lever_arm_m=(0.01, 0.01, 0.02),
        scanner_latency_s=0.0123,
        sd_scanner_latency_s=0.002,
        camera_boresight_rad=(0.01, 0.02, 0.03) if camera else None,
        sd_camera_boresight_rad=(0.001, 0.001, 0.001) if camera else None,
        camera_lever_arm_m=(0.1, 0.2, 0.3) if camera else None,
        sd_camera_lever_arm_m=(0.01, 0.01, 0.01) if camera else None,
    )


@pytest.mark.parametrize("camera", [False, True])
def test_calibration_round_trip(tmp_path: Path, camera: bool) -> None:
    cal = _cal(camera)
    p = tmp_path / "calibration.toml"
    write_calibration_toml(p, cal, comment="from targets\nsession 2")
    text = p.read_text()
    assert text.startswith("# from targets\n# session 2\n")
    for section in ("[boresight]", "[lever_arm]", "[antenna_lever_arm]", "[time]"):
        assert section in text
    assert ("[camera_boresight]" in text) is camera
    assert "omega_deg = 0.12" in text
    back = read_calibration_toml(p)
    np.testing.assert_allclose(back.boresight_rad, cal.boresight_rad, rtol=1e-15)
    assert back.lever_arm_m == cal.lever_arm_m
    assert back.antenna_lever_arm_m == cal.antenna_lever_arm_m
    assert back.scanner_latency_s == cal.scanner_latency_s
    if camera:
        np.testing.assert_allclose(back.camera_boresight_rad, cal.camera_boresight_rad)
        assert back.camera_lever_arm_m == cal.camera_lever_arm_m
    else:
        assert back.camera_boresight_rad is None


def test_calibration_missing_key_and_section(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    write_calibration_toml(p, _cal(False))
    text = p.read_text()
    (tmp_path / "k.toml").write_text(text.replace("sd_phi_deg", "sd_phi"))
    with pytest.raises(ConfigError, match=r"k\.toml: \[boresight\] lacks key 'sd_phi_deg'"):
        read_calibration_toml(tmp_path / "k.toml")
    (tmp_path / "s.toml").write_text(text.replace("[time]", "[timing]"))
    with pytest.raises(ConfigError, match=r"s\.toml: section \[time\] missing"):
        read_calibration_toml(tmp_path / "s.toml")
    (tmp_path / "n.toml").write_text(text.replace("sd_x_m = 0.005", "sd_x_m = -1.0"))
    with pytest.raises(ConfigError, match="negative"):
        read_calibration_toml(tmp_path / "n.toml")
