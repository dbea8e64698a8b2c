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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError, ValidationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples, Trajectory
from mobilemap.trajectory.magimu import (
    MagImuConfig,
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
    EarthTerms,
    NavState,
    earth_terms,
    error_dynamics,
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

GE = slice(15, 18)  # correlated GNSS position error states
MB = 18  # heading bias of the magnetometer (hard/soft iron, declination, tilt errors)
N_STATES = 19

_DEG = np.pi / 180.0
_MG = 9.80665e-3


@dataclass(frozen=True, kw_only=True)
class EkfConfig:
    """Settings of the GNSS/INS filter (defaults: Crossbow AHRS440 specifications, thesis 9.4.1.1).

    The defaults are the "data sheet" of the sensors, the same figures as the simulator's
    models (:class:`mobilemap.sim.imu.ImuConfig`, :class:`mobilemap.sim.gnss.RtkConfig`): gyro
    in-run drift driven by 0.0055 deg/s/sqrt(s) with 100 s correlation, i.e. a steady-state sd of
    0.0055 sqrt(100 / 2) = 0.039 deg/s (0.04 with the temperature term); accelerometer drift
    0.015 mg/sqrt(s) over 300 s, 0.18 mg steady state, 0.5 mg with the warm-up term; turn-on
    accelerometer bias uniform in +/-8.5 mg, sd 8.5 / sqrt(3) = 4.9 mg; gyro scale factor
    uniform in +/-1 %, sd 0.6 %; RTK sigmas per quality (fixed 1.5/2.5 cm, float 20/30 cm,
    single 1.8/3 m), 70 % of the variance Gauss-Markov with 2/10/30 s correlation times. With
    another unit, set these from its data sheet.

    Attributes
    ----------
    gyro_arw_dpsh, accel_vrw_mpssqrth : angle / velocity random walk (4.5 deg/sqrt(h), 1 m/s/
        sqrt(h)).
    gyro_bias_sd_dps, gyro_bias_tau_s : steady-state sd and correlation time of the in-run gyro
        bias (eq. 9.2). The sd also absorbs the unmodelled scale-factor and temperature terms.
    accel_bias_sd_mg, accel_bias_tau_s : the same for the accelerometers.
    init_accel_bias_sd_mg : a priori sd of the accelerometer turn-on bias.
    accel_bias_constant : the accelerometer bias state is a random constant (the turn-on bias)
        plus a random walk with the in-run drift's driving noise ``2 sd^2 / tau``, instead of a
        Gauss-Markov process: the prior of a turn-on bias must not decay. On a straight survey
        the roll/pitch - bias pairs are unobservable, and a decaying prior would make the
        filter claim a tilt accuracy it does not have.
    init_gyro_bias_sd_dps : a priori sd of the gyro bias after the static estimate (or of the
        turn-on bias when there is no static period).
    gyro_scale_sd, gyro_scale_corr_s : gyro scale factor error (not a state): the attitude
        noise gains ``(sd |omega|)^2 corr_s`` per second, a random walk that grows like the
        constant-scale error over a turn lasting ``corr_s``.
    antenna_lever_arm_b_m : GNSS antenna phase centre in the body frame, m.
    gnss_sd_scale : factor applied to the receiver's sigmas (receivers' GST are optimistic by
        some 20 %: 1.25 = 1 / 0.8, the simulator's ``RtkConfig.gst_factor``).
    gnss_correlated_fraction : share of the GNSS position error variance that is time-correlated.
    gnss_tau_s : correlation time per fix quality, s.
    default_sd_m : (horizontal, vertical) sigma per quality when a fix carries none.
    use_gnss_velocity, vel_sd_default_mps, vel_sd_vertical_factor : GNSS velocity updates.
    nhc, nhc_sd_mps, nhc_min_speed_mps, nhc_interval_s : non-holonomic constraint of a wheeled
        platform while moving: the body-frame lateral and vertical velocities are zero up to
        ``nhc_sd_mps`` (vibration, crab); makes the heading observable on straight lines.
    zupt, zupt_window_s, zupt_sd_mps, zupt_gyro_factor, zupt_accel_factor : zero-velocity
        updates; a window is stationary when its rate and acceleration sds are below these
        factors times the noise floor measured on the data (the quietest windows).
    static_max_s : longest initial static period used for alignment, s.
    heading_source : "auto" (magnetometer, then GNSS course at the first motion), "mag", "gnss".
    mag_declination_rad : magnetic declination added to magnetic headings.
    init_heading_rad : heading to start from when neither source is available.
    course_min_speed_mps : speed above which the GNSS course gives the heading.
    mag_aid, mag_aid_after_s, mag_heading_sd_deg, mag_norm_gate, mag_dip_gate_deg : Mag/IMU
        heading aid of 9.4.1.2: after ``mag_aid_after_s`` without GNSS (the thesis uses 5 s;
        0 = always, which with the bias state below is consistent), white sd of one smoothed
        heading, field gates.
    mag_interval_s : time between two magnetic heading updates (the smoothed headings of
        neighbouring epochs share their errors).
    mag_bias_sd_deg, mag_bias_per_turn_deg, mag_bias_rw_dpsqrts : the magnetic heading bias
        state (uncalibrated hard/soft iron: 5-10 deg, declination, tilt): a priori sd, sd of its
        change per radian turned (the hard-iron error depends on the heading), random walk.
    mag_smooth_s : moving-average window of the magnetic heading (10.1.2: 5 x the AHRS rate).
    hs_vel, hs_vel_interval_s, hs_vel_sd_scale, hs_after_s : velocity of the high-sensitivity
        receiver (thesis 8.1.2) as a measurement whenever the RTK position is older than
        ``hs_after_s``: one fix every ``hs_vel_interval_s`` (its error is correlated over some
        seconds, so denser fixes would be averaged as if independent), weighted by its sAcc times
        ``hs_vel_sd_scale``. It bounds the velocity error, hence the free-inertial drift, in
        RTK outages; the position of that receiver (metre-level bias) is not used.
    use_ahrs_attitude, ahrs_sd_rpy_deg : AHRS solution as attitude observation and its sigma.
    ahrs_imu, ahrs_imu_accel_bias_rw_mgsqrts : whether the inertial data are the AHRS's own
        output (A1 packets: rates and accelerations averaged over each output interval and
        corrected by the AHRS filter's running estimates); ``None`` = when their epochs are those
        of the AHRS solution. Such samples are integrated as interval means (not point samples:
        a half-interval lag, 25 ms at 20 Hz, turns a 2-8 Hz vibration of tenths of a degree into
        attitude errors of the same order), and the accelerometer bias gets an extra random walk
        (mg/sqrt(s)): the AHRS subtracts ``R_n^b b^n``, the nav-frame acceleration bias of its
        velocity filter, which takes up its own tilt error and wanders by 5-10 mg over 60-100 s
        on the simulated A1 streams (hence 0.65). Once the speed makes pitch observable
        (non-holonomic constraint), a constant-bias model turns that wander into optimistic tilts.
    gate_chi2 : innovation gate (chi-square of the 3-dof innovation).
    restart_after_s : outage length after which a fix failing the gate inflates the position and
        velocity covariances (process noise sized on the innovation) and is taken.
    output_rate_hz : output epochs when no AHRS epochs are given.
    magimu : Mag/IMU filter of 9.4.1.2 (:mod:`mobilemap.trajectory.magimu`), default None (off).
        When set, the roll, pitch and iron-corrected magnetic heading of eq. 9.5-9.6, with the
        annex F covariance, correct the filter's attitude at the epochs where the thesis' three
        conditions hold (GNSS absent > 5 s, vertical gyro bias > 1 deg/s, undisturbed field),
        every ``magimu.interval_s``; the heading aid ``mag_aid`` is then not used (the same
        magnetometer data must not be counted twice).
    """

    gyro_arw_dpsh: float = 4.5
    accel_vrw_mpssqrth: float = 1.0
    gyro_bias_sd_dps: float = 0.04
    gyro_bias_tau_s: float = 100.0
    accel_bias_sd_mg: float = 0.5
    accel_bias_tau_s: float = 300.0
    init_accel_bias_sd_mg: float = 4.9
    accel_bias_constant: bool = True
    init_gyro_bias_sd_dps: float = 0.02
    gyro_scale_sd: float = 0.006
    gyro_scale_corr_s: float = 10.0
    antenna_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gnss_sd_scale: float = 1.25
    gnss_correlated_fraction: float = 0.7
    gnss_tau_s: dict[int, float] = field(
        default_factory=lambda: {
            int(FixQuality.RTK_FIXED): 2.0,
            int(FixQuality.RTK_FLOAT): 10.0,
            int(FixQuality.DGPS): 30.0,
            int(FixQuality.SINGLE): 30.0,
        }
    )
    default_sd_m: dict[int, tuple[float, float]] = field(
        default_factory=lambda: {
            int(FixQuality.RTK_FIXED): (0.015, 0.025),
            int(FixQuality.RTK_FLOAT): (0.2, 0.3),
            int(FixQuality.DGPS): (1.0, 2.0),
            int(FixQuality.SINGLE): (1.8, 3.0),
        }
    )
    use_gnss_velocity: bool = True
    vel_sd_default_mps: float = 0.03
    vel_sd_vertical_factor: float = 1.7
    nhc: bool = True
    nhc_sd_mps: float = 0.02
    nhc_min_speed_mps: float = 0.2
    nhc_interval_s: float = 0.1
    zupt: bool = True
    zupt_window_s: float = 1.0
    zupt_sd_mps: float = 0.01
    zupt_gyro_factor: float = 1.6
    zupt_accel_factor: float = 1.6
    static_max_s: float = 120.0
    heading_source: str = "auto"
    mag_declination_rad: float = 0.0
    init_heading_rad: float = 0.0
    course_min_speed_mps: float = 0.3
    mag_aid: bool = True
    mag_aid_after_s: float = 0.0
    mag_heading_sd_deg: float = 1.5
    mag_interval_s: float = 2.0
    mag_bias_sd_deg: float = 8.5
    mag_bias_per_turn_deg: float = 8.5
    mag_bias_rw_dpsqrts: float = 0.02
    mag_norm_gate: float = 0.05
    mag_dip_gate_deg: float = 3.0
    mag_smooth_s: float = 5.0
    hs_vel: bool = True
    hs_vel_interval_s: float = 1.0
    hs_vel_sd_scale: float = 1.0
    hs_after_s: float = 0.5
    use_ahrs_attitude: bool = False
    ahrs_sd_rpy_deg: tuple[float, float, float] = (0.5, 0.5, 1.0)
    ahrs_imu: bool | None = None
    ahrs_imu_accel_bias_rw_mgsqrts: float = 0.65
    gate_chi2: float = 30.0
    restart_after_s: float = 30.0
    output_rate_hz: float = 20.0
    magimu: MagImuConfig | None = None

    def __post_init__(self) -> None:
        if self.heading_source not in ("auto", "mag", "gnss"):
            raise ValidationError(
                f"heading_source: found {self.heading_source!r}, expected 'auto', 'mag' or 'gnss'"
            )
        for name in (
            "gyro_arw_dpsh",
            "accel_vrw_mpssqrth",
            "gyro_bias_tau_s",
            "accel_bias_tau_s",
            "gnss_sd_scale",
            "zupt_window_s",
            "output_rate_hz",
        ):
            if not getattr(self, name) > 0:
                raise ValidationError(f"{name}: found {getattr(self, name)!r}, expected > 0")
        if not self.ahrs_imu_accel_bias_rw_mgsqrts >= 0:
            raise ValidationError(
                "ahrs_imu_accel_bias_rw_mgsqrts: found"
                f" {self.ahrs_imu_accel_bias_rw_mgsqrts!r}, expected >= 0"
            )


@dataclass(frozen=True, eq=False)
class ForwardPass:
    """Everything the forward filter kept at its epochs (K of them).

    Attributes
    ----------
    t_gps_s : (K,) s
    lat_rad, lon_rad, h_m : (K,) corrected (a posteriori) nominal position
    vel_ned_mps : (K, 3)
    r_b_n : (K, 3, 3) attitude
    dx : (K, 18) correction applied at the epoch (zero without measurement)
    p_prior, p_post : (K, 18, 18) covariances before and after the update
    phi : (K, 18, 18) transition matrix from the previous epoch (identity at the first)
    reset : (K,) bool, the filter was re-initialised at this epoch (no smoothing across it)
    is_output : (K,) bool, epoch requested as output
    n_updates : dict, number of updates of each kind and rejected fixes
    bias_est : (K, 7) nominal accelerometer bias (m/s^2), gyro bias (rad/s) and magnetic
        heading bias (rad) after the epoch's updates
    """

    t_gps_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    vel_ned_mps: np.ndarray
    r_b_n: np.ndarray
    dx: np.ndarray
    p_prior: np.ndarray
    p_post: np.ndarray
    phi: np.ndarray
    reset: np.ndarray
    is_output: np.ndarray
    n_updates: dict[str, int]
    bias_est: np.ndarray

    def to_trajectory(self, method: str = "ekf") -> Trajectory:
        """The a posteriori solution at the output epochs."""
        sel = self.is_output
        return _make_trajectory(
            self.t_gps_s[sel],
            self.lat_rad[sel],
            self.lon_rad[sel],
            self.h_m[sel],
            self.vel_ned_mps[sel],
            self.r_b_n[sel],
            self.p_post[sel],
            method,
        )


def psi2rpy_jacobian(rpy_rad: np.ndarray) -> np.ndarray:
    """Jacobian ``d(roll, pitch, yaw) / d psi`` of Euler angles w.r.t. the n-frame attitude error.

    With ``R = Rz Ry Rx`` a small rotation ``psi`` of the navigation frame is
    ``psi = Rz Ry x d_roll + Rz y d_pitch + z d_yaw``; the inverse of that (3, 3) map.

    Parameters
    ----------
    rpy_rad : (..., 3) rad

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    rpy = np.asarray(rpy_rad, dtype=float)
    cp, sp = np.cos(rpy[..., 1]), np.sin(rpy[..., 1])
    cy, sy = np.cos(rpy[..., 2]), np.sin(rpy[..., 2])
    m = np.zeros(rpy.shape[:-1] + (3, 3))
    m[..., 0, 0], m[..., 1, 0], m[..., 2, 0] = cp * cy, cp * sy, -sp
    m[..., 0, 1], m[..., 1, 1] = -sy, cy
    m[..., 2, 2] = 1.0
    out: np.ndarray = np.linalg.inv(m)
    return out


def _make_trajectory(
    t: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    vel: np.ndarray,
    r_b_n: np.ndarray,
    p: np.ndarray,
    method: str,
) -> Trajectory:
    rpy = frames.dcm2rpy(r_b_n)
    j = psi2rpy_jacobian(rpy)
    cov_rpy = j @ p[:, ATT, ATT] @ np.transpose(j, (0, 2, 1))
    return Trajectory(
        t_gps_s=t,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        vel_ned_mps=vel,
        rpy_rad=rpy,
        cov_pos_ned_m2=p[:, POS, POS],
        cov_vel_ned_m2ps2=p[:, VEL, VEL],
        cov_rpy_rad2=cov_rpy,
        method=method,
    )


# --- alignment helpers ---------------------------------------------------------------------------


def level_from_accel(f_b_mps2: np.ndarray) -> tuple[float, float]:
    """Roll and pitch from the mean specific force at rest (``f^b = R_n^b (0, 0, -g)``).

    Parameters
    ----------
    f_b_mps2 : (3,) m/s^2, mean accelerometer output over a static period.

    Returns
    -------
    roll_rad, pitch_rad : float
    """
    fx, fy, fz = (float(v) for v in f_b_mps2)
    return float(np.arctan2(-fy, -fz)), float(np.arctan2(fx, np.hypot(fy, fz)))


def _moving_sd(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving standard deviation over ``w`` samples of each column, (N,) summed norm."""
    w = max(int(w), 2)
    c1 = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x * x]), axis=0)
    n = x.shape[0]
    i = np.arange(n)
    lo = np.clip(i - w // 2, 0, n)
    hi = np.clip(lo + w, 0, n)
    lo = np.clip(hi - w, 0, n)
    cnt = (hi - lo)[:, None]
    mean = (c1[hi] - c1[lo]) / cnt
    var = np.maximum((c2[hi] - c2[lo]) / cnt - mean**2, 0.0)
    out: np.ndarray = np.sqrt(var.sum(axis=1))
    return out


def detect_stationary(
    imu: ImuSamples, *, window_s: float = 1.0, gyro_factor: float = 1.6, accel_factor: float = 1.6
) -> np.ndarray:
    """Stationary samples from the IMU alone: low variance of rates and accelerations.

    The noise floor of each sensor is taken as the 5th percentile of its windowed sd (the
    quietest windows of the survey, which is static at least at its start and end, 7.2); a
    sample is stationary when both windowed sds are below ``factor`` times their floor.

    Parameters
    ----------
    imu : ImuSamples
    window_s : float
        Window length, s.

    Returns
    -------
    (N,) bool
    """
    n = len(imu)
    if n < 3:
        return np.zeros(n, dtype=bool)
    dt = float(np.median(np.diff(imu.t_gps_s)))
    w = int(round(window_s / dt))
    sg = _moving_sd(imu.gyro_radps, w)
    sa = _moving_sd(imu.accel_mps2, w)
    fg, fa = np.percentile(sg, 5), np.percentile(sa, 5)
    return np.asarray((sg <= gyro_factor * fg) & (sa <= accel_factor * fa))


# --- the filter ----------------------------------------------------------------------------------


def _fix_sd(fixes: GnssFixes, cfg: EkfConfig) -> np.ndarray:
    """Per-fix (N, 3) position sigma, NED, m: the receiver's own or the quality default."""
    sd = np.stack([fixes.sd_n_m, fixes.sd_e_m, fixes.sd_d_m], axis=-1).astype(float)
    q = fixes.quality.astype(int)
    for qi in np.unique(q):
        h, v = cfg.default_sd_m.get(int(qi), (5.0, 8.0))
        sel = q == qi
        for k, dflt in enumerate((h, h, v)):
            col = sd[sel, k]
            col[~np.isfinite(col) | (col <= 0)] = dflt
            sd[sel, k] = col
    return np.asarray(sd * cfg.gnss_sd_scale)


def _yaw_row(r: np.ndarray) -> np.ndarray:
    """Row of H mapping the attitude error psi to the yaw error (derivative of atan2(R10, R00))."""
    d = r[0, 0] ** 2 + r[1, 0] ** 2
    return np.array([-r[0, 0] * r[2, 0] / d, -r[1, 0] * r[2, 0] / d, 1.0])


def _interp_row(t: np.ndarray, a: np.ndarray, tq: float) -> np.ndarray:
    """Row of ``a`` (N, 3) linearly interpolated at ``tq`` (clamped to the ends)."""
    j = int(np.clip(np.searchsorted(t, tq), 1, t.size - 1))
    w = float(np.clip((tq - t[j - 1]) / (t[j] - t[j - 1]), 0.0, 1.0))
    out: np.ndarray = (1.0 - w) * a[j - 1] + w * a[j]
    return out


def _vee(a: np.ndarray) -> np.ndarray:
    return 0.5 * np.array([a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1]])


class _Filter:
    """State of the running filter (nominal state, covariance, bias estimates)."""

    def __init__(
        self, cfg: EkfConfig, nav: NavState, p: np.ndarray, ba: np.ndarray, bg: np.ndarray
    ) -> None:
        self.cfg = cfg
        self.nav = nav
        self.p = p
        self.ba = ba
        self.bg = bg
        self.dx_epoch = np.zeros(N_STATES)
        self.lever = np.asarray(cfg.antenna_lever_arm_b_m, dtype=float)
        self.tau_ge = 2.0
        self.sd_ge = np.zeros(3)
        self.ge = np.zeros(3)  # estimate of the correlated GNSS error (nominal of states 15-17)
        self.mb = 0.0  # estimate of the magnetic heading bias (nominal of state 18)
        self.omega_b = np.zeros(3)  # body rate low-passed over 1 s
        self.ba_rw_extra = 0.0  # extra accelerometer bias random walk, (m/s^2)^2 / s
        self.counts = {
            "gnss_pos": 0,
            "gnss_vel": 0,
            "zupt": 0,
            "mag": 0,
            "ahrs": 0,
            "rejected": 0,
            "restarts": 0,
            "heading_resets": 0,
            "nhc": 0,
            "hs_vel": 0,
            "magimu": 0,
        }

    # -- prediction
    def q_matrix(self) -> np.ndarray:
        c = self.cfg
        q = np.zeros(N_STATES)
        q[VEL] = (c.accel_vrw_mpssqrth / 60.0) ** 2
        q[ATT] = (c.gyro_arw_dpsh / 60.0 * _DEG) ** 2
        q[BA] = 2.0 * (c.accel_bias_sd_mg * _MG) ** 2 / c.accel_bias_tau_s + self.ba_rw_extra
        q[BG] = 2.0 * (c.gyro_bias_sd_dps * _DEG) ** 2 / c.gyro_bias_tau_s
        q[GE] = 2.0 * self.sd_ge**2 / self.tau_ge
        q[ATT] += (c.gyro_scale_sd * np.abs(self.omega_b)) ** 2 * c.gyro_scale_corr_s
        q[MB] = (c.mag_bias_rw_dpsqrts * _DEG) ** 2 + (c.mag_bias_per_turn_deg * _DEG) ** 2 * abs(
            float(self.omega_b[2])
        )
        return q

    def transition(self, f_b: np.ndarray, dt: float, terms: EarthTerms) -> np.ndarray:
        c = self.cfg
        big_f = np.zeros((N_STATES, N_STATES))
        big_f[:15, :15] = error_dynamics(
            self.nav,
            f_b,
            tau_accel_s=np.inf if c.accel_bias_constant else c.accel_bias_tau_s,
            tau_gyro_s=c.gyro_bias_tau_s,
            terms=terms,
        )
        big_f[GE, GE] = -np.eye(3) / self.tau_ge
        fd = big_f * dt
        phi: np.ndarray = np.eye(N_STATES) + fd + 0.5 * (fd @ fd)
        return phi

    # -- update
    def update(
        self, y: np.ndarray, h: np.ndarray, r: np.ndarray, kind: str, gate: bool = True
    ) -> bool:
        """Kalman update with innovation ``y = predicted - measured``; returns acceptance."""
        s = h @ self.p @ h.T + r
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            return False
        if gate and float(y @ s_inv @ y) > self.cfg.gate_chi2 * max(len(y) / 3.0, 1.0):
            self.counts["rejected"] += 1
            return False
        k = self.p @ h.T @ s_inv
        dx = k @ y
        i_kh = np.eye(N_STATES) - k @ h
        self.p = i_kh @ self.p @ i_kh.T + k @ r @ k.T  # Joseph form
        self.apply(dx)
        self.counts[kind] += 1
        return True

    def vel_update(
        self, vel: np.ndarray, sd_mps: float, gyro_b: np.ndarray, sd_rate: float, kind: str
    ) -> bool:
        """Update with a GNSS antenna velocity ``v_ant = v + R (omega x a)``, NED, m/s.

        ``gyro_b`` is the raw rate at the fix (vibration makes ``omega x a`` reach dm/s); the
        noise of one rate sample, ``sd_rate`` (rad/s), enters R through the lever arm.
        """
        lever = self.lever
        wl = np.cross(gyro_b - self.bg, lever)
        nav = self.nav
        yv = nav.vel_ned_mps + nav.r_b_n @ wl - vel
        hv = np.zeros((3, N_STATES))
        hv[:, VEL] = np.eye(3)
        hv[:, ATT] = -frames.skew(nav.r_b_n @ wl)
        hv[:, BG] = nav.r_b_n @ frames.skew(lever)
        vf = self.cfg.vel_sd_vertical_factor
        rv = np.diag([sd_mps**2, sd_mps**2, (vf * sd_mps) ** 2])
        rv += np.eye(3) * (sd_rate * float(np.linalg.norm(lever))) ** 2
        return self.update(yv, hv, rv, kind)

    def apply(self, dx: np.ndarray) -> None:
        """Feed the estimated errors back into the nominal state (closed loop, fig. 5.2)."""
        nav = self.nav
        terms = earth_terms(nav)
        nav.lat_rad -= dx[0] / (terms.m_m + nav.h_m)
        nav.lon_rad -= dx[1] / ((terms.n_m + nav.h_m) * np.cos(nav.lat_rad))
        nav.h_m += dx[2]
        nav.vel_ned_mps = nav.vel_ned_mps - dx[VEL]
        nav.r_b_n = exp_so3(-dx[ATT]) @ nav.r_b_n
        self.ba = self.ba - dx[BA]
        self.bg = self.bg - dx[BG]
        self.ge = self.ge - dx[GE]
        self.mb = self.mb - float(dx[MB])
        self.dx_epoch = self.dx_epoch + dx


def _offset_ned(nav: NavState, lat: float, lon: float, h: float) -> np.ndarray:
    """NED offset (m) of a geodetic point from the nominal position (first order, < 1 mm/km)."""
    m, n = frames.radii_of_curvature(nav.lat_rad)
    return np.array(
        [
            (lat - nav.lat_rad) * (m + nav.h_m),
            frames.wrap_angle(lon - nav.lon_rad) * (n + nav.h_m) * np.cos(nav.lat_rad),
            -(h - nav.h_m),
        ]
    )


def _rotate_yaw(r_b_n: np.ndarray, dyaw: float) -> np.ndarray:
    out: np.ndarray = exp_so3(np.array([0.0, 0.0, dyaw])) @ r_b_n
    return out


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
    dt_imu = float(np.median(np.diff(t_imu)))

    # --- alignment on the initial static period --------------------------------------------------
    stationary = detect_stationary(
        imu,
        window_s=cfg.zupt_window_s,
        gyro_factor=cfg.zupt_gyro_factor,
        accel_factor=cfg.zupt_accel_factor,
    )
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
    ahrs_imu = cfg.ahrs_imu
    if ahrs_imu is None:
        ahrs_imu = bool(
            ahrs is not None
            and len(ahrs) == len(imu)
            and np.allclose(ahrs.t_gps_s, t_imu, rtol=0.0, atol=1e-6)
        )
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
    ev_t = np.union1d(np.union1d(out_t, fix_t), hs_t)
    ev_t = ev_t[ev_t >= t0]
    is_out = np.isin(ev_t, out_t)
    fix_idx = np.full(ev_t.size, -1)
    pos_in = np.searchsorted(ev_t, fix_t)
    fix_idx[pos_in[pos_in < ev_t.size]] = np.arange(fix_t.size)[pos_in < ev_t.size]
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
                if outage > cfg.restart_after_s or reject_run >= 20:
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
            # velocity
            vel = g.vel_ned_mps[fi]
            if cfg.use_gnss_velocity and np.all(np.isfinite(vel)):
                s_v = (
                    float(g.sd_vel_mps[fi])
                    if np.isfinite(g.sd_vel_mps[fi])
                    else (cfg.vel_sd_default_mps)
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
                    if yaw_from_mag and abs(dyaw) < 4.0 * np.hypot(np.sqrt(flt.p[8, 8]), sd_c):
                        # the compass start agrees: the filter refines it (NHC, GNSS), and the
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
            last_fix_t = float(te)
            last_quality = q_fix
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
        if fi >= 0 and np.all(np.isfinite(g.vel_ned_mps[fi])):
            last_speed = float(np.linalg.norm(g.vel_ned_mps[fi]))
        # the IMU window lags the start of motion: GNSS speed vetoes a stop
        if cfg.zupt and stationary[i_now] and last_speed < 0.1:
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
