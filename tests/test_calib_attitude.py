"""Tests of mobilemap.calib.attitude_average (thesis table 7.1)."""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap.calib.attitude_average import average_attitude_runs
from mobilemap.errors import EstimationError

# Thesis table 7.1: the eight admitted static AHRS runs (degrees).
# columns: roll, sd, pitch, sd, yaw, sd
TABLE_7_1 = np.array(
    [
        [0.1982, 0.0077, 0.5746, 0.0104, 49.3303, 0.0163],
        [0.1569, 0.0304, 0.5741, 0.0176, 49.2673, 0.0229],
        [0.1194, 0.0122, 0.5204, 0.032, 49.1945, 0.0302],
        [0.1665, 0.0081, 0.5983, 0.0097, 49.8641, 0.0077],
        [0.1633, 0.0077, 0.5892, 0.0109, 49.8479, 0.0715],
        [0.1689, 0.0062, 0.6242, 0.0125, 49.7424, 0.0816],
        [0.1478, 0.0139, 0.6036, 0.0093, 49.7228, 0.0439],
        [0.1721, 0.0285, 0.6218, 0.0184, 49.9044, 0.0764],
    ]
)
RPY_DEG = TABLE_7_1[:, [0, 2, 4]]
SD_DEG = TABLE_7_1[:, [1, 3, 5]]


def test_reproduces_table_7_1_with_inverse_sd_weights_and_no_rejection() -> None:
    avg = average_attitude_runs(
        np.deg2rad(RPY_DEG), np.deg2rad(SD_DEG), weighting="inverse_sd", reject_outliers=False
    )
    m = avg.mean_deg
    assert round(m[0], 4) == 0.1649
    assert round(m[1], 5) == 0.59346
    assert round(m[2], 4) == 49.6054
    assert avg.used.all() and avg.rejected == []
    # Propagated sd of a 1/sd-weighted mean: sqrt(K) / sum(1/sd).
    np.testing.assert_allclose(avg.sd_mean_deg, np.sqrt(8) / np.sum(1 / SD_DEG, axis=0))
    # The runs scatter far more than their sd's: the external sd is much larger (yaw).
    assert avg.sd_mean_external_rad[2] > 5 * avg.sd_mean_rad[2]
    np.testing.assert_allclose(np.diag(avg.cov()), avg.sd_mean_external_rad**2)


def test_inverse_variance_weights_do_not_give_the_printed_means() -> None:
    avg = average_attitude_runs(np.deg2rad(RPY_DEG), np.deg2rad(SD_DEG), reject_outliers=False)
    np.testing.assert_allclose(avg.mean_deg, [0.16792, 0.59543, 49.70320], atol=5e-6)
    np.testing.assert_allclose(avg.sd_mean_deg, 1 / np.sqrt(np.sum(SD_DEG**-2, axis=0)))


def test_default_rejection_on_table_7_1_drops_roll_of_run_3() -> None:
    avg = average_attitude_runs(np.deg2rad(RPY_DEG), np.deg2rad(SD_DEG), weighting="inverse_sd")
    assert [(r.run, r.angle) for r in avg.rejected] == [(2, "roll")]
    assert avg.rejected_runs == [2]
    assert "run 2 roll 0.1194 deg" in avg.rejected[0].reason
    assert not avg.used[2, 0] and avg.used[2, 1:].all()
    assert avg.weights[2, 0] == 0.0
    keep = np.arange(8) != 2
    w = 1 / SD_DEG[keep, 0]
    assert avg.mean_deg[0] == pytest.approx(np.sum(w * RPY_DEG[keep, 0]) / w.sum(), abs=1e-12)


def test_yaw_near_180_is_averaged_wrap_safe() -> None:
    yaw_deg = np.array([179.8, -179.9, 179.95, -179.7])
    sd_deg = np.array([0.1, 0.2, 0.1, 0.3])
    rpy = np.deg2rad(np.column_stack([np.zeros(4), np.zeros(4), yaw_deg]))
    sd = np.deg2rad(np.column_stack([sd_deg, sd_deg, sd_deg]))
    avg = average_attitude_runs(rpy, sd, reject_outliers=False)
    unwrapped = np.where(yaw_deg < 0, yaw_deg + 360, yaw_deg)
    w = 1 / sd_deg**2
    expect = (np.sum(w * unwrapped) / w.sum() + 180) % 360 - 180
    assert avg.mean_deg[2] == pytest.approx(expect, abs=1e-9)
    assert abs(avg.mean_deg[2]) > 179.0
    # And it is invariant to a rotation of all yaws (same result about 0 deg, shifted).
    rpy0 = rpy.copy()
    rpy0[:, 2] = np.deg2rad(((yaw_deg + 180.0) + 180) % 360 - 180)
    avg0 = average_attitude_runs(rpy0, sd, reject_outliers=False)
    assert ((avg0.mean_deg[2] + 180.0 - avg.mean_deg[2]) + 180) % 360 - 180 == pytest.approx(
        0.0, abs=1e-9
    )


def test_outlier_run_rejected_with_reason() -> None:
    rng = np.random.default_rng(5)
    k = 10
    sd = np.full((k, 3), np.deg2rad(0.05))
    truth = np.deg2rad([1.0, -2.0, 120.0])
    rpy = truth + rng.normal(0.0, 1.0, (k, 3)) * sd
    rpy[4, 2] += np.deg2rad(3.0)  # a run initialised on a wrong heading
    avg = average_attitude_runs(rpy, sd)
    assert avg.rejected_runs == [4]
    assert avg.rejected[0].angle == "yaw"
    assert avg.rejected[0].deviation_rad == pytest.approx(np.deg2rad(3.0), abs=np.deg2rad(0.3))
    assert np.all(np.abs(avg.mean_rad - truth) < 4 * avg.sd_mean_rad)
    kept = average_attitude_runs(rpy, sd, reject_outliers=False)
    assert abs(kept.mean_rad[2] - truth[2]) > np.deg2rad(0.2)


def test_sd_of_mean_covers_truth_over_seeds() -> None:
    z = []
    truth = np.deg2rad([0.3, -0.5, -170.0])
    for seed in range(200):
        rng = np.random.default_rng(seed)
        sd = np.deg2rad(rng.uniform(0.1, 0.5, (6, 3)))
        rpy = truth + rng.normal(0.0, 1.0, (6, 3)) * sd
        for weighting in ("inverse_variance", "inverse_sd"):
            avg = average_attitude_runs(rpy, sd, weighting=weighting, reject_outliers=False)
            d = (avg.mean_rad - truth + np.pi) % (2 * np.pi) - np.pi
            z.append(d / avg.sd_mean_rad)
    assert 0.9 < float(np.sqrt(np.mean(np.square(z)))) < 1.1


def test_bad_inputs_raise() -> None:
    rpy = np.zeros((3, 3))
    with pytest.raises(EstimationError, match="sd must be positive"):
        average_attitude_runs(rpy, np.zeros((3, 3)))
    with pytest.raises(EstimationError, match="shape"):
        average_attitude_runs(rpy, np.ones((2, 3)))
    with pytest.raises(EstimationError, match="weighting"):
        average_attitude_runs(rpy, np.ones((3, 3)), weighting="median")  # type: ignore[arg-type]
    bad = rpy.copy()
    bad[1, 1] = np.nan
    with pytest.raises(EstimationError, match="non-finite"):
        average_attitude_runs(bad, np.ones((3, 3)))
    with pytest.raises(EstimationError, match="1 run needed, found 0"):
        average_attitude_runs(np.zeros((0, 3)), np.zeros((0, 3)))
