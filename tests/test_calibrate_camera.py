"""Camera boresight and lever arm by space resection on the calibration station (thesis 11.3).

The simulator's calibration scenario writes the targets' image positions in one photo of the
station (``raw/photo_targets.csv``: true projection with the true interior orientation, 0.5 px
noise; the photo is not rendered) and ``raw/camera.toml`` (the laboratory interior orientation,
with its errors). Checked against ``truth/calibration.toml``'s camera mounting.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.errors import EstimationError, ParseError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.photo_targets_csv import read_photo_targets
from mobilemap.pipeline.calibrate_step import run_calibration
from mobilemap.sim.project import simulate_project

DURATION_S = 120.0
#: test seeds (nothing was tuned on them: the image sd is the simulator's 0.5 px)
SEEDS = tuple(range(101, 111))


def _station(root: Path, seed: int) -> Path:
    """A simulated station without the latency bench and the static scan (not needed here)."""
    simulate_project(root, "calibration", seed, duration_s=DURATION_S)
    doc = tomllib.loads((root / "project.toml").read_text(encoding="utf-8"))
    doc["raw"].pop("static_scan")
    doc["raw"].pop("latency_bench")
    doc.setdefault("options", {}).setdefault("calibration", {})["scanner_latency_s"] = 0.012
    (root / "project.toml").write_text(tomli_w.dumps(doc), encoding="utf-8")
    return root


def _errors(res, truth) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """Boresight (left error in the body frame, rad) and lever arm (m) errors against truth."""
    st = res.camera.result
    r_est = frames.boresight2dcm(*st.boresight_rad)
    r_true = frames.boresight2dcm(*truth.camera_boresight_rad)
    db = Rotation.from_matrix(r_est @ r_true.T).as_rotvec()
    return db, st.lever_arm_m - np.asarray(truth.camera_lever_arm_m)


@pytest.mark.slow
def test_ten_stations_camera_boresight_normalised_errors(tmp_path: Path) -> None:
    """Over 10 stations the boresight and lever arm errors / sigma have RMS 0.7-1.4, with the
    AHRS attitude of the station (the issue's check) and with the true attitude (the
    resection's own covariance)."""
    z_b, z_l, z_b0, z_l0, e_b, e_b0 = [], [], [], [], [], []
    for seed in SEEDS:
        root = _station(tmp_path / f"s{seed}", seed)
        truth = read_calibration_toml(root / "truth" / "calibration.toml")
        res = run_calibration(root, write=False)
        db, dl = _errors(res, truth)
        sd = np.sqrt(np.diag(res.camera.result.cov6))
        e_b.append(db)
        z_b.append(db / sd[:3])
        z_l.append(dl / sd[3:])
        rpy = np.load(root / "truth" / "trajectory.npz")["rpy_rad"][0]
        res0 = run_calibration(root, nav_attitude_rad=rpy, sd_nav_attitude_rad=0.0, write=False)
        db0, dl0 = _errors(res0, truth)
        sd0 = np.sqrt(np.diag(res0.camera.result.cov6))
        e_b0.append(db0)
        z_b0.append(db0 / sd0[:3])
        z_l0.append(dl0 / sd0[3:])

    def rms(a: list[np.ndarray]) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    msg = (
        f"AHRS attitude: boresight {np.rad2deg(rms(e_b)):.3f} deg, z {rms(z_b):.2f} / lever "
        f"{rms(z_l):.2f}; true attitude: boresight {np.rad2deg(rms(e_b0)):.4f} deg, z "
        f"{rms(z_b0):.2f} / lever {rms(z_l0):.2f}"
    )
    print(msg)
    assert 0.7 < rms(z_b) < 1.4, msg
    assert 0.7 < rms(z_l) < 1.4, msg
    assert 0.7 < rms(z_b0) < 1.4, msg
    assert 0.7 < rms(z_l0) < 1.4, msg
    # with the true attitude the photo fixes the camera to a few hundredths of a degree
    assert np.rad2deg(rms(e_b0)) < 0.1, msg


def test_calibration_toml_has_the_camera(tmp_path: Path) -> None:
    """products/calibration.toml carries the camera mounting, its sds those of (omega, phi,
    kappa), within 4 sigma of truth."""
    root = _station(tmp_path / "s", 112)
    run_calibration(root)
    truth = read_calibration_toml(root / "truth" / "calibration.toml")
    cal = read_calibration_toml(root / "products" / "calibration.toml")
    assert cal.camera_boresight_rad is not None and cal.sd_camera_boresight_rad is not None
    assert cal.camera_lever_arm_m is not None and cal.sd_camera_lever_arm_m is not None
    assert truth.camera_boresight_rad is not None and truth.camera_lever_arm_m is not None
    db = frames.wrap_angle(np.subtract(cal.camera_boresight_rad, truth.camera_boresight_rad))
    assert np.all(np.abs(db) < 4 * np.asarray(cal.sd_camera_boresight_rad))
    dl = np.subtract(cal.camera_lever_arm_m, truth.camera_lever_arm_m)
    assert np.all(np.abs(dl) < 4 * np.asarray(cal.sd_camera_lever_arm_m))
    assert "## Camera (thesis 11.3)" in (root / "products" / "calibration-report.md").read_text()


def test_too_few_photo_targets_named(tmp_path: Path) -> None:
    root = _station(tmp_path / "s", 111)
    p = root / "raw" / "photo_targets.csv"
    p.write_text("\n".join(p.read_text(encoding="ascii").splitlines()[:5]) + "\n", "ascii")
    with pytest.raises(EstimationError, match=r"photo_targets.csv: .*4 targets, at least 6"):
        run_calibration(root, write=False)


def test_photo_targets_file_errors(tmp_path: Path) -> None:
    p = tmp_path / "pt.csv"
    p.write_text("photo,target_id,x_m,y_m,z_m,col_px\n", encoding="ascii")
    with pytest.raises(ParseError, match="row_px"):
        read_photo_targets(p)
    p.write_text("photo,target_id,x_m,y_m,z_m,col_px,row_px\na,P1,1,2,x,4,5\n", encoding="ascii")
    with pytest.raises(ParseError, match="line 2"):
        read_photo_targets(p)
