"""Error-state layout and running state of the GNSS/INS filter of :mod:`mobilemap.trajectory.ekf`.

States 0-14 are those of :mod:`mobilemap.trajectory.mechanization` (position, velocity,
attitude error ``psi``, accelerometer and gyro biases); 15-17 (:data:`GE`) the time-correlated
GNSS position error, 18 (:data:`MB`) the magnetic heading bias. :class:`_Filter` carries the
nominal state, the covariance and the bias estimates, and does the prediction (process noise,
transition matrix), the gated Kalman update (Joseph form), the GNSS antenna velocity update and
the closed-loop feedback of the estimated errors.
"""

from __future__ import annotations

import numpy as np

from mobilemap import frames
from mobilemap.trajectory.ekf_config import EkfConfig
from mobilemap.trajectory.mechanization import (
    ATT,
    BA,
    BG,
    VEL,
    EarthTerms,
    NavState,
    earth_terms,
    error_dynamics,
    exp_so3,
)

__all__ = ["GE", "MB", "N_STATES"]

GE = slice(15, 18)  # correlated GNSS position error states
MB = 18  # heading bias of the magnetometer (hard/soft iron, declination, tilt errors)
N_STATES = 19

_DEG = np.pi / 180.0
_MG = 9.80665e-3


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
        # AHRS output (A1): horizontal bias noise of the AHRS's re-aiding after a gap of its
        # GNSS, (m/s^2)^2 / s (set per epoch)
        self.ba_reaid_h = 0.0
        self.t_now = 0.0
        self.log: list | None = None  # (t, kind, normalised innovation squared, dof) per update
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
        q[BA.start : BA.start + 2] += self.ba_reaid_h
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
        nis = float(y @ s_inv @ y)
        if self.log is not None:
            self.log.append((self.t_now, kind, nis, len(y)))
        if gate and nis > self.cfg.gate_chi2 * max(len(y) / 3.0, 1.0):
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
