"""Loosely coupled error-state extended Kalman filter GNSS/INS in the NED frame (thesis 5.4, 9.4.1).

The strapdown mechanization (:mod:`mobilemap.trajectory.mechanization`) runs at the inertial
rate on the raw (bias-corrected) rates and specific forces; an error-state filter estimates
the errors of that solution and feeds them back after every update (closed loop, fig. 5.2):

- states 0-14: position error (NED, m), velocity error (m/s), attitude error ``psi`` in ``n``
  (``R_hat = (I + [psi x]) R``), accelerometer bias error, gyro bias error (first-order
  Gauss-Markov, eq. 9.2-9.3);
- states 15-17: the time-correlated part of the GNSS position error (Gauss-Markov with the
  correlation time of the fix quality), so that 10 Hz RTK fixes are not averaged as if their
  errors were independent; without it the filter would claim millimetres and be inconsistent.

Measurements: GNSS antenna position (lever arm ``a^b`` in the body frame, ``r_ant = r + R a``),
GNSS velocity (``v_ant = v + R (omega x a)``), each weighted by the fix's own sigmas (GST,
hAcc/vAcc, RTKLIB sds) or a quality-dependent default; zero-velocity updates at stops detected
from the IMU alone (low variance of accelerations and rates over a window); optionally the
AHRS solution as an attitude observation; and the Mag/IMU heading aid of 9.4.1.2 (tilt
compensated magnetic heading) applied only under the thesis' conditions: GNSS absent for more
than 5 s and an undisturbed field (norm and dip within gates of the values seen at alignment).

Initialisation from the static period: levelling from the mean specific force, gyro bias from
the mean rate, heading from the tilt-compensated magnetometer, then reset from the GNSS course
once moving (``heading_source="auto"``).

RTK outages (thesis 8.1.2): free inertial navigation with this IMU drifts by 100 m and more in
a minute (a gyro in-run drift of 0.0055 deg/s/sqrt(s) tilts the platform by about a degree,
i.e. 0.17 m/s^2 of horizontal acceleration error); the non-holonomic constraint bounds the
cross-track and vertical errors but not the along-track one. The velocities of the
high-sensitivity receiver (``hs``, sAcc 0.05-0.1 m/s, rarely interrupted) are therefore
observed while RTK is absent: they bound the velocity error, and the smoother closes the
outage between the RTK fixes at both ends. Should the first fixes after an outage still fail
the gate, the position and velocity covariances are inflated (recorded as process noise of
that epoch, so that the smoother stays consistent) and the fix is taken.

The forward pass keeps, at every filter epoch, the corrected nominal state, the correction
applied, the a priori and a posteriori covariances and the transition matrix since the previous
epoch: everything :func:`mobilemap.trajectory.rts.rts_smooth` needs.

Layout: :mod:`~mobilemap.trajectory.ekf_config` (settings), :mod:`~mobilemap.trajectory.ekf_state`
(state layout, prediction and Kalman update), :mod:`~mobilemap.trajectory.ekf_measurements`
(measurement models), :mod:`~mobilemap.trajectory.ekf_align` (levelling, stationary detection),
:mod:`~mobilemap.trajectory.ekf_result` (:class:`ForwardPass`); every measurement, the Mag/IMU
attitude of 9.4.1.2 included, runs in the compiled loop :mod:`~mobilemap.trajectory.ekf_kernel`
(models in :mod:`mobilemap.trajectory.measurements`); this module prepares its inputs, holds
:func:`ekf_trajectory`, and re-exports the public names of the others.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples, Trajectory
from mobilemap.trajectory.ekf_align import detect_stationary, level_from_accel
from mobilemap.trajectory.ekf_config import EkfConfig
from mobilemap.trajectory.ekf_kernel import CFG_NAMES, COUNT_NAMES, run_forward
from mobilemap.trajectory.ekf_measurements import (
    _fix_sd,
    _fix_speed,
    _reaid_rate,
)
from mobilemap.trajectory.ekf_result import ForwardPass, psi2rpy_jacobian
from mobilemap.trajectory.ekf_state import _DEG, _MG, MB, N_STATES, _Filter
from mobilemap.trajectory.magimu import (
    MagImuConfig,
    correct_iron,
    field_norm_dip,
    mag_heading,
)
from mobilemap.trajectory.mechanization import (
    ATT,
    BA,
    BG,
    POS,
    VEL,
    NavState,
)

__all__ = [
    "EkfConfig",
    "ForwardPass",
    "detect_stationary",
    "ekf_forward",
    "ekf_trajectory",
    "level_from_accel",
    "mag_heading",
    "psi2rpy_jacobian",
]


def ekf_forward(
    gnss: GnssFixes,
    imu: ImuSamples,
    *,
    ahrs: AhrsSolution | None = None,
    hs: GnssFixes | None = None,
    output_times_s: np.ndarray | None = None,
    config: EkfConfig | None = None,
) -> ForwardPass:
    """Run the forward GNSS/INS filter.

    Parameters
    ----------
    gnss : GnssFixes
        Position fixes (NaN positions and INVALID quality are skipped), optionally velocities.
    imu : ImuSamples
        Raw rates and specific forces (20-100 Hz), optionally the magnetic field.
    ahrs : AhrsSolution, optional
        AHRS solution: its epochs are the output epochs (unless ``output_times_s`` is given)
        and, with ``config.use_ahrs_attitude``, its attitude is observed.
    hs : GnssFixes, optional
        Fixes of the high-sensitivity receiver (``raw/hs.ubx``): their velocities (``sd_vel_mps``
        = sAcc) aid the filter while RTK is absent (``config.hs_vel``).
    output_times_s : (M,) s, optional
        Output epochs (default: the AHRS epochs, else a grid at ``config.output_rate_hz``).
    config : EkfConfig

    Returns
    -------
    ForwardPass

    Raises
    ------
    EstimationError
        No GNSS fix inside the inertial span, or too few inertial samples.
    """
    return _ekf_forward_compiled(_prepare(gnss, imu, ahrs, hs, output_times_s, config))


def _prepare(
    gnss: GnssFixes,
    imu: ImuSamples,
    ahrs: AhrsSolution | None,
    hs: GnssFixes | None,
    output_times_s: np.ndarray | None,
    config: EkfConfig | None,
) -> dict[str, Any]:
    """Everything the forward loop needs that does not depend on its running state."""
    cfg = config or EkfConfig()
    if len(imu) < 10:
        raise EstimationError(f"EKF: {len(imu)} inertial samples, expected at least 10")
    t_imu = imu.t_gps_s
    ok = (
        np.isfinite(gnss.lat_rad)
        & np.isfinite(gnss.lon_rad)
        & np.isfinite(gnss.h_m)
        & (gnss.quality != int(FixQuality.INVALID))
    )
    ok &= (gnss.t_gps_s >= t_imu[0]) & (gnss.t_gps_s <= t_imu[-1])
    g = gnss.select(ok)
    if len(g) == 0:
        raise EstimationError(
            f"EKF: no valid GNSS fix inside the inertial span [{t_imu[0]:.3f}, {t_imu[-1]:.3f}] s"
        )
    sd_fix = _fix_sd(g, cfg)
    speed_fix = _fix_speed(g)
    dt_imu = float(np.median(np.diff(t_imu)))

    # --- alignment on the initial static period --------------------------------------------------
    stationary = detect_stationary(
        imu,
        window_s=cfg.zupt_window_s,
        gyro_factor=cfg.zupt_gyro_factor,
        accel_factor=cfg.zupt_accel_factor,
    )
    # the centred window lags the start of motion by half its length: a ZUPT only where every
    # window reaching the sample is stationary, so that it ends before the platform moves
    zupt_ok = _erode(stationary, int(round(cfg.zupt_window_s / dt_imu)))
    i_start = int(np.searchsorted(t_imu, g.t_gps_s[0]))
    n_static = 0
    while (
        i_start + n_static < len(imu)
        and stationary[i_start + n_static]
        and n_static * dt_imu < cfg.static_max_s
    ):
        n_static += 1
    static = n_static * dt_imu >= 2.0
    sl = slice(i_start, i_start + max(n_static, int(round(1.0 / dt_imu)) + 1))
    f_mean = imu.accel_mps2[sl].mean(axis=0)
    roll0, pitch0 = level_from_accel(f_mean)
    mags = imu.mag_gauss
    has_mag = bool(np.all(np.isfinite(mags[sl])))
    if has_mag and cfg.heading_source in ("auto", "mag"):
        nsl = sl.stop - sl.start
        psi_m = mag_heading(
            mags[sl], np.full(nsl, roll0), np.full(nsl, pitch0), cfg.mag_declination_rad
        )
        yaw0 = float(np.angle(np.mean(np.exp(1j * psi_m))))  # circular mean
        # the compass error is the bias state's (uncalibrated iron): yaw error = -bias error
        yaw_sd = np.hypot(cfg.mag_bias_sd_deg * _DEG, cfg.mag_heading_sd_deg * _DEG)
        yaw_from_mag = True
    else:
        yaw0, yaw_sd = cfg.init_heading_rad, np.pi / 2
        yaw_from_mag = False
    yaw_from_course = False
    if not yaw_from_mag and cfg.heading_source in ("auto", "gnss"):
        c0 = _course_start(g, imu, stationary, i_start, roll0, pitch0, cfg)
        if c0 is not None:
            # the course at the first clear motion, carried back to the start with the yaw rate:
            # the filter starts with the right heading, no reset to break the smoother
            yaw0, yaw_sd = c0
            yaw_from_course = True
    # with a magnetic start the GNSS course only resets the heading when it contradicts it
    heading_from_course = cfg.heading_source == "gnss" or (cfg.heading_source == "auto")
    r0 = frames.rpy2dcm(np.array([roll0, pitch0, yaw0]))
    lat0, lon0, h0 = float(g.lat_rad[0]), float(g.lon_rad[0]), float(g.h_m[0])
    nav = NavState(lat0, lon0, h0, np.zeros(3), r0)
    lever = np.asarray(cfg.antenna_lever_arm_b_m, dtype=float)
    # the fix is the antenna: move to the navigation centre
    off = r0 @ lever
    m_, n_ = frames.radii_of_curvature(lat0)
    nav.lat_rad -= off[0] / (m_ + h0)
    nav.lon_rad -= off[1] / ((n_ + h0) * np.cos(lat0))
    nav.h_m += off[2]
    bg0 = np.zeros(3)
    if static:
        w_ie_b = r0.T @ frames.earth_rate_ned(lat0)
        bg0 = imu.gyro_radps[sl].mean(axis=0) - w_ie_b
    ahrs_imu = cfg.ahrs_imu
    if ahrs_imu is None:
        ahrs_imu = bool(
            ahrs is not None
            and len(ahrs) == len(imu)
            and np.allclose(ahrs.t_gps_s, t_imu, rtol=0.0, atol=1e-6)
        )
    p0 = np.zeros(N_STATES)
    p0[POS] = np.maximum(sd_fix[0], 0.01) ** 2 + 0.05**2
    p0[VEL] = 0.01**2 if static else 1.0
    p0[ATT] = [(3.0 * _DEG) ** 2, (3.0 * _DEG) ** 2, yaw_sd**2]
    p0[BA] = (cfg.init_accel_bias_sd_mg * _MG) ** 2
    p0[BG] = (cfg.init_gyro_bias_sd_dps * _DEG) ** 2 if static else (0.1 * _DEG) ** 2
    p0[MB] = (cfg.mag_bias_sd_deg * _DEG) ** 2
    p_init = np.diag(p0)
    if static:
        # levelling makes R_hat f_meas vertical: the tilt error is the accelerometer bias
        # error seen in n, psi_N = (R dba)_E / g, psi_E = -(R dba)_N / g (plus the noise of the
        # mean, negligible over seconds)
        g0 = float(frames.gravity_ned(lat0, h0))
        a_t = np.zeros((3, 3))
        # a navigation-frame bias (AHRS output) is dba^n itself, a body-frame one R dba^b
        r_ba = np.eye(3) if ahrs_imu and cfg.ahrs_imu_accel_bias_frame == "nav" else r0
        a_t[0] = r_ba[1] / g0
        a_t[1] = -r_ba[0] / g0
        p_ba = p_init[BA, BA]
        p_init[ATT, ATT] = a_t @ p_ba @ a_t.T
        p_init[8, 8] = yaw_sd**2
        p_init[ATT, BA] = a_t @ p_ba
        p_init[BA, ATT] = (a_t @ p_ba).T
        p_init[6, 6] += (0.02 * _DEG) ** 2
        p_init[7, 7] += (0.02 * _DEG) ** 2
    if yaw_from_mag:
        p_init[8, MB] = p_init[MB, 8] = -p0[MB]
    flt = _Filter(cfg, nav, p_init, np.zeros(3), bg0)
    if ahrs_imu:
        flt.ba_rw_extra = (cfg.ahrs_imu_accel_bias_rw_mgsqrts * _MG) ** 2
    heading_done = not heading_from_course

    # --- reference field for the magnetic gates ---------------------------------------------------
    mag_ref_norm = float(np.median(np.linalg.norm(mags[sl], axis=1))) if has_mag else np.nan
    if has_mag:
        m_n = r0 @ np.median(mags[sl], axis=0)
        mag_ref_dip = float(np.arctan2(m_n[2], np.hypot(m_n[0], m_n[1])))
    else:
        mag_ref_dip = np.nan
    last_mag_t = -np.inf
    last_nhc_t = -np.inf

    # --- epochs ----------------------------------------------------------------------------------
    t0, t_end = float(t_imu[i_start]), float(t_imu[-1])
    if output_times_s is None:
        if ahrs is not None and len(ahrs) > 1:
            output_times_s = ahrs.t_gps_s
        else:
            output_times_s = np.arange(t0, t_end, 1.0 / cfg.output_rate_hz)
    out_t = np.asarray(output_times_s, dtype=float)
    out_t = out_t[(out_t >= t0) & (out_t <= t_end)]
    fix_t = g.t_gps_s
    hs_t = np.zeros(0)
    if hs is not None and cfg.hs_vel and len(hs) > 0:
        ok_hs = np.all(np.isfinite(hs.vel_ned_mps), axis=1) & (hs.t_gps_s >= t0)
        ok_hs &= (hs.t_gps_s <= t_end) & (hs.quality != int(FixQuality.INVALID))
        hs_all = hs.select(ok_hs)
        keep_hs = np.zeros(len(hs_all), dtype=bool)
        t_last = -np.inf
        for k, tk in enumerate(hs_all.t_gps_s):
            if tk - t_last >= cfg.hs_vel_interval_s - 1e-3:
                keep_hs[k] = True
                t_last = float(tk)
        hs_sel = hs_all.select(keep_hs)
        hs_t = hs_sel.t_gps_s
    # GNSS velocities that average over the previous interval describe the motion
    # velocity_lag_s earlier: observed at their own epochs
    # NMEA VTG gives the horizontal velocity only (NaN down): observed as such
    vel_ok = (
        np.all(np.isfinite(g.vel_ned_mps[:, :2]), axis=1)
        if cfg.use_gnss_velocity
        else np.zeros(len(g), dtype=bool)
    )
    vel_t = fix_t[vel_ok] - cfg.velocity_lag_s
    vel_fi = np.flatnonzero(vel_ok)
    keep_v = vel_t >= t0
    vel_t, vel_fi = vel_t[keep_v], vel_fi[keep_v]
    ev_t = np.union1d(np.union1d(np.union1d(out_t, fix_t), hs_t), vel_t)
    ev_t = ev_t[ev_t >= t0]
    is_out = np.isin(ev_t, out_t)
    reaid = np.zeros(ev_t.size)
    if ahrs_imu:
        # the AHRS's own aiding: the high-sensitivity receiver when there is one, else the RTK
        aid_t = hs.t_gps_s if hs is not None and len(hs) > 0 else fix_t
        reaid = _reaid_rate(aid_t, ev_t, cfg) * _MG**2
    fix_idx = np.full(ev_t.size, -1)
    pos_in = np.searchsorted(ev_t, fix_t)
    fix_idx[pos_in[pos_in < ev_t.size]] = np.arange(fix_t.size)[pos_in < ev_t.size]
    vel_idx = np.full(ev_t.size, -1)
    vel_idx[np.searchsorted(ev_t, vel_t)] = vel_fi
    hs_idx = np.full(ev_t.size, -1)
    if hs_t.size:
        pos_hs = np.searchsorted(ev_t, hs_t)
        hs_idx[pos_hs[pos_hs < ev_t.size]] = np.arange(hs_t.size)[pos_hs < ev_t.size]
    # AHRS attitude at the epochs (observation and/or nothing)
    ahrs_idx = np.full(ev_t.size, -1)
    if ahrs is not None and cfg.use_ahrs_attitude and len(ahrs) > 0:
        j = np.searchsorted(ahrs.t_gps_s, ev_t)
        j = np.clip(j, 0, len(ahrs) - 1)
        close = np.abs(ahrs.t_gps_s[j] - ev_t) < 1e-6
        ahrs_idx[close] = j[close]
        ahrs_dcm = frames.rpy2dcm(ahrs.rpy_rad)
    # magnetic heading smoothed (10.1.2), with its gates, at the inertial epochs
    if has_mag and cfg.mag_aid:
        w = max(int(round(cfg.mag_smooth_s / dt_imu)), 1)
        kern = np.ones(w) / w
        mag_s = np.stack([np.convolve(mags[:, k], kern, mode="same") for k in range(3)], axis=-1)
        mnorm = np.linalg.norm(mags, axis=1)
        mnorm_s = np.convolve(mnorm, kern, mode="same")
    # Mag/IMU filter (9.4.1.2): smoothed specific force and iron-corrected field, reference field
    mcfg = cfg.magimu
    use_magimu = has_mag and mcfg is not None
    if use_magimu:
        assert mcfg is not None
        w_mi = max(int(round(mcfg.smooth_s / dt_imu)), 1)
        k_mi = np.ones(w_mi) / w_mi
        m_cor = correct_iron(mags, np.asarray(mcfg.hard_iron_gauss), np.asarray(mcfg.soft_iron))
        mi_m = np.stack([np.convolve(m_cor[:, k], k_mi, mode="same") for k in range(3)], axis=-1)
        mi_f = np.stack(
            [np.convolve(imu.accel_mps2[:, k], k_mi, mode="same") for k in range(3)], axis=-1
        )
        mi_ref_norm, mi_ref_dip = (
            float(v) for v in field_norm_dip(np.median(m_cor[sl], axis=0), r0)
        )
        last_mi_t = -np.inf

    return dict(locals())


def _ekf_forward_compiled(prep: dict[str, Any], kernel: Any = run_forward) -> ForwardPass:
    """The forward loop compiled (:func:`mobilemap.trajectory.ekf_kernel.run_forward`).

    ``kernel`` may be ``run_forward.py_func``: the same loop run in Python (tests).
    """
    cfg: EkfConfig = prep["cfg"]
    imu: ImuSamples = prep["imu"]
    g: GnssFixes = prep["g"]
    t_imu = imu.t_gps_s
    ev_t = prep["ev_t"]
    dt_imu = prep["dt_imu"]
    n_imu = len(imu)
    k_ev = ev_t.size
    stationary = prep["stationary"]
    gyro, acc = imu.gyro_radps, imu.accel_mps2
    # low-passed specific force (0.5 s) and rate (1 s) at the middle of each epoch interval
    w_lp = max(int(round(0.5 / dt_imu)), 1)
    acc_lp = _moving_mean(acc, w_lp)
    rate_lp = _moving_mean(gyro, 2 * w_lp)
    t_prev = np.r_[t_imu[prep["i_start"]], ev_t[:-1]]
    j_f = np.minimum(np.searchsorted(t_imu, 0.5 * (ev_t + t_prev)), n_imu - 1)
    i_now = np.minimum(np.searchsorted(t_imu, ev_t, side="right") - 1, n_imu - 1)
    i_now = np.maximum(i_now, 0)
    vib_b = _vibration(gyro, dt_imu)
    ev_vec = np.zeros((k_ev, 28))
    ev_vec[:, 0:3] = acc_lp[j_f]
    ev_vec[:, 3:6] = rate_lp[j_f]
    # the rate at the epoch (lever-arm velocity), with the sd of that interpolation. Read at
    # their stamps even for interval means (AHRS output): half a sample earlier was worse on
    # the demo boulevard (RTK outage 0.35 m instead of 0.22 m horizontal RMS)
    ev_vec[:, 6:9] = np.stack([np.interp(ev_t, t_imu, gyro[:, k]) for k in range(3)], axis=-1)
    ev_vec[:, 19:22] = _interp_error_sd(gyro, 2 * w_lp)[i_now]
    ev_vec[:, 9:12] = vib_b[i_now]
    ev_vec[:, 16:19] = rate_lp[i_now]
    ev_flags = np.zeros((k_ev, 5), dtype=np.int8)
    ev_flags[:, 0] = stationary[j_f]
    ev_flags[:, 1] = ~stationary[i_now]
    zupt_ok = prep["zupt_ok"]
    ev_flags[:, 2] = zupt_ok[i_now]
    # at rest over the whole interval: every sample the mechanization uses in it
    bad = np.r_[0, np.cumsum(~zupt_ok)]
    i_prev = np.r_[int(prep["i_start"]), i_now[:-1]]
    ev_flags[:, 4] = (bad[np.minimum(i_now + 2, n_imu)] - bad[i_prev]) == 0
    use_mag = bool(prep["has_mag"] and cfg.mag_aid and not prep["use_magimu"])
    if use_mag:
        ev_vec[:, 12:15] = prep["mag_s"][i_now]
        ev_vec[:, 15] = prep["mnorm_s"][i_now]
        ev_flags[:, 3] = 1
    mcfg = cfg.magimu if prep["use_magimu"] else None
    if mcfg is not None:
        ev_vec[:, 22:25] = prep["mi_f"][i_now]
        ev_vec[:, 25:28] = prep["mi_m"][i_now]
    # per-fix arrays
    sd_fix = prep["sd_fix"]
    s_v = np.where(np.isfinite(g.sd_vel_mps), g.sd_vel_mps, _default_vel_sd(g, cfg))
    tau = np.array([cfg.gnss_tau_s.get(int(q), 30.0) for q in g.quality], dtype=float)
    hs_sel: Any = prep.get("hs_sel")
    if hs_sel is not None and len(hs_sel):
        hs_vel, hs_sd = hs_sel.vel_ned_mps, np.nan_to_num(hs_sel.sd_vel_mps, nan=-1.0)
    else:
        hs_vel, hs_sd = np.zeros((0, 3)), np.zeros(0)
    ahrs_dcm = prep["ahrs_dcm"] if prep.get("ahrs_dcm") is not None else np.zeros((0, 3, 3))
    flt = prep["flt"]
    cf = config_vector(
        cfg,
        sd_rate=cfg.gyro_arw_dpsh / 60.0 * _DEG / np.sqrt(dt_imu),
        ba_extra=flt.ba_rw_extra,
        ahrs_imu=bool(prep["ahrs_imu"]),
        nhc_sd_v=nhc_vertical_sd(cfg),
        ba_nav=bool(prep["ahrs_imu"]) and cfg.ahrs_imu_accel_bias_frame == "nav",
        yaw_q=(cfg.ahrs_imu_yaw_rw_dpsqrts * _DEG) ** 2 if prep["ahrs_imu"] else 0.0,
        tilt_q=(cfg.ahrs_imu_tilt_rw_dpsqrts * _DEG) ** 2 if prep["ahrs_imu"] else 0.0,
        heading_from_course=not prep["heading_done"],
        yaw_known=bool(prep["yaw_from_mag"] or prep["yaw_from_course"]),
        use_mag=use_mag,
        mag_ref_norm=float(prep["mag_ref_norm"]) if use_mag else 1.0,
        mag_ref_dip=float(prep["mag_ref_dip"]) if use_mag else 0.0,
        # the 1 s window mean of the rate (rate_lp): the angle random walk over 1 s
        zaru_sd=cfg.gyro_arw_dpsh / 60.0 * _DEG / np.sqrt(2 * w_lp * dt_imu),
        **(_magimu_settings(mcfg, prep) if mcfg is not None else {}),
    )
    nav = flt.nav
    out = kernel(
        cf,
        t_imu,
        gyro,
        acc,
        int(prep["i_start"]),
        ev_t,
        prep["fix_idx"].astype(np.int64),
        prep["vel_idx"].astype(np.int64),
        prep["hs_idx"].astype(np.int64),
        prep["ahrs_idx"].astype(np.int64),
        ev_flags,
        ev_vec,
        np.asarray(prep["reaid"], dtype=float),
        np.stack([g.lat_rad, g.lon_rad, g.h_m], axis=-1),
        np.ascontiguousarray(sd_fix, dtype=float),
        g.quality.astype(np.int64),
        tau,
        np.ascontiguousarray(g.vel_ned_mps, dtype=float),
        s_v * cfg.gnss_sd_scale,
        np.asarray(prep["speed_fix"], dtype=float),
        np.ascontiguousarray(hs_vel, dtype=float),
        np.asarray(hs_sd, dtype=float),
        np.ascontiguousarray(ahrs_dcm, dtype=float),
        np.radians(np.asarray(cfg.ahrs_sd_rpy_deg, dtype=float)),
        np.asarray(cfg.antenna_lever_arm_b_m, dtype=float),
        np.array([nav.lat_rad, nav.lon_rad, nav.h_m]),
        np.ascontiguousarray(nav.r_b_n, dtype=float),
        np.ascontiguousarray(flt.p, dtype=float),
        np.asarray(flt.bg, dtype=float),
    )
    pos, vel, rr, dx, pm, pp, phi_ins, phi_diag, reset, bias, counts = out
    return ForwardPass(
        t_gps_s=ev_t,
        lat_rad=pos[:, 0],
        lon_rad=pos[:, 1],
        h_m=pos[:, 2],
        vel_ned_mps=vel,
        r_b_n=rr,
        dx=dx,
        p_prior=pm,
        p_post=pp,
        phi_ins=phi_ins,
        phi_diag=phi_diag,
        reset=reset,
        is_output=prep["is_out"],
        n_updates={k: int(c) for k, c in zip(COUNT_NAMES, counts, strict=True)},
        bias_est=bias,
    )


def _default_vel_sd(g: GnssFixes, cfg: EkfConfig) -> np.ndarray:
    """sd (F,) of the fixes' velocities that carry none (NMEA VTG), m/s.

    ``cfg.vel_sd_default_mps`` under the survey's usual sky, scaled by the fix's HDOP over the
    median HDOP when the fixes carry one: a Doppler velocity degrades with the geometry as the
    position does. Near a mask the simulated HDOP rises from 1.2 to 3.3 (boulevard seed 59) and
    the velocity noise with it; a fixed sd there made the velocities and the course count three
    times what they are worth, right where the heading enters an outage.
    """
    sd = np.full(len(g), cfg.vel_sd_default_mps)
    hdop = g.hdop
    if hdop is None or not cfg.vel_sd_hdop:
        return sd
    h = np.asarray(hdop, dtype=float)
    ok = np.isfinite(h) & (h > 0)
    if ok.sum() < 10:
        return sd
    ratio = np.where(ok, h / np.median(h[ok]), 1.0)
    return sd * np.maximum(ratio, 1.0)


def _magimu_settings(mcfg: MagImuConfig, prep: dict[str, Any]) -> dict[str, float]:
    """The Mag/IMU entries of :func:`config_vector` (its reference field from the alignment)."""
    return {
        "mi_on": 1.0,
        "mi_dt": mcfg.interval_s,
        "mi_absent": mcfg.gnss_absent_s,
        "mi_bias_min": mcfg.gyro_bias_vertical_min_dps * _DEG,
        "mi_norm_gate": mcfg.norm_gate,
        "mi_dip_gate": mcfg.dip_gate_deg * _DEG,
        "mi_sf_gate": mcfg.sf_gate_mps2,
        "mi_decl": mcfg.declination_rad,
        "mi_sdf": mcfg.sd_f_mps2,
        "mi_sdm": mcfg.sd_m_gauss,
        "mi_diag": float(mcfg.diagonal),
        "mi_ref_norm": float(prep["mi_ref_norm"]),
        "mi_ref_dip": float(prep["mi_ref_dip"]),
    }


#: a vertical NHC row with this sd, m/s, carries no information (``nhc_vertical_sd_mps`` to
#: drop the row on a platform that may leave the road plane)
NHC_VERTICAL_OFF_SD_MPS = 1.0e3


def nhc_vertical_sd(cfg: EkfConfig) -> float:
    """sd of the vertical row of the non-holonomic constraint, m/s.

    ``cfg.nhc_vertical_sd_mps`` when given, else ``cfg.nhc_sd_mps``, on raw inertial data and on
    the AHRS's own output alike. The row applies only while the velocity is aided
    (``EkfConfig.nhc_vertical_aid_s``); until that gate existed it was dropped on AHRS output.
    """
    if cfg.nhc_vertical_sd_mps is not None:
        return float(cfg.nhc_vertical_sd_mps)
    return float(cfg.nhc_sd_mps)


def config_vector(cfg: EkfConfig, **run: float) -> np.ndarray:
    """The settings of the compiled loop (:data:`~mobilemap.trajectory.ekf_kernel.CFG_NAMES`).

    ``run`` gives the values that come from the data (sample rate, alignment, field).
    """
    v = {
        "vrw": cfg.accel_vrw_mpssqrth / 60.0,
        "arw": cfg.gyro_arw_dpsh / 60.0 * _DEG,
        "ba_q": 2.0 * (cfg.accel_bias_sd_mg * _MG) ** 2 / cfg.accel_bias_tau_s,
        "bg_q": 2.0 * (cfg.gyro_bias_sd_dps * _DEG) ** 2 / cfg.gyro_bias_tau_s,
        "tau_a": np.inf if cfg.accel_bias_constant else cfg.accel_bias_tau_s,
        "tau_g": cfg.gyro_bias_tau_s,
        "scale_q": cfg.gyro_scale_sd**2 * cfg.gyro_scale_corr_s,
        "mb_rw": (cfg.mag_bias_rw_dpsqrts * _DEG) ** 2,
        "mb_turn": (cfg.mag_bias_per_turn_deg * _DEG) ** 2,
        "ba_extra": 0.0,
        "frac": cfg.gnss_correlated_fraction,
        "gate": cfg.gate_chi2,
        "restart_s": cfg.restart_after_s,
        "reject_max": float(cfg.reject_run_max),
        "vel_vf": cfg.vel_sd_vertical_factor,
        "sd_rate": 0.0,
        "hs_after": cfg.hs_after_s,
        "hs_scale": cfg.hs_vel_sd_scale,
        "zupt": float(cfg.zupt),
        "zupt_sd": cfg.zupt_sd_mps,
        "nhc": float(cfg.nhc),
        "nhc_sd": cfg.nhc_sd_mps,
        "nhc_sd_v": nhc_vertical_sd(cfg),
        "nhc_min": cfg.nhc_min_speed_mps,
        "nhc_dt": cfg.nhc_interval_s,
        "ahrs_imu": 0.0,
        "course_min": cfg.course_min_speed_mps,
        "heading_from_course": 0.0,
        "yaw_known": 0.0,
        "use_mag": 0.0,
        "mag_ref_norm": 1.0,
        "mag_ref_dip": 0.0,
        "mag_norm_gate": cfg.mag_norm_gate,
        "mag_dip_gate": cfg.mag_dip_gate_deg * _DEG,
        "mag_after": cfg.mag_aid_after_s,
        "mag_dt": cfg.mag_interval_s,
        "mag_sd": cfg.mag_heading_sd_deg * _DEG,
        "mag_decl": cfg.mag_declination_rad,
        "course_meas": float(cfg.course_update),
        "course_speed": cfg.course_update_min_speed_mps,
        "course_crab": cfg.course_crab_sd_deg * _DEG,
        "course_dt": cfg.course_update_interval_s,
        "zupt_speed": cfg.zupt_veto_speed_mps,
        "hold": float(cfg.rest_attitude_hold),
        "zaru_sd": cfg.gyro_arw_dpsh / 60.0 * _DEG,
        "zaru_dt": cfg.zaru_interval_s,
        "mi_on": 0.0,
        "mi_dt": 1.0,
        "mi_absent": 5.0,
        "mi_bias_min": 0.0,
        "mi_norm_gate": 0.05,
        "mi_dip_gate": 0.05,
        "mi_sf_gate": 0.3,
        "mi_decl": 0.0,
        "mi_sdf": 0.05,
        "mi_sdm": 0.004,
        "mi_diag": 0.0,
        "mi_ref_norm": 1.0,
        "mi_ref_dip": 0.0,
        "ba_nav": 0.0,
        "yaw_q": 0.0,
        "tilt_q": 0.0,
        "rw_gap": cfg.ahrs_imu_rw_after_s,
        "nhc_v_aid": cfg.nhc_vertical_aid_s,
    }
    v.update({k: float(x) for k, x in run.items()})
    return np.array([float(v[k]) for k in CFG_NAMES])


def _moving_mean(a: np.ndarray, w: int) -> np.ndarray:
    """Centred moving mean over ``w`` samples of each column (zero-padded ends, as np.convolve)."""
    kern = np.ones(w) / w
    return np.stack([np.convolve(a[:, k], kern, mode="same") for k in range(a.shape[1])], axis=-1)


def _interp_error_sd(x: np.ndarray, w: int) -> np.ndarray:
    """Sd (N, 3) of ``x`` interpolated between its samples, from the data: the rms over a
    centred window of ``w`` samples of each sample's departure from its neighbours' mean
    (white noise and vibration alike; a vibration well below the Nyquist rate gives little)."""
    d = np.zeros_like(x)
    d[1:-1] = x[1:-1] - 0.5 * (x[:-2] + x[2:])
    ms = _moving_mean(d**2, max(w, 1))
    return np.sqrt(np.maximum(ms, 0.0))


def _vibration(gyro: np.ndarray, dt: float) -> np.ndarray:
    """Body vibration angles (N, 3): integrated rate minus its centred 1 s moving average."""
    theta = np.cumsum(gyro * dt, axis=0)
    w_v = max(int(round(1.0 / dt)), 1)
    return theta - np.stack(
        [
            np.convolve(
                np.pad(theta[:, k], (w_v // 2, w_v - 1 - w_v // 2), mode="edge"),
                np.ones(w_v) / w_v,
                mode="valid",
            )
            for k in range(3)
        ],
        axis=-1,
    )


def _erode(mask: np.ndarray, w: int) -> np.ndarray:
    """``mask`` true only where it is true over the ``w`` samples either side, (N,) bool."""
    if w <= 0 or mask.size == 0:
        return mask.copy()
    bad = np.r_[0, np.cumsum(~mask)]
    n = mask.size
    i = np.arange(n)
    lo = np.clip(i - w, 0, n)
    hi = np.clip(i + w + 1, 0, n)
    out: np.ndarray = (bad[hi] - bad[lo]) == 0
    return out


def _course_start(
    g: GnssFixes,
    imu: ImuSamples,
    stationary: np.ndarray,
    i_start: int,
    roll0: float,
    pitch0: float,
    cfg: EkfConfig,
) -> tuple[float, float] | None:
    """Initial yaw (rad) and its sd from the first GNSS course of clear motion, or None.

    The first velocity fix whose horizontal speed makes its course good to about 3 deg
    (``speed > 20 sd_v``), taken at the IMU epoch it describes (``velocity_lag_s``); the yaw
    turned between the start and that epoch (the levelled body rates' vertical component)
    is subtracted.
    """
    vel = g.vel_ned_mps
    sd_v = np.where(np.isfinite(g.sd_vel_mps), g.sd_vel_mps, cfg.vel_sd_default_mps)
    sd_v = sd_v * cfg.gnss_sd_scale
    speed = np.hypot(vel[:, 0], vel[:, 1])
    t_v = g.t_gps_s - cfg.velocity_lag_s
    t_imu = imu.t_gps_s
    ok = np.isfinite(speed) & (speed > np.maximum(cfg.course_min_speed_mps, 20.0 * sd_v))
    ok &= (t_v > t_imu[i_start]) & (t_v < t_imu[-1])
    for k in np.flatnonzero(ok)[:50]:
        j = int(np.searchsorted(t_imu, t_v[k]))
        if stationary[min(j, len(imu) - 1)]:
            continue
        r0 = frames.rpy2dcm(np.array([roll0, pitch0, 0.0]))
        dt = np.diff(t_imu[i_start : j + 1])
        w_n = imu.gyro_radps[i_start:j] @ r0.T
        turned = float(np.sum(w_n[:, 2] * dt))
        course = float(np.arctan2(vel[k, 1], vel[k, 0]))
        sd = float(np.hypot(sd_v[k] / speed[k], 2.0 * _DEG))
        return float(frames.wrap_angle(course - turned)), sd
    return None


def ekf_trajectory(
    gnss: GnssFixes,
    imu: ImuSamples,
    *,
    ahrs: AhrsSolution | None = None,
    hs: GnssFixes | None = None,
    output_times_s: np.ndarray | None = None,
    config: EkfConfig | None = None,
    smooth: bool = True,
) -> Trajectory:
    """GNSS/INS trajectory: the forward EKF, smoothed by RTS unless ``smooth=False``.

    Returns a :class:`~mobilemap.records.Trajectory` at the output epochs with method
    ``"ekf-rts"`` or ``"ekf"`` and every covariance filled.
    """
    fwd = ekf_forward(gnss, imu, ahrs=ahrs, hs=hs, output_times_s=output_times_s, config=config)
    if not smooth:
        return fwd.to_trajectory("ekf")
    from mobilemap.trajectory.rts import rts_smooth

    return rts_smooth(fwd).to_trajectory("ekf-rts")
