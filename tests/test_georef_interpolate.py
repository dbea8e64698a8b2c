"""Pose interpolation at shot times: exact at epochs, weight order, heading wrap, kernels."""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.georef.interpolate import interp_attitude, locate, pose_at, traj_table
from mobilemap.records import Trajectory

T0 = 1.4e9


def two_epochs(yaw0: float, yaw1: float) -> Trajectory:
    cp = np.stack([np.diag([1.0, 2.0, 3.0]), np.diag([5.0, 6.0, 11.0])])
    cv = np.stack([np.eye(3) * 0.1, np.eye(3) * 0.5])
    ca = np.stack([np.eye(3) * 1e-4, np.eye(3) * 5e-4])
    return Trajectory(
        t_gps_s=np.array([T0, T0 + 0.125]),  # binary fractions: exact times
        lat_rad=np.array([0.8, 0.8 + 4e-7]),
        lon_rad=np.array([0.1, 0.1 + 8e-7]),
        h_m=np.array([100.0, 104.0]),
        vel_ned_mps=np.array([[1.0, 2.0, 0.5], [3.0, 6.0, -1.5]]),
        rpy_rad=np.array([[0.0, 0.0, yaw0], [0.0, 0.0, yaw1]]),
        cov_pos_ned_m2=cp,
        cov_vel_ned_m2ps2=cv,
        cov_rpy_rad2=ca,
    )


def test_quarter_interval_weights_earlier_epoch_075() -> None:
    """A peer's filter swapped the weights: at 25 % the earlier epoch must weigh 0.75."""
    tr = two_epochs(0.2, 0.6)
    p = pose_at(tr, [T0 + 0.03125], method="linear")
    assert p.weight[0] == pytest.approx(0.25)
    for name, got, arr in [
        ("lat", p.lat_rad[0], tr.lat_rad),
        ("lon", p.lon_rad[0], tr.lon_rad),
        ("h", p.h_m[0], tr.h_m),
    ]:
        assert got == pytest.approx(0.75 * arr[0] + 0.25 * arr[1], abs=1e-15), name
    np.testing.assert_allclose(
        p.vel_ned_mps[0], 0.75 * tr.vel_ned_mps[0] + 0.25 * tr.vel_ned_mps[1]
    )
    np.testing.assert_allclose(p.h_m[0], 101.0)
    for got, arr in [
        (p.cov_pos_ned_m2[0], tr.cov_pos_ned_m2),
        (p.cov_vel_ned_m2ps2[0], tr.cov_vel_ned_m2ps2),
        (p.cov_rpy_rad2[0], tr.cov_rpy_rad2),
    ]:
        np.testing.assert_allclose(got, 0.75 * arr[0] + 0.25 * arr[1])
    # attitude about one axis: slerp is linear in the angle
    assert p.rpy_rad[0, 2] == pytest.approx(0.75 * 0.2 + 0.25 * 0.6)
    # Hermite: end values weigh h00(0.25) = 0.84375 and h01 = 0.15625, plus the slopes
    ph = pose_at(tr, [T0 + 0.03125], method="hermite")
    dt = 0.125
    hq = 0.84375 * 100.0 + 0.15625 * 104.0 + dt * (0.140625 * -0.5 + -0.046875 * 1.5)
    assert ph.h_m[0] == pytest.approx(hq, abs=1e-12)


def test_exact_at_epochs_and_heading_wrap() -> None:
    rng = np.random.default_rng(2)
    n = 30
    t = T0 + np.cumsum(rng.uniform(0.04, 0.06, n))
    yaw = frames.wrap_angle(np.pi - 0.05 + 0.01 * np.arange(n))  # crosses +180 -> -180
    rpy = np.stack([rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), yaw], axis=-1)
    tr = Trajectory(
        t_gps_s=t,
        lat_rad=0.8 + 1e-6 * np.arange(n),
        lon_rad=0.1 + 2e-6 * np.arange(n),
        h_m=100.0 + rng.normal(0, 0.1, n),
        vel_ned_mps=rng.normal(0, 1, (n, 3)),
        rpy_rad=rpy,
    )
    for method in ("linear", "hermite"):
        p = pose_at(tr, t, method=method)  # type: ignore[arg-type]
        np.testing.assert_array_equal(p.lat_rad, tr.lat_rad)
        np.testing.assert_array_equal(p.h_m, tr.h_m)
        np.testing.assert_allclose(p.r_b_n, frames.rpy2dcm(rpy), atol=1e-15)
    # across the wrap: mid-way between 179.7 and -179.7 deg is 180, not 0
    k = int(np.flatnonzero(np.diff(yaw) < 0)[0])
    mid = pose_at(tr, [0.5 * (t[k] + t[k + 1])])
    assert abs(abs(mid.rpy_rad[0, 2]) - np.pi) < 0.02
    # slerp agrees with scipy's
    tq = np.sort(rng.uniform(t[0], t[-1], 200))
    np.testing.assert_allclose(
        pose_at(tr, tq).r_b_n, frames.interp_dcm(tq, t, frames.rpy2dcm(rpy)), atol=1e-12
    )
    # the compiled kernel agrees with pose_at
    tab = traj_table(tr)
    i, w = locate(t, tq)
    out = np.empty((3, 3))
    ref = pose_at(tr, tq).r_b_n
    for m in range(0, tq.size, 17):
        interp_attitude(int(i[m]), float(w[m]), tab.dcm, tab.phi, out)
        np.testing.assert_allclose(out, ref[m], atol=1e-13)
    # the body rate of the interpolant: R(t + dt) ~ R(t) exp(omega dt)
    p = pose_at(tr, tq[:1])
    ta, tb = tq[0] - 1e-3, tq[0] + 1e-3  # same interval; dt taken as the floats hold it
    d = (pose_at(tr, [tb]).r_b_n[0] - pose_at(tr, [ta]).r_b_n[0]) / (tb - ta)
    np.testing.assert_allclose(d, p.r_b_n[0] @ frames.skew(p.omega_nb_b_radps[0]), atol=1e-6)


def test_hermite_follows_velocity_and_falls_back_to_linear() -> None:
    # constant vertical velocity: both interpolants are exact
    tr = two_epochs(0.0, 0.0).replace(vel_ned_mps=np.array([[0.0, 0.0, -32.0], [0.0, 0.0, -32.0]]))
    tq = T0 + np.linspace(0, 0.125, 11)
    np.testing.assert_allclose(pose_at(tr, tq).h_m, 100.0 + 32.0 * (tq - T0), atol=1e-9)
    # no velocity: Hermite becomes linear, velocity from the chord
    nov = two_epochs(0.0, 0.0).replace(vel_ned_mps=np.full((2, 3), np.nan))
    a, b = pose_at(nov, tq), pose_at(nov, tq, method="linear")
    np.testing.assert_array_equal(a.h_m, b.h_m)
    np.testing.assert_allclose(a.vel_ned_mps[:, 2], -32.0)


def test_out_of_span_and_bad_method() -> None:
    tr = two_epochs(0.0, 0.1)
    with pytest.raises(ValidationError, match="outside"):
        pose_at(tr, [T0 - 1.0])
    with pytest.raises(ValidationError, match="method"):
        pose_at(tr, [T0], method="cubic")  # type: ignore[arg-type]
