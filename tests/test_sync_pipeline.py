"""run_sync on simulated projects: shot times against truth, pauses, ids, degenerate captures."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import CaptureGapError, EstimationError
from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.scannerlink_writer import ScannerLinkWriter
from mobilemap.pipeline.sync_step import run_sync
from mobilemap.records import ScanShots

sim_project = pytest.importorskip("mobilemap.sim.project")


def _truth(d: Path) -> tuple[dict, np.ndarray]:
    clocks = tomllib.loads((d / "truth" / "clocks.toml").read_text())
    shots = np.loadtxt(d / "truth" / "shots.csv.gz", delimiter=",", skiprows=1, usecols=(0, 1))
    return clocks, shots


def _check_against_truth(d: Path, **kw: object) -> None:
    clocks, truth = _truth(d)
    r = run_sync(
        d,
        latency_s=clocks["scanner"]["latency_base_s"],
        sd_latency_s=0.0005,
        ahrs_logger_delay_s=clocks["ahrs_link"]["delay_s"],
        **kw,  # type: ignore[arg-type]
    )
    # bijection with the truth: every shot, same ids, same order
    np.testing.assert_array_equal(r.shots.shot_id, truth[:, 0].astype(np.uint64))
    err = r.shots.t_gps_s - truth[:, 1]
    assert np.sqrt(np.mean(err**2)) < 2e-3
    assert np.abs(err).max() < 4e-3
    true_p = np.asarray(clocks["scanner"]["pauses_gps_s"], dtype=float).reshape(-1, 2)
    assert r.timing.pauses_gps_s.shape == true_p.shape
    np.testing.assert_allclose(r.timing.pauses_gps_s, true_p, atol=2e-3)
    assert r.column_check is not None and r.column_check.agrees
    assert r.timing.shot_period_s == pytest.approx(1.0 / clocks["scanner"]["shot_rate_hz"], 1e-4)


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("sync") / "p"
    sim_project.simulate_project(d, "boulevard", seed=3, duration_s=70.0)
    return d


def test_run_sync_on_simulated_project(project: Path) -> None:
    _check_against_truth(project, plot=True)
    z = np.load(project / "products" / "shots.npz")
    for k in ("shot_id", "t_gps_s", "sd_t_s", "column_id", "xyz_s_m", "h_angle_rad",
              "v_angle_rad", "range_m", "intensity", "file_index"):  # fmt: skip
        assert k in z.files, k
    timing = json.loads((project / "products" / "sync.json").read_text())
    for k in ("latency_s", "clock_offset_s", "clock_drift", "clock_cov", "pauses_gps_s"):
        assert k in timing, k
    loaded = ScanShots.load(project / "products" / "shots.npz")
    np.testing.assert_array_equal(loaded.is_zero, z["range_m"] == 0.0)
    assert (project / "products" / "sync.png").stat().st_size > 10_000


def test_run_sync_defaults_cover_error_with_sd(project: Path) -> None:
    """With the default latency and logger delay the error stays within 3 reported sd."""
    _, truth = _truth(project)
    r = run_sync(project, latency_s=0.015, write=False)
    err = r.shots.t_gps_s - truth[:, 1]
    assert np.all(np.abs(err) < 3.0 * r.shots.sd_t_s)
    lines = r.summary_lines()
    assert any("pause" in ln for ln in lines)
    assert r.to_dict()["n_shots"] == truth.shape[0]


def _rewrite_capture(src: Path, dst: Path, drop: list[tuple[str, int]] | None = None) -> None:
    cap = read_scanner_capture(src).data
    w = ScannerLinkWriter(dst, rng_seed=1, drop=drop)
    ann = cap.announcements
    w.login(float(ann.t_pc_s[0]) - 2.0)
    for k in range(len(ann)):
        f = cap.files[int(ann.file_index[k])]
        w.announce(float(ann.t_pc_s[k]), f.name)
        w.transfer(float(f.t_first_pc_s) - 1e-3, f.name, f.data, rate_bytes_per_s=2e6)
    w.close(float(cap.files[-1].t_last_pc_s) + 1.0)


def test_empty_capture_is_a_clear_error(project: Path, tmp_path: Path) -> None:
    d = tmp_path / "p"
    shutil.copytree(project, d)
    w = ScannerLinkWriter(d / "raw" / "scanner.pcap", rng_seed=0)
    w.login(1.27e9)
    w.close(1.27e9 + 5.0)
    with pytest.raises(EstimationError, match=r"no \.bin file announced in raw/scanner\.pcap"):
        run_sync(d)


def test_missing_segment_names_the_file(project: Path, tmp_path: Path) -> None:
    d = tmp_path / "p"
    shutil.copytree(project, d)
    _rewrite_capture(project / "raw" / "scanner.pcap", d / "raw" / "scanner.pcap",
                     drop=[("scan00007.bin", 3)])  # fmt: skip
    with pytest.raises(CaptureGapError, match="scan00007.bin"):
        run_sync(d)
    # under "skip" the damaged columns are left out, every other shot keeps its truth id
    clocks, truth = _truth(d)
    r = run_sync(d, on_error="skip", latency_s=clocks["scanner"]["latency_base_s"], write=False)
    assert any("scan00007.bin" in w for w in r.warnings)
    ids = r.shots.shot_id.astype(np.int64)
    assert np.all(np.diff(ids) > 0)
    assert len(r.shots) < truth.shape[0]
    err = r.shots.t_gps_s - truth[ids, 1]
    assert np.sqrt(np.mean(err**2)) < 3e-3


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10, 15))
def test_run_sync_against_truth_over_seeds(seed: int, tmp_path: Path) -> None:
    d = tmp_path / "p"
    sim_project.simulate_project(
        d, "boulevard", seed=seed, duration_s=90.0, camera=False, reference=False
    )
    _check_against_truth(d, write=False)


@pytest.mark.slow
def test_shot_times_over_twenty_seeds_with_the_projects_own_settings(tmp_path: Path) -> None:
    """The issue's check, over 20 simulated projects, using only what the project declares.

    The latency comes from the pre-survey calibration (bench-measured, 1 ms sigma), so each
    survey's shot times carry one latency error: the RMS is pooled over the surveys, and the
    errors are checked against the sigmas the stage reports.
    """
    sq, z2, n = 0.0, 0.0, 0
    for seed in range(20, 40):
        d = tmp_path / f"p{seed}"
        sim_project.simulate_project(
            d, "boulevard", seed=seed, duration_s=75.0, camera=False, reference=False
        )
        clocks, truth = _truth(d)
        r = run_sync(d, write=False)
        np.testing.assert_array_equal(r.shots.shot_id, truth[:, 0].astype(np.uint64))
        true_p = np.asarray(clocks["scanner"]["pauses_gps_s"], dtype=float).reshape(-1, 2)
        assert r.timing.pauses_gps_s.shape == true_p.shape, seed
        np.testing.assert_allclose(r.timing.pauses_gps_s, true_p, atol=4e-3)
        err = r.shots.t_gps_s - truth[:, 1]
        sq += float(np.sum(err**2))
        z2 += float(np.sum((err / r.shots.sd_t_s) ** 2))
        n += err.size
    assert np.sqrt(sq / n) < 2e-3
    assert 0.5 < np.sqrt(z2 / n) < 1.5
