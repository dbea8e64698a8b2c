"""End to end: simulate, run (cached stages), products readable by any LAS reader, evaluate."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import laspy
import numpy as np
import pytest
import tomli_w

from mobilemap.pipeline.evaluate_step import evaluate_project
from mobilemap.pipeline.run import run_project
from mobilemap.sim.project import simulate_project

pytestmark = pytest.mark.slow

EXTRA = {
    "shot_id",
    "column_id",
    "sigma_x",
    "sigma_y",
    "sigma_z",
    "cov_xy",
    "cov_xz",
    "cov_yz",
    "sigma_3d",
    "zero_neighbour",
}


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("boulevard")
    simulate_project(out, "boulevard", seed=2, duration_s=100)
    return out


def test_run_products_and_cache(project):
    first = run_project(project, method="ekf-rts")
    assert [s.stage for s in first.stages] == ["calibration", "sync", "trajectory", "georeference"]
    assert not any(s.cached for s in first.stages)
    las = laspy.read(project / "products" / "cloud.laz")
    assert las.header.version.major == 1 and las.header.version.minor == 4
    assert las.header.point_format.id >= 6
    assert EXTRA <= set(las.point_format.extra_dimension_names)
    assert las.header.parse_crs() is not None
    assert len(las.points) > 1000
    # every written point is a shot with a return; ids unique
    shot_id = np.asarray(las["shot_id"])
    assert np.unique(shot_id).size == shot_id.size
    # sigma_3d is eq. 9.21: sqrt of the trace of the covariance
    s3 = np.sqrt(las["sigma_x"] ** 2 + las["sigma_y"] ** 2 + las["sigma_z"] ** 2)
    np.testing.assert_allclose(las["sigma_3d"], s3, rtol=1e-5)

    second = run_project(project, method="ekf-rts")
    assert all(s.cached for s in second.stages)
    log = (project / "products" / "run.log").read_text().splitlines()
    stage_lines = [ln for ln in log if not ln.startswith(" ")]  # indented: warnings, accounting
    assert len(stage_lines) == 8 and all("cached" in ln for ln in stage_lines[4:])

    # a georeferencing option changes only the last stage
    cfg = tomllib.loads((project / "project.toml").read_text())
    cfg.setdefault("options", {}).setdefault("georeference", {})["range_sd_per_m"] = 8e-5
    (project / "project.toml").write_text(tomli_w.dumps(cfg))
    third = run_project(project, method="ekf-rts")
    assert [s.cached for s in third.stages] == [True, True, True, False]


def test_evaluate_joins_every_shot(project):
    run_project(project, method="ekf-rts")
    doc = evaluate_project(project)
    assert doc["missing"] == []
    assert doc["shot_times"]["bijection"]
    assert doc["shot_times"]["rms_ms"] < 2.0
    ph = doc["photo_times"]  # sync timed the photos on its clock fit (products/photos.csv)
    assert ph["n_joined"] == ph["n_truth"] == ph["n_estimated"] > 0
    assert ph["sources"] == ["file_time"] and ph["rms_ms"] < 2.0 and ph["normalised_rms"] < 2.0
    cloud = doc["cloud"]
    assert cloud["n_joined"] == cloud["n_points"]
    assert set(cloud["bands"]) <= {"0-10 m", "10-20 m", "20-40 m", "40-60 m", ">60 m"}
    assert "ekf-rts" in doc["trajectories"]


def test_cli_run_and_evaluate_json(project):
    p = subprocess.run(
        [sys.executable, "-m", "mobilemap", "run", str(project), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["cloud"].endswith("cloud.laz")
    p = subprocess.run(
        [sys.executable, "-m", "mobilemap", "evaluate", str(project), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["shot_times"]["bijection"]


def test_cli_run_not_a_project(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "mobilemap", "run", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "no project.toml" in p.stderr and "Traceback" not in p.stderr


def test_cli_demo_with_a_relative_folder(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "mobilemap", "demo", "--out", "d", "--duration", "80"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "d" / "products" / "cloud.laz").exists()
    doc = json.loads((tmp_path / "d" / "products" / "evaluation.json").read_text())
    assert doc["shot_times"]["bijection"] and doc["missing"] == []
