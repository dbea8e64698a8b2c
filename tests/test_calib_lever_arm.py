"""Tests of mobilemap.calib.lever_arm: a measured lever arm joined to the station's estimate."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.calib.boresight import boresight_from_station
from mobilemap.calib.lever_arm import join_measured_lever_arm
from mobilemap.errors import ValidationError

DEG = np.pi / 180.0
BORESIGHT = np.array([np.pi + 0.3 * DEG, -0.2 * DEG, 1.1 * DEG])
LEVER = np.array([0.42, -0.05, -0.61])
RPY = np.array([0.4 * DEG, -1.2 * DEG, 49.6 * DEG])
R_NAV = np.array([0.3, -0.2, 0.9])
COV_RPY = np.diag(np.array([0.3, 0.3, 0.8]) * DEG) ** 2
COV_NAV = np.diag([0.004, 0.004, 0.008]) ** 2
COV_ROT = np.diag([0.01, 0.01, 0.01]) ** 2 * DEG**2
COV_CENTRE = np.eye(3) * 0.002**2


def _station(rng: np.random.Generator):
    """A station estimate from inputs drawn with the covariances above."""
    r_bn = frames.rpy2dcm(RPY)
    r_sn = r_bn @ frames.boresight2dcm(*BORESIGHT)
    r_s = R_NAV + r_bn @ LEVER
    th = rng.multivariate_normal(np.zeros(3), COV_ROT)
    return boresight_from_station(
        Rotation.from_rotvec(th).as_matrix() @ r_sn,
        COV_ROT,
        r_s + rng.multivariate_normal(np.zeros(3), COV_CENTRE),
        COV_CENTRE,
        R_NAV + rng.multivariate_normal(np.zeros(3), COV_NAV),
        COV_NAV,
        RPY + rng.multivariate_normal(np.zeros(3), COV_RPY),
        COV_RPY,
    )


def test_exact_measurement_takes_over_and_keeps_the_covariance_consistent() -> None:
    st = _station(np.random.default_rng(1))
    j = join_measured_lever_arm(st, LEVER, np.full(3, 1e-14))
    np.testing.assert_allclose(j.result.lever_arm_m, LEVER, atol=1e-6)
    assert np.all(j.result.sd_lever_arm_m < 1e-6)
    # the boresight moves by the correlation only, and its variance can only shrink
    assert np.all(np.diag(j.result.cov)[:3] <= np.diag(st.cov)[:3] + 1e-18)
    np.testing.assert_allclose(j.result.rot_s2b, frames.boresight2dcm(*j.result.boresight_rad))
    np.testing.assert_allclose(j.difference_m, LEVER - st.lever_arm_m)


def test_joined_errors_are_honest_over_draws() -> None:
    rng = np.random.default_rng(7)
    z_b, z_a, chi2, e_a = [], [], [], []
    sd_meas = 0.001
    for _ in range(400):
        st = _station(rng)
        meas = LEVER + rng.normal(0.0, sd_meas, 3)
        j = join_measured_lever_arm(st, meas, np.full(3, sd_meas**2))
        r = j.result
        db = frames.wrap_angle(r.boresight_rad - BORESIGHT)
        da = r.lever_arm_m - LEVER
        z_b.append(db / r.sd_boresight_rad)
        z_a.append(da / r.sd_lever_arm_m)
        e_a.append(da)
        chi2.append(j.chi2)
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
    assert 0.9 < rms(z_b) < 1.1
    assert 0.9 < rms(z_a) < 1.1
    assert rms(e_a) < 1.1 * sd_meas  # the measurement dominates, the station adds a little
    assert 2.6 < float(np.mean(chi2)) < 3.4  # chi-square with 3 dof under agreement


def test_disagreement_is_flagged() -> None:
    st = _station(np.random.default_rng(3))
    j = join_measured_lever_arm(st, LEVER + np.array([0.0, 0.05, 0.0]), np.full(3, 1e-6))
    assert not j.passed()
    assert j.pvalue < 1e-6


def test_bad_inputs() -> None:
    st = _station(np.random.default_rng(4))
    with pytest.raises(ValidationError, match="3 finite"):
        join_measured_lever_arm(st, [0.1, np.nan, 0.0], np.full(3, 1e-6))
    with pytest.raises(ValidationError, match="symmetric"):
        join_measured_lever_arm(st, LEVER, np.arange(9.0).reshape(3, 3))
    with pytest.raises(ValidationError, match="positive"):
        join_measured_lever_arm(st, LEVER, -np.eye(3))
