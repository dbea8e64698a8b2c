"""Thesis trajectory methods: HS registration (8.14), DR heading (8.15-8.17), segments (10.3)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.sim import gnss, platform, scenario
from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory.heading import DrHeading, dr_heading, fuse_heading, smooth_heading_bias
from mobilemap.trajectory.polynomial import PolynomialSettings, polynomial_trajectory
from mobilemap.trajectory.registration import (
    fill_rtk_gaps,
    match_epochs,
    register_hs_to_rtk,
    rtk_gaps,
)
from mobilemap.trajectory.segments import CURVE, STRAIGHT, segment_by_yaw_rate

LEVER = np.array([-0.2, 0.0, -1.1])


@lru_cache(maxsize=1)
def _data(seed: int = 3):  # type: ignore[no-untyped-def]
    run = simulate_sensor_run(
        "trailer",
        seed,
        duration_s=160.0,
        antenna_lever_arm_b_m=LEVER,
        outage_offsets_s=(70.0, 100.0),
    )
    m = run.motion
    rtk = run.rtk
    hs = run.hs
    ah = run.ahrs
    truth = run.truth
    outage = run.outage
    return m, rtk, hs, ah, truth, outage


def _antenna_ned(m, t, origin):  # type: ignore[no-untyped-def]
    ecef, _, _, _ = gnss.antenna_truth(m, t, LEVER)
    lat, lon, h = frames.ecef2geodetic(ecef[:, 0], ecef[:, 1], ecef[:, 2])
    return np.stack(frames.geodetic2ned(lat, lon, h, *origin), axis=-1)


# --- registration (8.1.2) -------------------------------------------------------------------


def test_match_epochs() -> None:
    ia, ib = match_epochs(np.array([0.0, 0.1, 0.2, 0.5]), np.array([0.0, 0.25, 0.5]), tol_s=0.01)
    assert ia.tolist() == [0, 3] and ib.tolist() == [0, 2]


def test_registration_recovers_known_transform() -> None:
    m, rtk, hs, *_ = _data()
    # HS = RTK rotated by 2 deg about down and shifted: the fit must find the inverse exactly
    f = rtk.fixes.select(rtk.fixes.quality == 4)
    o = (float(f.lat_rad[0]), float(f.lon_rad[0]), float(f.h_m[0]))
    p = np.stack(frames.geodetic2ned(f.lat_rad, f.lon_rad, f.h_m, *o), axis=-1)
    psi = np.radians(2.0)
    r = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    q = p @ r.T + np.array([3.0, -2.0, 1.5])
    lat, lon, h = frames.ned2geodetic(q[:, 0], q[:, 1], q[:, 2], *o)
    fake_hs = f.replace(lat_rad=lat, lon_rad=lon, h_m=h, quality=np.ones(len(f)))
    reg = register_hs_to_rtk(rtk.fixes, fake_hs, origin_rad_m=o)
    assert reg.yaw_rad == pytest.approx(-psi, abs=1e-9)
    back, cov = reg.apply(q)
    assert np.max(np.abs(back - p)) < 1e-6
    assert cov.shape == (len(f), 3, 3) and np.all(cov[:, 0, 0] >= 0)
    # the 6-parameter fit cannot tilt about a nearly straight track: it raises
    with pytest.raises(EstimationError, match="collinear"):
        register_hs_to_rtk(rtk.fixes, fake_hs, origin_rad_m=o, mode="3d")
    # on a planar square it recovers the same transform
    sq = np.array([[0, 0, 0], [50, 0, 0], [50, 50, 0], [0, 50, 0]], float)
    pts = np.concatenate([sq + [0, 0, z] for z in np.linspace(0, 0.3, 5)])
    qq = pts @ r.T + np.array([3.0, -2.0, 1.5])
    la, lo, hh = frames.ned2geodetic(pts[:, 0], pts[:, 1], pts[:, 2], *o)
    la2, lo2, hh2 = frames.ned2geodetic(qq[:, 0], qq[:, 1], qq[:, 2], *o)
    t = np.arange(pts.shape[0], dtype=float)
    a = f.select(slice(0, pts.shape[0])).replace(t_gps_s=t, lat_rad=la, lon_rad=lo, h_m=hh)
    b = a.replace(lat_rad=la2, lon_rad=lo2, h_m=hh2, quality=np.ones(t.size))
    reg3 = register_hs_to_rtk(a, b, origin_rad_m=o, mode="3d")
    assert np.max(np.abs(reg3.apply(qq)[0] - pts)) < 1e-5
    assert reg3.cov_params.shape == (6, 6)


def test_registration_too_few_pairs_raises() -> None:
    m, rtk, hs, *_ = _data()
    with pytest.raises(EstimationError, match="pairs"):
        register_hs_to_rtk(rtk.fixes, hs.fixes.select(slice(0, 3)))


def test_hs_fill_removes_most_of_the_bias_in_the_outage() -> None:
    m, rtk, hs, ah, truth, outage = _data()
    gaps = rtk_gaps(rtk.fixes)
    assert len(gaps) == 1 and gaps[0][0] < outage[0] + 0.2 and gaps[0][1] > outage[1]
    fill = fill_rtk_gaps(rtk.fixes, hs.fixes)
    assert fill.gaps == gaps and len(fill.registrations) == 1
    fx = fill.fixes.select(fill.filled)
    o = fill.registrations[0].origin_rad_m
    err = np.stack(frames.geodetic2ned(fx.lat_rad, fx.lon_rad, fx.h_m, *o), -1) - _antenna_ned(
        m, fx.t_gps_s, o
    )
    inside = (hs.fixes.t_gps_s > gaps[0][0]) & (hs.fixes.t_gps_s < gaps[0][1])
    raw_h = np.sqrt(np.mean(np.sum(hs.truth_error_ned_m[inside, :2] ** 2, axis=1)))
    reg_h = np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))
    print(f"HS horizontal error in the gap: raw {raw_h:.2f} m, registered {reg_h:.2f} m")
    assert raw_h > 3.0  # the simulated bias
    assert reg_h < 0.45 * raw_h
    # the reported sigmas are of the right size (NEES per axis within a factor 3 of 1)
    sd = np.stack([fx.sd_n_m, fx.sd_e_m, fx.sd_d_m], -1)
    nees = np.mean((err / sd) ** 2)
    assert 0.3 < nees < 3.0
    # time-sorted, nothing of the RTK lost outside the gap
    assert np.all(np.diff(fill.fixes.t_gps_s) >= 0)
    outside = (rtk.fixes.t_gps_s <= gaps[0][0]) | (rtk.fixes.t_gps_s >= gaps[0][1])
    assert (~fill.filled).sum() == outside.sum()


# --- dead-reckoning heading (8.1.3) ---------------------------------------------------------


def test_dr_heading_loop_through_180() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 60.0, 0.05)
    r, w = 20.0, 2 * np.pi / 60.0  # a full circle in 60 s, heading crosses +/-180 deg
    ang = w * t
    ne = np.stack([r * np.sin(ang), r * (1 - np.cos(ang))], -1) + rng.normal(0, 0.01, (t.size, 2))
    cov = np.broadcast_to(np.eye(2) * 1e-4, (t.size, 2, 2))
    dr = dr_heading(t, ne, cov, window_s=1.0)
    true = frames.wrap_angle(ang)
    err = np.degrees(frames.wrap_angle(dr.yaw_rad[dr.valid] - true[dr.valid]))
    assert dr.valid.mean() > 0.98
    assert np.sqrt(np.mean(err**2)) < 1.0 and np.max(np.abs(err)) < 3.0
    assert np.nanmax(dr.yaw_rad) > np.radians(170) and np.nanmin(dr.yaw_rad) < -np.radians(170)
    # sigma: lateral sd sqrt(2) cm over a ~2 m chord
    assert np.nanmedian(dr.sd_rad) == pytest.approx(np.sqrt(2) * 0.01 / (r * w), rel=0.05)


def test_static_platform_has_no_dr_heading() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 20.0, 0.05)
    x = np.where(t < 10, 0.0, (t - 10) * 1.0)
    ne = np.stack([x, np.zeros_like(x)], -1) + rng.normal(0, 0.01, (t.size, 2))
    dr = dr_heading(t, ne, window_s=1.0)
    assert not dr.valid[t < 9.4].any() and np.all(np.isnan(dr.yaw_rad[t < 9.4]))
    assert dr.valid[(t > 11) & (t < 19)].all()
    yaw, sd, w = fuse_heading(np.full(t.size, 0.3), np.full(t.size, 0.02), dr)
    assert np.all(yaw[t < 9.4] == pytest.approx(0.3)) and np.all(w[t < 9.4] == 0)


def test_fusion_weights_and_wrap() -> None:
    n = 4
    dr = DrHeading(
        t_gps_s=np.arange(n, dtype=float),
        yaw_rad=np.radians([179.0, 179.0, 10.0, 10.0]),
        sd_rad=np.radians([1.0, 2.0, 1.0, 1.0]),
        chord_m=np.ones(n),
        valid=np.array([True, True, True, False]),
    )
    ya = np.radians([-179.0, -179.0, 20.0, 20.0])
    sa = np.radians([1.0, 1.0, 3.0, 3.0])
    yaw, sd, w = fuse_heading(ya, sa, dr)
    assert np.degrees(yaw[0]) == pytest.approx(-180.0, abs=1e-9) or np.degrees(
        yaw[0]
    ) == pytest.approx(180.0, abs=1e-9)  # the mean of 179 and -179 is 180, not 0
    assert w[1] == pytest.approx(1.0 / 5.0)  # var 1 vs 4
    assert np.degrees(yaw[1]) == pytest.approx(-179.0 - 0.4, abs=1e-9)
    assert w[2] == pytest.approx(0.9) and np.degrees(yaw[2]) == pytest.approx(11.0)
    assert np.degrees(sd[2]) == pytest.approx(np.sqrt(9.0 / 10.0))
    assert w[3] == 0 and yaw[3] == pytest.approx(ya[3]) and sd[3] == pytest.approx(sa[3])
    _, _, w_sd = fuse_heading(ya, sa, dr, weighting="sd")
    assert w_sd[2] == pytest.approx(0.75)


def test_fused_heading_beats_both_on_simulated_data() -> None:
    m, rtk, hs, ah, truth, outage = _data()
    tp = polynomial_trajectory(
        rtk.fixes,
        ah.solution,
        antenna_lever_arm_b_m=tuple(LEVER),
        settings=PolynomialSettings(fuse_dr_heading=False),
    )
    o = (tp.lat_rad[0], tp.lon_rad[0], tp.h_m[0])
    ned = np.stack(frames.geodetic2ned(tp.lat_rad, tp.lon_rad, tp.h_m, *o), -1)
    dr = dr_heading(
        tp.t_gps_s, ned[:, :2], tp.cov_pos_ned_m2[:, :2, :2], window_s=1.0, end_correlation=0.95
    )
    yt = frames.slerp_rpy(tp.t_gps_s, truth.t_gps_s, truth.rpy_rad)[:, 2]
    sd_a = np.sqrt(tp.cov_rpy_rad2[:, 2, 2])
    yf, sf, w = fuse_heading(tp.rpy_rad[:, 2], sd_a, dr)
    v = dr.valid

    def rms(y: np.ndarray) -> float:
        return float(np.degrees(np.sqrt(np.mean(frames.wrap_angle(y[v] - yt[v]) ** 2))))

    e_dr, e_a, e_f = rms(dr.yaw_rad), rms(tp.rpy_rad[:, 2]), rms(yf)
    print(f"yaw rmse while moving: DR {e_dr:.2f}, AHRS {e_a:.2f}, fused {e_f:.2f} deg")
    assert v.mean() > 0.3
    # the AHRS yaw error is a slowly varying bias, not white: the fusion gains a lot on the
    # AHRS and stays at the DR level (measured: DR 0.68, AHRS 1.03, fused 0.69 deg)
    assert e_f < 0.75 * e_a and e_f < 1.05 * e_dr
    assert np.all(sf[v] <= sd_a[v] + 1e-12)


def test_heading_bias_smoother_beats_epoch_fusion() -> None:
    """AHRS yaw = truth + a Gauss-Markov bias (30 s, 1.5 deg); DR = truth + white 0.5 deg while
    moving only. The smoothed bias beats eq. 8.17 epoch by epoch, is honest, and reverts to
    the AHRS sd far from any DR heading."""
    rng = np.random.default_rng(11)
    dt, tau, sb = 0.05, 30.0, np.radians(1.5)
    t = np.arange(0.0, 600.0, dt)
    phi = np.exp(-dt / tau)
    b = np.zeros(t.size)
    b[0] = rng.normal(0, sb)
    q = rng.normal(0, sb * np.sqrt(1 - phi**2), t.size)
    for i in range(1, t.size):
        b[i] = phi * b[i - 1] + q[i]
    truth = frames.wrap_angle(0.01 * t)
    moving = (t > 60) & (t < 400)
    sd_dr = np.radians(0.5)
    # DR errors independent from one 2 s chord to the next (constant within a chord)
    e_dr = np.repeat(rng.normal(0, sd_dr, t.size // 40 + 1), 40)[: t.size]
    dr = DrHeading(
        t_gps_s=t,
        yaw_rad=np.where(moving, frames.wrap_angle(truth + e_dr), np.nan),
        sd_rad=np.where(moving, sd_dr, np.nan),
        chord_m=np.where(moving, 2.0, 0.0),
        valid=moving,
        span_s=np.full(t.size, 2.0),
    )
    ya = frames.wrap_angle(truth + b)
    sa = np.full(t.size, sb)
    ys, ss, used = smooth_heading_bias(ya, sa, dr, tau_s=tau)
    ye, _, _ = fuse_heading(ya, sa, dr)
    es = frames.wrap_angle(ys - truth)
    ee = frames.wrap_angle(ye - truth)
    m = moving
    rms_s, rms_e = np.sqrt(np.mean(es[m] ** 2)), np.sqrt(np.mean(ee[m] ** 2))
    print(f"moving: smoothed {np.degrees(rms_s):.3f}, epoch 8.17 {np.degrees(rms_e):.3f} deg")
    assert rms_s < 0.9 * rms_e  # measured 0.40 vs 0.49 deg
    assert 0.5 < np.mean((es[m] / ss[m]) ** 2) < 2.0  # honest sd
    assert 20 < used.sum() < 200  # one DR heading per 2 s chord
    far = t > 550
    assert np.all(ss[far] > 0.95 * sb) and np.all(ss[m] < 0.5 * sb)


# --- segmentation (10.3) --------------------------------------------------------------------


def test_segmentation_matches_track_curvature() -> None:
    sc = scenario.get_scenario("trailer", duration_s=300.0)
    tr = platform.make_track(sc, np.random.default_rng(6))
    m = platform.build_motion(sc, np.random.default_rng(5), track=tr)
    sp = np.hypot(m.vel_ned_mps[:, 0], m.vel_ned_mps[:, 1])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(m.t_gps_s))])
    rate = tr.at(s)[2] * sp  # true yaw rate from the track's curvature
    sub = slice(None, None, 5)  # 20 Hz, as the AHRS
    seg = segment_by_yaw_rate(m.t_gps_s[sub], m.rpy_rad[sub, 2], moving=m.moving[sub])
    true_curve = np.abs(rate[sub]) > np.radians(0.5)
    assert np.mean((seg.labels == CURVE) == true_curve) > 0.97
    # no straight epoch is in a sharp part of a curve; every curve is found
    assert np.max(np.abs(rate[sub][seg.labels == STRAIGHT])) < np.radians(1.0)
    n_true = np.sum(np.diff(true_curve.astype(int)) == 1)
    assert len(seg.intervals("curve")) == n_true >= 1
    assert seg.intervals("static")[0][0] == pytest.approx(m.t_gps_s[0])
    for s0 in seg.segments:
        assert s0.t1 - s0.t0 >= 3.0 - 0.05
