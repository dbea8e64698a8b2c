"""Output of the forward GNSS/INS filter of :mod:`mobilemap.trajectory.ekf`.

:class:`ForwardPass` keeps everything the forward pass recorded at its epochs (what the RTS
smoother needs) and turns into a :class:`~mobilemap.records.Trajectory`;
:func:`psi2rpy_jacobian` maps the n-frame attitude error covariance to roll, pitch and yaw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.records import Trajectory
from mobilemap.trajectory.mechanization import ATT, POS, VEL

__all__ = ["ForwardPass", "psi2rpy_jacobian"]


@dataclass(frozen=True, eq=False)
class ForwardPass:
    """Everything the forward filter kept at its epochs (K of them).

    Attributes
    ----------
    t_gps_s : (K,) s
    lat_rad, lon_rad, h_m : (K,) corrected (a posteriori) nominal position
    vel_ned_mps : (K, 3)
    r_b_n : (K, 3, 3) attitude
    dx : (K, N) correction applied at the epoch (zero without measurement), N = 19 states
    p_prior, p_post : (K, N, N) covariances before and after the update
    phi_ins, phi_diag : (K, 15, 15), (K, N - 15) transition matrix from the previous epoch
        (identity at the first): its inertial block and the diagonal of the other states (the
        correlated GNSS error and the magnetic bias do not couple in it); :attr:`phi` is the
        whole (K, N, N) matrix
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
    phi_ins: np.ndarray
    phi_diag: np.ndarray
    reset: np.ndarray
    is_output: np.ndarray
    n_updates: dict[str, int]
    bias_est: np.ndarray

    @property
    def phi(self) -> np.ndarray:
        """(K, N, N) transition matrices, assembled from :attr:`phi_ins` and :attr:`phi_diag`."""
        k, nb = self.phi_ins.shape[:2]
        n = nb + self.phi_diag.shape[1]
        out = np.zeros((k, n, n))
        out[:, :nb, :nb] = self.phi_ins
        i = np.arange(nb, n)
        out[:, i, i] = self.phi_diag
        return out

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
