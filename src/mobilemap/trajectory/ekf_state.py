"""Error-state layout and running state of the GNSS/INS filter of :mod:`mobilemap.trajectory.ekf`.

States 0-14 are those of :mod:`mobilemap.trajectory.mechanization` (position, velocity,
attitude error ``psi``, accelerometer and gyro biases); 15-17 (:data:`GE`) the time-correlated
GNSS position error, 18 (:data:`MB`) the magnetic heading bias. :class:`_Filter` carries the
initial nominal state, covariance and bias estimates that the alignment hands to the compiled
loop (:mod:`mobilemap.trajectory.ekf_kernel`, which does the prediction and the updates).
"""

from __future__ import annotations

import numpy as np

from mobilemap.trajectory.ekf_config import EkfConfig
from mobilemap.trajectory.mechanization import NavState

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
