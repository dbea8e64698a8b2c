"""The compiled RTS smoother against the plain numpy recursion it replaced.

The forward pass is that of ``test_traj_methods`` (simulated trailer survey, seed 3, an RTK
outage from 70 to 100 s); resets and a singular prior are then planted in copies of it so that
the recursion's break and its least-squares fallback are exercised too.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory import ekf
from mobilemap.trajectory.ekf_result import ForwardPass
from mobilemap.trajectory.ekf_state import MB
from mobilemap.trajectory.mechanization import (
    ATT,
    BA,
    BG,
    VEL,
    NavState,
    earth_terms,
    exp_so3,
)
from mobilemap.trajectory.rts import rts_smooth

LEVER = np.array([-0.2, 0.0, -1.1])
R_EARTH_M = 6.4e6  # to express latitude/longitude differences in metres


@lru_cache(maxsize=1)
def _forward() -> ForwardPass:
    run = simulate_sensor_run(
        "trailer", 3, duration_s=160.0, antenna_lever_arm_b_m=LEVER, outage_offsets_s=(70.0, 100.0)
    )
    cfg = ekf.EkfConfig(antenna_lever_arm_b_m=tuple(LEVER), gnss_sd_scale=1.25)
    return ekf.ekf_forward(run.rtk.fixes, run.imu.samples, ahrs=run.ahrs.solution, config=cfg)


def _reference(fwd: ForwardPass) -> ForwardPass:
    """The numpy implementation the compiled one replaced (kept verbatim in meaning)."""
    lat, lon, h = fwd.lat_rad.copy(), fwd.lon_rad.copy(), fwd.h_m.copy()
    vel, r, ps, bias = (
        fwd.vel_ned_mps.copy(),
        fwd.r_b_n.copy(),
        fwd.p_post.copy(),
        fwd.bias_est.copy(),
    )
    ds_all = np.zeros_like(fwd.dx)
    n = fwd.dx.shape[1]
    ds = np.zeros(n)
    phi_all = fwd.phi
    for k in range(fwd.t_gps_s.size - 2, -1, -1):
        if fwd.reset[k + 1]:
            ds = np.zeros(n)
            continue
        p_post, p_prior, phi = fwd.p_post[k], fwd.p_prior[k + 1], phi_all[k + 1]
        try:
            a = np.linalg.solve(p_prior, phi @ p_post).T
        except np.linalg.LinAlgError:
            a = (np.linalg.pinv(p_prior) @ phi @ p_post).T
        ds = a @ (ds + fwd.dx[k + 1])
        pk = p_post + a @ (ps[k + 1] - p_prior) @ a.T
        ps[k] = 0.5 * (pk + pk.T)
        ds_all[k] = ds
        terms = earth_terms(NavState(lat[k], lon[k], h[k], vel[k], r[k]))
        lat[k] -= ds[0] / (terms.m_m + h[k])
        lon[k] -= ds[1] / ((terms.n_m + h[k]) * np.cos(lat[k]))
        h[k] += ds[2]
        vel[k] = vel[k] - ds[VEL]
        r[k] = exp_so3(-ds[ATT]) @ r[k]
        bias[k, :6] -= ds[BA.start : BG.stop]
        bias[k, 6] -= ds[MB]
    return dataclasses.replace(
        fwd, lat_rad=lat, lon_rad=lon, h_m=h, vel_ned_mps=vel, r_b_n=r, dx=ds_all, p_post=ps,
        bias_est=bias,
    )  # fmt: skip


def _max_diffs(a: ForwardPass, b: ForwardPass) -> dict[str, float]:
    return {
        "lat_m": float(np.max(np.abs(a.lat_rad - b.lat_rad)) * R_EARTH_M),
        "lon_m": float(np.max(np.abs(a.lon_rad - b.lon_rad)) * R_EARTH_M),
        "h_m": float(np.max(np.abs(a.h_m - b.h_m))),
        "vel": float(np.max(np.abs(a.vel_ned_mps - b.vel_ned_mps))),
        "r": float(np.max(np.abs(a.r_b_n - b.r_b_n))),
        "dx": float(np.max(np.abs(a.dx - b.dx))),
        "p": float(np.max(np.abs(a.p_post - b.p_post))),
        "bias": float(np.max(np.abs(a.bias_est - b.bias_est))),
    }


def _check_same(fwd: ForwardPass) -> ForwardPass:
    got, want = rts_smooth(fwd), _reference(fwd)
    diffs = _max_diffs(got, want)
    assert max(diffs.values()) <= 1e-9, diffs
    np.testing.assert_array_equal(got.t_gps_s, fwd.t_gps_s)
    np.testing.assert_array_equal(got.p_prior, fwd.p_prior)
    np.testing.assert_array_equal(got.phi_ins, fwd.phi_ins)
    np.testing.assert_array_equal(got.phi_diag, fwd.phi_diag)
    return got


@pytest.mark.slow
def test_compiled_rts_matches_reference() -> None:
    fwd = _forward()
    got = _check_same(fwd)
    # the smoother did something: the state moved back from the forward one inside the outage
    ins = (fwd.t_gps_s > fwd.t_gps_s[0] + 75.0) & (fwd.t_gps_s < fwd.t_gps_s[0] + 95.0)
    moved = np.hypot(got.lat_rad - fwd.lat_rad, got.lon_rad - fwd.lon_rad)[ins] * R_EARTH_M
    assert np.median(moved) > 0.01
    # and it does not touch its input
    np.testing.assert_array_equal(_forward().lat_rad, fwd.lat_rad)


@pytest.mark.slow
def test_compiled_rts_resets_and_singular_prior() -> None:
    fwd = _forward()
    k_n = fwd.t_gps_s.size
    reset = fwd.reset.copy()
    reset[[k_n // 3, k_n // 2, k_n - 1]] = True
    planted = dataclasses.replace(fwd, reset=reset)
    got = _check_same(planted)
    # no smoothing across a reset: the epoch before it keeps its forward state
    for k in (k_n // 3 - 1, k_n // 2 - 1, k_n - 2):
        assert got.lat_rad[k] == fwd.lat_rad[k]
        np.testing.assert_array_equal(got.p_post[k], fwd.p_post[k])
        assert not got.dx[k].any()
    # a singular prior (one state without variance) takes the pseudo-inverse branch
    p_prior = fwd.p_prior.copy()
    k_s = 2 * k_n // 3
    p_prior[k_s, MB, :] = 0.0
    p_prior[k_s, :, MB] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.solve(p_prior[k_s], np.eye(p_prior.shape[1]))
    _check_same(dataclasses.replace(fwd, p_prior=p_prior))
