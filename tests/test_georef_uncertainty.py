"""Per-point covariance of eq. 7.14 against Monte Carlo through the exact nonlinear equation."""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.georef.interpolate import pose_at, traj_table
from mobilemap.georef.uncertainty import (
    SHARE_NAMES,
    ScannerErrorModel,
    cov6_to_full,
    full_to_cov6,
    propagate_rows,
    sigma_3d,
)
from mobilemap.records import Calibration, Trajectory

LAT0, LON0, H0 = np.deg2rad(48.58), np.deg2rad(7.75), 150.0
N_MC = 2000


def make_traj(method_rate_hz: float = 20.0, n: int = 200) -> Trajectory:
    """A turning, rolling platform (yaw crosses +/-180 deg) with correlated covariances."""
    t = 1.4e9 + np.arange(n) / method_rate_hz
    tau = t - t[0]
    yaw = frames.wrap_angle(np.deg2rad(170.0) + 0.25 * tau)  # through +/-180 deg
    speed = 6.0
    # integrate the NED track so that velocity and positions agree
    vn = speed * np.cos(yaw)
    ve = speed * np.sin(yaw)
    vd = 0.1 * np.sin(0.7 * tau)
    dt = np.diff(tau, prepend=0.0)
    pn, pe, pd = np.cumsum(vn * dt), np.cumsum(ve * dt), np.cumsum(vd * dt)
    lat, lon, h = frames.ned2geodetic(pn, pe, pd, LAT0, LON0, H0)
    roll = np.deg2rad(3.0) * np.sin(0.9 * tau)
    pitch = np.deg2rad(-4.0) + np.deg2rad(2.0) * np.cos(0.5 * tau)
    rpy = np.stack([roll, pitch, yaw], axis=-1)
    cp = np.array(
        [[0.02**2, 0.3e-4, 0.1e-4], [0.3e-4, 0.025**2, -0.2e-4], [0.1e-4, -0.2e-4, 0.04**2]]
    )
    d = np.deg2rad([0.3, 0.4, 1.0])
    corr = np.array([[1.0, 0.3, -0.2], [0.3, 1.0, 0.1], [-0.2, 0.1, 1.0]])
    ca = corr * np.outer(d, d)
    grow = (1.0 + 0.5 * np.sin(tau))[:, None, None]
    return Trajectory(
        t_gps_s=t,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        vel_ned_mps=np.stack([vn, ve, vd], axis=-1),
        rpy_rad=rpy,
        cov_pos_ned_m2=cp[None] * grow,
        cov_rpy_rad2=ca[None] * grow,
    )


CAL = Calibration(
    boresight_rad=(np.pi + 0.01, -0.02, 0.03),
    sd_boresight_rad=(np.deg2rad(0.3), np.deg2rad(0.2), np.deg2rad(0.4)),
    lever_arm_m=(0.35, 0.24, -0.52),
    sd_lever_arm_m=(0.01, 0.02, 0.015),
)
SE = ScannerErrorModel(
    range_sd_const_m=0.005, range_sd_per_m=1e-3, h_angle_sd_rad=2e-3, v_angle_sd_rad=3e-3
)


def points() -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(11)
    k = 10
    rho = np.concatenate([[2.0, 60.0], rng.uniform(2.0, 60.0, k - 2)])
    h = rng.uniform(-np.pi, np.pi, k)
    v = rng.uniform(-0.5, 0.8, k)
    t0 = 1.4e9
    t = t0 + rng.uniform(0.2, 9.5, k)
    sd_t = rng.uniform(0.002, 0.01, k)
    return rho, h, v, t, sd_t


def exact_points(
    traj: Trajectory,
    t: np.ndarray,
    rho: np.ndarray,
    h: np.ndarray,
    v: np.ndarray,
    d_pos_ned: np.ndarray,
    d_rpy: np.ndarray,
    bore: np.ndarray,
    lever: np.ndarray,
    method: str,
) -> np.ndarray:
    """Eq. 7.14 with every input given, exact (no linearisation), vectorised; ECEF (S, 3)."""
    pose = pose_at(traj, t, method=method)  # type: ignore[arg-type]
    r = frames.rpy2dcm(pose.rpy_rad + d_rpy)
    rsb = frames.boresight2dcm(bore[:, 0], bore[:, 1], bore[:, 2])
    xs = frames.spherical2scanner(rho, h, v)
    lb = np.einsum("sij,sj->si", rsb, xs) + lever
    ln = np.einsum("sij,sj->si", r, lb) + d_pos_ned
    c_n_e = np.swapaxes(frames.dcm_ecef2ned(pose.lat_rad, pose.lon_rad), -1, -2)
    return pose.ecef_m() + np.einsum("sij,sj->si", c_n_e, ln)


SOURCES = ("position", "attitude", "scanner", "boresight", "lever", "time")


def mc_cov(
    traj: Trajectory,
    k: int,
    pts: tuple[np.ndarray, ...],
    sources: tuple[str, ...],
    method: str,
    rng: np.random.Generator,
) -> np.ndarray:
    rho, h, v, t, sd_t = (np.full(N_MC, a[k]) for a in pts)
    pose0 = pose_at(traj, t[:1], method=method)  # type: ignore[arg-type]
    # standard normals for every input at once, whitened so that their sample mean is 0 and
    # their sample covariance exactly I: the sampling noise of the 2000 draws then cancels in
    # the linear part and the comparison measures the Jacobian (and the nonlinearity) only
    z = rng.standard_normal((N_MC, 16))
    z -= z.mean(axis=0)
    z = z @ np.linalg.inv(np.linalg.cholesky(np.cov(z.T))).T
    z3 = np.zeros((N_MC, 3))
    d_pos, d_rpy = z3.copy(), z3.copy()
    bore = np.tile(np.asarray(CAL.boresight_rad), (N_MC, 1))
    lever = np.tile(np.asarray(CAL.lever_arm_m), (N_MC, 1))
    if "position" in sources:
        d_pos = z[:, 0:3] @ np.linalg.cholesky(pose0.cov_pos_ned_m2[0]).T
    if "attitude" in sources:
        d_rpy = z[:, 3:6] @ np.linalg.cholesky(pose0.cov_rpy_rad2[0]).T
    if "scanner" in sources:
        rho = rho + z[:, 6] * SE.range_sd_m(rho)
        h = h + z[:, 7] * SE.h_angle_sd_rad
        v = v + z[:, 8] * SE.v_angle_sd_rad
    if "boresight" in sources:
        bore = bore + z[:, 9:12] * np.asarray(CAL.sd_boresight_rad)
    if "lever" in sources:
        lever = lever + z[:, 12:15] * np.asarray(CAL.sd_lever_arm_m)
    if "time" in sources:
        t = t + z[:, 15] * sd_t
    p = exact_points(traj, t, rho, h, v, d_pos, d_rpy, bore, lever, method)
    return np.cov(p.T)


def propagated(
    traj: Trajectory, pts: tuple[np.ndarray, ...], sources: tuple[str, ...], method: str
) -> np.ndarray:
    rho, h, v, t, sd_t = pts
    on = set(sources)
    nan33 = np.zeros((len(traj), 3, 3))
    tr = traj.replace(
        cov_pos_ned_m2=traj.cov_pos_ned_m2 if "position" in on else nan33,
        cov_rpy_rad2=traj.cov_rpy_rad2 if "attitude" in on else nan33,
    )
    cal = Calibration(
        boresight_rad=CAL.boresight_rad,
        sd_boresight_rad=CAL.sd_boresight_rad if "boresight" in on else (0.0, 0.0, 0.0),
        lever_arm_m=CAL.lever_arm_m,
        sd_lever_arm_m=CAL.sd_lever_arm_m if "lever" in on else (0.0, 0.0, 0.0),
    )
    se = SE if "scanner" in on else ScannerErrorModel(0.0, 0.0, 0.0, 0.0)
    cov6, _ = propagate_rows(
        traj_table(tr, method),  # type: ignore[arg-type]
        t,
        rho,
        h,
        v,
        sd_t if "time" in on else np.zeros_like(sd_t),
        cal,
        se,
    )
    return cov6_to_full(cov6)


@pytest.mark.parametrize(
    ("sources", "method"),
    [((s,), "linear") for s in SOURCES] + [(SOURCES, "linear"), (SOURCES, "hermite")],
)
def test_monte_carlo_matches_propagation(sources: tuple[str, ...], method: str) -> None:
    traj = make_traj()
    pts = points()
    cov = propagated(traj, pts, sources, method)
    rng = np.random.default_rng(1234)
    worst = 0.0
    for k in range(pts[0].size):
        emp = mc_cov(traj, k, pts, sources, method, rng)
        rel = np.linalg.norm(emp - cov[k]) / np.linalg.norm(cov[k])
        worst = max(worst, rel)
    assert worst < 0.05, f"{sources}: worst relative Frobenius difference {worst:.3f}"
    if "time" not in sources:
        # the whitened draws leave only the nonlinearity: a small-angle pitch derivative
        # (1.4 % here) fails this
        assert worst < 0.005, f"{sources}: worst relative Frobenius difference {worst:.4f}"


def test_shares_and_sigma3d() -> None:
    traj = make_traj()
    rho, h, v, t, sd_t = points()
    cov6, sh = propagate_rows(traj_table(traj, "linear"), t, rho, h, v, sd_t, CAL, SE, shares=True)
    assert sh is not None and sh.shape == (rho.size, len(SHARE_NAMES))
    s3 = sigma_3d(cov6)
    full = cov6_to_full(cov6)
    np.testing.assert_allclose(s3, np.sqrt(np.trace(full, axis1=1, axis2=2)))
    col = {n: sh[:, i] for i, n in enumerate(SHARE_NAMES)}
    # position share = sqrt(trace(cov_pos)) at the shot time
    pose = pose_at(traj, t, method="linear")
    np.testing.assert_allclose(
        col["position"], np.sqrt(np.trace(pose.cov_pos_ned_m2, axis1=1, axis2=2))
    )
    # scanner = range (+) angles; uncorrelated sources add in quadrature to the total when the
    # attitude is uncorrelated
    np.testing.assert_allclose(col["scanner"] ** 2, col["range"] ** 2 + col["scan_angles"] ** 2)
    d = np.deg2rad([0.3, 0.4, 1.0])
    tr = traj.replace(cov_rpy_rad2=np.broadcast_to(np.diag(d**2), (len(traj), 3, 3)).copy())
    cov6b, shb = propagate_rows(traj_table(tr, "linear"), t, rho, h, v, sd_t, CAL, SE, shares=True)
    assert shb is not None
    total = np.sqrt(np.sum(shb[:, :7] ** 2, axis=1))
    np.testing.assert_allclose(total, sigma_3d(cov6b), rtol=1e-10)
    # the range share: sd_range * |unit vector| = a + b rho
    np.testing.assert_allclose(col["range"], SE.range_sd_m(rho), rtol=1e-12)
    # yaw moves the point horizontally only: its share is sd_yaw * horizontal lever
    assert np.all(col["yaw"] > 0)


def test_missing_covariance_policy() -> None:
    traj = make_traj().replace(cov_pos_ned_m2=None)
    traj = Trajectory(
        t_gps_s=traj.t_gps_s,
        lat_rad=traj.lat_rad,
        lon_rad=traj.lon_rad,
        h_m=traj.h_m,
        vel_ned_mps=traj.vel_ned_mps,
        rpy_rad=traj.rpy_rad,
    )
    rho, h, v, t, sd_t = points()
    tab = traj_table(traj, "linear")
    c_nan, _ = propagate_rows(tab, t, rho, h, v, sd_t, CAL, SE)
    assert np.all(np.isnan(c_nan))
    c0, _ = propagate_rows(tab, t, rho, h, v, sd_t, CAL, SE, missing_cov="zero")
    assert np.all(np.isfinite(c0)) and np.all(c0[:, :3] > 0)
    with pytest.raises(ValidationError):
        propagate_rows(tab, t, rho, h, v, np.full_like(sd_t, np.nan), CAL, SE)


def test_cov6_roundtrip() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((5, 3, 3))
    c = a @ np.swapaxes(a, 1, 2)
    np.testing.assert_array_equal(cov6_to_full(full_to_cov6(c)), c)
