"""Raw sensors of the Crossbow AHRS440: gyros, accelerometers, magnetometers and temperature.

The error model follows the thesis (4.7.1, 7.1 and eq. 9.2) with the AHRS440 figures:

- gyro: turn-on bias drawn per run, uniform in +/-0.1 deg/s (7.1); angle random walk
  4.5 deg/sqrt(h) (9.4.1.1); in-run bias drift a first-order Gauss-Markov process (eq. 9.2)
  driven by 0.0055 deg/s per sqrt(s) (the thesis' "0.0055 deg/s^2");
  scale factor error up to 1 % (7.1); small cross-axis coupling;
- accelerometer: turn-on bias of a few mg, velocity random walk 1 m/s/sqrt(h), in-run drift a
  Gauss-Markov process driven by 0.015 mg per sqrt(s) (eq. 9.2), scale factor error;
- magnetometer (4.3.1, 4.7.1.2): the Earth field of the site (a constant NED vector from
  declination, inclination and intensity; Strasbourg by default), hard-iron offset and
  soft-iron matrix of the platform (4.7.1.2.1), a time-correlated platform disturbance (the
  scanner's field, which the thesis found made the magnetic heading "very noisy", 10.1.2) and
  white noise;
- temperature: a warm-up curve; a small residual temperature sensitivity of the biases (the
  factory compensation is not perfect, 4.7.2).

Eq. 9.2 calls alpha and beta the white noises, but they multiply the biases in the dynamics
matrix of eq. 9.3 (``-diag(alpha)``): they are the inverse correlation times of the
Gauss-Markov drifts. The thesis does not print their values; the defaults here (100 s for the
gyros, 300 s for the accelerometers) are the author's choice, documented in :class:`ImuConfig`.
Every error term is drawn from the generator passed in, so that one seed gives one set-up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mobilemap.errors import ConfigError, ValidationError
from mobilemap.frames import rpy2dcm, slerp_rpy
from mobilemap.records import ImuSamples, Motion

__all__ = [
    "ImuConfig",
    "ImuSim",
    "ImuTruth",
    "earth_field_ned",
    "epoch_grid",
    "gauss_markov",
    "simulate_imu",
]

_DEG = np.pi / 180.0
_MG = 9.80665e-3  # one milli-g, m/s^2


@dataclass(frozen=True, kw_only=True)
class ImuConfig:
    """Error model of the AHRS440's raw sensors (user-facing units, named so).

    Attributes
    ----------
    gyro_bias_turn_on_dps : half-range of the uniform turn-on gyro bias, deg/s (7.1: +/-0.1).
    gyro_arw_dpsh : angle random walk, deg/sqrt(h) (9.4.1.1: 4.5).
    gyro_bias_drift_dpssqrt : driving noise of the in-run gyro bias drift, deg/s per sqrt(s)
        (eq. 9.2: 0.0055).
    gyro_bias_tau_s : correlation time of the gyro bias drift, s (1/beta of eq. 9.3; not given
        in the thesis, chosen here).
    gyro_scale_max : half-range of the uniform gyro scale factor error (7.1: 1 %).
    gyro_cross_axis_sd_rad : sd of the gyro cross-axis (non-orthogonality) terms (4.7.2).
    gyro_temp_coeff_dpspc : residual gyro bias temperature sensitivity, deg/s per degC.
    accel_bias_turn_on_mg : half-range of the uniform turn-on accelerometer bias, mg ("a few
        mg"; the AHRS440 data sheet bound of +/-8.5 mg is assumed).
    accel_vrw_mpssqrth : velocity random walk, m/s/sqrt(h) (9.4.1.1: 1).
    accel_bias_drift_mgsqrt : driving noise of the accelerometer bias drift, mg per sqrt(s)
        (eq. 9.2: 0.015).
    accel_bias_tau_s : correlation time of the accelerometer bias drift, s (1/alpha, chosen).
    accel_scale_max : half-range of the uniform accelerometer scale factor error.
    accel_cross_axis_sd_rad : sd of the accelerometer cross-axis terms.
    accel_temp_coeff_mgpc : residual accelerometer bias temperature sensitivity, mg per degC.
    mag_declination_deg, mag_inclination_deg, mag_total_gauss : the site's Earth field
        (Strasbourg, 2010s: D ~ +2 deg east, I ~ 64 deg down, F ~ 0.47 gauss).
    mag_hard_iron_sd_gauss : sd of each hard-iron offset component drawn per run.
    mag_soft_iron_sd : sd of the symmetric soft-iron perturbation of the identity.
    mag_noise_gauss : white noise sd of one magnetometer sample.
    mag_disturbance_gauss, mag_disturbance_tau_s : body-fixed Gauss-Markov disturbance (the
        scanner's varying field), sd and correlation time.
    temp_start_c, temp_rise_c, temp_tau_s, temp_noise_c : warm-up curve
        ``T = start + rise (1 - exp(-t / tau))`` and the sensor's read noise.
    """

    gyro_bias_turn_on_dps: float = 0.1
    gyro_arw_dpsh: float = 4.5
    gyro_bias_drift_dpssqrt: float = 0.0055
    gyro_bias_tau_s: float = 100.0
    gyro_scale_max: float = 0.01
    gyro_cross_axis_sd_rad: float = 1.0e-3
    gyro_temp_coeff_dpspc: float = 0.002
    accel_bias_turn_on_mg: float = 8.5
    accel_vrw_mpssqrth: float = 1.0
    accel_bias_drift_mgsqrt: float = 0.015
    accel_bias_tau_s: float = 300.0
    accel_scale_max: float = 0.003
    accel_cross_axis_sd_rad: float = 1.0e-3
    accel_temp_coeff_mgpc: float = 0.05
    mag_declination_deg: float = 2.0
    mag_inclination_deg: float = 64.0
    mag_total_gauss: float = 0.47
    mag_hard_iron_sd_gauss: float = 0.03
    mag_soft_iron_sd: float = 0.03
    mag_noise_gauss: float = 0.002
    mag_disturbance_gauss: float = 0.006
    mag_disturbance_tau_s: float = 1.0
    temp_start_c: float = 18.0
    temp_rise_c: float = 8.0
    temp_tau_s: float = 900.0
    temp_noise_c: float = 0.05

    def __post_init__(self) -> None:
        for name in ("gyro_bias_tau_s", "accel_bias_tau_s", "mag_disturbance_tau_s", "temp_tau_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(
                    f"ImuConfig.{name}: expected a positive time, found {getattr(self, name)!r}"
                )
        for name, val in vars(self).items():
            if not np.isfinite(val):
                raise ConfigError(f"ImuConfig.{name}: non-finite value {val!r}")
            if name.endswith(("_sd_gauss", "_sd", "_sd_rad", "_max", "_noise_gauss")) and val < 0:
                raise ConfigError(f"ImuConfig.{name}: expected a non-negative value, found {val}")

    # --- the same figures in SI units ---
    @property
    def gyro_arw_radpssqrt(self) -> float:
        """Angle random walk, rad/sqrt(s) (white rate noise density, rad/s/sqrt(Hz))."""
        return self.gyro_arw_dpsh * _DEG / 60.0

    @property
    def accel_vrw_mpssqrt(self) -> float:
        """Velocity random walk, m/s/sqrt(s) (white acceleration noise density)."""
        return self.accel_vrw_mpssqrth / 60.0

    @property
    def gyro_bias_drift_radpssqrt(self) -> float:
        return self.gyro_bias_drift_dpssqrt * _DEG

    @property
    def accel_bias_drift_mps2sqrt(self) -> float:
        return self.accel_bias_drift_mgsqrt * _MG


@dataclass(frozen=True, eq=False, kw_only=True)
class ImuTruth:
    """The error terms that produced :attr:`ImuSim.samples` (all SI, body axes).

    Attributes
    ----------
    gyro_bias_radps : (N, 3) rad/s, total gyro bias (turn-on + drift + temperature).
    accel_bias_mps2 : (N, 3) m/s^2, total accelerometer bias.
    gyro_turn_on_bias_radps, accel_turn_on_bias_mps2 : (3,) the turn-on parts.
    gyro_scale, accel_scale : (3,) scale factor errors (fraction).
    gyro_misalignment, accel_misalignment : (3, 3) cross-axis matrices (zero diagonal);
        ``gyro = (I + diag(scale) + misalignment) omega + bias + noise``.
    hard_iron_gauss : (3,) hard-iron offset; soft_iron : (3, 3) soft-iron matrix;
        ``mag = soft_iron R_n^b m^n + hard_iron + disturbance + noise``.
    mag_earth_ned_gauss : (3,) the site's Earth field in NED.
    mag_disturbance_gauss : (N, 3) the body-fixed disturbance.
    declination_rad : the site's declination.
    temp_c : (N,) true temperature.
    """

    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    gyro_turn_on_bias_radps: np.ndarray
    accel_turn_on_bias_mps2: np.ndarray
    gyro_scale: np.ndarray
    accel_scale: np.ndarray
    gyro_misalignment: np.ndarray
    accel_misalignment: np.ndarray
    hard_iron_gauss: np.ndarray
    soft_iron: np.ndarray
    mag_earth_ned_gauss: np.ndarray
    mag_disturbance_gauss: np.ndarray
    declination_rad: float
    temp_c: np.ndarray


@dataclass(frozen=True, eq=False, kw_only=True)
class ImuSim:
    """Simulated raw sensor output and the truth behind it."""

    samples: ImuSamples
    truth: ImuTruth
    config: ImuConfig
    rate_hz: float


def earth_field_ned(declination_rad: float, inclination_rad: float, total: float) -> np.ndarray:
    """Earth magnetic field vector in NED from its declination, inclination and intensity.

    ``m^n = F (cos I cos D, cos I sin D, sin I)``: D east of north, I positive downwards
    (northern hemisphere), thesis figure 4.3.
    """
    ci = np.cos(inclination_rad)
    return total * np.array(
        [ci * np.cos(declination_rad), ci * np.sin(declination_rad), np.sin(inclination_rad)]
    )


def epoch_grid(t_start_s: float, t_end_s: float, rate_hz: float) -> np.ndarray:
    """Epochs at exact multiples of ``1 / rate_hz`` in GPS time within ``[t_start, t_end]``.

    Returns an (M,) float64 array ``k / rate_hz`` for the integers k in range (so 10 Hz epochs
    are the doubles nearest to 0.1 s multiples, never accumulated sums).
    """
    if not rate_hz > 0 or not np.isfinite(rate_hz):
        raise ConfigError(f"rate_hz: expected a positive rate, found {rate_hz!r}")
    k0 = int(np.ceil(t_start_s * rate_hz - 1e-6))
    k1 = int(np.floor(t_end_s * rate_hz + 1e-6))
    k = np.arange(k0, k1 + 1, dtype=np.float64)
    return k / rate_hz


def gauss_markov(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    tau_s: float,
    sigma: float | np.ndarray,
    *,
    dims: int = 3,
    start: str = "stationary",
) -> np.ndarray:
    """First-order Gauss-Markov process sampled every ``dt_s``, shape (n, dims).

    ``x_k = phi x_{k-1} + sqrt(1 - phi^2) sigma w_k`` with ``phi = exp(-dt / tau)``: the exact
    discretisation of ``dx/dt = -x / tau + w``, whose steady-state sd is ``sigma``.

    Parameters
    ----------
    sigma : float or (dims,) array
        Steady-state standard deviation per component.
    start : "stationary" (x_0 drawn with sd sigma) or "zero" (x_0 = 0, as for an in-run drift
        starting from the turn-on value).
    """
    sig = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (dims,))
    if n == 0:
        return np.zeros((0, dims))
    phi = float(np.exp(-dt_s / tau_s))
    w = rng.standard_normal((n, dims))
    drive = np.sqrt(1.0 - phi * phi) * w
    if start == "stationary":
        drive[0] = w[0]
    elif start == "zero":
        drive[0] = 0.0
    else:
        raise ValueError(f"start: expected 'stationary' or 'zero', found {start!r}")
    x = _ar1(np.ascontiguousarray(drive), phi)
    return np.asarray(x * sig, dtype=np.float64)


@numba.njit(cache=True)
def _ar1(drive: np.ndarray, phi: float) -> np.ndarray:  # pragma: no cover - compiled
    """``x_k = phi x_{k-1} + drive_k`` down the rows of ``drive`` (n, dims), ``x_0 = drive_0``.

    The recursion ``scipy.signal.lfilter([1], [1, -phi], drive, axis=0)`` computes, with its
    operations in the same order (``phi * x_{k-1}`` then plus ``drive_k``: the same bits), without
    importing scipy.signal (seconds of a simulation's start-up).
    """
    x = np.empty_like(drive)
    n, m = drive.shape
    for j in range(m):
        acc = 0.0
        for k in range(n):
            acc = acc * phi + drive[k, j]
            x[k, j] = acc
    return x


def _interp_rows(tq: np.ndarray, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``a`` (N, k) at ``tq``."""
    return np.stack([np.interp(tq, t, a[:, i]) for i in range(a.shape[1])], axis=1)


def _check_motion(motion: Motion) -> None:
    if len(motion) < 2:
        raise ValidationError(f"motion: expected at least 2 samples, found {len(motion)}")


def simulate_imu(
    motion: Motion,
    rng: np.random.Generator,
    *,
    rate_hz: float = 100.0,
    config: ImuConfig | None = None,
) -> ImuSim:
    """Simulate the AHRS440's raw gyros, accelerometers, magnetometers and thermometer.

    Parameters
    ----------
    motion : Motion
        True kinematics of the navigation centre (the AHRS is the navigation centre).
    rng : numpy.random.Generator
        Source of every random term (turn-on biases, drifts, noises, iron).
    rate_hz : float
        Sampling rate; samples are at exact multiples of ``1 / rate_hz`` inside the motion span,
        the motion being interpolated linearly to them.
    config : ImuConfig

    Returns
    -------
    ImuSim
        ``samples`` (rad/s, m/s^2 specific force, gauss, degC; body x fwd y right z down: at
        rest and level the accelerometers read (0, 0, -g)) and ``truth``.
    """
    cfg = config if config is not None else ImuConfig()
    _check_motion(motion)
    # one child generator per error family, so that a new term never shifts the others
    g_gyro, g_acc, g_mag, g_temp = rng.spawn(4)
    t = epoch_grid(float(motion.t_gps_s[0]), float(motion.t_gps_s[-1]), rate_hz)
    n = t.size
    dt = 1.0 / rate_hz
    omega = _interp_rows(t, motion.t_gps_s, motion.omega_ib_b_radps)
    f_b = _interp_rows(t, motion.t_gps_s, motion.f_b_mps2)
    r_bn = rpy2dcm(slerp_rpy(t, motion.t_gps_s, motion.rpy_rad))  # (n, 3, 3) R_b^n

    # temperature: warm-up from power-on at the first sample
    since = t - t[0]
    temp_true = cfg.temp_start_c + cfg.temp_rise_c * (1.0 - np.exp(-since / cfg.temp_tau_s))
    temp_read = temp_true + cfg.temp_noise_c * g_temp.standard_normal(n)
    d_temp = (temp_true - cfg.temp_start_c)[:, None]

    # gyros (eq. 4.14 with eq. 9.2 for the drift)
    b_g0 = g_gyro.uniform(-1.0, 1.0, 3) * cfg.gyro_bias_turn_on_dps * _DEG
    s_g = g_gyro.uniform(-1.0, 1.0, 3) * cfg.gyro_scale_max
    m_g = g_gyro.standard_normal((3, 3)) * cfg.gyro_cross_axis_sd_rad
    np.fill_diagonal(m_g, 0.0)
    sig_gm = cfg.gyro_bias_drift_radpssqrt * np.sqrt(cfg.gyro_bias_tau_s / 2.0)
    drift_g = gauss_markov(g_gyro, n, dt, cfg.gyro_bias_tau_s, sig_gm, start="zero")
    b_g = b_g0 + drift_g + cfg.gyro_temp_coeff_dpspc * _DEG * d_temp
    noise_g = g_gyro.standard_normal((n, 3)) * (cfg.gyro_arw_radpssqrt / np.sqrt(dt))
    k_g = np.eye(3) + np.diag(s_g) + m_g
    gyro = omega @ k_g.T + b_g + noise_g

    # accelerometers
    b_a0 = g_acc.uniform(-1.0, 1.0, 3) * cfg.accel_bias_turn_on_mg * _MG
    s_a = g_acc.uniform(-1.0, 1.0, 3) * cfg.accel_scale_max
    m_a = g_acc.standard_normal((3, 3)) * cfg.accel_cross_axis_sd_rad
    np.fill_diagonal(m_a, 0.0)
    sig_am = cfg.accel_bias_drift_mps2sqrt * np.sqrt(cfg.accel_bias_tau_s / 2.0)
    drift_a = gauss_markov(g_acc, n, dt, cfg.accel_bias_tau_s, sig_am, start="zero")
    b_a = b_a0 + drift_a + cfg.accel_temp_coeff_mgpc * _MG * d_temp
    noise_a = g_acc.standard_normal((n, 3)) * (cfg.accel_vrw_mpssqrt / np.sqrt(dt))
    k_a = np.eye(3) + np.diag(s_a) + m_a
    accel = f_b @ k_a.T + b_a + noise_a

    # magnetometers (4.7.1.2.1): soft iron acts on the Earth field, hard iron adds to it
    decl = cfg.mag_declination_deg * _DEG
    m_n = earth_field_ned(decl, cfg.mag_inclination_deg * _DEG, cfg.mag_total_gauss)
    hard = g_mag.standard_normal(3) * cfg.mag_hard_iron_sd_gauss
    e = g_mag.standard_normal((3, 3)) * cfg.mag_soft_iron_sd
    soft = np.eye(3) + 0.5 * (e + e.T)
    disturb = gauss_markov(g_mag, n, dt, cfg.mag_disturbance_tau_s, cfg.mag_disturbance_gauss)
    m_b = np.einsum("nji,j->ni", r_bn, m_n)  # R_n^b m^n
    mag = m_b @ soft.T + hard + disturb + g_mag.standard_normal((n, 3)) * cfg.mag_noise_gauss

    samples = ImuSamples(
        t_gps_s=t,
        gyro_radps=gyro,
        accel_mps2=accel,
        mag_gauss=mag,
        temp_c=temp_read,
        source="sim:AHRS440",
    )
    truth = ImuTruth(
        gyro_bias_radps=b_g,
        accel_bias_mps2=b_a,
        gyro_turn_on_bias_radps=b_g0,
        accel_turn_on_bias_mps2=b_a0,
        gyro_scale=s_g,
        accel_scale=s_a,
        gyro_misalignment=m_g,
        accel_misalignment=m_a,
        hard_iron_gauss=hard,
        soft_iron=soft,
        mag_earth_ned_gauss=m_n,
        mag_disturbance_gauss=disturb,
        declination_rad=decl,
        temp_c=temp_true,
    )
    return ImuSim(samples=samples, truth=truth, config=cfg, rate_hz=float(rate_hz))
