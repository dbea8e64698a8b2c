"""Mag/IMU filter of the thesis' cascaded AHRS filter (9.4.1.2, eq. 9.4-9.6, annex F)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.sim import gnss, imu, platform, scenario
from mobilemap.trajectory import ekf, evaluate, magimu
from mobilemap.trajectory.ekf_kernel import run_forward
from mobilemap.trajectory.ekf_result import psi2rpy_jacobian
from mobilemap.trajectory.magimu import field_norm_dip
from mobilemap.trajectory.measurements.mag_imu import mag_imu, mag_imu_conditions
from mobilemap.trajectory.mechanization import exp_so3

DEG = np.pi / 180.0
G = 9.80665
LEVER = np.array([-0.2, 0.0, -1.1])


def _earth_field(decl_rad: float, incl_deg: float = 64.0, total: float = 0.47) -> np.ndarray:
    inc = incl_deg * DEG
    return total * np.array(
        [np.cos(inc) * np.cos(decl_rad), np.cos(inc) * np.sin(decl_rad), np.sin(inc)]
    )


def _static_sensors(rpy: np.ndarray, m_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r_nb = np.swapaxes(frames.rpy2dcm(rpy), -1, -2)
    f_b = r_nb @ np.array([0.0, 0.0, -G])
    m_b = r_nb @ m_n
    return f_b, m_b


ATTITUDES_DEG = np.array(
    [
        [0.0, 0.0, 0.0],
        [2.0, -3.0, 45.0],
        [30.0, -20.0, 120.0],
        [-15.0, 25.0, -60.0],
        [5.0, 10.0, 179.9],
        [-5.0, -10.0, -179.9],
        [60.0, 40.0, 180.0 - 1e-7],
        [120.0, 10.0, -90.0],  # upside-down roll: the atan2 form of eq. 9.5 still holds
    ]
)


def test_measurement_recovers_static_attitude() -> None:
    decl = 2.0 * DEG
    m_n = _earth_field(decl)
    rpy = ATTITUDES_DEG * DEG
    f_b, m_b = _static_sensors(rpy, m_n)
    meas, r = magimu.mag_imu_measurement(f_b, m_b, declination_rad=decl, sd_f=0.05, sd_m=0.002)
    err = frames.wrap_angle(meas - rpy)
    assert np.max(np.abs(err)) < 1e-9
    assert r.shape == (len(rpy), 3, 3)
    assert np.all(np.linalg.eigvalsh(r) > 0)
    # one epoch at a time gives the same as the vectorised call
    m1, r1 = magimu.mag_imu_measurement(f_b[2], m_b[2], declination_rad=decl, sd_f=0.05, sd_m=0.002)
    np.testing.assert_allclose(m1, meas[2], atol=1e-12)
    np.testing.assert_allclose(r1, r[2], rtol=1e-12)


def test_iron_correction_round_trip() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(size=(50, 3)) * 0.3
    e = rng.normal(size=(3, 3)) * 0.03
    soft = np.eye(3) + 0.5 * (e + e.T)
    hard = np.array([0.03, -0.02, 0.05])
    np.testing.assert_allclose(magimu.correct_iron(m @ soft.T + hard, hard, soft), m, atol=1e-12)


@pytest.mark.parametrize("k", [0, 2, 3, 4, 6])
def test_annex_f_covariance_matches_monte_carlo(k: int) -> None:
    rng = np.random.default_rng(100 + k)
    decl = -1.0 * DEG
    rpy = ATTITUDES_DEG[k] * DEG
    f0, m0 = _static_sensors(rpy, _earth_field(decl))
    sd_f, sd_m = 0.05, 0.002
    n = 40000
    f = f0 + rng.normal(size=(n, 3)) * sd_f
    m = m0 + rng.normal(size=(n, 3)) * sd_m
    meas, _ = magimu.mag_imu_measurement(f, m, declination_rad=decl, sd_f=sd_f, sd_m=sd_m)
    _, r = magimu.mag_imu_measurement(f0, m0, declination_rad=decl, sd_f=sd_f, sd_m=sd_m)
    d = meas - rpy
    d[:, 2] = frames.wrap_angle(d[:, 2])
    emp = np.cov(d.T)
    np.testing.assert_allclose(np.diag(emp), np.diag(r), rtol=0.10)
    # correlations (yaw depends on the levelling): within 0.05
    c_emp = emp / np.sqrt(np.outer(np.diag(emp), np.diag(emp)))
    c_r = r / np.sqrt(np.outer(np.diag(r), np.diag(r)))
    np.testing.assert_allclose(c_emp, c_r, atol=0.05)
    # R depends on roll and pitch (annex F): the level attitude of the same heading differs
    _, r_level = magimu.mag_imu_measurement(
        *_static_sensors(np.array([0.0, 0.0, rpy[2]]), _earth_field(decl)),
        declination_rad=decl,
        sd_f=sd_f,
        sd_m=sd_m,
    )
    if abs(rpy[0]) + abs(rpy[1]) > 20 * DEG:
        assert abs(r[2, 2] / r_level[2, 2] - 1.0) > 0.05


def _cond(**kw: object) -> magimu.Conditions:
    m_n = _earth_field(0.0)
    r = frames.rpy2dcm(np.array([0.02, -0.01, 0.7]))
    args: dict[str, object] = {
        "gnss_gap_s": 8.0,
        "gyro_bias_b_radps": np.array([0.0, 0.0, 1.5 * DEG]),
        "r_b_n": r,
        "m_b": r.T @ m_n,
        "f_b": r.T @ np.array([0.0, 0.0, -G]),
        "ref_norm_gauss": 0.47,
        "ref_dip_rad": 64.0 * DEG,
        "g_mps2": G,
        "config": magimu.MagImuConfig(),
    }
    args.update(kw)
    return magimu.conditions_met(**args)  # type: ignore[arg-type]


def test_conditions_gate() -> None:
    assert _cond()
    assert _cond().reasons == ()
    # 1. GNSS present, or absent for less than 5 s
    for gap in (0.0, 1.0, 4.9, 5.0):
        c = _cond(gnss_gap_s=gap)
        assert not c and len(c.reasons) == 1 and "GNSS present" in c.reasons[0]
    assert _cond(gnss_gap_s=5.1)
    # 2. vertical gyro bias of the GPS/IMU filter below 1 deg/s; a horizontal bias does not count
    c = _cond(gyro_bias_b_radps=np.array([2.0 * DEG, 0.0, 0.5 * DEG]))
    assert not c and "vertical gyro bias" in c.reasons[0]
    assert _cond(gyro_bias_b_radps=np.array([0.0, 0.0, -1.2 * DEG]))
    # a threshold of 0 drops condition 2
    assert _cond(
        gyro_bias_b_radps=np.zeros(3), config=magimu.MagImuConfig(gyro_bias_vertical_min_dps=0.0)
    )
    # 3. disturbed field: norm, dip; and a specific force far from gravity
    r = frames.rpy2dcm(np.array([0.02, -0.01, 0.7]))
    m_n = _earth_field(0.0)
    c = _cond(m_b=r.T @ (1.1 * m_n))
    assert not c and "norm" in c.reasons[0]
    m_tilt = _earth_field(0.0, incl_deg=68.0)
    c = _cond(m_b=r.T @ m_tilt)
    assert not c and "dip" in c.reasons[0]
    c = _cond(f_b=r.T @ np.array([1.0, 0.0, -G - 0.5]))
    assert not c and "|f| - g" in c.reasons[0]
    # every failed condition is reported
    assert len(_cond(gnss_gap_s=1.0, m_b=r.T @ (1.2 * m_n)).reasons) == 2


def test_cascade_corrects_drifting_heading() -> None:
    rng = np.random.default_rng(7)
    decl = 2.0 * DEG
    m_n = _earth_field(decl)
    t = np.arange(0.0, 90.0, 0.5)
    k = t.size
    rpy_true = np.tile(np.array([0.03, -0.02, 3.1]), (k, 1))
    gap = np.where(t < 20.0, 0.0, t - 20.0)  # GNSS lost at t = 20 s
    drift = np.where(t < 20.0, 0.0, (t - 20.0) * 0.05 * DEG)  # 0.05 deg/s heading drift
    r_true = frames.rpy2dcm(rpy_true)
    r_gi = np.stack([exp_so3(np.array([0.0, 0.0, d])) for d in drift]) @ r_true
    sd_att = np.sqrt((0.1 * DEG) ** 2 + (0.05 * DEG * gap) ** 2)
    p_gi = np.zeros((k, 3, 3))
    p_gi[:, 0, 0] = p_gi[:, 1, 1] = (0.1 * DEG) ** 2
    p_gi[:, 2, 2] = sd_att**2
    f_b, m_b = _static_sensors(rpy_true, m_n)
    f_b = f_b + rng.normal(size=(k, 3)) * 0.02
    m_b = m_b + rng.normal(size=(k, 3)) * 0.001
    cfg = magimu.MagImuConfig(declination_rad=decl, sd_m_gauss=0.001, sd_f_mps2=0.02)
    bias = np.tile(np.array([0.0, 0.0, 1.5 * DEG]), (k, 1))
    res = magimu.magimu_cascade(
        t, r_gi, p_gi, bias, f_b, m_b, gap,
        ref_norm_gauss=0.47, ref_dip_rad=64.0 * DEG, g_mps2=G, config=cfg, lat_rad=0.85,
    )  # fmt: skip
    present = gap <= 5.0
    np.testing.assert_allclose(res.r_b_n[present], r_gi[present], atol=1e-15)
    assert not res.applied[present].any()
    assert res.applied[~present].sum() >= 25
    yaw_gi = np.abs(frames.wrap_angle(frames.dcm2rpy(r_gi)[:, 2] - rpy_true[:, 2]))
    yaw_ci = np.abs(frames.wrap_angle(res.rpy_rad[:, 2] - rpy_true[:, 2]))
    late = t > 60.0
    assert np.max(yaw_gi[late]) > 2.0 * DEG
    assert np.max(yaw_ci[late]) < 1.0 * DEG
    assert np.sqrt(np.mean(yaw_ci[late] ** 2)) < 0.5 * DEG
    # a bias below the thesis' 1 deg/s keeps the loop closed
    res0 = magimu.magimu_cascade(
        t, r_gi, p_gi, bias * 0.5, f_b, m_b, gap,
        ref_norm_gauss=0.47, ref_dip_rad=64.0 * DEG, g_mps2=G, config=cfg,
    )  # fmt: skip
    assert not res0.applied.any()
    assert all(any("vertical gyro bias" in s for s in r) for r in res0.reasons)


# --- in the GNSS/INS filter: 60 s RTK outage, no high-sensitivity aiding -------------------------


@lru_cache(maxsize=1)
def _outage_inputs() -> tuple:
    """200 s boulevard (seed 2), a 60 s RTK outage 20 s after the start of motion, a gyro whose
    vertical bias exceeds the thesis' 1 deg/s (condition 2)."""
    sc = scenario.get_scenario("boulevard", duration_s=200.0)
    rng = np.random.default_rng(2)
    m = platform.build_motion(sc, rng)
    mov_t = m.t_gps_s[m.moving]
    outage = (float(mov_t[0]) + 20.0, float(mov_t[0]) + 80.0)
    masked = evaluate.outage_mask(m.t_gps_s, [outage])
    rtk = gnss.simulate_rtk(m, rng, masked=masked, antenna_lever_arm_b_m=LEVER)
    raw = imu.simulate_imu(m, rng, rate_hz=100.0, config=imu.ImuConfig(gyro_bias_turn_on_dps=3.0))
    tr = raw.truth
    mc = magimu.MagImuConfig(
        declination_rad=float(tr.declination_rad),
        hard_iron_gauss=(
            float(tr.hard_iron_gauss[0]),
            float(tr.hard_iron_gauss[1]),
            float(tr.hard_iron_gauss[2]),
        ),
        soft_iron=tuple(float(v) for v in np.ravel(tr.soft_iron)),
    )
    vbias = float(np.abs(tr.gyro_turn_on_bias_radps[2])) / DEG
    return rtk.fixes, raw.samples, m.to_trajectory(), outage, mc, vbias


@lru_cache(maxsize=1)
def _outage_runs() -> dict[str, np.ndarray]:
    fixes, samples, truth, outage, mc, vbias = _outage_inputs()
    lever = (float(LEVER[0]), float(LEVER[1]), float(LEVER[2]))
    out: dict[str, np.ndarray] = {"vbias_dps": np.array([vbias])}
    for name, mcfg in (("off", None), ("on", mc)):
        # the attitude hold at rest off: the configuration the former Python loop of the Mag/IMU
        # path ran (it had no hold, no ZARU); the compiled loop gives its figures again
        cfg = ekf.EkfConfig(
            antenna_lever_arm_b_m=lever, hs_vel=False, magimu=mcfg, rest_attitude_hold=False
        )
        fwd = ekf.ekf_forward(fixes, samples, config=cfg)
        e = evaluate.errors_vs_truth(fwd.to_trajectory(), truth)
        ins = evaluate.outage_mask(e.t_gps_s, [outage])
        out[name] = e.rpy_rad[ins]
        out[name + "_n"] = np.array([fwd.n_updates["magimu"]])
    return out


def test_magimu_option_reduces_yaw_error_in_outage() -> None:
    r = _outage_runs()
    assert r["vbias_dps"][0] > 1.0
    assert r["off_n"][0] == 0
    assert r["on_n"][0] >= 20  # one every 2 s over most of the 55 s after the first 5
    yaw_off = np.sqrt(np.mean(r["off"][:, 2] ** 2)) / DEG
    yaw_on = np.sqrt(np.mean(r["on"][:, 2] ** 2)) / DEG
    rp_off = np.sqrt(np.mean(r["off"][:, :2] ** 2)) / DEG
    rp_on = np.sqrt(np.mean(r["on"][:, :2] ** 2)) / DEG
    # measured (seed 2), compiled loop: yaw RMS 0.51 deg on (the former Python loop: 0.51, 29
    # updates both), 0.78 deg off (legacy heading aid); roll/pitch RMS 0.35 vs 0.89 deg (Python
    # loop: 0.34). With the attitude hold at rest (the default) on gives 0.56 deg, off 0.60.
    assert yaw_on < 0.9 * yaw_off, (yaw_on, yaw_off)
    assert yaw_on < 0.7
    assert rp_on < rp_off


def test_magimu_measurement_compiled_matches_numpy() -> None:
    rng = np.random.default_rng(3)  # any seed: an identity, not a tuning
    for _ in range(5):
        r = exp_so3(rng.normal(size=3) * 0.4)
        f = -r.T @ np.array([0.0, 0.0, G]) + rng.normal(size=3) * 0.1
        m = r.T @ np.array([0.2, 0.01, 0.45]) + rng.normal(size=3) * 0.01
        a_kin = rng.normal(size=3) * 0.1
        for diag in (False, True):
            rpy_z, r_z = magimu.mag_imu_measurement(
                f, m, declination_rad=0.1, sd_f=0.05, sd_m=0.004, a_kin_b=a_kin, diagonal=diag
            )
            rpy_h = frames.dcm2rpy(r)
            y, h, rr = mag_imu(r, f, m, a_kin, 0.1, 0.05, 0.004, diag)
            np.testing.assert_allclose(y, frames.wrap_angle(rpy_h - rpy_z), atol=1e-14)
            np.testing.assert_allclose(h[:, 6:9], psi2rpy_jacobian(rpy_h), atol=1e-13)
            np.testing.assert_allclose(rr, r_z, rtol=1e-12, atol=1e-18)
            for gap, bias_min in ((10.0, 0.0), (1.0, 0.0), (10.0, 1.0 * DEG)):
                bias = np.array([0.0, 0.0, 0.5 * DEG])
                ref = magimu.conditions_met(
                    gnss_gap_s=gap,
                    gyro_bias_b_radps=bias,
                    r_b_n=r,
                    m_b=m,
                    f_b=f - a_kin,
                    ref_norm_gauss=float(np.linalg.norm(m)),
                    ref_dip_rad=float(field_norm_dip(m, r)[1]),
                    g_mps2=G,
                    config=magimu.MagImuConfig(gyro_bias_vertical_min_dps=bias_min / DEG),
                )
                got = mag_imu_conditions(
                    gap,
                    bias,
                    r,
                    m,
                    f - a_kin,
                    float(np.linalg.norm(m)),
                    float(field_norm_dip(m, r)[1]),
                    G,
                    5.0,
                    bias_min,
                    0.05,
                    3.0 * DEG,
                    0.3,
                )
                assert got == ref.ok, ref.reasons


def test_magimu_compiled_loop_matches_python() -> None:
    fixes, samples, _, outage, mc, _ = _outage_inputs()
    # up to 20 s into the outage: several Mag/IMU corrections
    t_end = outage[0] + 20.0
    fixes = fixes.select(fixes.t_gps_s < t_end)
    samples = samples.select(samples.t_gps_s < t_end)
    cfg = ekf.EkfConfig(antenna_lever_arm_b_m=tuple(float(x) for x in LEVER), magimu=mc)
    prep = ekf._prepare(fixes, samples, None, None, None, cfg)
    fast = ekf._ekf_forward_compiled(prep)
    slow = ekf._ekf_forward_compiled(prep, kernel=run_forward.py_func)
    assert fast.n_updates == slow.n_updates
    assert fast.n_updates["magimu"] >= 5 and fast.n_updates["zaru"] > 10
    assert np.max(np.abs(fast.lat_rad - slow.lat_rad)) * 6.4e6 < 1e-6
    assert np.max(np.abs(fast.r_b_n - slow.r_b_n)) < 1e-10
    assert np.max(np.abs(fast.p_post - slow.p_post)) < 1e-10
