"""Tests of mobilemap.calib.rigid: SVD + Gauss-Newton rigid fit with covariance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.calib.rigid import angles2rotvec_jacobian, fit_rigid_transform
from mobilemap.errors import EstimationError

R_TRUE = Rotation.from_euler("ZYX", [123.0, 2.0, -1.5], degrees=True).as_matrix()
T_TRUE = np.array([652_100.25, 6_861_300.5, 45.3])


def _targets(rng: np.random.Generator, n: int) -> np.ndarray:
    """Targets 5-30 m from the scanner in all directions, 0-4 m above it."""
    rng_m = rng.uniform(5.0, 30.0, n)
    az = rng.uniform(-np.pi, np.pi, n)
    z = rng.uniform(-1.5, 4.0, n)
    return np.column_stack([rng_m * np.cos(az), rng_m * np.sin(az), z])


def _rot_err(r_true: np.ndarray, r_est: np.ndarray) -> np.ndarray:
    """Left rotation vector taking the estimate to the truth (destination frame)."""
    return np.asarray(Rotation.from_matrix(r_true @ r_est.T).as_rotvec())


def test_recovers_known_transform_from_noisy_targets() -> None:
    rng = np.random.default_rng(7)
    src = _targets(rng, 10)
    sd = 0.003
    dst = src @ R_TRUE.T + T_TRUE + rng.normal(0.0, sd, src.shape)
    fit = fit_rigid_transform(src, dst, weights=np.full(10, 1.0 / sd**2))
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0, abs=1e-12)
    sig = np.sqrt(np.diag(fit.cov_apriori))
    # Errors within 4 reported sigmas, and the sigmas are what 3 mm on 10 targets gives.
    assert np.all(np.abs(_rot_err(R_TRUE, fit.rotation)) < 4 * sig[:3])
    assert np.all(np.abs(T_TRUE - fit.translation) < 4 * sig[3:])
    assert 1e-5 < sig[0] < 1e-3 and 5e-4 < sig[3] < 3e-3
    assert fit.dof == 24
    assert fit.residuals.shape == (10, 3) and fit.residual_norm.shape == (10,)
    assert fit.rms == pytest.approx(np.sqrt(np.mean(np.sum(fit.residuals**2, axis=1))))
    assert 0.3 < fit.sigma0_sq < 2.5
    assert fit.chi2_passed(0.01)
    np.testing.assert_allclose(fit.cov_aposteriori, fit.sigma0_sq * fit.cov_apriori)
    # Residuals are dst minus the model.
    np.testing.assert_allclose(
        fit.residuals, dst - (src @ fit.rotation.T + fit.translation), atol=1e-9
    )
    w, p, k = fit.rotation_angles_rad
    np.testing.assert_allclose(frames.boresight2dcm(w, p, k), fit.rotation, atol=1e-12)


def test_chi_square_test_flags_wrong_a_priori_weights() -> None:
    rng = np.random.default_rng(12)
    src = _targets(rng, 12)
    dst = src @ R_TRUE.T + T_TRUE + rng.normal(0.0, 0.009, src.shape)
    honest = fit_rigid_transform(src, dst, weights=np.full(12, 1 / 0.009**2))
    optimistic = fit_rigid_transform(src, dst, weights=np.full(12, 1 / 0.003**2))
    assert honest.chi2_passed(0.01)
    assert not optimistic.chi2_passed(0.01)
    assert optimistic.sigma0_sq == pytest.approx(9 * honest.sigma0_sq, rel=1e-9)
    assert optimistic.chi2_statistic == pytest.approx(optimistic.dof * optimistic.sigma0_sq)
    # The a posteriori covariance does not depend on the stated noise level.
    np.testing.assert_allclose(optimistic.cov_aposteriori, honest.cov_aposteriori, rtol=1e-9)


def test_exact_data_recovered_exactly() -> None:
    rng = np.random.default_rng(1)
    src = _targets(rng, 4)
    dst = src @ R_TRUE.T + T_TRUE
    fit = fit_rigid_transform(src, dst)
    np.testing.assert_allclose(fit.rotation, R_TRUE, atol=1e-12)
    np.testing.assert_allclose(fit.translation, T_TRUE, atol=1e-7)
    assert fit.rms < 1e-7


@pytest.mark.parametrize("kind", ["apriori", "aposteriori"])
def test_covariance_coverage_over_200_seeds(kind: str) -> None:
    z_all = []
    for seed in range(200):
        rng = np.random.default_rng(1000 + seed)
        n = 8
        src = _targets(rng, n)
        sd = rng.uniform(0.002, 0.005, n)  # per-target noise, known a priori
        dst = src @ R_TRUE.T + T_TRUE + rng.normal(0.0, 1.0, src.shape) * sd[:, None]
        fit = fit_rigid_transform(src, dst, weights=1.0 / sd**2)
        err = np.concatenate([_rot_err(R_TRUE, fit.rotation), T_TRUE - fit.translation])
        chol = np.linalg.cholesky(fit.covariance(kind))  # type: ignore[arg-type]
        z_all.append(np.linalg.solve(chol, err))
    rms = float(np.sqrt(np.mean(np.square(z_all))))
    assert 0.8 < rms < 1.2


def test_anisotropic_dst_covariance_coverage() -> None:
    cov = np.diag([0.002, 0.002, 0.008]) ** 2
    z_all = []
    for seed in range(100):
        rng = np.random.default_rng(5000 + seed)
        src = _targets(rng, 6)
        noise = rng.multivariate_normal(np.zeros(3), cov, 6)
        dst = src @ R_TRUE.T + T_TRUE + noise
        fit = fit_rigid_transform(src, dst, dst_cov=np.broadcast_to(cov, (6, 3, 3)))
        err = np.concatenate([_rot_err(R_TRUE, fit.rotation), T_TRUE - fit.translation])
        z_all.append(np.linalg.solve(np.linalg.cholesky(fit.cov_apriori), err))
    assert 0.8 < float(np.sqrt(np.mean(np.square(z_all)))) < 1.2


def test_source_covariance_enlarges_uncertainty() -> None:
    rng = np.random.default_rng(3)
    src = _targets(rng, 6)
    dst = src @ R_TRUE.T + T_TRUE + rng.normal(0.0, 0.002, src.shape)
    c = np.broadcast_to(np.eye(3) * 0.002**2, (6, 3, 3))
    f1 = fit_rigid_transform(src, dst, dst_cov=c)
    f2 = fit_rigid_transform(src, dst, dst_cov=c, src_cov=c)
    # Isotropic source noise of the same size doubles the variances.
    np.testing.assert_allclose(np.diag(f2.cov_apriori), 2 * np.diag(f1.cov_apriori), rtol=1e-6)


def test_planar_targets_never_return_a_reflection() -> None:
    """Planar targets with noise: the unguarded SVD returns det -1 for some seeds."""
    n_reflect = 0
    r_true = Rotation.from_euler("ZYX", [40.0, 0.3, 0.2], degrees=True).as_matrix()
    for seed in range(40):
        rng = np.random.default_rng(seed)
        src = _targets(rng, 5)
        src[:, 2] = 0.0  # targets on one plane, measured with noise in both frames
        dst = src @ r_true.T + rng.normal(0.0, 0.004, src.shape)
        src = src + rng.normal(0.0, 0.004, src.shape)
        h = (src - src.mean(0)).T @ (dst - dst.mean(0))
        u, _, vt = np.linalg.svd(h)
        n_reflect += np.linalg.det(vt.T @ u.T) < 0
        fit = fit_rigid_transform(src, dst)
        assert np.linalg.det(fit.rotation) == pytest.approx(1.0, abs=1e-9)
        assert np.linalg.norm(_rot_err(r_true, fit.rotation)) < 2e-3
    assert n_reflect >= 5  # the guard was exercised


def test_opposite_handedness_detected() -> None:
    rng = np.random.default_rng(11)
    src = _targets(rng, 6)
    dst = src @ R_TRUE.T + T_TRUE + rng.normal(0.0, 0.003, src.shape)
    dst_swapped = dst[:, [1, 0, 2]]  # e.g. (E, N, U) read as (N, E, U): left-handed
    with pytest.raises(EstimationError, match="opposite handedness"):
        fit_rigid_transform(src, dst_swapped)
    # Without the check the best proper rotation is returned, with large residuals.
    fit = fit_rigid_transform(src, dst_swapped, check_handedness=False)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    assert fit.rms > 0.5


def test_two_targets_raise() -> None:
    src = np.array([[1.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    with pytest.raises(EstimationError, match="3 targets needed, found 2"):
        fit_rigid_transform(src, src)


def test_collinear_targets_raise() -> None:
    rng = np.random.default_rng(2)
    s = np.linspace(0.0, 20.0, 5)
    src = np.column_stack([s, 2 * s, 0.5 * s]) + rng.normal(0.0, 1e-5, (5, 3))
    dst = src @ R_TRUE.T + T_TRUE
    with pytest.raises(EstimationError, match="collinear"):
        fit_rigid_transform(src, dst)


def test_bad_inputs_raise() -> None:
    rng = np.random.default_rng(4)
    src = _targets(rng, 5)
    dst = src @ R_TRUE.T + T_TRUE
    bad = dst.copy()
    bad[2, 1] = np.nan
    with pytest.raises(EstimationError, match="non-finite coordinates at rows \\[2\\]"):
        fit_rigid_transform(src, bad)
    with pytest.raises(EstimationError, match="same shape"):
        fit_rigid_transform(src, dst[:4])
    with pytest.raises(EstimationError, match="shape \\(N, 3\\)"):
        fit_rigid_transform(src[:, :2], dst[:, :2])
    with pytest.raises(EstimationError, match="positive"):
        fit_rigid_transform(src, dst, weights=np.array([1.0, 1.0, 0.0, 1.0, 1.0]))
    with pytest.raises(EstimationError, match="either weights or dst_cov"):
        fit_rigid_transform(src, dst, weights=np.ones(5), dst_cov=np.tile(np.eye(3), (5, 1, 1)))


def test_matches_scipy_align_vectors() -> None:
    rng = np.random.default_rng(21)
    src = _targets(rng, 9)
    w = rng.uniform(0.5, 3.0, 9)
    dst = src @ R_TRUE.T + T_TRUE + rng.normal(0.0, 0.01, src.shape)
    fit = fit_rigid_transform(src, dst, weights=w)
    wn = w / w.sum()
    rot, _ = Rotation.align_vectors(dst - wn @ dst, src - wn @ src, weights=w)
    np.testing.assert_allclose(fit.rotation, rot.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(fit.translation, wn @ dst - fit.rotation @ (wn @ src), atol=1e-8)


def test_similarity_scale_recovered() -> None:
    rng = np.random.default_rng(8)
    src = _targets(rng, 8)
    dst = 1.0003 * src @ R_TRUE.T + T_TRUE + rng.normal(0.0, 0.001, src.shape)
    fit = fit_rigid_transform(src, dst, allow_scale=True, weights=np.full(8, 1e6))
    sd_lns = np.sqrt(fit.cov_apriori[6, 6])
    assert fit.cov_apriori.shape == (7, 7) and fit.dof == 17
    assert abs(np.log(fit.scale / 1.0003)) < 4 * sd_lns
    assert sd_lns < 1e-4


def test_angle_jacobian_and_angle_covariance() -> None:
    ang = np.array([0.4, -0.3, 2.0])
    m = angles2rotvec_jacobian(ang[0], ang[1])
    r0 = frames.boresight2dcm(*ang)
    h = 1e-7
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        col = Rotation.from_matrix(frames.boresight2dcm(*(ang + d)) @ r0.T).as_rotvec() / h
        np.testing.assert_allclose(col, m[:, j], atol=1e-6)
    # cov_angles is the rotation-vector covariance mapped through M^-1.
    rng = np.random.default_rng(9)
    src = _targets(rng, 5)
    dst = src @ r0.T + rng.normal(0.0, 0.003, src.shape)
    fit = fit_rigid_transform(src, dst)
    minv = np.linalg.inv(angles2rotvec_jacobian(*fit.rotation_angles_rad[:2]))
    np.testing.assert_allclose(
        fit.cov_angles(), minv @ fit.cov_aposteriori[:3, :3] @ minv.T, rtol=1e-12
    )
