"""The command line: inspect on real recordings, JSON output, one-line errors and exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from realdata import REAL


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mobilemap", *args], capture_output=True, text=True, timeout=120
    )


def test_missing_file_one_line_exit_2(tmp_path):
    p = run("inspect", str(tmp_path / "nope.ubx"))
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "no such file" in p.stderr
    assert "Traceback" not in p.stderr


def test_directory_exit_2(tmp_path):
    p = run("inspect", str(tmp_path))
    assert p.returncode == 2 and "is a directory" in p.stderr


def test_unknown_format_one_line(tmp_path):
    f = tmp_path / "mystery.dat"
    f.write_bytes(b"\x00\x01\x02 nothing known here" * 10)
    p = run("inspect", str(f))
    assert p.returncode == 1
    assert "format not recognised" in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.count("\n") == 1


def test_usage_error_exit_2():
    p = run("no-such-command")
    assert p.returncode == 2 and "Traceback" not in p.stderr


def test_inspect_json_real_files():
    files = [
        REAL / "leeward" / "points.las",
        REAL / "leeward" / "sbet.out",
        REAL / "gnss-imu-drive" / "gnss_1934_sf.pos",
    ]
    p = run("inspect", "--json", *map(str, files))
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    by_path = {Path(f["path"]).name: f for f in doc["files"]}
    for f in doc["files"]:
        for key in ("path", "format", "records", "rejected", "rejected_by_reason", "t_start"):
            assert key in f
    las = by_path["points.las"]
    assert las["format"] == "las" and las["records"] == 1325 and las["rejected"] == 0
    assert las["t_start"] == pytest.approx(400825.106, abs=1e-3)
    assert las["t_end"] == pytest.approx(400825.900, abs=1e-3)
    sbet = by_path["sbet.out"]
    assert sbet["format"] == "sbet" and sbet["records"] == 200
    assert sbet["rate_hz"] == pytest.approx(200.0, rel=1e-3)
    pos = by_path["gnss_1934_sf.pos"]
    assert pos["format"] == "rtklib-pos" and pos["records"] == 2197
    assert pos["rate_hz"] == pytest.approx(4.0, rel=1e-3)
    assert set(pos["fix_types"]) <= {"rtk_fixed", "rtk_float"}
    assert pos["t_end"] - pos["t_start"] == pytest.approx(549, abs=1)


def test_inspect_table_prints_every_file():
    p = run("inspect", str(REAL / "leeward" / "points.las"), str(REAL / "leeward" / "sbet.out"))
    assert p.returncode == 0, p.stderr
    assert "points.las" in p.stdout and "sbet.out" in p.stdout and "1325" in p.stdout


def test_inspect_project_products(tmp_path):
    from mobilemap.pipeline.run import run_project
    from mobilemap.sim.project import simulate_project

    simulate_project(tmp_path, "boulevard", seed=3, duration_s=70)
    run_project(tmp_path, method="ahrs")
    files = [
        tmp_path / "project.toml",
        tmp_path / "products" / "shots.npz",
        tmp_path / "products" / "trajectory-ahrs.npz",
        tmp_path / "products" / "cloud.laz",
        tmp_path / "raw" / "calibration.toml",
        *sorted(f for f in (tmp_path / "raw").iterdir() if f.suffix in (".nmea", ".ubx", ".bin")),
        tmp_path / "raw" / "scanner.pcap",
    ]
    p = run("inspect", "--json", "--week", "1580", *map(str, files))
    assert p.returncode == 0, p.stderr
    doc = {Path(f["path"]).name: f for f in json.loads(p.stdout)["files"]}
    assert doc["shots.npz"]["format"] == "npz:ScanShots"
    assert doc["project.toml"]["raw_missing"] == []
    assert all(f["rejected"] == 0 for f in doc.values())
    # the cloud holds every shot with a return
    assert (
        doc["cloud.laz"]["records"] == doc["shots.npz"]["records"] - doc["shots.npz"]["zero_shots"]
    )
