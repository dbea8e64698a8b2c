"""A measured scanner lever arm joined to the calibration station's estimate (thesis 7.4, 7.7.1).

The station gives the scanner lever arm indirectly (eq. 7.8: the scanner centre from the targets,
the antenna from the static GNSS, the body attitude from the AHRS), so its error is the GNSS
mean's plus the AHRS attitude's times the scanner-antenna distance: several millimetres to a
centimetre. The thesis measures the lever arms with a tacheometer instead (1 mm, 7.7.1) and keeps
the indirect value as a check ("elle peut servir de vérification de l'exactitude du calcul").

:func:`join_measured_lever_arm` does both at once: the measurement is a direct observation of the
lever-arm part of the station's joint (boresight, lever arm) estimate, so the estimate is
conditioned on it (a Kalman update with ``H = [0 I]``; the boresight moves too, through the
station's boresight-lever arm correlation), and the innovation is tested against its covariance
(chi-square, 3 dof): a failed test means the tacheometer and the station disagree beyond their
uncertainties (a wrong sign convention, a lever arm measured to the wrong point, a bad target).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.calib.boresight import BoresightResult
from mobilemap.errors import ValidationError

__all__ = ["LeverArmJoin", "join_measured_lever_arm"]

Float = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LeverArmJoin:
    """The station estimate conditioned on a measured lever arm, and the check between them.

    Attributes
    ----------
    result : BoresightResult
        Boresight and lever arm after the join, with their covariance.
    station_lever_arm_m : ndarray of shape (3,), m
        The station's (indirect) lever arm before the join.
    measured_lever_arm_m : ndarray of shape (3,), m
    difference_m : ndarray of shape (3,), m
        Measured minus station.
    sd_difference_m : ndarray of shape (3,), m
        sd of the difference (station and measurement variances added).
    chi2 : float
        Squared Mahalanobis norm of the difference (3 dof).
    pvalue : float
        Probability of a larger chi2 under agreement.
    """

    result: BoresightResult
    station_lever_arm_m: Float
    measured_lever_arm_m: Float
    difference_m: Float
    sd_difference_m: Float
    chi2: float
    pvalue: float

    def passed(self, alpha: float = 0.01) -> bool:
        """True when the measurement and the station agree at level ``alpha``."""
        return bool(self.pvalue >= alpha)


def join_measured_lever_arm(
    station: BoresightResult, lever_arm_m: ArrayLike, cov_lever_arm_m2: ArrayLike
) -> LeverArmJoin:
    """Condition the station's boresight and lever arm on a measured lever arm.

    Parameters
    ----------
    station : BoresightResult
        The station's estimate (:func:`mobilemap.calib.boresight.boresight_from_fit`), its
        covariance joint over (boresight, lever arm).
    lever_arm_m : array_like of shape (3,), m
        Measured scanner lever arm in b (tacheometer).
    cov_lever_arm_m2 : array_like of shape (3, 3) or (3,), m^2
        Its covariance (a vector is taken as the diagonal of variances).

    Returns
    -------
    LeverArmJoin

    Raises
    ------
    ValidationError
        Non-finite measurement or a covariance that is not symmetric positive definite.
    """
    z = np.asarray(lever_arm_m, dtype=np.float64).reshape(-1)
    r = np.asarray(cov_lever_arm_m2, dtype=np.float64)
    if r.shape == (3,):
        r = np.diag(r)
    if z.shape != (3,) or not np.all(np.isfinite(z)):
        raise ValidationError(f"measured lever arm must be 3 finite numbers, found {z!r}")
    if r.shape != (3, 3) or not np.all(np.isfinite(r)) or not np.allclose(r, r.T):
        raise ValidationError(f"lever arm covariance must be a symmetric 3x3, found {r!r}")
    a = np.asarray(station.lever_arm_m, dtype=np.float64)
    d = z - a
    s = station.cov[3:, 3:] + r
    try:
        chol = np.linalg.cholesky(s)
    except np.linalg.LinAlgError:
        raise ValidationError(
            "station and measured lever arm covariances add to a matrix that is not positive "
            "definite"
        ) from None
    w = np.linalg.solve(chol, d)
    chi2 = float(w @ w)

    def update(p: Float) -> tuple[Float, Float]:
        k = np.linalg.solve(s, p[3:, :]).T  # P H^T S^-1, with S symmetric
        p_new = p - k @ p[3:, :]
        return k @ d, 0.5 * (p_new + p_new.T)

    dx_angles, cov = update(station.cov)
    dx_rv, cov_rv = update(station.cov_rotvec)
    # the rotation moves by the rotation-vector correction (R = exp([dx]x) R_hat, as cov_rotvec)
    rot = Rotation.from_rotvec(dx_rv[:3]).as_matrix() @ station.rot_s2b
    boresight = np.asarray(frames.dcm2boresight(rot), dtype=np.float64)
    joined = dataclasses.replace(
        station,
        rot_s2b=rot,
        boresight_rad=boresight,
        lever_arm_m=a + dx_angles[3:],
        cov=cov,
        cov_rotvec=cov_rv,
    )
    return LeverArmJoin(
        result=joined,
        station_lever_arm_m=a,
        measured_lever_arm_m=z,
        difference_m=d,
        sd_difference_m=np.sqrt(np.diag(s)),
        chi2=chi2,
        pvalue=float(stats.chi2.sf(chi2, 3)),
    )
