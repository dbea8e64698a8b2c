"""Weighted average of static AHRS attitude runs (thesis 7.4, table 7.1).

The thesis re-initialises the AHRS several times at the calibration station instead of relying on
one long static series, and averages the per-run mean attitudes weighted by the inverse of their
standard deviations. Table 7.1 (eight runs) is reproduced by ``weighting="inverse_sd"`` with
``reject_outliers=False``: weights ``1/sd`` and all eight runs kept give roll 0.1649, pitch
0.59346 and yaw 49.6054 deg, the printed digits (inverse-variance weights would give
0.1679 / 0.5954 / 49.7032 deg, and the robust rejection below would drop the roll of run 3).
From the command line: ``mobilemap calibrate --weighting inverse_sd`` with
``[options.calibration] ahrs_reject_outliers = false`` (the robust rejection is on by default).

Every angle is averaged wrap-safe: the values are unwrapped around their weighted circular mean
(mean of weighted unit vectors), averaged linearly, and wrapped back to [-pi, pi). This is exact
for runs that agree to within +/-180 deg of each other, and keeps a yaw near +/-180 deg right.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.errors import EstimationError

__all__ = ["AttitudeAverage", "RejectedRun", "average_attitude_runs"]

Float = NDArray[np.float64]

ANGLE_NAMES = ("roll", "pitch", "yaw")
# Consistency constant of the median absolute deviation for a normal distribution.
_MAD_TO_SD = 1.482602218505602


@dataclass(frozen=True)
class RejectedRun:
    """One angle of one run left out of the mean, and why."""

    run: int
    angle: str
    value_rad: float
    deviation_rad: float
    threshold_rad: float
    reason: str


@dataclass(frozen=True, kw_only=True)
class AttitudeAverage:
    """Result of :func:`average_attitude_runs`.

    Attributes
    ----------
    mean_rad : ndarray of shape (3,), rad
        Weighted mean roll, pitch, yaw (roll and yaw in [-pi, pi)).
    sd_mean_rad : ndarray of shape (3,), rad
        Internal standard deviation of the means, propagated from the run sd's: for
        inverse-variance weights ``1 / sqrt(sum 1/sd_i^2)``; for inverse-sd weights
        ``sqrt(sum w_i^2 sd_i^2) / sum w_i = sqrt(K) / sum(1/sd_i)``.
    sd_mean_external_rad : ndarray of shape (3,), rad
        The internal sd scaled by the Birge ratio ``sqrt(sum((x_i - m)^2 / sd_i^2) / (K - 1))``:
        what the scatter between runs says (NaN with a single run).
    weights : ndarray of shape (K, 3)
        Normalised weights used (0 for rejected values).
    used : ndarray of shape (K, 3), bool
        Which run values entered each mean.
    rejected : list of RejectedRun
    weighting : str
    """

    mean_rad: Float
    sd_mean_rad: Float
    sd_mean_external_rad: Float
    weights: Float
    used: NDArray[np.bool_]
    rejected: list[RejectedRun] = field(default_factory=list)
    weighting: str = "inverse_variance"

    @property
    def mean_deg(self) -> Float:
        """Weighted mean roll, pitch, yaw, degrees."""
        return np.asarray(np.rad2deg(self.mean_rad), dtype=np.float64)

    @property
    def sd_mean_deg(self) -> Float:
        """Internal sd of the means, degrees."""
        return np.asarray(np.rad2deg(self.sd_mean_rad), dtype=np.float64)

    @property
    def rejected_runs(self) -> list[int]:
        """Indices of runs with at least one angle rejected, sorted."""
        return sorted({r.run for r in self.rejected})

    def cov(self, kind: Literal["internal", "external", "conservative"] = "conservative") -> Float:
        """Diagonal covariance (3, 3), rad^2, of the mean (roll, pitch, yaw).

        ``conservative`` takes, per angle, the larger of the internal and external sd: static
        runs usually scatter more than their own sd's say (each run has its own gyro bias).
        The angles are treated as uncorrelated (runs give no cross-covariance).
        """
        if kind == "internal":
            sd = self.sd_mean_rad
        elif kind == "external":
            sd = self.sd_mean_external_rad
        elif kind == "conservative":
            sd = np.fmax(self.sd_mean_rad, self.sd_mean_external_rad)
        else:
            raise ValueError(f"kind must be internal, external or conservative, got {kind!r}")
        return np.diag(sd**2)


def _circular_reference(x: Float, w: Float) -> float:
    """Weighted circular mean, rad: the unwrapping reference."""
    c = float(np.sum(w * np.cos(x)))
    s = float(np.sum(w * np.sin(x)))
    if np.hypot(c, s) < 1e-12 * float(np.sum(w)):
        # Directions cancel (e.g. two runs 180 deg apart): fall back to the first value.
        return float(x[0])
    return float(np.arctan2(s, c))


def average_attitude_runs(
    rpy_rad: ArrayLike,
    sd_rad: ArrayLike,
    *,
    weighting: Literal["inverse_variance", "inverse_sd"] = "inverse_variance",
    reject_outliers: bool = True,
    k: float = 3.0,
) -> AttitudeAverage:
    """Weighted mean of K static attitude runs, with optional robust outlier rejection.

    Parameters
    ----------
    rpy_rad : array_like of shape (K, 3), rad
        Mean roll, pitch, yaw of every run (convert degrees with ``np.deg2rad`` at the edge).
    sd_rad : array_like of shape (K, 3), rad
        Standard deviation of every run's angles (strictly positive).
    weighting : {"inverse_variance", "inverse_sd"}
        Weights ``1/sd^2`` (the minimum-variance mean) or ``1/sd`` (the thesis, table 7.1).
    reject_outliers : bool
        Per angle, drop the runs further than ``k * max(robust_scatter, sd_i)`` from the median
        of the runs, where ``robust_scatter = 1.4826 * MAD``. Only with 3 runs or more; a single
        pass (no iteration). Each angle is screened on its own.
    k : float
        Rejection threshold in units of the scatter.

    Returns
    -------
    AttitudeAverage

    Raises
    ------
    EstimationError
        Wrong shapes, non-finite values, non-positive sd, no run.
    """
    x = np.asarray(rpy_rad, dtype=np.float64)
    sd = np.asarray(sd_rad, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise EstimationError(f"rpy_rad: expected an array of shape (K, 3), got {x.shape}")
    if sd.shape != x.shape:
        raise EstimationError(f"sd_rad: expected shape {x.shape} like rpy_rad, got {sd.shape}")
    n_runs = x.shape[0]
    if n_runs == 0:
        raise EstimationError("attitude average: 1 run needed, found 0")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(sd))):
        raise EstimationError("attitude average: non-finite angle or standard deviation")
    if np.any(sd <= 0):
        bad = np.argwhere(sd <= 0).tolist()
        raise EstimationError(f"attitude average: sd must be positive, found <= 0 at {bad}")
    if weighting == "inverse_variance":
        w_all = 1.0 / sd**2
    elif weighting == "inverse_sd":
        w_all = 1.0 / sd
    else:
        raise EstimationError(
            f"weighting must be 'inverse_variance' or 'inverse_sd', got {weighting!r}"
        )

    mean = np.empty(3)
    sd_int = np.empty(3)
    sd_ext = np.empty(3)
    used = np.ones((n_runs, 3), dtype=bool)
    weights = np.zeros((n_runs, 3))
    rejected: list[RejectedRun] = []
    for j in range(3):
        xj, sj, wj = x[:, j], sd[:, j], w_all[:, j]
        ref = _circular_reference(xj, wj)
        d = np.asarray(frames.wrap_angle(xj - ref), dtype=np.float64)  # unwrapped about ref
        if reject_outliers and n_runs >= 3:
            med = float(np.median(d))
            dev = np.abs(d - med)
            scatter = _MAD_TO_SD * float(np.median(dev))
            thr = k * np.maximum(scatter, sj)
            for i in np.flatnonzero(dev > thr):
                used[i, j] = False
                rejected.append(
                    RejectedRun(
                        run=int(i),
                        angle=ANGLE_NAMES[j],
                        value_rad=float(xj[i]),
                        deviation_rad=float(d[i] - med),
                        threshold_rad=float(thr[i]),
                        reason=(
                            f"run {i} {ANGLE_NAMES[j]} {np.rad2deg(xj[i]):.4f} deg is "
                            f"{np.rad2deg(d[i] - med):+.4f} deg from the median of the runs, "
                            f"beyond k={k:g} x max(robust scatter "
                            f"{np.rad2deg(scatter):.4f}, run sd {np.rad2deg(sj[i]):.4f}) deg"
                        ),
                    )
                )
        m = used[:, j]
        wu, du, su = wj[m], d[m], sj[m]
        wn = wu / wu.sum()
        weights[m, j] = wn
        mean[j] = float(frames.wrap_angle(ref + float(wn @ du)))
        # Propagated sd of sum(wn_i x_i) with independent x_i of sd s_i; for w = 1/s^2 this is
        # 1/sqrt(sum w), for w = 1/s it is sqrt(K)/sum(1/s).
        sd_int[j] = float(np.sqrt(np.sum(wn**2 * su**2)))
        if m.sum() >= 2:
            chi2_red = float(np.sum(((du - wn @ du) / su) ** 2)) / (m.sum() - 1)
            sd_ext[j] = sd_int[j] * np.sqrt(chi2_red)
        else:
            sd_ext[j] = np.nan
    return AttitudeAverage(
        mean_rad=mean,
        sd_mean_rad=sd_int,
        sd_mean_external_rad=sd_ext,
        weights=weights,
        used=used,
        rejected=rejected,
        weighting=weighting,
    )
