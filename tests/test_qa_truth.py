"""Truth comparisons: joins on shot_id, Mahalanobis statistics, coverage; the stage cache."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import EstimationError
from mobilemap.pipeline.cache import StageCache, stage_key
from mobilemap.qa.truth import CHI2_3_95, calibration_errors, cloud_errors, shot_time_errors
from mobilemap.records import Calibration, Cloud


def _cloud_with_honest_cov(n: int, rng: np.random.Generator, scale: float = 1.0):
    truth = rng.uniform(-50, 50, (n, 3))
    a = rng.normal(0, 0.01, (n, 3, 3))
    cov = a @ np.swapaxes(a, 1, 2) + np.eye(3) * 1e-6
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.standard_normal((n, 3))) * scale
    cov6 = np.column_stack(
        [cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]]
    )
    ids = rng.permutation(n * 2)[:n]  # ids unordered and sparse
    cloud = Cloud(xyz_m=truth + err, shot_id=ids, cov6_m2=cov6)
    return cloud, ids, truth


def test_cloud_errors_honest_covariance():
    rng = np.random.default_rng(4)
    cloud, ids, truth = _cloud_with_honest_cov(20000, rng)
    order = np.argsort(ids)  # the truth in another order: the join must not care
    res = cloud_errors(cloud, ids[order], truth[order])
    assert res["n_joined"] == 20000
    assert res["all"]["mean_mahalanobis2"] == pytest.approx(3.0, rel=0.03)
    assert res["all"]["coverage_95"] == pytest.approx(0.95, abs=0.005)


def test_cloud_errors_detect_optimism_and_bands():
    rng = np.random.default_rng(5)
    cloud, ids, truth = _cloud_with_honest_cov(5000, rng, scale=2.0)
    ranges = np.linalg.norm(truth, axis=1)
    res = cloud_errors(cloud, ids, truth, range_by_shot=(ids, ranges))
    assert res["all"]["mean_mahalanobis2"] == pytest.approx(12.0, rel=0.06)
    assert res["all"]["coverage_95"] < 0.7
    assert sum(b["n"] for b in res["bands"].values()) == 5000
    assert "10-20 m" in res["bands"] and ">60 m" in res["bands"]


def test_cloud_errors_need_a_join():
    cloud = Cloud(xyz_m=np.zeros((2, 3)), shot_id=[1, 2])
    with pytest.raises(EstimationError, match="shares a shot_id"):
        cloud_errors(cloud, np.array([5, 6]), np.zeros((2, 3)))
    with pytest.raises(EstimationError, match="no points"):
        cloud_errors(Cloud.empty(), np.array([5]), np.zeros((1, 3)))


def test_shot_time_errors_and_bijection():
    ids = np.arange(100)
    t = 1e9 + ids * 5e-4
    res = shot_time_errors(ids, t + 1e-3, np.full(100, 1e-3), ids, t)
    assert res["bijection"] and res["rms_ms"] == pytest.approx(1.0, rel=1e-3)
    assert res["normalised_rms"] == pytest.approx(1.0, rel=1e-3)
    lost = shot_time_errors(ids[:-1], t[:-1], np.full(99, 1e-3), ids, t)
    assert not lost["bijection"] and lost["n_joined"] == 99


def test_calibration_errors_units_and_wrap():
    truth = Calibration(boresight_rad=(np.pi - 1e-4, 0.0, 0.0), lever_arm_m=(0.3, 0.1, -0.6))
    est = Calibration(
        boresight_rad=(-np.pi + 1e-4, 0.0, 0.0),
        sd_boresight_rad=(1e-4, 1e-4, 1e-4),
        lever_arm_m=(0.302, 0.1, -0.6),
        sd_lever_arm_m=(0.002, 0.002, 0.002),
    )
    res = calibration_errors(est, truth)
    assert res["boresight"]["error_deg"][0] == pytest.approx(np.degrees(2e-4))
    assert res["boresight"]["normalised"][0] == pytest.approx(2.0)
    assert res["lever_arm"]["error_mm"][0] == pytest.approx(2.0)
    assert res["lever_arm"]["normalised"][0] == pytest.approx(1.0)


def test_chi2_constant():
    from scipy.stats import chi2

    assert chi2.ppf(0.95, 3) == pytest.approx(CHI2_3_95)


def test_stage_cache(tmp_path):
    raw = tmp_path / "raw.bin"
    raw.write_bytes(b"abc")
    k1 = stage_key("sync", files=[raw], settings={"latency": 0.015})
    assert k1 == stage_key("sync", files=[raw], settings={"latency": 0.015})
    assert k1 != stage_key("sync", files=[raw], settings={"latency": 0.016})
    cache = StageCache(tmp_path / "products")
    out = tmp_path / "products" / "shots.npz"
    out.parent.mkdir()
    out.write_bytes(b"product")
    cache.record("sync", k1, [out])
    assert cache.fresh("sync", k1)
    raw.write_bytes(b"abd")  # edited input: new key
    assert not cache.fresh("sync", stage_key("sync", files=[raw], settings={"latency": 0.015}))
    out.write_bytes(b"truncated")  # product changed behind our back
    assert not cache.fresh("sync", k1)
    out.unlink()
    assert not cache.fresh("sync", k1)


def test_stage_cache_relative_project_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "proj" / "products").mkdir(parents=True)
    out = Path("proj") / "products" / "cloud.laz"
    out.write_bytes(b"x")
    cache = StageCache(Path("proj") / "products")
    cache.record("georeference", "k", [out])
    assert cache.fresh("georeference", "k")
