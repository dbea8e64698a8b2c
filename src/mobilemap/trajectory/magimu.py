"""Mag/IMU attitude filter, second stage of the thesis' cascaded AHRS filter (9.4.1.2, annex F).

The thesis models the AHRS440's embedded filter as two filters run one after the other: the
GPS/IMU filter (9.4.1.1, :mod:`mobilemap.trajectory.ekf`) and a Mag/IMU filter that "inherits
the corrected roll and pitch of the GPS/IMU filter" and "produces the final attitude", i.e. an
inertial unit aided by GNSS plus a tilt-compensated compass.

- State (eq. 9.4): attitude error ``eps`` of the GPS/IMU attitude (n frame,
  ``R_GI = (I + [eps x]) R``), accelerometer bias error ``df^b`` and gyro bias error ``dw^b``;
  ``eps' = -Omega_ie eps + R_b^n dw``, ``df' = -alpha df``, ``dw' = -beta dw``. The process
  noise of ``eps`` is, as the thesis states, the diagonal of the GPS/IMU attitude covariance
  (``Q_k = G Q G^T dt``, read as a variance per second).
- Measurement (eq. 9.5-9.6, annex F): ``dz = (phi_grav - phi_GI, theta_grav - theta_GI,
  psi_mag - psi_GI)``, the roll and pitch of gravity in the body frame
  ``g_b = a_dyn + omega_ib^b x v_b - f_b`` (eq. 9.6; ``f_b`` the measured specific force) and the
  tilt-compensated heading of the hard/soft-iron corrected field.
- Noise ``R``: the accelerometer and magnetometer noise propagated through those formulas (the
  "law of error transmission" of annex F), so it depends on roll and pitch. Annex F prints the
  diagonal with OCR-damaged, partly dimensionally inconsistent terms; the first-order Jacobians are
  derived here again from the formulas (with the yaw/roll/pitch cross terms, which annex F drops;
  ``diagonal=True`` keeps its diagonal form).
- Conditions of the correction loop (9.4.1.2, all three required, "il est préférable de valider
  les deux"): (1) GNSS unavailable for more than 5 s; (2) the vertical angular-rate bias from
  the GPS/IMU filter above 1 deg/s; (3) undisturbed magnetic measurements (here: field norm and
  dip within gates of the reference field, and a specific force close to gravity so that the
  levelling is valid). "La boucle de correction tourne tant qu'aucune mesure GPS n'est acquise."

Condition (2) as stated never holds for the AHRS440 itself (turn-on gyro bias +/-0.1 deg/s, 7.1);
the thesis says it was set empirically on its unit. ``MagImuConfig.gyro_bias_vertical_min_dps``
keeps the thesis' 1 deg/s by default; set it to 0 to gate on conditions (1) and (3) only.

Angles follow DESIGN.md: body x fwd, y right, z down; ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)``. With
that convention ``g_b = g (-sin theta, sin phi cos theta, cos phi cos theta)``, so
``theta = asin(-g_x / |g|)`` and ``phi = asin(g_y / (|g| cos theta))`` (eq. 9.5; computed with
atan2, identical for ``|phi| < 90 deg`` and defined beyond). The heading is
``psi = atan2(-H_y, H_x) + declination`` with ``H_x = m_x cos(theta) + m_y sin(phi) sin(theta) +
m_z cos(phi) sin(theta)``, ``H_y = m_y cos(phi) - m_z sin(phi)`` (annex F prints the signs of its
own axes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.trajectory.mechanization import exp_so3

__all__ = [
    "CascadeResult",
    "Conditions",
    "MagImuConfig",
    "levelled_field",
    "mag_heading",
    "conditions_met",
    "correct_iron",
    "field_norm_dip",
    "mag_imu_measurement",
    "magimu_cascade",
]

_DEG = np.pi / 180.0


@dataclass(frozen=True, kw_only=True)
class MagImuConfig:
    """Settings of the Mag/IMU filter (thesis 9.4.1.2).

    Attributes
    ----------
    declination_rad : magnetic declination (east positive) added to the magnetic heading.
    hard_iron_gauss : (3,) hard-iron offset of the platform (4.7.1.2.1), from a calibration.
    soft_iron : (3, 3) soft-iron matrix, ``m_raw = S m + b`` (row-major, 9 values).
    sd_f_mps2 : sd of the (low-passed) specific force used for levelling, m/s^2 (noise plus the
        unmodelled dynamic acceleration).
    sd_m_gauss : sd of one (low-passed, iron-corrected) magnetometer component, gauss (noise plus
        the platform's residual disturbance).
    gnss_absent_s : condition 1, GNSS unavailable for more than this, s (thesis: 5).
    gyro_bias_vertical_min_dps : condition 2, vertical gyro bias of the GPS/IMU filter above
        this, deg/s (thesis: 1); 0 drops the condition.
    norm_gate, dip_gate_deg : condition 3, ``| |m| / |m_ref| - 1 |`` and ``|dip - dip_ref|``.
    sf_gate_mps2 : condition 3 (levelling), ``| |f| - g |`` below this, m/s^2.
    smooth_s : moving-average window of the accelerometers and magnetometers (10.1.2).
    interval_s : time between two corrections (the smoothed measurements of neighbouring epochs
        share their errors).
    diagonal : keep only the diagonal of R, as annex F writes it.
    gate_chi2 : innovation gate of the 3-dof correction.
    """

    declination_rad: float = 0.0
    hard_iron_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)
    soft_iron: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    sd_f_mps2: float = 0.05
    sd_m_gauss: float = 0.004
    gnss_absent_s: float = 5.0
    gyro_bias_vertical_min_dps: float = 1.0
    norm_gate: float = 0.05
    dip_gate_deg: float = 3.0
    sf_gate_mps2: float = 0.3
    smooth_s: float = 5.0
    interval_s: float = 2.0
    diagonal: bool = False
    gate_chi2: float = 30.0

    def __post_init__(self) -> None:
        if len(self.soft_iron) != 9 or len(self.hard_iron_gauss) != 3:
            raise ValidationError(
                f"MagImuConfig: soft_iron has {len(self.soft_iron)} values and hard_iron_gauss "
                f"{len(self.hard_iron_gauss)}, expected 9 and 3"
            )
        for name in ("sd_f_mps2", "sd_m_gauss", "smooth_s", "norm_gate", "dip_gate_deg"):
            if not getattr(self, name) > 0:
                raise ValidationError(f"MagImuConfig.{name}: found {getattr(self, name)!r}, > 0")


def correct_iron(
    m_raw: np.ndarray, hard_iron_gauss: np.ndarray, soft_iron: np.ndarray
) -> np.ndarray:
    """Hard/soft-iron corrected field ``m = S^-1 (m_raw - b)`` (thesis 4.7.1.2.1).

    Parameters
    ----------
    m_raw : (..., 3) measured field, gauss
    hard_iron_gauss : (3,) offset ``b``
    soft_iron : (3, 3) matrix ``S`` of ``m_raw = S m + b``

    Returns
    -------
    ndarray of shape (..., 3), gauss
    """
    s = np.asarray(soft_iron, dtype=float).reshape(3, 3)
    d = np.asarray(m_raw, dtype=float) - np.asarray(hard_iron_gauss, dtype=float)
    out: np.ndarray = np.linalg.solve(s, d[..., None])[..., 0]
    return out


def levelled_field(
    m_b: np.ndarray, roll_rad: np.ndarray, pitch_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The body-frame field levelled into the horizontal plane: ``(H_x, H_y)`` (eq. 4.5)."""
    m = np.asarray(m_b, dtype=float)
    sr, cr = np.sin(roll_rad), np.cos(roll_rad)
    sp, cp = np.sin(pitch_rad), np.cos(pitch_rad)
    hx = m[..., 0] * cp + m[..., 1] * sr * sp + m[..., 2] * cr * sp
    hy = m[..., 1] * cr - m[..., 2] * sr
    return hx, hy


def mag_heading(
    mag_b: np.ndarray, roll_rad: np.ndarray, pitch_rad: np.ndarray, declination_rad: float = 0.0
) -> np.ndarray:
    """Tilt-compensated magnetic heading (thesis eq. 4.5, annex F), plus the declination.

    ``H_x = m_x cos(theta) + m_y sin(phi) sin(theta) + m_z cos(phi) sin(theta)``,
    ``H_y = m_y cos(phi) - m_z sin(phi)`` (the field levelled into the horizontal plane; annex F
    prints the signs for its own axes) and ``psi = atan2(-H_y, H_x)``.

    Parameters
    ----------
    mag_b : (N, 3) magnetic field in the body frame (any unit)
    roll_rad, pitch_rad : (N,) rad
    declination_rad : float
        Magnetic declination (east positive) added to obtain a true heading.

    Returns
    -------
    (N,) rad, in [-pi, pi)
    """
    hx, hy = levelled_field(np.atleast_2d(mag_b), roll_rad, pitch_rad)
    return np.asarray(frames.wrap_angle(np.arctan2(-hy, hx) + declination_rad))


def mag_imu_measurement(
    f_b: np.ndarray,
    m_b: np.ndarray,
    *,
    declination_rad: float,
    sd_f: float | np.ndarray,
    sd_m: float | np.ndarray,
    a_kin_b: np.ndarray | None = None,
    diagonal: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch from gravity and the tilt-compensated heading, with their covariance R.

    Parameters
    ----------
    f_b : (..., 3) measured specific force, m/s^2 (bias-corrected)
    m_b : (..., 3) magnetic field in the body frame, hard/soft-iron corrected, gauss
    declination_rad : magnetic declination added to the heading, rad
    sd_f : float or (3,), sd of each specific-force component, m/s^2
    sd_m : float or (3,), sd of each magnetometer component, gauss
    a_kin_b : (..., 3), optional
        ``a_dyn + omega_ib^b x v_b`` of eq. 9.6 from the GPS/IMU filter, m/s^2 (default 0).
    diagonal : keep only the diagonal of R (annex F).

    Returns
    -------
    rpy_meas : (..., 3) rad, yaw in [-pi, pi)
    R : (..., 3, 3) rad^2, first-order propagation of the sensor noise (annex F)
    """
    f = np.asarray(f_b, dtype=float)
    m = np.asarray(m_b, dtype=float)
    g = -f if a_kin_b is None else np.asarray(a_kin_b, dtype=float) - f  # eq. 9.6
    gx, gy, gz = g[..., 0], g[..., 1], g[..., 2]
    rho2 = gy * gy + gz * gz
    rho = np.sqrt(rho2)
    n2 = rho2 + gx * gx
    roll = np.arctan2(gy, gz)  # = asin(g_y / (|g| cos theta))
    pitch = np.arctan2(-gx, rho)  # = asin(-g_x / |g|)
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    mx, my, mz = m[..., 0], m[..., 1], m[..., 2]
    hx, hy = levelled_field(m, roll, pitch)
    yaw = frames.wrap_angle(np.arctan2(-hy, hx) + declination_rad)
    rpy = np.stack([roll, pitch, yaw], axis=-1)

    # Jacobians w.r.t. g (dg/df = -I, so the sign drops out of the covariance)
    shape = g.shape[:-1]
    j_g = np.zeros(shape + (3, 3))
    j_g[..., 0, 1] = gz / rho2
    j_g[..., 0, 2] = -gy / rho2
    j_g[..., 1, 0] = -rho / n2
    j_g[..., 1, 1] = gx * gy / (rho * n2)
    j_g[..., 1, 2] = gx * gz / (rho * n2)
    h2 = hx * hx + hy * hy
    # psi = atan2(-hy, hx): d psi = (hy d hx - hx d hy) / h^2
    dpsi_dhx, dpsi_dhy = hy / h2, -hx / h2
    dhx_droll = my * cr * sp - mz * sr * sp
    dhx_dpitch = -mx * sp + my * sr * cp + mz * cr * cp
    dhy_droll = -my * sr - mz * cr
    dpsi_droll = dpsi_dhx * dhx_droll + dpsi_dhy * dhy_droll
    dpsi_dpitch = dpsi_dhx * dhx_dpitch
    j_g[..., 2, :] = (
        dpsi_droll[..., None] * j_g[..., 0, :] + dpsi_dpitch[..., None] * j_g[..., 1, :]
    )
    j_m = np.zeros(shape + (3, 3))
    j_m[..., 2, 0] = dpsi_dhx * cp
    j_m[..., 2, 1] = dpsi_dhx * sr * sp + dpsi_dhy * cr
    j_m[..., 2, 2] = dpsi_dhx * cr * sp - dpsi_dhy * sr
    var_f = np.broadcast_to(np.asarray(sd_f, dtype=float) ** 2, (3,))
    var_m = np.broadcast_to(np.asarray(sd_m, dtype=float) ** 2, (3,))
    r = (j_g * var_f) @ np.swapaxes(j_g, -1, -2) + (j_m * var_m) @ np.swapaxes(j_m, -1, -2)
    if diagonal:
        r = r * np.eye(3)
    return rpy, r


def field_norm_dip(m_b: np.ndarray, r_b_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Norm (gauss) and dip (rad, positive down) of the field rotated into the n frame.

    Parameters
    ----------
    m_b : (..., 3) gauss; r_b_n : (..., 3, 3)
    """
    m_n = (np.asarray(r_b_n) @ np.asarray(m_b)[..., None])[..., 0]
    dip = np.arctan2(m_n[..., 2], np.hypot(m_n[..., 0], m_n[..., 1]))
    return np.linalg.norm(m_n, axis=-1), dip


@dataclass(frozen=True)
class Conditions:
    """Outcome of the thesis' three conditions; truthy when the correction may run.

    ``reasons`` names every condition that failed (empty when ``ok``).
    """

    ok: bool
    reasons: tuple[str, ...]

    def __bool__(self) -> bool:
        return self.ok


def conditions_met(
    *,
    gnss_gap_s: float,
    gyro_bias_b_radps: np.ndarray,
    r_b_n: np.ndarray,
    m_b: np.ndarray,
    f_b: np.ndarray,
    ref_norm_gauss: float,
    ref_dip_rad: float,
    g_mps2: float,
    config: MagImuConfig,
) -> Conditions:
    """The three conditions of 9.4.1.2 under which the Mag/IMU correction loop runs.

    1. GNSS unavailable for more than ``config.gnss_absent_s`` (5 s);
    2. vertical angular-rate bias of the GPS/IMU filter, ``|(R_b^n b_g)_D|``, above
       ``config.gyro_bias_vertical_min_dps`` (1 deg/s);
    3. undisturbed magnetic measurement: ``| |m| / ref - 1 | < norm_gate``,
       ``|dip - ref_dip| < dip_gate_deg``, and ``| |f| - g | < sf_gate_mps2`` (levelling valid).

    Parameters
    ----------
    gnss_gap_s : time since the last GNSS fix, s
    gyro_bias_b_radps : (3,) gyro bias estimated by the GPS/IMU filter, rad/s
    r_b_n : (3, 3) GPS/IMU attitude
    m_b : (3,) iron-corrected field, gauss; f_b : (3,) specific force, m/s^2
    ref_norm_gauss, ref_dip_rad : reference field (site values or the alignment's)
    g_mps2 : local gravity
    config : MagImuConfig

    Returns
    -------
    Conditions
    """
    c = config
    reasons: list[str] = []
    if not gnss_gap_s > c.gnss_absent_s:
        reasons.append(
            f"GNSS present: last fix {gnss_gap_s:.2f} s ago, needs > {c.gnss_absent_s} s"
        )
    bz = abs(float((np.asarray(r_b_n) @ np.asarray(gyro_bias_b_radps))[2])) / _DEG
    if c.gyro_bias_vertical_min_dps > 0 and not bz > c.gyro_bias_vertical_min_dps:
        reasons.append(
            f"vertical gyro bias {bz:.3f} deg/s, needs > {c.gyro_bias_vertical_min_dps} deg/s"
        )
    norm, dip = field_norm_dip(m_b, r_b_n)
    dn = float(norm) / ref_norm_gauss - 1.0
    if not abs(dn) < c.norm_gate:
        reasons.append(f"field norm off by {100 * dn:.1f} %, gate {100 * c.norm_gate:.1f} %")
    dd = float(frames.wrap_angle(float(dip) - ref_dip_rad)) / _DEG
    if not abs(dd) < c.dip_gate_deg:
        reasons.append(f"field dip off by {dd:.2f} deg, gate {c.dip_gate_deg} deg")
    df = float(np.linalg.norm(f_b)) - g_mps2
    if not abs(df) < c.sf_gate_mps2:
        reasons.append(f"|f| - g = {df:.3f} m/s^2, gate {c.sf_gate_mps2} m/s^2")
    return Conditions(not reasons, tuple(reasons))


def _psi2rpy(rpy: np.ndarray) -> np.ndarray:
    """``d(roll, pitch, yaw) / d eps`` for ``R_hat = (I + [eps x]) R`` (as ekf.psi2rpy_jacobian)."""
    cp, sp = np.cos(rpy[1]), np.sin(rpy[1])
    cy, sy = np.cos(rpy[2]), np.sin(rpy[2])
    m = np.array([[cp * cy, -sy, 0.0], [cp * sy, cy, 0.0], [-sp, 0.0, 1.0]])
    out: np.ndarray = np.linalg.inv(m)
    return out


@dataclass(frozen=True, eq=False)
class CascadeResult:
    """Output of :func:`magimu_cascade` at the K epochs of the GPS/IMU solution.

    Attributes
    ----------
    r_b_n : (K, 3, 3) final attitude ``exp(-eps) R_GI``
    rpy_rad : (K, 3) the same as angles
    eps_rad : (K, 3) estimated attitude error of the GPS/IMU solution (n frame)
    p_att : (K, 3, 3) covariance of the final attitude error (n frame), rad^2
    applied : (K,) bool, a correction was applied at the epoch
    reasons : tuple of K tuples of str, failed conditions at each epoch
    """

    r_b_n: np.ndarray
    rpy_rad: np.ndarray
    eps_rad: np.ndarray
    p_att: np.ndarray
    applied: np.ndarray
    reasons: tuple[tuple[str, ...], ...]


def magimu_cascade(
    t_s: np.ndarray,
    r_b_n_gi: np.ndarray,
    p_att_gi: np.ndarray,
    gyro_bias_b_radps: np.ndarray,
    f_b: np.ndarray,
    m_raw_b: np.ndarray,
    gnss_gap_s: np.ndarray,
    *,
    ref_norm_gauss: float,
    ref_dip_rad: float,
    g_mps2: float,
    config: MagImuConfig,
    lat_rad: float = 0.0,
    sd_gyro_bias_radps: float = 0.04 * _DEG,
    gyro_bias_tau_s: float = 100.0,
    accel_bias_tau_s: float = 300.0,
) -> CascadeResult:
    """Run the Mag/IMU filter (eq. 9.4-9.6) after the GPS/IMU filter; returns the final attitude.

    The state ``(eps, df^b, dw^b)`` starts from zero with the GPS/IMU attitude covariance at
    every epoch where the conditions fail because GNSS is present (the GPS/IMU attitude is then
    the final one); while GNSS is absent it is predicted with eq. 9.4 and corrected by
    ``dz = rpy_meas - rpy_GI = -J eps + w`` whenever the three conditions hold.

    Parameters
    ----------
    t_s : (K,) s, epochs of the GPS/IMU solution
    r_b_n_gi : (K, 3, 3) GPS/IMU attitude; p_att_gi : (K, 3, 3) its covariance (n frame), rad^2
    gyro_bias_b_radps : (K, 3) gyro bias estimated by the GPS/IMU filter, rad/s
    f_b : (K, 3) low-passed, bias-corrected specific force, m/s^2
    m_raw_b : (K, 3) low-passed raw magnetometer (the iron correction of ``config`` is applied)
    gnss_gap_s : (K,) time since the last GNSS fix, s
    ref_norm_gauss, ref_dip_rad, g_mps2 : reference field and gravity for the conditions
    config : MagImuConfig
    lat_rad : latitude, rad (Earth rate of eq. 9.4)
    sd_gyro_bias_radps, gyro_bias_tau_s, accel_bias_tau_s : prior and Gauss-Markov times of the
        bias states (``1 / beta``, ``1 / alpha`` of eq. 9.2).

    Returns
    -------
    CascadeResult
    """
    c = config
    t = np.asarray(t_s, dtype=float)
    k_n = t.size
    m_b = correct_iron(m_raw_b, np.asarray(c.hard_iron_gauss), np.asarray(c.soft_iron))
    rpy_meas, r_meas = mag_imu_measurement(
        f_b,
        m_b,
        declination_rad=c.declination_rad,
        sd_f=c.sd_f_mps2,
        sd_m=c.sd_m_gauss,
        diagonal=c.diagonal,
    )
    rpy_gi = frames.dcm2rpy(r_b_n_gi)
    x = np.zeros(9)
    p = np.zeros((9, 9))
    out_r = np.array(r_b_n_gi, dtype=float, copy=True)
    out_eps = np.zeros((k_n, 3))
    out_p = np.array(p_att_gi, dtype=float, copy=True)
    applied = np.zeros(k_n, dtype=bool)
    reasons: list[tuple[str, ...]] = []
    active = False
    last_t = -np.inf
    w_ie = np.asarray(frames.earth_rate_ned(lat_rad), dtype=float)
    for k in range(k_n):
        cond = conditions_met(
            gnss_gap_s=float(gnss_gap_s[k]),
            gyro_bias_b_radps=gyro_bias_b_radps[k],
            r_b_n=r_b_n_gi[k],
            m_b=m_b[k],
            f_b=f_b[k],
            ref_norm_gauss=ref_norm_gauss,
            ref_dip_rad=ref_dip_rad,
            g_mps2=g_mps2,
            config=c,
        )
        reasons.append(cond.reasons)
        if gnss_gap_s[k] <= c.gnss_absent_s:
            # GNSS present: the GPS/IMU attitude is final; restart the cascade state from it
            active = False
            continue
        if not active:
            x = np.zeros(9)
            p = np.zeros((9, 9))
            p[:3, :3] = p_att_gi[k]
            p[3:6, 3:6] = np.eye(3) * (0.5e-3 * 9.80665) ** 2
            p[6:, 6:] = np.eye(3) * sd_gyro_bias_radps**2
            active = True
        else:
            dt = float(t[k] - t[k - 1])
            f_mat = np.zeros((9, 9))
            f_mat[:3, :3] = -frames.skew(w_ie)
            f_mat[:3, 6:] = r_b_n_gi[k]
            f_mat[3:6, 3:6] = -np.eye(3) / accel_bias_tau_s
            f_mat[6:, 6:] = -np.eye(3) / gyro_bias_tau_s
            phi = np.eye(9) + f_mat * dt
            q = np.zeros((9, 9))
            q[:3, :3] = np.diag(np.diag(p_att_gi[k])) * dt  # thesis: Q = diag(P_att of GPS/IMU)
            q[6:, 6:] = np.eye(3) * 2.0 * sd_gyro_bias_radps**2 / gyro_bias_tau_s * dt
            x = phi @ x
            p = phi @ p @ phi.T + q
        if cond.ok and t[k] - last_t >= c.interval_s - 1e-9:
            j = _psi2rpy(rpy_gi[k])
            h = np.zeros((3, 9))
            h[:, :3] = -j
            dz = rpy_meas[k] - rpy_gi[k]
            dz[2] = frames.wrap_angle(dz[2])
            y = dz - h @ x
            s = h @ p @ h.T + r_meas[k]
            s_inv = np.linalg.inv(s)
            if float(y @ s_inv @ y) <= c.gate_chi2:
                gain = p @ h.T @ s_inv
                x = x + gain @ y
                ikh = np.eye(9) - gain @ h
                p = ikh @ p @ ikh.T + gain @ r_meas[k] @ gain.T
                applied[k] = True
                last_t = float(t[k])
        out_eps[k] = x[:3]
        out_r[k] = exp_so3(-x[:3]) @ r_b_n_gi[k]
        out_p[k] = p[:3, :3]
    return CascadeResult(
        r_b_n=out_r,
        rpy_rad=frames.dcm2rpy(out_r),
        eps_rad=out_eps,
        p_att=out_p,
        applied=applied,
        reasons=tuple(reasons),
    )
