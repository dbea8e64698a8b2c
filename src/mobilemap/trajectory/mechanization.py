"""Strapdown inertial mechanization in the local navigation frame (NED), thesis 5.2-5.4.

The navigation state is geodetic position, NED velocity and the attitude matrix ``R_b^n``. One
step integrates the gyro and accelerometer outputs over ``dt``:

- attitude: ``R_b^n <- exp(-[omega_in^n x] dt) R_b^n exp([omega_ib^b x] dt)`` (body rotation
  measured by the gyros, minus the rotation of the NED frame, Earth rate plus transport rate);
- velocity: ``v' = R_b^n f^b - (2 omega_ie^n + omega_en^n) x v + g^n``, ``g^n = (0, 0, g)``;
- position: ``lat' = v_n / (M + h)``, ``lon' = v_e / ((N + h) cos lat)``, ``h' = -v_d``.

:func:`error_dynamics` gives the matrix of the linearised error model (the local-level form of
eq. 9.3 / annex E) for the error-state filter of :mod:`mobilemap.trajectory.ekf`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames

__all__ = [
    "EarthTerms",
    "NavState",
    "earth_terms",
    "error_dynamics",
    "exp_so3",
    "mechanize_step",
    "orthonormalise",
]

#: Indices of the error-state blocks: position (NED, m), velocity, attitude error (in n, rad),
#: accelerometer bias, gyro bias.
POS, VEL, ATT, BA, BG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
N_INS = 15


@dataclass
class NavState:
    """Navigation state of the strapdown solution.

    Attributes
    ----------
    lat_rad, lon_rad, h_m : float
        Geodetic WGS84 position of the navigation centre.
    vel_ned_mps : ndarray of shape (3,), m/s
    r_b_n : ndarray of shape (3, 3)
        Attitude ``R_b^n``.
    """

    lat_rad: float
    lon_rad: float
    h_m: float
    vel_ned_mps: np.ndarray
    r_b_n: np.ndarray

    def copy(self) -> NavState:
        return NavState(
            self.lat_rad, self.lon_rad, self.h_m, self.vel_ned_mps.copy(), self.r_b_n.copy()
        )


def exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (3,) rad (Rodrigues)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    a2 = x * x + y * y + z * z
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    if a2 < 1e-18:
        s, c = 1.0, 0.5
    else:
        a = np.sqrt(a2)
        s, c = np.sin(a) / a, (1.0 - np.cos(a)) / a2
    out: np.ndarray = np.eye(3) + s * k + c * (k @ k)
    return out


def orthonormalise(r: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), to remove the numerical drift of repeated products."""
    u, _, vt = np.linalg.svd(r)
    out: np.ndarray = u @ vt
    return out


@dataclass(frozen=True)
class EarthTerms:
    """Slowly varying Earth terms at a state: rates (rad/s), gravity (m/s^2), radii (m)."""

    w_ie: np.ndarray
    w_en: np.ndarray
    g_mps2: float
    m_m: float
    n_m: float


def earth_terms(state: NavState) -> EarthTerms:
    """Earth rate, transport rate, normal gravity and radii of curvature at ``state``.

    They change by parts per million over a second at road speeds, so the filter evaluates
    them once per filter epoch (every 0.05-0.1 s) rather than at every inertial sample.
    """
    m, n = frames.radii_of_curvature(state.lat_rad)
    return EarthTerms(
        w_ie=np.asarray(frames.earth_rate_ned(state.lat_rad), dtype=float),
        w_en=np.asarray(
            frames.transport_rate_ned(state.lat_rad, state.h_m, state.vel_ned_mps), dtype=float
        ),
        g_mps2=float(frames.gravity_ned(state.lat_rad, state.h_m)),
        m_m=float(m),
        n_m=float(n),
    )


def mechanize_step(
    state: NavState,
    gyro_radps: np.ndarray,
    accel_mps2: np.ndarray,
    dt_s: float,
    terms: EarthTerms | None = None,
) -> NavState:
    """Advance the navigation state by one step of the strapdown equations.

    Parameters
    ----------
    state : NavState
        State at the start of the step (not modified).
    gyro_radps : ndarray of shape (3,), rad/s
        Bias-corrected angular rate ``omega_ib^b`` averaged over the step.
    accel_mps2 : ndarray of shape (3,), m/s^2
        Bias-corrected specific force ``f^b`` averaged over the step.
    dt_s : float
        Step, s.
    terms : EarthTerms, optional
        Earth terms to use (computed at ``state`` when omitted).

    Returns
    -------
    NavState
    """
    if terms is None:
        terms = earth_terms(state)
    h, v = state.h_m, state.vel_ned_mps
    w_ie, w_en = terms.w_ie, terms.w_en
    # attitude: body rotation (gyros), then the rotation of the navigation frame
    r = exp_so3(-(w_ie + w_en) * dt_s) @ state.r_b_n @ exp_so3(gyro_radps * dt_s)
    # velocity: specific force in n at mid-step, Coriolis and transport terms, normal gravity
    half = 0.5 * gyro_radps * dt_s
    f_b_mid = accel_mps2 + np.cross(half, accel_mps2)  # rotate f to the mid-step attitude
    f_n = state.r_b_n @ f_b_mid
    acc = f_n - np.cross(2.0 * w_ie + w_en, v)
    acc[2] += terms.g_mps2
    v_new = v + acc * dt_s
    # position: trapezoidal velocity over the step
    vm = 0.5 * (v + v_new)
    lat_new = state.lat_rad + vm[0] / (terms.m_m + h) * dt_s
    lon_new = state.lon_rad + vm[1] / ((terms.n_m + h) * np.cos(state.lat_rad)) * dt_s
    h_new = h - vm[2] * dt_s
    return NavState(float(lat_new), float(lon_new), float(h_new), v_new, r)


def error_dynamics(
    state: NavState,
    f_b_mps2: np.ndarray,
    *,
    tau_accel_s: float,
    tau_gyro_s: float,
    terms: EarthTerms | None = None,
) -> np.ndarray:
    """Continuous-time error dynamics matrix ``F`` (15 x 15) in the local NED frame.

    Errors are estimate minus truth (Groves' convention): position error in NED metres, velocity
    error, attitude error ``psi`` with ``R_hat = (I + [psi x]) R``, and the errors of the
    accelerometer and gyro bias estimates, ``delta b = b_hat - b`` (so the corrected sensor
    error is ``-delta b``). The biases are first-order Gauss-Markov processes (eq. 9.2).

    Terms kept: ``dr' = dv``; ``dv' = -[f^n x] psi - (2 omega_ie + omega_en) x dv
    - R delta b_a`` plus the vertical gravity gradient ``2 g / R dr_d``; ``psi' = -[omega_in x] psi
    - R delta b_g``; ``delta b' = -delta b / tau``. The position-dependent terms of the Earth and
    transport rates are below the noise of a consumer MEMS unit over the outages considered.
    """
    if terms is None:
        terms = earth_terms(state)
    r = state.r_b_n
    w_ie, w_en, g = terms.w_ie, terms.w_en, terms.g_mps2
    f_n = r @ f_b_mps2
    big_f = np.zeros((N_INS, N_INS))
    big_f[POS, VEL] = np.eye(3)
    big_f[VEL, VEL] = -frames.skew(2.0 * w_ie + w_en)
    big_f[VEL, ATT] = -frames.skew(f_n)
    big_f[VEL, BA] = -r
    big_f[5, 2] = 2.0 * g / frames.WGS84_A  # a position too low sees a larger gravity
    big_f[ATT, ATT] = -frames.skew(w_ie + w_en)
    big_f[ATT, BG] = -r
    big_f[BA, BA] = -np.eye(3) / tau_accel_s
    big_f[BG, BG] = -np.eye(3) / tau_gyro_s
    return big_f
