"""Table 7.1 from ``mobilemap calibrate``: ``[options.calibration] ahrs_reject_outliers``."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mobilemap.cli import app
from mobilemap.errors import ConfigError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.pipeline.calibrate_step import run_calibration
from mobilemap.project import load_project, save_project
from mobilemap.sim.project import simulate_project


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated station (seed 5, 4 static runs): the roll of run 2 is rejected by default
    (1.68 deg against a median of about 1.1 deg, run sd 0.07 deg)."""
    root = tmp_path_factory.mktemp("cal71") / "s5"
    simulate_project(root, "calibration", 5, duration_s=240.0)
    shutil.rmtree(root / "products", ignore_errors=True)
    return root


def _with_option(root: Path, dst: Path, value: object) -> Path:
    shutil.copytree(root, dst)
    cfg = load_project(dst)
    cal = {**cfg.options.get("calibration", {}), "ahrs_reject_outliers": value}
    save_project(cfg.model_copy(update={"options": {**cfg.options, "calibration": cal}}), dst)
    return dst


def test_outlier_run_kept_only_when_rejection_is_off(station: Path, tmp_path: Path) -> None:
    default = run_calibration(station, weighting="inverse_sd", write=False)
    assert default.attitude is not None
    rej = default.attitude.rejected
    assert rej and not default.attitude.used.all()  # robust rejection by default
    off = _with_option(station, tmp_path / "off", False)
    res = CliRunner().invoke(app, ["calibrate", str(off), "--weighting", "inverse_sd"])
    assert res.exit_code == 0, res.output
    kept = run_calibration(off, weighting="inverse_sd", write=False)
    assert kept.attitude is not None and kept.attitude.used.all() and not kept.attitude.rejected
    # the rejected angle's mean now includes the run: it moves towards it by its weight share
    j = ["roll", "pitch", "yaw"].index(rej[0].angle)
    i = rej[0].run
    share = kept.attitude.weights[i, j]
    moved = kept.attitude.mean_rad[j] - default.attitude.mean_rad[j]
    to_run = rej[0].value_rad - default.attitude.mean_rad[j]
    assert 0.05 < share < 0.9 and moved == pytest.approx(share * to_run, rel=1e-6)
    # the CLI wrote the calibration of the all-runs mean
    cal = read_calibration_toml(off / "products" / "calibration.toml")
    ref = run_calibration(off, weighting="inverse_sd", write=False).calibration
    np.testing.assert_allclose(cal.boresight_rad, ref.boresight_rad, atol=1e-9)


def test_bad_option_value(station: Path, tmp_path: Path) -> None:
    bad = _with_option(station, tmp_path / "bad", "no")
    with pytest.raises(ConfigError, match="ahrs_reject_outliers"):
        run_calibration(bad, write=False)
