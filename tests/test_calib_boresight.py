"""Tests of mobilemap.calib.boresight and mobilemap.calib.validation, and an end-to-end
synthetic calibration (targets -> rigid fit, AHRS runs -> average, GNSS -> boresight)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.calib import (
    antenna_lever_arm_from_scan,
    average_attitude_runs,
    boresight_from_fit,
    boresight_from_station,
    cloud_offset,
    enu2ned,
    fit_rigid_transform,
    ned2enu,
    scanner2nav,
    target_residuals,
)
from mobilemap.errors import EstimationError
from mobilemap.records import Calibration

DEG = np.pi / 180.0
# Scanner upright (z up) on a body frame with z down: nominal omega = 180 deg, as in mobilemap.sim.
BORESIGHT_TRUE = np.array([180.25 * DEG, -0.3 * DEG, 0.4 * DEG])
LEVER_TRUE = np.array([0.3, 0.1, -0.6])
RPY_TRUE = np.array([0.3 * DEG, -0.5 * DEG, 49.6 * DEG])
R_NAV_TRUE = np.array([2.0, -1.0, -1.2])


def _station(boresight=BORESIGHT_TRUE, lever=LEVER_TRUE, rpy=RPY_TRUE, r_nav=R_NAV_TRUE):
    r_bn = frames.rpy2dcm(rpy)
    r_sb = frames.boresight2dcm(*boresight)
    return r_bn @ r_sb, r_nav + r_bn @ lever  # R_s^n, r_s^n


def _angle_diff(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    return np.asarray(frames.wrap_angle(np.asarray(a) - np.asarray(b)))


def _targets_ned(rng: np.random.Generator, centre: np.ndarray, n: int) -> np.ndarray:
    rng_m = rng.uniform(5.0, 30.0, n)
    az = rng.uniform(-np.pi, np.pi, n)
    return centre + np.column_stack(
        [rng_m * np.cos(az), rng_m * np.sin(az), -rng.uniform(-1, 5, n)]
    )


def test_enu2ned_is_a_proper_axis_change() -> None:
    enu = np.array([[652100.0, 6861300.0, 45.0], [1.0, 2.0, 3.0]])
    ned = enu2ned(enu)
    np.testing.assert_array_equal(ned, [[6861300.0, 652100.0, -45.0], [2.0, 1.0, -3.0]])
    np.testing.assert_array_equal(ned2enu(ned), enu)
    assert np.linalg.det(frames.dcm_ned2enu()) == pytest.approx(1.0)
    with pytest.raises(EstimationError, match="shape"):
        enu2ned(np.zeros((3, 2)))
    # Meridian convergence: a point due grid north has true azimuth +gamma.
    gamma = 0.02
    p = enu2ned([0.0, 100.0, 5.0], convergence_rad=gamma)
    assert np.arctan2(p[1], p[0]) == pytest.approx(gamma, abs=1e-12)
    assert np.hypot(p[0], p[1]) == pytest.approx(100.0) and p[2] == pytest.approx(-5.0)
    yaw_true = frames.grid_heading2true(0.0, gamma)
    assert np.arctan2(p[1], p[0]) == pytest.approx(yaw_true, abs=1e-12)


def test_exact_inputs_give_the_true_calibration() -> None:
    r_sn, r_s = _station()
    res = boresight_from_station(r_sn, None, r_s, None, R_NAV_TRUE, None, RPY_TRUE, None)
    np.testing.assert_allclose(_angle_diff(res.boresight_rad, BORESIGHT_TRUE), 0.0, atol=1e-12)
    np.testing.assert_allclose(res.lever_arm_m, LEVER_TRUE, atol=1e-12)
    np.testing.assert_allclose(res.rot_s2b, frames.boresight2dcm(*BORESIGHT_TRUE), atol=1e-12)
    np.testing.assert_array_equal(res.cov, np.zeros((6, 6)))
    cal = res.to_calibration(Calibration(scanner_latency_s=0.02))
    assert cal.scanner_latency_s == 0.02
    np.testing.assert_allclose(cal.lever_arm_m, LEVER_TRUE, atol=1e-12)
    np.testing.assert_allclose(_angle_diff(cal.boresight_rad, BORESIGHT_TRUE), 0.0, atol=1e-12)


def _perturbed(x: np.ndarray, r_sn: np.ndarray, r_s: np.ndarray) -> np.ndarray:
    """(omega, phi, kappa, a) for inputs perturbed by x = (theta_n, d r_s, d r_nav, d rpy)."""
    r = Rotation.from_rotvec(x[0:3]).as_matrix() @ r_sn
    res = boresight_from_station(
        r, None, r_s + x[3:6], None, R_NAV_TRUE + x[6:9], None, RPY_TRUE + x[9:12], None
    )
    return np.concatenate([res.boresight_rad, res.lever_arm_m])


def _input_cov(rng: np.random.Generator) -> np.ndarray:
    c = np.zeros((12, 12))
    a = rng.normal(size=(6, 6))
    c[0:6, 0:6] = a @ a.T * 1e-6  # rotation and centre, correlated (as from the target fit)
    b = rng.normal(size=(3, 3))
    c[6:9, 6:9] = b @ b.T * 1e-4
    d = rng.normal(size=(3, 3))
    c[9:12, 9:12] = d @ d.T * (0.2 * DEG) ** 2
    return c


def _from_cov(r_sn: np.ndarray, r_s: np.ndarray, c: np.ndarray):
    return boresight_from_station(
        r_sn,
        c[0:3, 0:3],
        r_s,
        c[3:6, 3:6],
        R_NAV_TRUE,
        c[6:9, 6:9],
        RPY_TRUE,
        c[9:12, 9:12],
        cov_rot_centre=c[0:3, 3:6],
    )


def test_covariance_matches_finite_difference_jacobian() -> None:
    r_sn, r_s = _station()
    base = _perturbed(np.zeros(12), r_sn, r_s)
    h = 1e-6
    jac = np.zeros((6, 12))
    for j in range(12):
        dx = np.zeros(12)
        dx[j] = h
        plus, minus = _perturbed(dx, r_sn, r_s), _perturbed(-dx, r_sn, r_s)
        diff = plus - minus
        diff[:3] = _angle_diff(plus[:3], minus[:3])
        jac[:, j] = diff / (2 * h)
    assert np.all(np.isfinite(base))
    c = _input_cov(np.random.default_rng(0))
    res = _from_cov(r_sn, r_s, c)
    expect = jac @ c @ jac.T
    np.testing.assert_allclose(res.cov, expect, rtol=1e-5, atol=1e-16)


def test_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    r_sn, r_s = _station()
    c = _input_cov(rng)
    res = _from_cov(r_sn, r_s, c)
    base = _perturbed(np.zeros(12), r_sn, r_s)
    xs = rng.multivariate_normal(np.zeros(12), c, 4000)
    out = np.array([_perturbed(x, r_sn, r_s) for x in xs])
    d = out - base
    d[:, :3] = _angle_diff(out[:, :3], base[:3])
    mc = np.cov(d.T)
    np.testing.assert_allclose(np.sqrt(np.diag(mc)), np.sqrt(np.diag(res.cov)), rtol=0.05)
    corr_mc = mc / np.sqrt(np.outer(np.diag(mc), np.diag(mc)))
    corr = res.cov / np.sqrt(np.outer(np.diag(res.cov), np.diag(res.cov)))
    np.testing.assert_allclose(corr_mc, corr, atol=0.06)


def test_reflection_and_implausible_inputs_raise() -> None:
    r_sn, r_s = _station()
    flip = r_sn @ np.diag([1.0, -1.0, 1.0])
    with pytest.raises(EstimationError, match="reflection"):
        boresight_from_station(flip, None, r_s, None, R_NAV_TRUE, None, RPY_TRUE, None)
    with pytest.raises(EstimationError, match="not orthonormal"):
        boresight_from_station(1.1 * r_sn, None, r_s, None, R_NAV_TRUE, None, RPY_TRUE, None)
    with pytest.raises(EstimationError, match="exceeds max_lever_arm_m"):
        boresight_from_station(r_sn, None, r_s + 50.0, None, R_NAV_TRUE, None, RPY_TRUE, None)


def test_enu_targets_fed_as_ned_are_caught_and_conversion_fixes_it() -> None:
    rng = np.random.default_rng(3)
    r_sn, r_s = _station()
    known_ned = _targets_ned(rng, r_s, 4)
    shots_s = (known_ned - r_s) @ r_sn  # R_s^n^T (t - r_s), row-wise
    known_enu = ned2enu(known_ned)  # as they come from a projected CRS
    # Without conversion: a proper rotation fits perfectly, the handedness is the same ...
    bad_fit = fit_rigid_transform(shots_s, known_enu)
    assert bad_fit.rms < 1e-9
    # ... but the levelled scanner's up axis would point down in "NED": caught.
    with pytest.raises(EstimationError, match="enu2ned"):
        boresight_from_fit(bad_fit, R_NAV_TRUE, None, RPY_TRUE, None)
    # Axes swapped without the Up flip (left-handed mix): caught by the fit itself.
    with pytest.raises(EstimationError, match="opposite handedness"):
        fit_rigid_transform(shots_s, known_enu[:, [1, 0, 2]])
    fit = fit_rigid_transform(shots_s, enu2ned(known_enu))
    res = boresight_from_fit(fit, R_NAV_TRUE, None, RPY_TRUE, None)
    np.testing.assert_allclose(_angle_diff(res.boresight_rad, BORESIGHT_TRUE), 0.0, atol=1e-9)
    np.testing.assert_allclose(res.lever_arm_m, LEVER_TRUE, atol=1e-8)


def test_antenna_lever_arm_from_scan() -> None:
    r_sn, r_s = _station()
    res = boresight_from_station(r_sn, None, r_s, None, R_NAV_TRUE, None, RPY_TRUE, None)
    ant_b_true = np.array([-0.2, 0.0, -1.5])
    ant_s = res.rot_s2b.T @ (ant_b_true - LEVER_TRUE)
    cov_s = np.diag([1e-6, 2e-6, 3e-6])
    a, cov = antenna_lever_arm_from_scan(ant_s, cov_s, res)
    np.testing.assert_allclose(a, ant_b_true, atol=1e-12)
    np.testing.assert_allclose(cov, res.rot_s2b @ cov_s @ res.rot_s2b.T, atol=1e-18)


def test_target_residuals_table_7_2() -> None:
    rng = np.random.default_rng(4)
    cal = Calibration(boresight_rad=tuple(BORESIGHT_TRUE), lever_arm_m=tuple(LEVER_TRUE))
    r_sn, r_s = _station()
    known = _targets_ned(rng, r_s, 3)
    shots = (known - r_s) @ r_sn
    exact = target_residuals(shots, known, R_NAV_TRUE, RPY_TRUE, cal, target_id=[10, 14, 15])
    np.testing.assert_allclose(exact.d_enu, 0.0, atol=1e-9)
    assert [r["id"] for r in exact.rows()] == [10.0, 14.0, 15.0, -1.0]
    # A lever arm 2 cm too long along body x, platform level and heading north: every target
    # is computed 2 cm too far north, so known - computed is dN = -0.02, dE = dU = 0.
    rpy0 = np.array([0.0, 0.0, 0.0])
    r_sn0, r_s0 = _station(rpy=rpy0)
    shots0 = (known - r_s0) @ r_sn0
    cal_bad = Calibration(
        boresight_rad=tuple(BORESIGHT_TRUE), lever_arm_m=tuple(LEVER_TRUE + [0.02, 0.0, 0.0])
    )
    res = target_residuals(shots0, known, R_NAV_TRUE, rpy0, cal_bad)
    np.testing.assert_allclose(res.d_enu, np.tile([0.0, -0.02, 0.0], (3, 1)), atol=1e-9)
    np.testing.assert_allclose(res.d_3d, 0.02, atol=1e-9)
    np.testing.assert_allclose(res.rms_enu, [0.0, 0.02, 0.0], atol=1e-9)
    assert res.rms_3d == pytest.approx(0.02)
    np.testing.assert_allclose(res.computed_ned, scanner2nav(shots0, R_NAV_TRUE, rpy0, cal_bad))


def test_cloud_offset_table_7_3() -> None:
    rng = np.random.default_rng(6)
    static = _targets_ned(rng, np.zeros(3), 500)
    shift = np.array([0.019, 0.020, 0.004])
    rot = frames.boresight2dcm(0.001, -0.0005, 0.002)
    computed = (static - shift) @ rot  # static = rot @ computed + shift
    off = cloud_offset(static, computed)
    np.testing.assert_allclose(off.translation_m, shift, atol=1e-9)
    np.testing.assert_allclose(off.rotation_angles_rad, [0.001, -0.0005, 0.002], atol=1e-12)
    np.testing.assert_allclose(off.mean_offset_m, np.mean(static - computed, axis=0))
    assert off.rms_after_m < 1e-9 < off.rms_before_m
    with pytest.raises(EstimationError, match="same shape"):
        cloud_offset(static, computed[:-1])


def _simulate_calibration(seed: int):
    """One synthetic station: targets, AHRS runs, static GNSS; returns truth and estimate."""
    rng = np.random.default_rng(seed)
    boresight = np.array([np.pi, 0.0, 0.0]) + rng.normal(0.0, 0.3 * DEG, 3)
    lever = LEVER_TRUE + rng.normal(0.0, 0.02, 3)
    rpy = np.array([rng.normal(0, 1 * DEG), rng.normal(0, 1 * DEG), rng.uniform(-np.pi, np.pi)])
    r_sn, r_s = _station(boresight, lever, rpy, R_NAV_TRUE)
    n_t = 6
    known_true = _targets_ned(rng, r_s, n_t)
    sd_t = rng.uniform(0.002, 0.005, n_t)
    shots = (known_true - r_s) @ r_sn
    known = known_true + rng.normal(0.0, 1.0, (n_t, 3)) * sd_t[:, None]
    fit = fit_rigid_transform(shots, known, weights=1.0 / sd_t**2)
    k_runs = 6
    sd_runs = rng.uniform(0.1, 0.5, (k_runs, 3)) * DEG
    runs = rpy + rng.normal(0.0, 1.0, (k_runs, 3)) * sd_runs
    avg = average_attitude_runs(runs, sd_runs, reject_outliers=False)
    sd_nav = 0.01
    r_nav_obs = R_NAV_TRUE + rng.normal(0.0, sd_nav, 3)
    res = boresight_from_fit(
        fit, r_nav_obs, np.eye(3) * sd_nav**2, avg.mean_rad, avg.cov("internal")
    )
    return boresight, lever, res


def test_end_to_end_synthetic_calibration_recovers_truth_with_consistent_sigmas() -> None:
    z = []
    for seed in range(30):
        boresight, lever, res = _simulate_calibration(100 + seed)
        err = np.concatenate([_angle_diff(res.boresight_rad, boresight), res.lever_arm_m - lever])
        sd = np.sqrt(np.diag(res.cov))
        # Tolerances: the AHRS runs (0.1-0.5 deg each) limit the boresight to ~0.1 deg.
        assert np.all(np.abs(err[:3]) < 0.5 * DEG)
        assert np.all(np.abs(err[3:]) < 0.05)
        assert np.all(np.abs(err) < 5 * sd)
        z.append(np.linalg.solve(np.linalg.cholesky(res.cov), err))
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.4
