"""A model of the AHRS440's embedded GNSS-aided filter: what the AHRS records (A1/N1 packets).

The real filter is a black box (thesis 8.1.1, 9.4.1: loosely coupled, fed by NMEA GGA/VTG of the
high-sensitivity receiver, correction loop at the GNSS rate, prediction at 20-100 Hz; 3 x 8 states
in the manufacturer's description). This model is a small filter of the same family, run on the
simulated raw sensors, so that the recorded attitude errors come from the sensor errors and the
filter, not from noise added to the truth:

- attitude: a multiplicative extended Kalman filter of the attitude error (3, navigation frame)
  and the gyro bias (3), propagated with the bias- and Earth-rate-compensated gyro increments at
  the output rate (prediction loop);
- levelling: the accelerometers measure ``R_n^b (a^n - g^n)``; while GNSS is valid ``a^n`` is the
  GNSS-derived acceleration (differences of the receiver's horizontal velocities over
  ``accel_window_s``, hence a lag in curves), otherwise ``a^n = 0`` and the accelerometers are
  trusted far less (``coast_level_sd_mps2``): without GNSS the attitude drifts with the
  gyros (8.1.1: "la dérive de la centrale est tellement forte en cas d'absence du signal GPS");
- heading: from the magnetometers compensated with the AHRS's own hard/soft-iron calibration
  (which misses the truth by ``hard_iron_residual_sd_gauss`` / ``soft_iron_residual_sd``) and its
  declination table (off by ``declination_error_sd_deg``), tilt-compensated with the filter's
  roll and pitch (eq. 4.9), applied always (10.1.2: "les corrections magnétiques sont appliquées
  même quand le HSGPS capte un signal"), gated on field strength and dip; and, when moving, from
  the GNSS course over ground;
- velocity and position: a per-axis Kalman filter of position, velocity and acceleration bias in
  NED, driven by ``R_b^n f^b + g^n``, corrected by GNSS position and horizontal velocity; N1
  position is given only while GNSS is valid (8.1: "en l'absence de signal GPS, la centrale
  inertielle ne produit pas de position").

Output at ``rate_hz`` (20 Hz: A1/N1 as set in the thesis) with the rates, accelerations and
magnetic field corrected by the filter's own estimates (bias, calibration), as the A1 packet
carries them. No residual misalignment term is added.

The per-epoch loop is compiled (:func:`mobilemap.sim.ahrs_kernel.run_filter`); every random draw
(the AHRS's calibration errors) is made here, before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.errors import ConfigError, ValidationError
from mobilemap.frames import (
    dcm2rpy,
    earth_rate_ned,
    geodetic2ned,
    gravity_ned,
    ned2geodetic,
    rpy2dcm,
    slerp_rpy,
    wrap_angle,
)
from mobilemap.records import AhrsSolution, ImuSamples, Motion
from mobilemap.sim.ahrs_kernel import CFG_NAMES, run_filter
from mobilemap.sim.gnss import GnssSim
from mobilemap.sim.imu import ImuSim, epoch_grid

__all__ = ["AhrsConfig", "AhrsSim", "simulate_ahrs"]

_DEG = np.pi / 180.0


@dataclass(frozen=True, kw_only=True)
class AhrsConfig:
    """Tuning and knowledge of the embedded filter (what the AHRS assumes, not the truth).

    Attributes
    ----------
    filter_arw_dpsh : gyro white noise the filter assumes, deg/sqrt(h).
    filter_bias_drift_dpssqrt, filter_bias_tau_s : gyro bias Gauss-Markov model it assumes.
    init_tilt_sd_deg, init_yaw_sd_deg, init_bias_sd_dps : initial uncertainty.
    align_s : length of the static alignment window at power-on, s.
    level_sd_mps2 : accelerometer (gravity) measurement sd while GNSS-aided, m/s^2.
    level_dyn_gain : extra sd per m/s^2 of ``| |f| - g |`` (distrust under acceleration).
    coast_level_sd_mps2 : the same without GNSS.
    accel_window_s : window of the GNSS velocity differences giving the acceleration, s.
    mag_heading_sd_deg : magnetic heading measurement sd, deg.
    mag_norm_gate, mag_dip_gate_deg : rejection of disturbed fields (relative field strength,
        dip angle difference).
    hard_iron_residual_sd_gauss, soft_iron_residual_sd : errors of the AHRS's own iron
        calibration (drawn per run).
    declination_error_sd_deg : error of its declination table (drawn per run).
    course_min_speed_mps, course_extra_sd_deg : GNSS course aiding above this speed, with this
        sd added to the receiver's cAcc.
    gnss_timeout_s : GNSS is valid while the last fix is at most this old.
    vel_accel_sd_mps2sqrt, vel_bias_drift_mps2sqrt : velocity filter process noise.
    lever_arm_b_m : antenna lever arm configured in the AHRS (zero: it reports the antenna).
    site_lat_deg, site_h_m : where the AHRS believes it is before the first fix (gravity and
        Earth rate).
    """

    filter_arw_dpsh: float = 6.0
    filter_bias_drift_dpssqrt: float = 0.0055
    filter_bias_tau_s: float = 100.0
    init_tilt_sd_deg: float = 1.0
    init_yaw_sd_deg: float = 5.0
    init_bias_sd_dps: float = 0.1
    align_s: float = 1.0
    level_sd_mps2: float = 2.0
    level_dyn_gain: float = 3.0
    coast_level_sd_mps2: float = 10.0
    accel_window_s: float = 1.0
    mag_heading_sd_deg: float = 4.0
    mag_norm_gate: float = 0.15
    mag_dip_gate_deg: float = 8.0
    hard_iron_residual_sd_gauss: float = 0.002
    soft_iron_residual_sd: float = 0.005
    declination_error_sd_deg: float = 0.2
    course_min_speed_mps: float = 0.3
    course_extra_sd_deg: float = 2.0
    gnss_timeout_s: float = 1.0
    vel_accel_sd_mps2sqrt: float = 0.1
    vel_bias_drift_mps2sqrt: float = 0.002
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    site_lat_deg: float = 48.58
    site_h_m: float = 190.0

    def __post_init__(self) -> None:
        for name in (
            "filter_arw_dpsh",
            "filter_bias_tau_s",
            "align_s",
            "level_sd_mps2",
            "coast_level_sd_mps2",
            "accel_window_s",
            "mag_heading_sd_deg",
            "gnss_timeout_s",
            "init_tilt_sd_deg",
            "init_yaw_sd_deg",
        ):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0):
                raise ConfigError(f"AhrsConfig.{name}: expected a positive value, found {val!r}")


@dataclass(frozen=True, eq=False, kw_only=True)
class AhrsSim:
    """What the AHRS records, and how wrong it is.

    Attributes
    ----------
    solution : AhrsSolution at ``rate_hz`` (attitude, velocity; position NaN where GNSS invalid).
    imu : ImuSamples at ``rate_hz``: rates, accelerations, magnetic field corrected by the
        filter's estimates (as the A1 packet carries them).
    truth_error_rpy_rad : (N, 3) rad, recorded minus true roll, pitch, yaw (wrapped).
    truth_error_vel_ned_mps : (N, 3) m/s, recorded minus true velocity of the navigation centre.
    gnss_valid : (N,) bool, whether the filter had a valid GNSS fix (N1 carries a position).
    gyro_bias_est_radps : (N, 3) the filter's gyro bias estimate.
    sd_rpy_rad : (N, 3) the filter's own one-sigma of roll, pitch, yaw (approximate: the
        navigation-frame attitude error sds).
    packet : "A1" or "N1".
    """

    solution: AhrsSolution
    imu: ImuSamples
    truth_error_rpy_rad: np.ndarray
    truth_error_vel_ned_mps: np.ndarray
    gnss_valid: np.ndarray
    gyro_bias_est_radps: np.ndarray
    sd_rpy_rad: np.ndarray
    packet: str


def _gnss_inputs(
    hs: GnssSim, lat0: float, lon0: float, h0: float, window_s: float
) -> dict[str, np.ndarray]:
    """The HS fixes as the AHRS sees them: NED position, velocity, sigmas, derived acceleration."""
    f = hs.fixes
    n, e, d = geodetic2ned(f.lat_rad, f.lon_rad, f.h_m, lat0, lon0, h0)
    pos = np.stack([np.asarray(n), np.asarray(e), np.asarray(d)], axis=1).reshape(-1, 3)
    vel = np.asarray(f.vel_ned_mps, dtype=np.float64)
    t = f.t_gps_s
    # acceleration from velocity differences over the window (causal: the latest fixes only)
    acc = np.full((t.size, 3), np.nan)
    if t.size > 1:
        j = np.searchsorted(t, t - window_s + 1e-6, side="left")
        span = t - t[j]
        ok = (span > 0.5 * window_s) & (span < 1.5 * window_s)
        # a gap inside the window makes the difference meaningless
        gaps = np.concatenate([[0.0], np.diff(t)])
        big = np.maximum.accumulate(np.where(gaps > 2.0 * window_s, np.arange(t.size), 0))
        ok &= big <= j
        acc[ok, :2] = (vel[ok, :2] - vel[j[ok], :2]) / span[ok, None]
        acc[ok, 2] = 0.0  # VTG carries no vertical velocity
    sd_pos = np.stack([f.sd_n_m, f.sd_e_m, f.sd_d_m], axis=1)
    sd_pos = np.where(np.isfinite(sd_pos), sd_pos, 5.0)
    sd_vel = np.where(np.isfinite(f.sd_vel_mps), f.sd_vel_mps, 0.5)
    return {"t": t, "pos": pos, "vel": vel, "acc": acc, "sd_pos": sd_pos, "sd_vel": sd_vel}


def simulate_ahrs(
    motion: Motion,
    imu: ImuSim,
    hs: GnssSim,
    rng: np.random.Generator,
    *,
    rate_hz: float = 20.0,
    packet: str = "A1",
    config: AhrsConfig | None = None,
) -> AhrsSim:
    """Run the embedded-filter model on the raw sensors and the HS receiver's fixes.

    Parameters
    ----------
    motion : Motion
        Truth, used only to compute ``truth_error_*`` (the filter never sees it).
    imu : ImuSim
        Raw sensors from :func:`mobilemap.sim.imu.simulate_imu`; its rate must be a multiple of
        ``rate_hz``.
    hs : GnssSim
        High-sensitivity receiver fixes from :func:`mobilemap.sim.gnss.simulate_hs`.
    rng : numpy.random.Generator
        Draws the AHRS's calibration errors (iron, declination).
    rate_hz : float
        Output rate (20 Hz in the thesis).
    packet : "A1" (angles, rates, accelerations, magnetic field, velocities) or "N1"
        (navigation: attitude, velocity, position).
    config : AhrsConfig

    Returns
    -------
    AhrsSim
    """
    cfg = config if config is not None else AhrsConfig()
    if packet not in ("A1", "N1"):
        raise ConfigError(f"packet: expected 'A1' or 'N1', found {packet!r}")
    s = imu.samples
    ratio = imu.rate_hz / rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"rate_hz: the IMU rate {imu.rate_hz} Hz is not a multiple of the "
            f"output rate {rate_hz} Hz"
        )
    t_out = epoch_grid(float(s.t_gps_s[0]), float(s.t_gps_s[-1]), rate_hz)
    idx = np.searchsorted(s.t_gps_s, t_out - 1e-7)
    idx = np.minimum(idx, len(s) - 1)
    if not np.allclose(s.t_gps_s[idx], t_out, atol=1e-6, rtol=0):
        raise ValidationError("imu.samples: output epochs do not fall on IMU samples")
    n_out = t_out.size
    dt_imu = 1.0 / imu.rate_hz
    dt = 1.0 / rate_hz

    # --- the AHRS's own calibration of the magnetometers (imperfect) -------------------------
    g_cal = rng.spawn(1)[0]
    tr = imu.truth
    hi_est = tr.hard_iron_gauss + g_cal.standard_normal(3) * cfg.hard_iron_residual_sd_gauss
    e = g_cal.standard_normal((3, 3)) * cfg.soft_iron_residual_sd
    soft_est = tr.soft_iron + 0.5 * (e + e.T)
    decl_est = tr.declination_rad + g_cal.standard_normal() * cfg.declination_error_sd_deg * _DEG
    m_ref = tr.mag_earth_ned_gauss
    f_ref = float(np.linalg.norm(m_ref))
    dip_ref = float(np.arctan2(m_ref[2], np.hypot(m_ref[0], m_ref[1])))

    # --- interval quantities (vectorised): gyro increments, mean specific force and field ------
    gyro, acc, mag = s.gyro_radps, s.accel_mps2, s.mag_gauss
    cum = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * dt_imu, axis=0)]
    )  # trapezoid
    dtheta = np.zeros((n_out, 3))
    dtheta[1:] = cum[idx[1:]] - cum[idx[:-1]]
    csum_a = np.concatenate([np.zeros((1, 3)), np.cumsum(acc, axis=0)])
    csum_g = np.concatenate([np.zeros((1, 3)), np.cumsum(gyro, axis=0)])
    csum_m = np.concatenate([np.zeros((1, 3)), np.cumsum(mag, axis=0)])
    csum_t = np.concatenate([[0.0], np.cumsum(s.temp_c)])
    lo = np.concatenate([[0], idx[:-1] + 1])
    hi = idx + 1
    cnt = (hi - lo)[:, None].astype(np.float64)
    f_avg = (csum_a[hi] - csum_a[lo]) / cnt
    w_avg = (csum_g[hi] - csum_g[lo]) / cnt
    m_avg = (csum_m[hi] - csum_m[lo]) / cnt
    temp_avg = (csum_t[hi] - csum_t[lo]) / cnt[:, 0]
    m_cal = (m_avg - hi_est) @ np.linalg.inv(soft_est).T

    # --- reference point, gravity, Earth rate ---------------------------------------------------
    if len(hs.fixes):
        lat0, lon0, h0 = (
            float(hs.fixes.lat_rad[0]),
            float(hs.fixes.lon_rad[0]),
            float(hs.fixes.h_m[0]),
        )
    else:
        lat0, lon0, h0 = cfg.site_lat_deg * _DEG, 0.0, cfg.site_h_m
    g = float(gravity_ned(lat0, h0))
    w_ie = np.asarray(earth_rate_ned(lat0), dtype=np.float64)
    gi = _gnss_inputs(hs, lat0, lon0, h0, cfg.accel_window_s)
    # the fix processed at output epoch j: fixes with t in (t_{j-1}, t_j]
    fix_at = np.searchsorted(gi["t"], t_out + 1e-7, side="right") - 1  # latest fix <= t_j
    lever = np.asarray(cfg.lever_arm_b_m, dtype=np.float64)

    # --- alignment: level from the mean specific force, heading from the magnetometers --------
    n_al = max(1, int(round(cfg.align_s * imu.rate_hz)))
    f0 = acc[:n_al].mean(axis=0)
    roll0 = np.arctan2(-f0[1], -f0[2])
    pitch0 = np.arctan2(f0[0], np.hypot(f0[1], f0[2]))
    m0 = (mag[:n_al].mean(axis=0) - hi_est) @ np.linalg.inv(soft_est).T
    r_lvl = rpy2dcm(np.array([roll0, pitch0, 0.0]))
    mh = r_lvl @ m0
    yaw0 = float(wrap_angle(decl_est - np.arctan2(mh[1], mh[0])))
    r = rpy2dcm(np.array([roll0, pitch0, yaw0]))
    p_att = np.diag(
        np.r_[
            np.full(2, (cfg.init_tilt_sd_deg * _DEG) ** 2),
            (cfg.init_yaw_sd_deg * _DEG) ** 2,
            np.full(3, (cfg.init_bias_sd_dps * _DEG) ** 2),
        ]
    )
    q_arw = (cfg.filter_arw_dpsh * _DEG / 60.0) ** 2 * dt
    phi_b = float(np.exp(-dt / cfg.filter_bias_tau_s))
    q_b = (cfg.filter_bias_drift_dpssqrt * _DEG) ** 2 * dt

    # velocity/position filter: per axis state (p, v, b), shared dynamics and initial covariance
    f_v = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    qa = cfg.vel_accel_sd_mps2sqrt**2 * dt
    qb = cfg.vel_bias_drift_mps2sqrt**2 * dt
    q_v = np.array(
        [[qa * dt * dt / 3.0, qa * dt / 2.0, 0.0], [qa * dt / 2.0, qa, 0.0], [0.0, 0.0, qb]]
    )
    pv0 = np.diag([100.0, 0.25, 0.05**2])

    out_r = np.empty((n_out, 3, 3))
    out_b = np.empty((n_out, 3))
    out_vel = np.empty((n_out, 3))
    out_pos = np.empty((n_out, 3))
    out_sd = np.empty((n_out, 3))
    out_bn = np.empty((n_out, 3))
    valid = np.zeros(n_out, dtype=bool)
    settings = {
        "dt": dt,
        "g": g,
        "phi_b": phi_b,
        "q_arw": q_arw,
        "q_b": q_b,
        "r_lev_gnss": cfg.level_sd_mps2**2,
        "r_lev_coast": cfg.coast_level_sd_mps2**2,
        "level_dyn_gain": cfg.level_dyn_gain,
        "r_mag": (cfg.mag_heading_sd_deg * _DEG) ** 2,
        "mag_norm_gate": cfg.mag_norm_gate,
        "dip_gate": cfg.mag_dip_gate_deg * _DEG,
        "f_ref": f_ref,
        "dip_ref": dip_ref,
        "decl_est": float(decl_est),
        "course_min_speed": cfg.course_min_speed_mps,
        "course_extra_var": (cfg.course_extra_sd_deg * _DEG) ** 2,
        "gnss_timeout": cfg.gnss_timeout_s,
    }
    c64 = np.ascontiguousarray
    run_filter(
        c64(t_out, dtype=np.float64),
        c64(dtheta),
        c64(f_avg),
        c64(m_cal),
        c64(fix_at, dtype=np.int64),
        c64(gi["t"], dtype=np.float64),
        c64(gi["pos"], dtype=np.float64),
        c64(gi["vel"], dtype=np.float64),
        c64(gi["acc"], dtype=np.float64),
        c64(gi["sd_pos"], dtype=np.float64),
        c64(gi["sd_vel"], dtype=np.float64),
        c64(r, dtype=np.float64),
        c64(p_att),
        c64(w_ie),
        c64(lever),
        f_v,
        q_v,
        pv0,
        np.array([settings[name] for name in CFG_NAMES], dtype=np.float64),
        out_r,
        out_b,
        out_vel,
        out_pos,
        out_bn,
        out_sd,
        valid,
    )

    rpy = dcm2rpy(out_r)
    lat, lon, h = ned2geodetic(out_pos[:, 0], out_pos[:, 1], out_pos[:, 2], lat0, lon0, h0)
    # N1 carries a position only while GNSS is valid; A1 carries none
    carry = valid if packet == "N1" else np.zeros(n_out, dtype=bool)
    lat = np.where(carry, lat, np.nan)
    lon = np.where(carry, lon, np.nan)
    h = np.where(carry, h, np.nan)
    solution = AhrsSolution(
        t_gps_s=t_out,
        rpy_rad=rpy,
        vel_ned_mps=out_vel,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        status=np.zeros(n_out, dtype=np.uint16),
        yaw_is_true=True,
        source=f"sim:AHRS440:{packet}",
    )
    accel_bias_b = np.einsum("nji,nj->ni", out_r, out_bn)  # R_n^b of the nav-frame bias
    imu_out = ImuSamples(
        t_gps_s=t_out,
        gyro_radps=w_avg - out_b,
        accel_mps2=f_avg - accel_bias_b,
        mag_gauss=m_cal,
        temp_c=temp_avg,
        source=f"sim:AHRS440:{packet}",
    )
    rpy_true = slerp_rpy(t_out, motion.t_gps_s, motion.rpy_rad)
    err = np.asarray(wrap_angle(rpy - rpy_true))
    vel_true = np.stack(
        [np.interp(t_out, motion.t_gps_s, motion.vel_ned_mps[:, i]) for i in range(3)], axis=1
    )
    return AhrsSim(
        solution=solution,
        imu=imu_out,
        truth_error_rpy_rad=err,
        truth_error_vel_ned_mps=out_vel - vel_true,
        gnss_valid=valid,
        gyro_bias_est_radps=out_b,
        sd_rpy_rad=out_sd,
        packet=packet,
    )
