"""``mobilemap init``: a project.toml written from the logs' own content (real and simulated)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mobilemap.cli import app
from mobilemap.errors import ConfigError
from mobilemap.project import load_project
from mobilemap.project_init import init_project
from realdata import REAL

DRIVE = REAL / "gnss-imu-drive"
WALK = REAL / "gnss-imu-walk"


@pytest.mark.skipif(not DRIVE.is_dir(), reason="real recordings not available")
def test_init_real_drive(tmp_path: Path) -> None:
    res = init_project(tmp_path / "p", from_dir=DRIVE)
    roles = {g.role: g for g in res.logs}
    assert set(roles) == {"rtk", "imu", "imu_tag"}
    assert roles["rtk"].format == "rtklib-pos" and roles["rtk"].records == 2197
    assert roles["rtk"].rate_hz == pytest.approx(4.0, rel=1e-6)
    assert roles["imu"].rate_hz == pytest.approx(100.0, rel=1e-3)
    # the drive is on 2025-07-08 (GPS week 2374), 18 leap seconds, Colorado (UTM 13N)
    assert (res.gps_week, res.leap_seconds, res.crs) == (2374, 18, "EPSG:32613")
    # the tag of the receiver's own log, absent here, is reported, not dropped
    assert [p.name for p, _ in res.unassigned] == ["gnss_1934.ubx.tag"]
    text = res.project_toml.read_text()
    assert 'rtk = "raw/gnss_1934_sf.pos"' in text and 'format = "rtklib"' in text
    assert (tmp_path / "p" / "raw" / "imu_1934.csv").stat().st_size == (
        DRIVE / "imu_1934.csv"
    ).stat().st_size


@pytest.mark.skipif(not WALK.is_dir(), reason="real recordings not available")
def test_init_real_walk_two_receivers(tmp_path: Path) -> None:
    res = init_project(tmp_path / "p", from_dir=WALK)
    roles = {g.role: g.format for g in res.logs}
    # the RTK solution has the fixed/float epochs; the raw u-blox log is the second receiver
    assert roles["rtk"] == "rtklib-pos" and roles["hs"] == "ubx"
    assert res.gps_week == 2381


def test_init_simulated_logs_give_the_simulator_raw_table(tmp_path: Path) -> None:
    from mobilemap.sim.project import simulate_project

    sim = tmp_path / "sim"
    simulate_project(sim, "boulevard", seed=2, duration_s=30.0)
    logs = tmp_path / "logs"
    shutil.copytree(sim / "raw", logs)
    (logs / "notes.txt").write_text("field notes\n")
    res = init_project(tmp_path / "p", from_dir=logs)
    cfg = load_project(res.project_toml)
    want = load_project(sim / "project.toml")
    for key in ("rtk", "hs", "ahrs", "ahrs_arrival", "rtk_arrival", "scanner", "photos"):
        assert getattr(cfg.raw, key) == getattr(want.raw, key), key
    assert cfg.raw.photo_times == want.raw.photo_times
    assert cfg.raw.camera == want.raw.camera
    assert (cfg.gps_week, cfg.leap_seconds) == (want.gps_week, want.leap_seconds)
    assert cfg.calibration.path == "raw/calibration.toml"
    assert cfg.sensors.rtk is not None and cfg.sensors.rtk.rate_hz == pytest.approx(10.0)
    assert cfg.sensors.ahrs is not None and cfg.sensors.ahrs.rate_hz == pytest.approx(20.0)
    assert [p.name for p, _ in res.unassigned] == ["notes.txt"]


def test_init_refuses_an_existing_project_and_needs_a_week(tmp_path: Path) -> None:
    from mobilemap.sim.project import simulate_project

    sim = tmp_path / "sim"
    simulate_project(sim, "boulevard", seed=2, duration_s=30.0)
    with pytest.raises(ConfigError, match="already exists"):
        init_project(sim, from_dir=sim / "raw")
    # an AHRS log alone carries only times of week
    only = tmp_path / "only"
    only.mkdir()
    shutil.copy(sim / "raw" / "ahrs.bin", only)
    with pytest.raises(ConfigError, match="--week"):
        init_project(tmp_path / "p", from_dir=only)
    res = init_project(tmp_path / "p", from_dir=only, week=1580)
    assert res.gps_week == 1580 and res.leap_seconds == 15
    with pytest.raises(ConfigError, match="no such folder"):
        init_project(tmp_path / "q", from_dir=tmp_path / "none")


@pytest.mark.skipif(not DRIVE.is_dir(), reason="real recordings not available")
def test_cli_init_json(tmp_path: Path) -> None:
    r = CliRunner().invoke(app, ["init", str(tmp_path / "p"), "--from", str(DRIVE), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["gps_week"] == 2374
    assert {g["role"] for g in doc["logs"]} == {"rtk", "imu", "imu_tag"}
    r2 = CliRunner().invoke(app, ["init", str(tmp_path / "p"), "--from", str(DRIVE)])
    assert r2.exit_code != 0
