"""Trajectory methods on simulated data: EKF+RTS vs the AHRS-only and polynomial methods."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.records import FixQuality
from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory import ekf, evaluate
from mobilemap.trajectory.ahrs import ahrs_trajectory
from mobilemap.trajectory.polynomial import (
    fit_multi_polynomial,
    fit_polynomial,
    polynomial_trajectory,
    split_track,
)
from mobilemap.trajectory.rts import rts_smooth

LEVER = np.array([-0.2, 0.0, -1.1])
# the simulated receiver reports 0.8 x its true sigmas (optimistic GST): undo it
CFG = dict(antenna_lever_arm_b_m=tuple(LEVER), gnss_sd_scale=1.25)


@lru_cache(maxsize=1)
def _data(seed: int = 3, duration_s: float = 160.0):  # type: ignore[no-untyped-def]
    run = simulate_sensor_run(
        "trailer",
        seed,
        duration_s=duration_s,
        antenna_lever_arm_b_m=LEVER,
        outage_offsets_s=(70.0, 100.0),
    )
    m = run.motion
    rtk = run.rtk
    raw = run.imu
    ah = run.ahrs
    truth = run.truth
    outage = run.outage
    fwd = ekf.ekf_forward(rtk.fixes, raw.samples, ahrs=ah.solution, config=ekf.EkfConfig(**CFG))
    return m, rtk, raw, ah, truth, outage, fwd


def _fixed_mask(rtk, outage):  # type: ignore[no-untyped-def]
    """Epochs outside the outage where the receiver is RTK-fixed (float recovery excluded)."""
    f = rtk.fixes
    fixed_t = f.t_gps_s[f.quality == int(FixQuality.RTK_FIXED)]

    def fn(t: np.ndarray) -> np.ndarray:
        j = np.clip(np.searchsorted(fixed_t, t), 1, fixed_t.size - 1)
        near = np.minimum(np.abs(fixed_t[j] - t), np.abs(fixed_t[j - 1] - t)) < 0.11
        return ~near  # "inside" = not fixed

    return fn


def test_ekf_rts_accuracy_and_outage_bound() -> None:
    m, rtk, raw, ah, truth, outage, fwd = _data()
    sm = rts_smooth(fwd).to_trajectory("ekf-rts")
    tab = evaluate.compare_trajectories(sm, truth, outage_mask_fn=_fixed_mask(rtk, outage))
    print(tab)
    assert tab["outside"]["rmse_h_m"] < 0.03  # cm level with RTK fixed
    assert tab["outside"]["rmse_v_m"] < 0.03
    out = evaluate.compare_trajectories(sm, truth, intervals=[outage])
    assert out["inside"]["max_h_m"] < 1.5  # 30 s without GNSS, bridged by the smoother
    assert out["all"]["rmse_roll_deg"] < 0.4 and out["all"]["rmse_pitch_deg"] < 0.4
    assert fwd.n_updates["gnss_pos"] > 1000 and fwd.n_updates["zupt"] > 100


def test_ekf_rts_beats_ahrs_and_polynomial_in_outage() -> None:
    m, rtk, raw, ah, truth, outage, fwd = _data()
    sm = rts_smooth(fwd).to_trajectory("ekf-rts")
    t_a = ahrs_trajectory(rtk.fixes, ah.solution, antenna_lever_arm_b_m=tuple(LEVER))
    t_p = polynomial_trajectory(rtk.fixes, ah.solution, antenna_lever_arm_b_m=tuple(LEVER))
    res = {}
    for name, tr in (("ekf-rts", sm), ("ahrs", t_a), ("polynomial", t_p)):
        res[name] = evaluate.compare_trajectories(tr, truth, intervals=[outage])
    print({k: (v["inside"]["rmse_h_m"], v["outside"]["rmse_h_m"]) for k, v in res.items()})
    for other in ("ahrs", "polynomial"):
        assert res["ekf-rts"]["inside"]["rmse_h_m"] * 2 <= res[other]["inside"]["rmse_h_m"]
        assert res["ekf-rts"]["outside"]["rmse_h_m"] <= res[other]["outside"]["rmse_h_m"] * 1.05


def test_smoothed_nees() -> None:
    m, rtk, raw, ah, truth, outage, fwd = _data()
    sm = rts_smooth(fwd).to_trajectory("ekf-rts")
    moving = np.interp(sm.t_gps_s, m.t_gps_s, m.moving.astype(float)) > 0.5
    tab = evaluate.compare_trajectories(sm, truth, outage_mask_fn=lambda t: moving)
    print(tab["inside"]["nees_pos"], tab["inside"]["nees_att"])
    # measured while moving; see the report for the static periods
    assert 0.3 < tab["inside"]["nees_pos"] < 3.0
    assert 0.3 < tab["inside"]["nees_att"] < 3.0


def test_wrong_lever_arm_sign_fits_worse() -> None:
    m, rtk, raw, ah, truth, outage, fwd = _data()
    bad = dict(CFG, antenna_lever_arm_b_m=tuple(-LEVER))
    f_bad = ekf.ekf_forward(rtk.fixes, raw.samples, ahrs=ah.solution, config=ekf.EkfConfig(**bad))
    good = evaluate.compare_trajectories(rts_smooth(fwd).to_trajectory(), truth)
    worse = evaluate.compare_trajectories(rts_smooth(f_bad).to_trajectory(), truth)
    assert worse["all"]["rmse_v_m"] > 5 * good["all"]["rmse_v_m"]
    assert worse["all"]["rmse_v_m"] > 1.5  # 2 x 1.1 m vertical lever arm


def test_multi_polynomial_is_c1_and_split() -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0, 100, 1001)
    x = np.where(t < 50, t, 50 + (t - 50) * np.cos(np.radians(40)))
    y = np.where(t < 50, 0.0, (t - 50) * np.sin(np.radians(40)))
    xy = np.stack([x, y], -1) + rng.normal(0, 0.01, (t.size, 2))
    brk = split_track(xy, np.full(t.size, 0.01))
    assert any(abs(t[b] - 50) < 3 for b in brk[1:-1])
    tb = np.array([0.0, 50.0, 100.0 + 1e-9])
    coef, tbb, s0 = fit_multi_polynomial(t, xy[:, 1], np.full(t.size, 1e4), tb, 3)
    d = tbb[1] - tbb[0]
    v_left = np.polynomial.polynomial.polyval(d, coef[0])
    dv_left = np.polynomial.polynomial.polyval(d, np.polynomial.polynomial.polyder(coef[0]))
    assert v_left == pytest.approx(coef[1, 0], abs=1e-9)
    assert dv_left == pytest.approx(coef[1, 1], abs=1e-9)
    single = fit_polynomial(t, xy[:, 1], np.full(t.size, 1e4), 3).sigma0
    assert s0 < 0.5 * single


def test_static_levelling_recovers_roll_pitch() -> None:
    rpy = np.radians([2.0, -3.0, 50.0])
    g = 9.81
    f_b = frames.rpy2dcm(rpy).T @ np.array([0.0, 0.0, -g])
    roll, pitch = ekf.level_from_accel(f_b)
    assert roll == pytest.approx(rpy[0], abs=1e-12)
    assert pitch == pytest.approx(rpy[1], abs=1e-12)
