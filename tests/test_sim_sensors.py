"""Sensor models of the simulator: GNSS receivers, AHRS440 raw sensors and its embedded filter.

A simple Motion is built here (static, straights and curves at cart speed) so that these tests
do not depend on the platform model; one integration test uses ``build_motion`` when present.
"""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap.frames import (
    earth_rate_ned,
    geodetic2ned,
    gravity_ned,
    ned2geodetic,
    rpy2dcm,
    transport_rate_ned,
)
from mobilemap.records import FixQuality, Motion
from mobilemap.sim.ahrs_filter import AhrsConfig, simulate_ahrs
from mobilemap.sim.gnss import HsConfig, RtkConfig, antenna_truth, simulate_hs, simulate_rtk
from mobilemap.sim.imu import ImuConfig, gauss_markov, simulate_imu

LAT0, LON0, H0 = np.deg2rad(48.58), np.deg2rad(7.75), 190.0
T0 = 1.0e9  # GPS seconds, a round epoch


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def make_motion(
    *,
    rate_hz: float = 100.0,
    static_s: float = 120.0,
    speed: float = 0.65,
    end_static_s: float = 30.0,
    legs: tuple[tuple[float, float], ...] = (
        (150.0, 0.0),
        (30.0, 3.0),
        (100.0, 0.0),
        (20.0, -3.0),
        (130.0, 0.0),
    ),
    tilt_deg: tuple[float, float] = (0.5, -0.3),
    vib_deg: tuple[float, float] = (0.2, 0.15),
) -> Motion:
    """Static, then legs of (duration s, yaw rate deg/s) at constant speed, then static."""
    move_s = sum(d for d, _ in legs)
    n = int(round((static_s + move_s + end_static_s) * rate_hz)) + 1
    dt = 1.0 / rate_hz
    tt = np.arange(n) * dt
    env = _smooth((tt - static_s) / 5.0) * (1.0 - _smooth((tt - (static_s + move_s - 5.0)) / 5.0))
    v = speed * env
    yr = np.zeros(n)
    s0 = static_s
    for d, r in legs:
        yr += np.deg2rad(r) * (_smooth(tt - s0) - _smooth(tt - s0 - d))
        s0 += d
    yaw = np.deg2rad(20.0) + np.concatenate([[0.0], np.cumsum(0.5 * (yr[1:] + yr[:-1]) * dt)])
    roll = np.deg2rad(tilt_deg[0]) + np.deg2rad(vib_deg[0]) * env * np.sin(2 * np.pi * 1.3 * tt)
    pitch = np.deg2rad(tilt_deg[1]) + np.deg2rad(vib_deg[1]) * env * np.sin(
        2 * np.pi * 0.9 * tt + 1.0
    )
    vel = np.stack([v * np.cos(yaw), v * np.sin(yaw), np.zeros(n)], axis=1)
    pos = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)])
    acc = np.gradient(vel, dt, axis=0)
    lat, lon, h = ned2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], LAT0, LON0, H0)
    rpy = np.stack([roll, pitch, yaw], axis=1)
    dr, dp, dy = (np.gradient(a, dt) for a in (roll, pitch, yaw))
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    w_nb = np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=1)
    r = rpy2dcm(rpy)
    w_ie, w_en = earth_rate_ned(lat), transport_rate_ned(lat, h, vel)
    g = gravity_ned(lat, h)
    f_n = acc + np.cross(2 * w_ie + w_en, vel)
    f_n[:, 2] -= g
    return Motion(
        t_gps_s=T0 + tt,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        pos_ned_m=pos,
        vel_ned_mps=vel,
        acc_ned_mps2=acc,
        rpy_rad=rpy,
        omega_ib_b_radps=w_nb + np.einsum("nji,nj->ni", r, w_ie + w_en),
        f_b_mps2=np.einsum("nji,nj->ni", r, f_n),
        moving=env > 0,
        lat0_rad=LAT0,
        lon0_rad=LON0,
        h0_m=H0,
    )


@pytest.fixture(scope="module")
def motion() -> Motion:
    return make_motion()


@pytest.fixture(scope="module")
def static_motion() -> Motion:
    return make_motion(static_s=600.0, legs=(), end_static_s=0.0)


def _mask_window(motion: Motion, t_from: float, t_to: float) -> np.ndarray:
    t = motion.t_gps_s - motion.t_gps_s[0]
    return (t >= t_from) & (t < t_to)


# --- GNSS: RTK ---------------------------------------------------------------------------------


def test_rtk_epochs_and_lever_arm(motion: Motion) -> None:
    lever = np.array([0.3, -0.2, -0.8])
    sim = simulate_rtk(motion, np.random.default_rng(1), rate_hz=20.0, antenna_lever_arm_b_m=lever)
    f = sim.fixes
    k = f.t_gps_s * 20.0
    np.testing.assert_array_equal(k, np.round(k))  # exact multiples of 1/rate
    assert len(f) == int(round((motion.t_gps_s[-1] - motion.t_gps_s[0]) * 20)) + 1  # open sky
    # recorded minus true antenna position (computed independently, r_nav + R_b^n a) = error
    i = np.searchsorted(motion.t_gps_s, f.t_gps_s[::50])
    ant = motion.pos_ned_m[i] + rpy2dcm(motion.rpy_rad[i]) @ lever
    n, e, d = geodetic2ned(f.lat_rad[::50], f.lon_rad[::50], f.h_m[::50], LAT0, LON0, H0)
    rec = np.stack([n, e, d], axis=1)
    np.testing.assert_allclose(rec - ant, sim.truth_error_ned_m[::50], atol=2e-4)
    assert np.all(f.quality == FixQuality.RTK_FIXED)


def test_rtk_fixed_noise_matches_model(motion: Motion) -> None:
    cfg = RtkConfig()
    sim = simulate_rtk(motion, np.random.default_rng(2), rate_hz=10.0, config=cfg)
    assert len(sim.fixes) == 5801
    z = sim.truth_error_ned_m / sim.truth_sd_ned_m
    sd_h = np.std(z[:, :2]) * np.mean(sim.truth_sd_ned_m[:, 0])
    sd_v = np.std(z[:, 2]) * np.mean(sim.truth_sd_ned_m[:, 2])
    mean_scale = np.mean(sim.truth_sd_ned_m[:, 0]) / cfg.sd_fixed_h_m
    assert 0.85 < mean_scale < 1.15  # GDOP variation under open sky is small
    assert abs(np.std(z[:, :2]) - 1.0) < 0.1
    assert abs(np.std(z[:, 2]) - 1.0) < 0.15
    assert 0.010 < sd_h < 0.020 and 0.018 < sd_v < 0.032
    # time-correlated: the lag-1 s autocorrelation of a 2 s Gauss-Markov part of 70 % variance
    zn = z[:, 0]
    rho = np.corrcoef(zn[:-10], zn[10:])[0, 1]
    assert 0.3 < rho < 0.55  # expected 0.7 * exp(-0.5) = 0.42
    # GST sigmas: the receiver reports 0.8 x the true sigma (optimistic)
    ratio = sim.fixes.sd_n_m / sim.truth_sd_ned_m[:, 0]
    assert abs(np.median(ratio) - cfg.gst_factor) < 0.01
    assert 0.02 < np.std(np.log(ratio)) < 0.08
    # the errors normalised by the reported sigma are then 1/0.8 = 1.25 wide
    assert abs(np.std(sim.truth_error_ned_m[:, 0] / sim.fixes.sd_n_m) - 1.25) < 0.15
    # VTG velocity noise
    assert 0.025 < np.std(sim.truth_vel_error_ned_mps[:, :2]) < 0.037


def test_rtk_mask_outage_and_reacquisition(motion: Motion) -> None:
    masked = _mask_window(motion, 200.0, 260.0)
    cfg = RtkConfig()
    sim = simulate_rtk(motion, np.random.default_rng(3), masked=masked, config=cfg)
    t = sim.fixes.t_gps_s - motion.t_gps_s[0]
    q = sim.fixes.quality
    # no fix while masked, nor where the GDOP near the mask is above the cut
    assert not np.any((t >= 200.0) & (t < 260.0))
    assert np.all(sim.gdop <= cfg.gdop_cut)
    assert np.all(q[(t > 190.0) & (t < 200.0)] == FixQuality.RTK_FIXED)
    gap_before = 200.0 - t[t < 200.0].max()
    assert 0.5 < gap_before < 3.0  # GDOP cut drops the last ~1.4 s before the mask
    after = t >= 260.0
    qa, ta = q[after], t[after]
    # reacquisition: single, then float, then fixed, in that order, over tens of seconds
    order = [FixQuality.SINGLE, FixQuality.RTK_FLOAT, FixQuality.RTK_FIXED]
    first = [ta[qa == o].min() for o in order]
    last = [ta[qa == o].max() for o in order[:2]]
    assert first[0] < first[1] < first[2] and last[0] < first[1] and last[1] < first[2]
    assert 260.0 + cfg.single_s[0] <= first[1] <= 262.0 + cfg.single_s[1]
    assert 15.0 < first[2] - first[1] < 47.0
    # noise follows the quality
    err_h = np.hypot(sim.truth_error_ned_m[:, 0], sim.truth_error_ned_m[:, 1])
    assert np.median(err_h[after][qa == FixQuality.SINGLE]) > 0.5
    assert 0.05 < np.median(err_h[after][qa == FixQuality.RTK_FLOAT]) < 0.5
    assert np.median(err_h[q == FixQuality.RTK_FIXED]) < 0.04
    # the DOP rises near the mask: fewer satellites, larger HDOP
    near = (t > 260.0) & (t < 263.0)
    far = t > 400.0
    assert sim.fixes.hdop[near].mean() > sim.fixes.hdop[far].mean() + 0.5
    assert sim.fixes.n_sats[near].mean() < sim.fixes.n_sats[far].mean()


def test_rtk_deterministic(motion: Motion) -> None:
    masked = _mask_window(motion, 300.0, 320.0)
    a = simulate_rtk(motion, np.random.default_rng(7), masked=masked)
    b = simulate_rtk(motion, np.random.default_rng(7), masked=masked)
    c = simulate_rtk(motion, np.random.default_rng(8), masked=masked)
    assert a.fixes == b.fixes
    np.testing.assert_array_equal(a.truth_error_ned_m, b.truth_error_ned_m)
    assert not np.array_equal(a.fixes.lat_rad[:100], c.fixes.lat_rad[:100])


# --- GNSS: high sensitivity --------------------------------------------------------------------


def test_hs_noise_bias_and_reports(motion: Motion) -> None:
    cfg = HsConfig()
    sim = simulate_hs(motion, np.random.default_rng(4), config=cfg)
    f = sim.fixes
    assert len(f) == 2321 and np.all(f.t_gps_s * 4.0 == np.round(f.t_gps_s * 4.0))
    white = sim.truth_error_ned_m - sim.truth_bias_ned_m
    assert abs(np.std(white[:, :2]) / cfg.sd_white_h_m - 1.0) < 0.1
    assert abs(np.std(white[:, 2]) / cfg.sd_white_v_m - 1.0) < 0.1
    # first differences remove the slow bias: the same white sigma, from the recorded error alone
    d = np.diff(sim.truth_error_ned_m[:, :2], axis=0)
    assert abs(np.std(d) / np.sqrt(2.0) / cfg.sd_white_h_m - 1.0) < 0.1
    # hAcc/vAcc (sd_*) are the model's total sigma times acc_factor
    np.testing.assert_allclose(
        f.sd_n_m, cfg.acc_factor * np.hypot(cfg.sd_white_h_m, cfg.sd_bias_h_m)
    )
    np.testing.assert_allclose(
        f.sd_d_m, cfg.acc_factor * np.hypot(cfg.sd_white_v_m, cfg.sd_bias_v_m)
    )
    assert np.all(f.quality == FixQuality.SINGLE) and np.all(sim.fix_type == 3)
    v_err = sim.truth_vel_error_ned_mps[:, :2]
    assert 0.045 < np.std(v_err) < 0.07
    np.testing.assert_allclose(f.sd_vel_mps, cfg.sacc_factor * np.hypot(0.05, 0.03))


def test_hs_bias_ensemble_sigma() -> None:
    # the slow bias cannot be measured over one 10-min run; over 400 short runs its sd can
    m = make_motion(static_s=2.0, legs=(), end_static_s=0.0)
    cfg = HsConfig()
    b = np.array(
        [
            simulate_hs(m, np.random.default_rng(s), config=cfg).truth_bias_ned_m[0]
            for s in range(400)
        ]
    )
    assert abs(np.std(b[:, :2]) / cfg.sd_bias_h_m - 1.0) < 0.1
    assert abs(np.std(b[:, 2]) / cfg.sd_bias_v_m - 1.0) < 0.1


def test_hs_interruption(motion: Motion) -> None:
    cfg = HsConfig()
    masked = _mask_window(motion, 300.0, 310.0)
    sim = simulate_hs(motion, np.random.default_rng(5), masked_hs=masked, config=cfg)
    t = sim.fixes.t_gps_s - motion.t_gps_s[0]
    assert not np.any((t >= 300.0) & (t < 310.0 + cfg.reacq_s))
    twod = sim.fix_type == 2
    # the epoch at 310.0 s still holds masked samples in its (309.75, 310] window: the mask ends
    # at 310.25 s, the 2D fixes come reacq_s later for twod_s
    assert np.all((t[twod] >= 312.25) & (t[twod] < 313.25)) and twod.sum() == 4
    # 2D fixes hold the last 3D height
    np.testing.assert_array_equal(sim.fixes.h_m[twod], sim.fixes.h_m[t < 300.0][-1])


def test_gauss_markov_statistics() -> None:
    x = gauss_markov(np.random.default_rng(0), 200_000, 0.1, 2.0, 3.0)
    assert abs(np.std(x) / 3.0 - 1.0) < 0.03
    rho = np.mean(x[:-20] * x[20:]) / np.var(x)
    assert abs(rho - np.exp(-1.0)) < 0.03


# --- IMU ---------------------------------------------------------------------------------------


def test_imu_static_signs_and_earth_rate(static_motion: Motion) -> None:
    quiet = ImuConfig(
        gyro_arw_dpsh=0.0, accel_vrw_mpssqrth=0.0, mag_noise_gauss=0.0, mag_disturbance_gauss=0.0
    )
    m = make_motion(static_s=10.0, legs=(), end_static_s=0.0, tilt_deg=(0.0, 0.0))
    sim = simulate_imu(m, np.random.default_rng(1), config=quiet)
    tr = sim.truth
    k_a = np.eye(3) + np.diag(tr.accel_scale) + tr.accel_misalignment
    f = np.linalg.solve(k_a, (sim.samples.accel_mps2 - tr.accel_bias_mps2).T).T
    g = gravity_ned(LAT0, H0)
    np.testing.assert_allclose(f, np.tile([0.0, 0.0, -g], (len(f), 1)), atol=1e-9)
    k_g = np.eye(3) + np.diag(tr.gyro_scale) + tr.gyro_misalignment
    w = np.linalg.solve(k_g, (sim.samples.gyro_radps - tr.gyro_bias_radps).T).T
    # level, facing yaw = 20 deg: the Earth rate projected on the body axes
    w_ie = earth_rate_ned(LAT0)  # (7.29e-5 cos lat, 0, -7.29e-5 sin lat)
    expect = rpy2dcm(np.array([0.0, 0.0, np.deg2rad(20.0)])).T @ w_ie
    np.testing.assert_allclose(w, np.tile(expect, (len(w), 1)), atol=1e-10)
    assert abs(np.hypot(expect[0], expect[1]) - 7.292115e-5 * np.cos(LAT0)) < 1e-12
    assert abs(expect[2] + 7.292115e-5 * np.sin(LAT0)) < 1e-12
    # raw output with its biases: still (0, 0, -g) within the bias range
    a_mean = sim.samples.accel_mps2.mean(axis=0)
    assert np.all(np.abs(a_mean - [0.0, 0.0, -g]) < 0.0086 * 9.81 + 0.01 * g * np.r_[0, 0, 1])


def test_imu_noise_and_bias_match_model(static_motion: Motion) -> None:
    cfg = ImuConfig()
    sim = simulate_imu(static_motion, np.random.default_rng(2), config=cfg)
    s, tr = sim.samples, sim.truth
    dt = 0.01
    k_g = np.eye(3) + np.diag(tr.gyro_scale) + tr.gyro_misalignment
    w_true = static_motion.omega_ib_b_radps[: len(s)] @ k_g.T
    noise = s.gyro_radps - w_true - tr.gyro_bias_radps
    arw = np.std(noise) * np.sqrt(dt)  # rad/sqrt(s)
    assert abs(arw / cfg.gyro_arw_radpssqrt - 1.0) < 0.05
    # the same ARW from the raw static output alone: sd of 1-s averages (bias drift removed by
    # differencing consecutive averages)
    raw = (s.gyro_radps - w_true)[:60000].reshape(600, 100, 3).mean(axis=1)
    arw_raw = np.std(np.diff(raw, axis=0)) / np.sqrt(2.0) * np.sqrt(1.0)
    assert abs(arw_raw / cfg.gyro_arw_radpssqrt - 1.0) < 0.1
    k_a = np.eye(3) + np.diag(tr.accel_scale) + tr.accel_misalignment
    a_noise = s.accel_mps2 - static_motion.f_b_mps2[: len(s)] @ k_a.T - tr.accel_bias_mps2
    assert abs(np.std(a_noise) * np.sqrt(dt) / cfg.accel_vrw_mpssqrt - 1.0) < 0.05
    raw_a = (s.accel_mps2 - static_motion.f_b_mps2[: len(s)] @ k_a.T)[:60000]
    avg = raw_a.reshape(600, 100, 3).mean(axis=1)
    vrw_raw = np.std(np.diff(avg, axis=0)) / np.sqrt(2.0)
    assert abs(vrw_raw / cfg.accel_vrw_mpssqrt - 1.0) < 0.1
    # turn-on bias inside +/-0.1 deg/s; in-run drift of the size eq. 9.2 gives
    b0 = np.rad2deg(tr.gyro_turn_on_bias_radps)
    assert np.all(np.abs(b0) <= 0.1)
    drift = np.rad2deg(tr.gyro_bias_radps - tr.gyro_turn_on_bias_radps)
    assert np.all(np.abs(drift) < 0.2)
    inc = np.diff(drift[::100], axis=0)  # 1-s increments ~ 0.0055 deg/s
    assert abs(np.std(inc) / 0.0055 - 1.0) < 0.1
    assert np.all(np.abs(tr.gyro_scale) <= 0.01)
    assert np.all(np.abs(tr.accel_turn_on_bias_mps2) <= 8.5e-3 * 9.80665)
    # temperature warms up
    assert s.temp_c[-1000:].mean() > s.temp_c[:1000].mean() + 2.0


def test_imu_magnetometer_field_and_hard_iron() -> None:
    # a full turn on the spot: the horizontal field traces an ellipse off-centred by hard iron
    m = make_motion(
        static_s=5.0,
        speed=0.0,
        legs=((120.0, 3.0),),
        end_static_s=5.0,
        tilt_deg=(0.0, 0.0),
        vib_deg=(0.0, 0.0),
    )
    cfg = ImuConfig()
    sim = simulate_imu(m, np.random.default_rng(3), config=cfg)
    mag = sim.samples.mag_gauss
    tr = sim.truth
    f_tot = np.linalg.norm(tr.mag_earth_ned_gauss)
    assert abs(f_tot - 0.47) < 1e-12
    incl = np.rad2deg(np.arctan2(tr.mag_earth_ned_gauss[2], np.hypot(*tr.mag_earth_ned_gauss[:2])))
    assert abs(incl - 64.0) < 1e-9
    centre = 0.5 * (mag[:, :2].max(axis=0) + mag[:, :2].min(axis=0))
    # the centre of the trace is the hard iron plus the soft-iron share of the vertical field
    expect = tr.hard_iron_gauss[:2] + tr.soft_iron[:2, 2] * tr.mag_earth_ned_gauss[2]
    np.testing.assert_allclose(centre, expect, atol=0.01)
    assert np.linalg.norm(tr.hard_iron_gauss[:2]) > 0.01  # visible
    # the noise (white + disturbance) has the configured sd
    ideal = (
        np.einsum(
            "nji,j->ni",
            rpy2dcm(
                np.interp(sim.samples.t_gps_s, m.t_gps_s, m.rpy_rad[:, 2])[:, None] * [0, 0, 1]
            ),
            tr.mag_earth_ned_gauss,
        )
        @ tr.soft_iron.T
        + tr.hard_iron_gauss
    )
    res = mag - ideal
    expect_sd = np.hypot(cfg.mag_noise_gauss, cfg.mag_disturbance_gauss)
    assert abs(np.std(res) / expect_sd - 1.0) < 0.1


def test_imu_deterministic(motion: Motion) -> None:
    a = simulate_imu(motion, np.random.default_rng(11))
    b = simulate_imu(motion, np.random.default_rng(11))
    assert a.samples == b.samples
    np.testing.assert_array_equal(a.truth.gyro_bias_radps, b.truth.gyro_bias_radps)


# --- AHRS embedded filter ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def ahrs_runs(motion: Motion) -> dict[str, object]:
    rng = np.random.default_rng(21)
    g_imu, g_hs, g_ahrs = rng.spawn(3)
    imu = simulate_imu(motion, g_imu)
    hs = simulate_hs(motion, g_hs, antenna_lever_arm_b_m=np.array([0.0, 0.0, -0.6]))
    a = simulate_ahrs(motion, imu, hs, np.random.default_rng(5), packet="N1")
    masked = _mask_window(motion, 250.0, 370.0)
    hs_gap = simulate_hs(
        motion, g_hs.spawn(1)[0], masked_hs=masked, antenna_lever_arm_b_m=np.array([0.0, 0.0, -0.6])
    )
    b = simulate_ahrs(motion, imu, hs_gap, np.random.default_rng(5), packet="N1")
    return {"imu": imu, "hs": hs, "a": a, "b": b, "g_ahrs": g_ahrs}


def test_ahrs_attitude_errors_like_the_thesis(ahrs_runs: dict, motion: Motion) -> None:
    a = ahrs_runs["a"]
    assert len(a.solution) == int(round((motion.t_gps_s[-1] - motion.t_gps_s[0]) * 20)) + 1
    assert np.all(a.solution.t_gps_s * 20 == np.round(a.solution.t_gps_s * 20))
    e = np.rad2deg(a.truth_error_rpy_rad[400:])  # after 20 s of convergence
    rms = np.sqrt(np.mean(e**2, axis=0))
    rp = np.sqrt(np.mean(rms[:2] ** 2))
    assert 0.25 < rp < 0.8, rms
    assert 0.5 < rms[2] < 1.6, rms
    # velocity aided by the HS receiver: a few cm/s
    v = a.truth_error_vel_ned_mps[400:, :2]
    assert np.sqrt(np.mean(v**2)) < 0.1
    # the filter knows roughly how good it is
    sd = np.rad2deg(a.sd_rpy_rad[400:]).mean(axis=0)
    assert np.all(sd > 0.05) and np.all(sd < 3.0)


def test_ahrs_drifts_without_gnss_and_n1_position(ahrs_runs: dict, motion: Motion) -> None:
    a, b = ahrs_runs["a"], ahrs_runs["b"]
    t = a.solution.t_gps_s - motion.t_gps_s[0]
    gap = (t >= 280.0) & (t < 370.0)
    assert np.all(~b.gnss_valid[gap]) and np.all(b.gnss_valid[(t > 20) & (t < 249)])
    assert np.all(np.isnan(b.solution.lat_rad[gap])) and np.all(np.isfinite(a.solution.lat_rad))
    e_a = np.rad2deg(a.truth_error_rpy_rad[gap, :2])
    e_b = np.rad2deg(b.truth_error_rpy_rad[gap, :2])
    assert np.sqrt(np.mean(e_b**2)) > 1.3 * np.sqrt(np.mean(e_a**2))
    # velocity drifts too without GNSS
    v_a = np.sqrt(np.mean(a.truth_error_vel_ned_mps[gap, :2] ** 2))
    v_b = np.sqrt(np.mean(b.truth_error_vel_ned_mps[gap, :2] ** 2))
    assert v_b > 3.0 * v_a
    # A1-style corrected rates: the filter's bias estimate removes most of the turn-on bias
    imu = ahrs_runs["imu"]
    est = a.gyro_bias_est_radps[-1]
    true = imu.truth.gyro_bias_radps[-1]
    assert np.linalg.norm(est - true) < 0.6 * np.linalg.norm(true) + np.deg2rad(0.01)
    # N1 position: the antenna (no lever arm configured in the AHRS) with HS accuracy
    n, e_, d = geodetic2ned(a.solution.lat_rad, a.solution.lon_rad, a.solution.h_m, LAT0, LON0, H0)
    i = np.searchsorted(motion.t_gps_s, a.solution.t_gps_s)
    ecef, r_ne, _, _ = antenna_truth(motion, a.solution.t_gps_s, np.array([0.0, 0.0, -0.6]))
    ant = motion.pos_ned_m[i] + rpy2dcm(motion.rpy_rad[i]) @ np.array([0.0, 0.0, -0.6])
    dpos = np.stack([n, e_, d], axis=1) - ant
    assert np.sqrt(np.mean(dpos[:, :2] ** 2)) < 6.0


def test_ahrs_outputs_and_determinism(ahrs_runs: dict, motion: Motion) -> None:
    imu, hs = ahrs_runs["imu"], ahrs_runs["hs"]
    short = make_motion(static_s=30.0, legs=((40.0, 0.0), (20.0, 3.0)), end_static_s=5.0)
    runs = []
    for _ in range(2):
        g_i, g_h, g_a = np.random.default_rng(9).spawn(3)
        runs.append(simulate_ahrs(short, simulate_imu(short, g_i), simulate_hs(short, g_h), g_a))
    assert runs[0].solution == runs[1].solution and runs[0].imu == runs[1].imu
    a1 = simulate_ahrs(motion, imu, hs, np.random.default_rng(9))
    assert a1.packet == "A1" and np.all(np.isnan(a1.solution.lat_rad))
    assert a1.solution.yaw_is_true
    # corrected rates at rest: the bias-compensated gyros read near zero (Earth rate 0.004 deg/s)
    static = (a1.imu.t_gps_s - motion.t_gps_s[0] > 60) & (a1.imu.t_gps_s - motion.t_gps_s[0] < 115)
    w = np.rad2deg(a1.imu.gyro_radps[static].mean(axis=0))
    raw = np.rad2deg(imu.samples.gyro_radps[6000:11500].mean(axis=0))
    assert np.all(np.abs(w) < 0.04) and np.linalg.norm(w) < 0.5 * np.linalg.norm(raw)
    # corrected accelerations at rest: about (0, 0, -g) in body z-down
    f = a1.imu.accel_mps2[static].mean(axis=0)
    assert f[2] < -9.7 and np.hypot(f[0], f[1]) < 0.3
    # calibrated magnetic field has the Earth field's strength
    mnorm = np.linalg.norm(a1.imu.mag_gauss[static], axis=1).mean()
    assert abs(mnorm - 0.47) < 0.02
    with pytest.raises(Exception, match="multiple"):
        simulate_ahrs(motion, imu, hs, np.random.default_rng(9), rate_hz=30.0)
    with pytest.raises(Exception, match="packet"):
        simulate_ahrs(motion, imu, hs, np.random.default_rng(9), packet="X9")
    _ = AhrsConfig()


@pytest.mark.slow
def test_with_platform_motion() -> None:
    platform = pytest.importorskip("mobilemap.sim.platform")
    scenario = pytest.importorskip("mobilemap.sim.scenario")
    sc = scenario.get_scenario("boulevard", duration_s=420.0)
    rng = np.random.default_rng(3)
    g_m, g_i, g_h, g_a = rng.spawn(4)
    m = platform.build_motion(sc, g_m)
    imu = simulate_imu(m, g_i)
    hs = simulate_hs(m, g_h)
    a = simulate_ahrs(m, imu, hs, g_a)
    e = np.rad2deg(a.truth_error_rpy_rad[400:])
    rms = np.sqrt(np.mean(e**2, axis=0))
    assert 0.2 < np.sqrt(np.mean(rms[:2] ** 2)) < 0.8, rms
    assert 0.4 < rms[2] < 1.8, rms
    rtk = simulate_rtk(m, g_h.spawn(1)[0])
    assert np.all(rtk.fixes.quality == FixQuality.RTK_FIXED)
    assert np.std(rtk.truth_error_ned_m[:, 0]) < 0.03
