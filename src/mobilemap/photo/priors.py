"""The trajectory's errors between epochs: the priors of the strip adjustment and of the fusion.

The direct orientation of photo ``i`` errs by ``y_i = J_i s_i + G_i c`` (:mod:`.direct`): ``s_i``
the trajectory's errors at the photo (navigation-centre position, NED m; roll, pitch, yaw, rad)
and ``c`` the calibration's (camera lever arm, boresight, photo time), one draw for the whole
survey. Between two epochs a and b each component of ``s`` is correlated as

``cov(s_a, s_b) = f min(P_a, P_b) + (1 - f) sqrt(P_a) exp(-|t_a - t_b| / tau) sqrt(P_b)``

(per component; the Gauss-Markov part keeps the position's north-east-down correlation). The
position's Gauss-Markov part may have its own time and be of second order, ``(1 + x) exp(-x)``
with ``x = |t_a - t_b| / tau``: a smoother's position error is the integral of its velocity
error, smooth over seconds (its change over ``dt`` grows as ``dt``, not as ``sqrt(dt)``), and a
first-order model would let it wander between photos a few seconds apart. The
first part is the error that stays (an AHRS's roll that a filter cannot see wanders little while
its reported sd grows): the smaller of the two variances is shared. A part proportional to each
epoch's sd instead (``sqrt(P_a) f sqrt(P_b)``) would read a growing sd as a growing error and
extrapolate the strip's common attitude from its best photos (negative weights on the others):
the roll about the track, which the photos cannot see, came out worse than the trajectory's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ErrorModel", "PhotoPriors", "error_correlation"]


def error_correlation(
    dt_s: np.ndarray, tau_s: float, fraction: float | tuple[float, ...]
) -> np.ndarray:
    """Correlation of errors ``dt_s`` apart for errors of equal variance, shape
    ``dt_s.shape + (6,)``: ``fraction + (1 - fraction) exp(-|dt| / tau)`` per component
    (``tau_s <= 0``: white)."""
    dt = np.abs(np.asarray(dt_s, float))
    gm = np.exp(-dt / tau_s) if tau_s > 0 else (dt == 0).astype(float)
    f = np.broadcast_to(np.asarray(fraction, float), (6,))
    return np.asarray(f + (1.0 - f) * gm[..., None])


def _gauss_markov(dt: np.ndarray, tau_s: float, order: int) -> np.ndarray:
    """Correlation of a Gauss-Markov error ``dt`` apart: ``exp(-x)`` (order 1) or
    ``(1 + x) exp(-x)`` (order 2), ``x = |dt| / tau_s``; ``tau_s <= 0``: white."""
    dt = np.abs(np.asarray(dt, float))
    if tau_s <= 0:
        return (dt == 0).astype(float)
    x = dt / tau_s
    return np.exp(-x) * (1.0 + x) if order == 2 else np.exp(-x)


@dataclass(frozen=True)
class ErrorModel:
    """The trajectory's error correlation (module docstring): ``fraction`` (6,) the staying part
    per component (position N, E, D; roll, pitch, yaw), ``tau_s`` the Gauss-Markov time,
    ``position_tau_s`` the position's (None: ``tau_s``) and ``position_order`` its order (1, 2)."""

    tau_s: float
    fraction: tuple[float, ...]
    position_tau_s: float | None = None
    position_order: int = 1

    def position_correlation(self, dt_s: np.ndarray) -> np.ndarray:
        """The Gauss-Markov part's correlation of the position errors ``dt_s`` apart."""
        tau = self.tau_s if self.position_tau_s is None else self.position_tau_s
        return _gauss_markov(dt_s, tau, self.position_order)

    def attitude_correlation(self, dt_s: np.ndarray) -> np.ndarray:
        """The Gauss-Markov part's correlation of the attitude errors ``dt_s`` apart."""
        return _gauss_markov(dt_s, self.tau_s, 1)

    def kernel(
        self,
        t_a: np.ndarray,
        cov_pos_a: np.ndarray,
        var_rpy_a: np.ndarray,
        t_b: np.ndarray,
        cov_pos_b: np.ndarray,
        var_rpy_b: np.ndarray,
    ) -> np.ndarray:
        """(A, 6, B, 6) covariance of the trajectory's errors ``s`` (position NED, m; roll,
        pitch, yaw, rad) at epochs ``t_a`` (A,) and ``t_b`` (B,); ``cov_pos`` (., 3, 3) m^2,
        ``var_rpy`` (., 3) rad^2."""
        f = np.broadcast_to(np.asarray(self.fraction, float), (6,))
        dt = np.asarray(t_a, float)[:, None] - np.asarray(t_b, float)[None, :]
        gm_p, gm = self.position_correlation(dt), self.attitude_correlation(dt)
        va = np.concatenate([np.diagonal(cov_pos_a, axis1=1, axis2=2), var_rpy_a], axis=1)
        vb = np.concatenate([np.diagonal(cov_pos_b, axis1=1, axis2=2), var_rpy_b], axis=1)
        stay = np.minimum(va[:, None, :], vb[None, :, :]) * f  # (A, B, 6)
        k = np.zeros((len(va), 6, len(vb), 6))
        idx = np.arange(6)
        k[:, idx, :, idx] = np.moveaxis(stay, 2, 0)
        # the Gauss-Markov part: position with its correlations, attitude per component
        la = np.linalg.cholesky(np.nan_to_num(cov_pos_a) + 1e-16 * np.eye(3))
        lb = np.linalg.cholesky(np.nan_to_num(cov_pos_b) + 1e-16 * np.eye(3))
        g = (1.0 - f[:3]) ** 0.5  # the position's share, the same for N, E, D when equal
        k[:, :3, :, :3] += np.einsum("aij,ab,bkj->aibk", la * g, gm_p, lb * g)
        sa, sb = np.sqrt(np.clip(var_rpy_a, 0.0, None)), np.sqrt(np.clip(var_rpy_b, 0.0, None))
        for c in range(3):
            k[:, 3 + c, :, 3 + c] += (1.0 - f[3 + c]) * gm * sa[:, None, c] * sb[None, :, c]
        return k


@dataclass(frozen=True, eq=False)
class PhotoPriors:
    """The prior errors of K direct orientations (module docstring), in one frame.

    Attributes
    ----------
    t_s : (K,) s
    jac_traj : (K, 6, 6) ``J``: orientation error (centre m; left attitude rad) per trajectory
        error (position NED m; roll, pitch, yaw rad).
    jac_common : (K, 6, C) ``G``: per unit common error (the calibration's sds folded in).
    cov_pos_m2 : (K, 3, 3), var_rpy_rad2 : (K, 3) the trajectory's covariance at the photos.
    model : ErrorModel
    """

    t_s: np.ndarray
    jac_traj: np.ndarray
    jac_common: np.ndarray
    cov_pos_m2: np.ndarray
    var_rpy_rad2: np.ndarray
    model: ErrorModel

    def __len__(self) -> int:
        return len(self.t_s)

    def select(self, idx: np.ndarray) -> PhotoPriors:
        return PhotoPriors(
            self.t_s[idx],
            self.jac_traj[idx],
            self.jac_common[idx],
            self.cov_pos_m2[idx],
            self.var_rpy_rad2[idx],
            self.model,
        )

    def rotated(self, t6: np.ndarray) -> PhotoPriors:
        """The same errors in another frame: ``t6`` (K, 6, 6) maps each photo's error."""
        return PhotoPriors(
            self.t_s,
            t6 @ self.jac_traj,
            t6 @ self.jac_common,
            self.cov_pos_m2,
            self.var_rpy_rad2,
            self.model,
        )

    def traj_kernel(self) -> np.ndarray:
        """(K, 6, K, 6) covariance of the trajectory's errors at the photos."""
        c, v = self.cov_pos_m2, self.var_rpy_rad2
        return self.model.kernel(self.t_s, c, v, self.t_s, c, v)

    def cov(self) -> np.ndarray:
        """(6K, 6K) covariance of the orientations' errors."""
        k = len(self)
        kt = self.traj_kernel()
        c = np.einsum("iab,ibjc,jdc->iajd", self.jac_traj, kt, self.jac_traj)
        g = self.jac_common.reshape(6 * k, -1)
        return np.asarray(c.reshape(6 * k, 6 * k) + g @ g.T)

    def cov6(self) -> np.ndarray:
        """(K, 6, 6) each orientation's own covariance."""
        k = len(self)
        full = self.cov().reshape(k, 6, k, 6)
        return np.asarray(full[np.arange(k), :, np.arange(k), :])

    def cross_traj(
        self, t_s: np.ndarray, cov_pos_m2: np.ndarray, var_rpy_rad2: np.ndarray
    ) -> np.ndarray:
        """(N, 6, 6K) covariance of the trajectory's errors ``s`` at epochs ``t_s`` (N,) with
        the orientations' errors."""
        kt = self.model.kernel(
            t_s, cov_pos_m2, var_rpy_rad2, self.t_s, self.cov_pos_m2, self.var_rpy_rad2
        )
        c = np.einsum("naib,idb->naid", kt, self.jac_traj)
        return np.asarray(c.reshape(len(t_s), 6, 6 * len(self)))
