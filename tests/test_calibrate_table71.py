"""Table 7.1 from ``mobilemap calibrate``: ``[options.calibration] ahrs_reject_outliers``."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mobilemap.cli import app
from mobilemap.errors import ConfigError
from mobilemap.io.ahrs440 import read_ahrs440
from mobilemap.io.ahrs440_writer import write_ahrs440
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.pipeline.calibrate_step import run_calibration
from mobilemap.project import load_project, save_project
from mobilemap.sim.project import simulate_project


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated station (seed 5, 4 static runs) whose last run's yaw is 0.5 deg off."""
    root = tmp_path_factory.mktemp("cal71") / "s5"
    simulate_project(root, "calibration", 5, duration_s=240.0)
    cfg = load_project(root)
    run = cfg.resolve(cfg.raw.ahrs_runs[-1], root)
    data = read_ahrs440(run, week=cfg.gps_week).data
    rpy = data.solution.rpy_rad.copy()
    rpy[:, 2] += np.radians(0.5)
    write_ahrs440(run, data.solution.replace(rpy_rad=rpy), data.imu, packet="A1")
    shutil.rmtree(root / "products", ignore_errors=True)
    return root


def _with_option(root: Path, dst: Path, value: object) -> Path:
    shutil.copytree(root, dst)
    cfg = load_project(dst)
    cal = {**cfg.options.get("calibration", {}), "ahrs_reject_outliers": value}
    save_project(cfg.model_copy(update={"options": {**cfg.options, "calibration": cal}}), dst)
    return dst


def test_outlier_run_kept_only_when_rejection_is_off(station: Path, tmp_path: Path) -> None:
    default = run_calibration(station, write=False)
    assert default.attitude is not None
    assert 3 in default.attitude.rejected_runs  # the 0.5 deg run is dropped by default
    off = _with_option(station, tmp_path / "off", False)
    res = CliRunner().invoke(app, ["calibrate", str(off), "--weighting", "inverse_sd"])
    assert res.exit_code == 0, res.output
    kept = run_calibration(off, weighting="inverse_sd", write=False)
    assert kept.attitude is not None and kept.attitude.used.all() and not kept.attitude.rejected
    # the mean yaw moves towards the shifted run by its weight share of 0.5 deg
    share = kept.attitude.weights[3, 2]
    d_yaw = np.degrees(kept.attitude.mean_rad[2] - default.attitude.mean_rad[2])
    assert 0.1 < share < 0.5 and d_yaw == pytest.approx(0.5 * share, abs=0.02)
    # the CLI wrote the calibration of the all-runs mean
    cal = read_calibration_toml(off / "products" / "calibration.toml")
    ref = run_calibration(off, weighting="inverse_sd", write=False).calibration
    np.testing.assert_allclose(cal.boresight_rad, ref.boresight_rad, atol=1e-9)


def test_bad_option_value(station: Path, tmp_path: Path) -> None:
    bad = _with_option(station, tmp_path / "bad", "no")
    with pytest.raises(ConfigError, match="ahrs_reject_outliers"):
        run_calibration(bad, write=False)
