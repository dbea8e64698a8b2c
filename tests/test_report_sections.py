"""The report's sections follow the products that exist; the CLI's report and view commands."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from mobilemap.io.calibration_toml import write_calibration_toml
from mobilemap.io.las import write_las
from mobilemap.records import Calibration, Cloud
from mobilemap.report import write_report
from mobilemap.report.html import fmt, markdown

EXE = str(Path(sys.executable).with_name("mobilemap"))


def _project(root: Path, n: int = 3000) -> Path:
    (root / "products").mkdir(parents=True)
    (root / "project.toml").write_text('version = 1\nname = "street"\ngps_week = 2000\n')
    rng = np.random.default_rng(2)  # test data only
    sig = rng.uniform(0.01, 0.03, (n, 3))
    write_las(
        root / "products" / "cloud.laz",
        Cloud(
            xyz_m=rng.uniform(0, 60, (n, 3)) + [651000.0, 6861000.0, 0.0],
            t_gps_s=1.0e9 + np.arange(n) * 0.01,
            shot_id=np.arange(n, dtype=np.uint32),
            cov6_m2=np.column_stack([sig**2, np.zeros((n, 3))]),
            sigma_3d_m=np.linalg.norm(sig, axis=1),
            crs_wkt="",
        ),
    )
    cal = Calibration(boresight_rad=(0.01, -0.02, 0.5), sd_boresight_rad=(1e-3, 1e-3, 2e-3))
    write_calibration_toml(root / "products" / "calibration.toml", cal, comment="test")
    return root


def _ids(html: str) -> list[str]:
    return re.findall(r'<section id="([^"]+)"', html)


def test_sections_follow_the_products(tmp_path) -> None:
    root = _project(tmp_path / "p")
    res = write_report(root)
    html = res.path.read_text()
    assert _ids(html) == ["project", "calibration", "cloud"]
    assert "3\u202f000" in html  # the points of the LAZ header
    assert "28.65" in html  # the boresight's kappa, 0.5 rad in degrees
    # later products: their sections appear
    p = root / "products"
    (p / "photo-eo.csv").write_text(
        "file,t_gps_s,x_m,y_m,z_m,omega_deg,phi_deg,kappa_deg,sd_x_m,sd_y_m,sd_z_m,"
        "sd_omega_deg,sd_phi_deg,sd_kappa_deg,source\n"
        "IMG_0001.JPG,1000000001.5,651010.1,6861020.2,45.3,1,2,3,0.02,0.02,0.03,0.01,0.01,0.02,"
        "adjusted\nIMG_0002.JPG,1000000006.5,651015.1,6861021.2,45.3,1,2,3,,,,,,,trajectory\n"
    )
    (p / "photo-report.md").write_text(
        "# Photos\n\n| photo | rays |\n|---|---|\n| IMG_0001 | 42 |\n"
    )
    (p / "planes.csv").write_text(
        "plane_id,nx,ny,nz,d_m,n_points,area_m2,rms_m,sd_angle_deg,sd_d_m\n"
        "0,0,0,1,-40.0,1800,350.5,0.004,0.01,0.002\n1,1,0,0,-651030,700,120.25,0.006,0.02,0.003\n"
    )
    (p / "assessment.json").write_text(
        '{"references": {"tls": {"c2c": {"n": 2900, "rms_m": 0.0421, "mean_m": 0.01},'
        ' "normalised": {"mean_square": 1.13, "coverage_95": 0.94, "median_abs": 0.7,'
        ' "expected": {"mean_square": 1.0, "coverage_95": 0.95, "median_abs": 0.674}},'
        ' "icp": {"rotation_deg": [0.1, 0.2, 0.3]}}}, "notes": ["segments from x"]}'
    )
    (p / "run.log").write_text(
        "2026-01-01T00:00:00Z georeference  ran         1.50 s  3000 points\n"
        "    warning: something odd\n"
    )
    html = write_report(root).path.read_text()
    assert _ids(html) == [
        "project", "calibration", "cloud", "assessment", "photogrammetry", "modelling",
        "accounting",
    ]  # fmt: skip
    assert "2 photos, 1 with an adjusted" in html
    assert "2 planes, 2\u202f500 points" in html and "470.8 m²" in html
    assert "0.0421" in html and "IMG_0001" in html
    assert "<h3>against tls</h3>" in html and "<td>1.13</td><td>1</td>" in html
    assert "0.1, 0.2, 0.3" in html
    assert "<td>42</td>" in html


def test_damaged_product_costs_its_section_only(tmp_path) -> None:
    root = _project(tmp_path / "p")
    (root / "products" / "calibration.toml").write_text("[boresight\n")
    res = write_report(root)
    html = res.path.read_text()
    assert "calibration" not in _ids(html) and "cloud" in _ids(html)
    assert any("calibration.toml" in w for w in res.problems)
    assert "calibration.toml" in html  # listed among the warnings


def test_markdown_and_numbers() -> None:
    out = markdown("## T\n\n| a | b |\n|---:|---|\n| 1 | `x` |\n\n- one\n- **two**\n")
    assert "<h4>T</h4>" in out and "<td><code>x</code></td>" in out
    assert "<li><b>two</b></li>" in out
    assert fmt(1234567) == "1\u202f234\u202f567" and fmt(float("nan")) == "-"
    assert fmt(0.000012345) == "1.234e-05" and fmt(None) == "-"


def test_cli_report_and_view_errors(tmp_path) -> None:
    r = subprocess.run([EXE, "report", str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no such project" in r.stderr
    (tmp_path / "q").mkdir()
    (tmp_path / "q" / "project.toml").write_text('version = 1\nname = "q"\ngps_week = 2000\n')
    r = subprocess.run(
        [EXE, "view", str(tmp_path / "q"), "--static", str(tmp_path / "s")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "cloud.laz" in r.stderr and "Traceback" not in r.stderr
    root = _project(tmp_path / "p")
    r = subprocess.run(
        [EXE, "view", str(root), "--static", str(tmp_path / "s")], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "s" / "index.html").is_file()
    assert (tmp_path / "s" / "static" / "three.module.min.js").is_file()
    assert (tmp_path / "s" / "static" / "LICENSE-three.txt").read_text().startswith("The MIT")
    r = subprocess.run([EXE, "view", str(root), "--port", "70000"], capture_output=True, text=True)
    assert r.returncode == 2 and "--port" in r.stderr
