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
:mod:`~mobilemap.trajectory.ekf_result` (:class:`ForwardPass`); this module holds the forward pass
and :func:`ekf_trajectory`, and re-exports the public names of the others.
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
    _interp_row,
    _offset_ned,
    _reaid_rate,
    _rotate_yaw,
    _vee,
    _yaw_row,
)
from mobilemap.trajectory.ekf_result import ForwardPass, psi2rpy_jacobian
from mobilemap.trajectory.ekf_state import _DEG, _MG, GE, MB, N_STATES, _Filter
from mobilemap.trajectory.magimu import (
    conditions_met,
    correct_iron,
    field_norm_dip,
    mag_heading,
    mag_imu_measurement,
)
from mobilemap.trajectory.mechanization import (
    ATT,
    BA,
    BG,
    POS,
    VEL,
    NavState,
    earth_terms,
    exp_so3,
    mechanize_step,
    orthonormalise,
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
    prep = _prepare(gnss, imu, ahrs, hs, output_times_s, config)
    if prep["cfg"].magimu is not None and prep["use_magimu"]:
        return _ekf_forward_python(prep)
    return _ekf_forward_compiled(prep)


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
        a_t[0] = r0[1] / g0
        a_t[1] = -r0[0] / g0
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


def _ekf_forward_python(prep: dict[str, Any]) -> ForwardPass:
    """The forward loop in Python: the path of the Mag/IMU heading aid (``config.magimu``),
    which the compiled loop does not have."""
    cfg = prep["cfg"]
    imu = prep["imu"]
    g = prep["g"]
    t_imu = prep["t_imu"]
    sd_fix = prep["sd_fix"]
    speed_fix = prep["speed_fix"]
    dt_imu = prep["dt_imu"]
    stationary = prep["stationary"]
    zupt_ok = prep["zupt_ok"]
    i_start = prep["i_start"]
    has_mag = prep["has_mag"]
    yaw_from_mag = prep["yaw_from_mag"]
    yaw_from_course = prep["yaw_from_course"]
    nav = prep["nav"]
    lever = prep["lever"]
    flt = prep["flt"]
    heading_done = prep["heading_done"]
    mag_ref_norm = prep["mag_ref_norm"]
    mag_ref_dip = prep["mag_ref_dip"]
    last_mag_t = prep["last_mag_t"]
    last_nhc_t = prep["last_nhc_t"]
    t0 = prep["t0"]
    fix_t = prep["fix_t"]
    ev_t = prep["ev_t"]
    is_out = prep["is_out"]
    reaid = prep["reaid"]
    fix_idx = prep["fix_idx"]
    vel_idx = prep["vel_idx"]
    hs_idx = prep["hs_idx"]
    ahrs_idx = prep["ahrs_idx"]
    ahrs_imu = prep["ahrs_imu"]
    hs_sel: Any = prep.get("hs_sel")
    ahrs_dcm: Any = prep.get("ahrs_dcm")
    mag_s: Any = prep.get("mag_s")
    mnorm_s: Any = prep.get("mnorm_s")
    mcfg: Any = prep.get("mcfg")
    use_magimu: Any = prep.get("use_magimu")
    mi_m: Any = prep.get("mi_m")
    mi_f: Any = prep.get("mi_f")
    mi_ref_norm: Any = prep.get("mi_ref_norm")
    mi_ref_dip: Any = prep.get("mi_ref_dip")
    last_mi_t: Any = prep.get("last_mi_t")
    k_ev = ev_t.size
    rec_lat = np.empty(k_ev)
    rec_lon = np.empty(k_ev)
    rec_h = np.empty(k_ev)
    rec_v = np.empty((k_ev, 3))
    rec_r = np.empty((k_ev, 3, 3))
    rec_dx = np.zeros((k_ev, N_STATES))
    rec_pm = np.empty((k_ev, N_STATES, N_STATES))
    rec_pp = np.empty((k_ev, N_STATES, N_STATES))
    rec_phi = np.empty((k_ev, N_STATES, N_STATES))
    rec_reset = np.zeros(k_ev, dtype=bool)
    rec_bias = np.zeros((k_ev, 7))

    phi_acc = np.eye(N_STATES)
    last_fix_t = float(fix_t[0])
    last_quality = int(g.quality[0])
    reject_run = 0
    last_speed = 0.0
    i = i_start
    tc = t0
    terms = earth_terms(flt.nav)
    terms_t = tc
    gyro, acc = imu.gyro_radps, imu.accel_mps2
    w_lp = max(int(round(0.5 / dt_imu)), 1)
    acc_lp = np.stack(
        [np.convolve(acc[:, k], np.ones(w_lp) / w_lp, mode="same") for k in range(3)], axis=-1
    )
    rate_lp = np.stack(
        [np.convolve(gyro[:, k], np.ones(w_lp * 2) / (w_lp * 2), mode="same") for k in range(3)],
        axis=-1,
    )
    # body vibration angles: integrated rate minus its centred 1 s moving average (a turn or
    # a bias, linear in time, averages to itself and leaves nothing)
    theta = np.cumsum(gyro * dt_imu, axis=0)
    w_v = max(int(round(1.0 / dt_imu)), 1)
    vib_b = theta - np.stack(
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
    # sd of one gyro sample (white rate noise at the inertial rate), for the lever-arm velocity
    sd_rate_sample = cfg.gyro_arw_dpsh / 60.0 * _DEG / np.sqrt(dt_imu)
    t_prev_ep = tc
    eye = np.eye(N_STATES)
    for e in range(k_ev):
        te = float(ev_t[e])
        flt.t_now = te
        # --- propagate from tc to te at the inertial rate
        while tc < te - 1e-9:
            while i + 1 < len(imu) and t_imu[i + 1] <= tc + 1e-9:
                i += 1
            t_next = float(t_imu[i + 1]) if i + 1 < len(imu) else te
            t_step = min(te, t_next)
            dt = t_step - tc
            if i + 1 < len(imu):
                # point samples: interpolate at mid-step; interval means (AHRS output): the
                # sample at t[i+1] is the mean over (t[i], t[i+1]]
                a_w = (
                    1.0
                    if ahrs_imu
                    else (0.5 * (tc + t_step) - t_imu[i]) / (t_imu[i + 1] - t_imu[i])
                )
                w_b = (1 - a_w) * gyro[i] + a_w * gyro[i + 1] - flt.bg
                f_b = (1 - a_w) * acc[i] + a_w * acc[i + 1] - flt.ba
            else:
                w_b, f_b = gyro[i] - flt.bg, acc[i] - flt.ba
            if tc - terms_t > 0.1:
                terms = earth_terms(flt.nav)
                terms_t = tc
            flt.nav = mechanize_step(flt.nav, w_b, f_b, dt, terms)
            flt.ge = flt.ge * np.exp(-dt / flt.tau_ge)
            tc = t_step
        # covariance over the epoch interval, with the low-passed specific force: the white
        # noise of single samples would otherwise make the heading spuriously observable
        dt_ep = te - t_prev_ep
        if dt_ep > 0:
            j_f = min(int(np.searchsorted(t_imu, 0.5 * (te + t_prev_ep))), len(imu) - 1)
            if stationary[j_f]:
                # at rest the specific force is known: gravity alone. The estimate's residual
                # horizontal part comes from its own tilt/bias errors, and would feed the
                # heading a spurious second-order observability
                f_model = flt.nav.r_b_n.T @ np.array([0.0, 0.0, -terms.g_mps2])
            else:
                f_model = acc_lp[j_f] - flt.ba
            # rate averaged over 1 s: drives the scale-factor and magnetic-bias noise. The
            # vibration (degrees at 1-4 Hz, rates of several deg/s) averages out: a scale error
            # on an oscillating rate gives a bounded oscillating angle, not a random walk
            flt.omega_b = rate_lp[j_f] - flt.bg
            flt.ba_reaid_h = float(reaid[e])
            phi = flt.transition(f_model, dt_ep, terms)
            flt.p = phi @ flt.p @ phi.T + np.diag(flt.q_matrix() * dt_ep)
            phi_acc = phi
        t_prev_ep = te
        flt.nav.r_b_n = orthonormalise(flt.nav.r_b_n)
        flt.p = 0.5 * (flt.p + flt.p.T)
        rec_pm[e] = flt.p
        rec_phi[e] = phi_acc
        phi_acc = eye.copy()
        flt.dx_epoch = np.zeros(N_STATES)
        i_now = min(int(np.searchsorted(t_imu, te, side="right")) - 1, len(imu) - 1)
        moving_now = not stationary[i_now]
        nav = flt.nav
        # --- GNSS
        fi = int(fix_idx[e])
        if fi >= 0:
            q_fix = int(g.quality[fi])
            outage = te - last_fix_t
            sd = sd_fix[fi]
            frac = cfg.gnss_correlated_fraction
            tau = cfg.gnss_tau_s.get(q_fix, 30.0)
            if q_fix != last_quality or outage > tau:
                # new error process: restart the correlated GNSS error state
                flt.p[GE, :] = 0.0
                flt.p[:, GE] = 0.0
                flt.p[GE, GE] = np.diag(frac * sd**2)
                flt.ge = np.zeros(3)
                # part of the prediction: GE rows of the transition become zero, the new
                # variance is process noise; this keeps the smoother's prior consistent
                rec_pm[e] = flt.p
                rec_phi[e][GE, :] = 0.0
            flt.tau_ge = tau
            flt.sd_ge = np.sqrt(frac) * sd
            meas = _offset_ned(nav, float(g.lat_rad[fi]), float(g.lon_rad[fi]), float(g.h_m[fi]))
            cl = nav.r_b_n @ lever
            y = cl + flt.ge - meas
            h = np.zeros((3, N_STATES))
            h[:, POS] = np.eye(3)
            h[:, ATT] = -frames.skew(cl)
            h[:, GE] = np.eye(3)
            r = np.diag((1.0 - frac) * sd**2 + 1e-6)
            accepted = flt.update(y, h, r, "gnss_pos")
            if accepted:
                reject_run = 0
            else:
                reject_run += 1
                if outage > cfg.restart_after_s or reject_run >= cfg.reject_run_max:
                    # the free-inertial error outgrew the model: widen position and velocity
                    # by process noise sized on the innovation (recorded as part of this
                    # epoch's prediction, so the smoother still bridges the outage), then
                    # take the fix
                    inflate = np.zeros(N_STATES)
                    inflate[POS] = 4.0 * y**2 + sd**2
                    inflate[VEL] = (2.0 * np.abs(y) / max(outage, 1.0)) ** 2 + 0.01
                    flt.p = flt.p + np.diag(inflate)
                    rec_pm[e] = flt.p
                    flt.update(y, h, r, "gnss_pos", gate=False)
                    flt.counts["restarts"] += 1
                    reject_run = 0
            last_fix_t = float(te)
            last_quality = q_fix
        # --- GNSS velocity (at its own epoch when it lags, ``velocity_lag_s``)
        vi = int(vel_idx[e])
        if vi >= 0:
            vel = g.vel_ned_mps[vi]
            s_v = (
                float(g.sd_vel_mps[vi]) if np.isfinite(g.sd_vel_mps[vi]) else cfg.vel_sd_default_mps
            )
            s_v *= cfg.gnss_sd_scale
            flt.vel_update(vel, s_v, _interp_row(t_imu, gyro, te), sd_rate_sample, "gnss_vel")
            # heading from the course at the first motion
            speed = float(np.hypot(vel[0], vel[1]))
            if not heading_done and speed > cfg.course_min_speed_mps and moving_now:
                course = float(np.arctan2(vel[1], vel[0]))
                yaw = float(frames.dcm2rpy(flt.nav.r_b_n)[2])
                dyaw = float(frames.wrap_angle(course - yaw))
                sd_c = np.hypot(s_v / speed, 3.0 * _DEG)
                if (yaw_from_mag or yaw_from_course) and abs(dyaw) < 4.0 * np.hypot(
                    np.sqrt(flt.p[8, 8]), sd_c
                ):
                    # the start agrees: the filter refines it (NHC, GNSS), and the
                    # smoother carries the result back to the static start
                    heading_done = True
                    dyaw = 0.0
            if not heading_done and speed > cfg.course_min_speed_mps and moving_now:
                flt.nav.r_b_n = _rotate_yaw(flt.nav.r_b_n, dyaw)
                flt.p[8, :] = 0.0
                flt.p[:, 8] = 0.0
                flt.p[8, 8] = sd_c**2
                heading_done = True
                rec_reset[e] = True
                flt.counts["heading_resets"] += 1
        # --- velocity of the high-sensitivity receiver while RTK is absent (8.1.2)
        hi = int(hs_idx[e])
        if hi >= 0:
            vel_hs = hs_sel.vel_ned_mps[hi]
            if te - last_fix_t > cfg.hs_after_s:
                s_hs = float(hs_sel.sd_vel_mps[hi])
                if not (np.isfinite(s_hs) and s_hs > 0):
                    s_hs = 0.1
                flt.vel_update(
                    vel_hs,
                    s_hs * cfg.hs_vel_sd_scale,
                    _interp_row(t_imu, gyro, te),
                    sd_rate_sample,
                    "hs_vel",
                )
                last_speed = float(np.linalg.norm(vel_hs))
        # --- zero-velocity update
        if fi >= 0 and np.isfinite(speed_fix[fi]):
            last_speed = float(speed_fix[fi])
        # the IMU window lags the start of motion: GNSS speed vetoes a stop
        if cfg.zupt and zupt_ok[i_now] and last_speed < 0.1:
            hz = np.zeros((3, N_STATES))
            hz[:, VEL] = np.eye(3)
            flt.update(
                flt.nav.vel_ned_mps.copy(), hz, np.eye(3) * cfg.zupt_sd_mps**2, "zupt", gate=False
            )
        # --- non-holonomic constraint: no lateral / vertical body velocity while rolling
        if (
            cfg.nhc
            and moving_now
            and te - last_nhc_t >= cfg.nhc_interval_s - 1e-6
            and float(np.linalg.norm(flt.nav.vel_ned_mps)) > cfg.nhc_min_speed_mps
        ):
            # constrain the vibration-free body axes: projecting the velocity on the vibrating
            # axes would shorten it by v (1 - cos(vibration)) at every update, a systematic
            # deceleration (rectification) that builds up metres in an outage
            r_nb = (flt.nav.r_b_n @ exp_so3(-vib_b[i_now])).T
            v_b = r_nb @ flt.nav.vel_ned_mps
            hn = np.zeros((2, N_STATES))
            hn[:, VEL] = r_nb[1:]
            hn[:, ATT] = (r_nb @ frames.skew(flt.nav.vel_ned_mps))[1:]
            flt.update(v_b[1:], hn, np.eye(2) * cfg.nhc_sd_mps**2, "nhc")
            last_nhc_t = te
        # --- AHRS attitude observation
        if cfg.use_ahrs_attitude and ahrs_idx[e] >= 0:
            r_m = ahrs_dcm[int(ahrs_idx[e])]
            y_a = _vee(flt.nav.r_b_n @ r_m.T)
            ha = np.zeros((3, N_STATES))
            ha[:, ATT] = np.eye(3)
            sd_r = np.radians(np.asarray(cfg.ahrs_sd_rpy_deg))
            flt.update(y_a, ha, np.diag(sd_r**2), "ahrs")
        # --- Mag/IMU heading aid (9.4.1.2)
        if use_magimu and mcfg is not None and te - last_mi_t >= mcfg.interval_s - 1e-6:
            f_now = mi_f[i_now] - flt.ba
            # eq. 9.6: a_dyn (neglected, gated by |f| - g) + omega_ib^b x v_b from this filter
            a_kin = np.cross(rate_lp[i_now] - flt.bg, flt.nav.r_b_n.T @ flt.nav.vel_ned_mps)
            cond = conditions_met(
                gnss_gap_s=float(te - last_fix_t),
                gyro_bias_b_radps=flt.bg,
                r_b_n=flt.nav.r_b_n,
                m_b=mi_m[i_now],
                f_b=f_now - a_kin,
                ref_norm_gauss=mi_ref_norm,
                ref_dip_rad=mi_ref_dip,
                g_mps2=terms.g_mps2,
                config=mcfg,
            )
            if cond.ok:
                rpy_z, r_z = mag_imu_measurement(
                    f_now,
                    mi_m[i_now],
                    declination_rad=mcfg.declination_rad,
                    sd_f=mcfg.sd_f_mps2,
                    sd_m=mcfg.sd_m_gauss,
                    a_kin_b=a_kin,
                    diagonal=mcfg.diagonal,
                )
                rpy_h = frames.dcm2rpy(flt.nav.r_b_n)
                y_z = np.asarray(frames.wrap_angle(rpy_h - rpy_z))
                h_z = np.zeros((3, N_STATES))
                h_z[:, ATT] = psi2rpy_jacobian(rpy_h)
                if flt.update(y_z, h_z, r_z, "magimu"):
                    last_mi_t = te
        if has_mag and cfg.mag_aid and not use_magimu:
            rpy = frames.dcm2rpy(flt.nav.r_b_n)
            norm_ok = abs(mnorm_s[i_now] / mag_ref_norm - 1.0) < cfg.mag_norm_gate
            m_n = flt.nav.r_b_n @ mag_s[i_now]
            dip = float(np.arctan2(m_n[2], np.hypot(m_n[0], m_n[1])))
            dip_ok = abs(dip - mag_ref_dip) < cfg.mag_dip_gate_deg * _DEG
            psi_mag = float(mag_heading(mag_s[i_now], rpy[0], rpy[1], cfg.mag_declination_rad)[0])
            gnss_gap = float(te - last_fix_t)
            if (
                norm_ok
                and dip_ok
                and (heading_done or yaw_from_mag)
                and gnss_gap >= cfg.mag_aid_after_s
                and te - last_mag_t >= cfg.mag_interval_s - 1e-6
            ):
                # psi_mag = yaw + b_mag + noise: the bias state takes the iron/declination
                # error, learnt whenever the heading is observable (motion with GNSS)
                y_m = float(frames.wrap_angle(rpy[2] + flt.mb - psi_mag))
                hm = np.zeros((1, N_STATES))
                hm[0, ATT] = _yaw_row(flt.nav.r_b_n)
                hm[0, MB] = 1.0
                flt.update(
                    np.array([y_m]),
                    hm,
                    np.array([[(cfg.mag_heading_sd_deg * _DEG) ** 2]]),
                    "mag",
                )
                last_mag_t = te
        # --- record
        nav = flt.nav
        rec_lat[e], rec_lon[e], rec_h[e] = nav.lat_rad, nav.lon_rad, nav.h_m
        rec_v[e] = nav.vel_ned_mps
        rec_r[e] = nav.r_b_n
        rec_dx[e] = flt.dx_epoch
        rec_pp[e] = flt.p
        rec_bias[e, :3], rec_bias[e, 3:6], rec_bias[e, 6] = flt.ba, flt.bg, flt.mb
    return ForwardPass(
        t_gps_s=ev_t,
        lat_rad=rec_lat,
        lon_rad=rec_lon,
        h_m=rec_h,
        vel_ned_mps=rec_v,
        r_b_n=rec_r,
        dx=rec_dx,
        p_prior=rec_pm,
        p_post=rec_pp,
        phi=rec_phi,
        reset=rec_reset,
        is_output=is_out,
        n_updates=dict(flt.counts),
        bias_est=rec_bias,
    )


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
    ev_vec = np.zeros((k_ev, 22))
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
    # per-fix arrays
    sd_fix = prep["sd_fix"]
    s_v = np.where(np.isfinite(g.sd_vel_mps), g.sd_vel_mps, cfg.vel_sd_default_mps)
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
        heading_from_course=not prep["heading_done"],
        yaw_known=bool(prep["yaw_from_mag"] or prep["yaw_from_course"]),
        use_mag=use_mag,
        mag_ref_norm=float(prep["mag_ref_norm"]) if use_mag else 1.0,
        mag_ref_dip=float(prep["mag_ref_dip"]) if use_mag else 0.0,
        # the 1 s window mean of the rate (rate_lp): the angle random walk over 1 s
        zaru_sd=cfg.gyro_arw_dpsh / 60.0 * _DEG / np.sqrt(2 * w_lp * dt_imu),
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
    pos, vel, rr, dx, pm, pp, phi, reset, bias, counts = out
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
        phi=phi,
        reset=reset,
        is_output=prep["is_out"],
        n_updates={k: int(c) for k, c in zip(COUNT_NAMES, counts, strict=True)},
        bias_est=bias,
    )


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
