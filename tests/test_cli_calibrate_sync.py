"""`mobilemap calibrate` and `mobilemap sync` end to end through the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mobilemap", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_calibrate_station_from_the_cli(tmp_path: Path) -> None:
    root = tmp_path / "cal"
    p = run("simulate", str(root), "--scenario", "calibration", "--seed", "2", "--duration", "240")
    assert p.returncode == 0, p.stderr
    p = run("calibrate", str(root), "--json", "--plot")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    # the latency from the bench (7.5.4), the measured lever arm checked, table 7.3
    assert doc["sources"]["latency"] == "latency bench (7.5.4)"
    assert doc["latency_bench"]["n_pairs_used"] >= 3
    assert 0.005 < doc["scanner_latency_s"] < 0.025
    assert doc["lever_arm_check"]["pvalue"] > 0.001
    assert doc["static_scan"]["n_points"] > 1000
    for name in ("calibration.toml", "calibration-report.md", "calibration.png"):
        assert (root / "products" / name).is_file()
    assert (root / "products" / "latency_bench.png").is_file()
    assert (root / "products" / "static_scan.png").stat().st_size > 10_000  # fig. 7.7
    # a usage error is one line, exit 2
    p = run("calibrate", str(root), "--weighting", "median")
    assert p.returncode == 2 and "Traceback" not in p.stderr


@pytest.mark.slow
def test_sync_clock_sources_from_the_cli(tmp_path: Path) -> None:
    root = tmp_path / "b"
    p = run("simulate", str(root), "--seed", "3", "--duration", "45", "--no-reference")
    assert p.returncode == 0, p.stderr
    p = run("sync", str(root), "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["clock_source"] == "ahrs" and doc["clock_cross_check"] is not None
    assert doc["photos"]["n_photos"] >= 3
    assert (root / "products" / "photos.csv").is_file()
    p = run("sync", str(root), "--clock-source", "zda", "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["clock_source"] == "zda"
    p = run("sync", str(root), "--clock-source", "pps")
    assert p.returncode == 2 and "expected auto, ahrs or zda" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
