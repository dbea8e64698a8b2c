"""``mobilemap check``: a project validated without running it, each stage's inputs listed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mobilemap.cli import app
from mobilemap.errors import ConfigError
from mobilemap.pipeline.check_step import check_project


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mobilemap.sim.project import simulate_project

    d = tmp_path_factory.mktemp("check") / "p"
    simulate_project(d, "boulevard", seed=4, duration_s=30.0)
    return d


def test_simulated_project_is_ready_and_runs_nothing(sim: Path) -> None:
    res = check_project(sim)
    assert res.ok
    stages = {s.stage: s for s in res.stages}
    assert [s for s in stages] == ["calibration", "sync", "trajectory", "georeference", "assess"]
    assert (
        "[raw] scanner" in stages["sync"].inputs and "[raw] ahrs_arrival" in stages["sync"].inputs
    )
    assert stages["trajectory"].inputs[:2] == ["[raw] rtk", "[raw] ahrs"]
    files = {f.key: f for f in res.files}
    assert files["[raw] ahrs"].format == "ahrs440" and files["[raw] ahrs"].records > 500
    assert files["[raw] rtk"].rejected == 0
    assert not (sim / "products").exists()  # nothing run, nothing written


def test_missing_and_damaged_inputs_are_named(sim: Path, tmp_path: Path) -> None:
    d = tmp_path / "p"
    shutil.copytree(sim, d)
    (d / "raw" / "scanner.pcap").unlink()
    (d / "raw" / "hs.ubx").write_bytes(b"")
    res = check_project(d)
    assert not res.ok
    files = {f.key: f for f in res.files}
    assert not files["[raw] scanner"].exists
    assert "empty" in (files["[raw] hs"].problem or "")
    r = CliRunner().invoke(app, ["check", str(d), "--json"])
    assert r.exit_code == 1
    doc = json.loads(r.stdout)
    assert doc["ok"] is False


def test_bad_settings_and_outside_paths_refused(sim: Path, tmp_path: Path) -> None:
    d = tmp_path / "p"
    shutil.copytree(sim, d)
    toml = d / "project.toml"
    text = toml.read_text()
    toml.write_text(text.replace('rtk = "raw/rtk.nmea"', 'rtk = "../outside.nmea"', 1))
    with pytest.raises(ConfigError, match="outside the project folder"):
        check_project(d)
    toml.write_text(text.replace("[options.sync]", "[options.sync]\nturn_period = 1.0", 1))
    r = CliRunner().invoke(app, ["check", str(d)])
    assert isinstance(r.exception, ConfigError)
    assert "did you mean turn_periods" in str(r.exception)


def test_a_car_without_scanner_has_no_sync_stage(tmp_path: Path) -> None:
    """The real drive's project (GNSS + IMU only): sync and georeference are not used."""
    from realdata import REAL

    src = REAL / "gnss-imu-drive"
    if not src.is_dir():
        pytest.skip("real recordings not available")
    from mobilemap.project_init import init_project

    init_project(tmp_path / "p", from_dir=src)
    res = check_project(tmp_path / "p")
    used = {s.stage: s.used for s in res.stages}
    assert used == {"calibration": False, "sync": False, "trajectory": True, "georeference": False}
    assert res.ok
