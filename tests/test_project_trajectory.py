"""project.toml for the trajectory stage: [sensors.<gnss>], [sensors.imu], [options.trajectory]."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import ConfigError
from mobilemap.project import (
    EKF_OPTION_KEYS,
    ImuSensor,
    TrajectoryOptions,
    load_project,
    trajectory_options,
)
from mobilemap.records import ImuSamples
from mobilemap.trajectory.ekf_config import EkfConfig
from mobilemap.trajectory.mounting import level_at_rest
from mobilemap.trajectory.platform import PLATFORMS
from realdata import REAL

DRIVE = REAL / "gnss-imu-drive"

# the project of ../shared/checks/08-trajectory.py for the real drive (without the outages)
DRIVE_TOML = """
version = 1
name = "gnss-imu-drive"
gps_week = 2374
leap_seconds = 18

[crs]
output = "EPSG:4979"

[raw]
rtk = "raw/gnss.pos"
imu = "raw/imu_1934.csv"
imu_tag = "raw/imu_1934.csv.tag"

[sensors.rtk]
format = "rtklib"
lever_arm_m = [0.0, -0.05, 0.0]

[sensors.imu]
format = "rtklib-csv"
mounting_rpy_deg = [MOUNTING]
time_offset_s = "auto"

[options.trajectory]
platform = "car"
"""
MOUNTING = "-179.36394952, 6.76028246, -174.61243248"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "project.toml"
    p.write_text(text.replace("MOUNTING", MOUNTING))
    return p


def test_drive_project_loads(tmp_path: Path) -> None:
    cfg = load_project(_write(tmp_path, DRIVE_TOML))
    assert cfg.sensors.rtk is not None and cfg.sensors.rtk.format == "rtklib"
    assert cfg.sensors.rtk.lever_arm_m == (0.0, -0.05, 0.0)
    imu = cfg.sensors.imu
    assert imu is not None and imu.format == "rtklib-csv" and imu.time_offset_s == "auto"
    assert imu.mounting_rpy_deg == pytest.approx((-179.36394952, 6.76028246, -174.61243248))
    opts = cfg.trajectory_options()
    assert opts.platform == "car" and opts.method is None and opts.velocity_lag_s == "auto"


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        (
            "[options.trajectory]\nnhcc = true",
            "[options.trajectory] nhcc: unknown key (did you mean nhc?)",
        ),
        ("[options.trajectory]\nplatfrom = 'car'", "did you mean platform?"),
        (
            "[options.trajectory]\nimu_to_body_rpy_deg = [0, 0, 0]",
            "now [sensors.imu] mounting_rpy_deg",
        ),
        ("[options.trajectory]\nplatform = 'bike'", "[options.trajectory] platform"),
        ("[options.trajectory]\ngate_chi2 = -1", "[options.trajectory] gate_chi2"),
        ("[options.trajectory]\nvelocity_lag_s = 'x'", "[options.trajectory] velocity_lag_s"),
        ("[options]\ntrajectory = 3", "[options.trajectory] must be a table"),
        ("[sensors.imu]\nmountig_rpy_deg = [0, 0, 0]", "did you mean mounting_rpy_deg?"),
        ("[sensors.imu]\ntime_offset_s = 'later'", "[sensors.imu] time_offset_s"),
        ("[sensors.imu]\nmounting_rpy_deg = [0, 0]", "mounting_rpy_deg: expected 3 finite numbers"),
        ("[sensors.imu]\nformat = 'csv'", "needs columns"),
        ("[sensors.rtk]\nlever_arm = [0, 0, 0]", "did you mean lever_arm_m?"),
        ("[sensors.rtk]\nlever_arm_m = [0, 0, nan]", "lever_arm_m: expected 3 finite numbers"),
        ("[raw]\nimu_format = 'csv'", "now [sensors.imu] format"),
    ],
)
def test_bad_keys_named_at_load(tmp_path: Path, table: str, needle: str) -> None:
    text = "version = 1\ngps_week = 2374\n" + table + "\n"
    with pytest.raises(ConfigError) as err:
        load_project(_write(tmp_path, text))
    assert needle in str(err.value)
    assert "TypeError" not in str(err.value)


def test_ekf_overrides_map_onto_ekf_config() -> None:
    """Every override key of [options.trajectory] is a field of EkfConfig (or its unit twin),
    every platform preset builds a filter configuration."""
    values: dict[str, object] = {}
    for k in EKF_OPTION_KEYS:
        ann = str(TrajectoryOptions.model_fields[k].annotation)
        if "bool" in ann:
            values[k] = True
        elif k == "heading_source":
            values[k] = "gnss"
        elif k == "gnss_correlated_fraction":
            values[k] = 0.5
        else:
            values[k] = 2.0
    over = trajectory_options(values).ekf_overrides()
    assert over["mag_declination_rad"] == pytest.approx(math.radians(2.0))
    assert "mag_declination_deg" not in over
    cfg = EkfConfig(**over)
    assert cfg.gate_chi2 == 2.0 and cfg.nhc is True
    for name, preset in PLATFORMS.items():
        assert isinstance(EkfConfig(**preset.ekf), EkfConfig), name
    assert PLATFORMS["handheld"].ekf["nhc"] is False and PLATFORMS["car"].ekf["nhc"] is True
    noise = ImuSensor(gyro_arw_dpsh=0.23, accel_bias_sd_mg=0.1).noise()
    assert EkfConfig(**noise).gyro_arw_dpsh == 0.23


def test_level_at_rest_finds_the_tilt() -> None:
    """A still IMU tilted by roll 3 deg, pitch -12 deg, then moving: the quiet window's tilt."""
    rng = np.random.default_rng(4)
    n = 3000
    t = 1e9 + np.arange(n) * 0.01
    r, p = np.radians(3.0), np.radians(-12.0)
    g = 9.80665
    f_rest = np.array([g * np.sin(p), -g * np.cos(p) * np.sin(r), -g * np.cos(p) * np.cos(r)])
    acc = f_rest + rng.normal(0, 0.05, (n, 3))
    gyro = rng.normal(0, 0.002, (n, 3))
    gyro[1500:] += rng.normal(0, 0.3, (n - 1500, 3))  # moving after 15 s
    acc[1500:] += rng.normal(0, 2.0, (n - 1500, 3))
    rest = level_at_rest(ImuSamples(t_gps_s=t, gyro_radps=gyro, accel_mps2=acc))
    assert rest is not None and rest.t_end_s < t[1500]
    assert np.degrees(rest.roll_rad) == pytest.approx(3.0, abs=0.05)
    assert np.degrees(rest.pitch_rad) == pytest.approx(-12.0, abs=0.05)
    assert np.degrees(rest.tilt_rad) == pytest.approx(12.37, abs=0.1)


def _drive_project(tmp_path: Path, mounting: str) -> Path:
    root = tmp_path / "drive"
    (root / "raw").mkdir(parents=True)
    shutil.copyfile(DRIVE / "gnss_1934_sf.pos", root / "raw" / "gnss.pos")
    for f in ("imu_1934.csv", "imu_1934.csv.tag"):
        shutil.copyfile(DRIVE / f, root / "raw" / f)
    (root / "project.toml").write_text(DRIVE_TOML.replace("MOUNTING", mounting))
    return root


def test_methods_needing_the_ahrs_say_so(tmp_path: Path) -> None:
    from mobilemap.pipeline.trajectory_step import compute_trajectory

    root = _drive_project(tmp_path, MOUNTING)
    for method in ("ahrs", "polynomial"):
        with pytest.raises(ConfigError, match=f"method '{method}' needs the AHRS"):
            compute_trajectory(root, method=method)  # type: ignore[arg-type]


@pytest.mark.slow
def test_drive_through_the_step_wrong_mounting_warns(tmp_path: Path) -> None:
    """The real drive from project.toml alone (no AHRS log, no calibration file); with the IMU
    left in its own (upside-down) axes the step warns about the mounting."""
    from mobilemap.io.trajectory_csv import read_trajectory_csv
    from mobilemap.pipeline.trajectory_step import compute_trajectory

    root = _drive_project(tmp_path, "0.0, 0.0, 0.0")
    run = compute_trajectory(root, method="ekf")
    assert any("implausible for the platform" in w for w in run.warnings), run.warnings
    assert run.rest is not None and np.degrees(run.rest.tilt_rad) > 90.0
    assert run.time_offset is not None  # still estimated: the vertical is levelled from data
    assert -0.28 < run.time_offset.offset_s < -0.23
    doc = json.loads((root / "products" / "trajectory-ekf.json").read_text())
    assert doc["time_offset_estimated"] and doc["time_offset_sd_s"] > 0
    assert doc["lever_arm_source"] == "[sensors.rtk] lever_arm_m"
    assert doc["time_offset_s"] == pytest.approx(-0.255, abs=0.02)
    back = read_trajectory_csv(run.csv_path).data
    assert len(back) == len(run.trajectory) > 10_000
