"""Static statistics of a calibration station (thesis 7.4): the GNSS mean and the AHRS runs.

- :func:`static_gnss_mean`: mean static antenna position with a batch-means standard error
  (:class:`StaticGnss`);
- :func:`run_mean_attitude`: circular mean and sd of one static AHRS run;
- :func:`attitude_covariance`: covariance of the weighted mean of the runs.

The ``DEFAULT_*`` values are the a priori accuracies the calibration falls back on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.calib.attitude_average import AttitudeAverage
from mobilemap.errors import ConfigError, EstimationError
from mobilemap.records import FixQuality, GnssFixes

__all__ = [
    "DEFAULT_AHRS_PRIOR_RUNS",
    "DEFAULT_AHRS_RUN_SD_DEG",
    "DEFAULT_AHRS_SETTLE_S",
    "DEFAULT_ANTENNA_SD_M",
    "DEFAULT_GNSS_BATCHES",
    "DEFAULT_TARGET_SD_M",
    "StaticGnss",
    "attitude_covariance",
    "run_mean_attitude",
    "static_gnss_mean",
    "triple",
]

Float = NDArray[np.float64]

#: sd of a scanner-frame target coordinate, m (GX target centre at 10-35 m).
DEFAULT_TARGET_SD_M = 0.002
#: sd of a measured (tacheometer) lever arm component, m (thesis 7.7.1).
DEFAULT_ANTENNA_SD_M = 0.001
#: Seconds dropped at the start of each static AHRS run (the filter's convergence).
DEFAULT_AHRS_SETTLE_S = 10.0
#: A priori accuracy of the mean attitude of one static AHRS run (roll, pitch, yaw), deg: a MEMS
#: AHRS re-initialised gives roll and pitch to a few tenths of a degree (accelerometer biases)
#: and a magnetic heading to a degree or two (iron calibration, declination), conservatively.
DEFAULT_AHRS_RUN_SD_DEG = (0.5, 0.5, 1.5)
#: Weight of that prior, in pseudo-runs (scaled inverse chi-square prior of the run variance).
DEFAULT_AHRS_PRIOR_RUNS = 4.0
#: Batches of the batch-means standard error of the static GNSS mean.
DEFAULT_GNSS_BATCHES = 20


@dataclass(frozen=True, eq=False)
class StaticGnss:
    """Mean static antenna position and its uncertainty (see :func:`static_gnss_mean`).

    Attributes
    ----------
    lat_rad, lon_rad, h_m : float
        Mean antenna position (the origin of the station's NED frame).
    cov_ned_m2 : ndarray of shape (3, 3), m^2
        Covariance of the mean (diagonal).
    scatter_sd_m : ndarray of shape (3,), m
        sd of the epochs about the mean (N, E, D).
    gst_sd_m : ndarray of shape (3,), m
        Mean GST sigma of the epochs (NaN without GST).
    se_batch_m : ndarray of shape (3,), m
        Batch-means standard error of the mean (NaN with too few epochs).
    n_eff : ndarray of shape (3,)
        Effective number of independent epochs, ``N (SE_iid / SE_batch)^2``.
    n_used, n_total : int
        Epochs averaged (those of the best quality present) and epochs in the log.
    quality : int
        The FixQuality averaged.
    duration_s : float
    """

    lat_rad: float
    lon_rad: float
    h_m: float
    cov_ned_m2: Float
    scatter_sd_m: Float
    gst_sd_m: Float
    se_batch_m: Float
    n_eff: Float
    n_used: int
    n_total: int
    quality: int
    duration_s: float

    @property
    def sd_ned_m(self) -> Float:
        return np.asarray(np.sqrt(np.diag(self.cov_ned_m2)), dtype=np.float64)


def static_gnss_mean(fixes: GnssFixes, *, n_batches: int = DEFAULT_GNSS_BATCHES) -> StaticGnss:
    """Mean of static GNSS fixes with an honest standard error under time correlation.

    The epochs of the best quality present (RTK fixed, else float, DGPS, single) are averaged
    in a local NED frame. RTK errors are correlated over seconds (multipath), so ``sd / sqrt(N)``
    is far too small. The standard error is the batch-means one: the epochs are split into
    ``n_batches`` consecutive batches and ``SE = sd(batch means) / sqrt(n_batches)``, valid when
    the correlation time is short against a batch. The GST sigmas are then scaled by the same
    effective sample size ``n_eff = N (SE_iid / SE)^2`` and the larger of the two is kept per
    axis (GST sigmas of a receiver are usually optimistic, but the batch SE itself is noisy by
    ``1 / sqrt(2 (n_batches - 1))``). With fewer than ``5 n_batches`` epochs no averaging credit is
    taken: the sd is the GST sigma (or the scatter).

    Parameters
    ----------
    fixes : GnssFixes
    n_batches : int

    Returns
    -------
    StaticGnss

    Raises
    ------
    EstimationError
        No valid fix.
    """
    ok = np.isfinite(fixes.lat_rad) & np.isfinite(fixes.lon_rad) & np.isfinite(fixes.h_m)
    q = np.asarray(fixes.quality)
    ok &= q != FixQuality.INVALID
    if not ok.any():
        raise EstimationError(
            f"static GNSS {fixes.source or ''}: no valid fix among {len(fixes.t_gps_s)} epochs"
        )
    best = int(FixQuality.SINGLE)
    for cand in (FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT, FixQuality.DGPS):
        if np.any(ok & (q == cand)):
            best = int(cand)
            break
    sel = ok & (q == best) if best != FixQuality.SINGLE else ok
    idx = np.flatnonzero(sel)
    lat, lon, h = fixes.lat_rad[idx], fixes.lon_rad[idx], fixes.h_m[idx]
    n, e, d = frames.geodetic2ned(lat, lon, h, lat[0], lon[0], h[0])
    x = np.column_stack([n, e, d])
    m = x.mean(axis=0)
    lat0, lon0, h0 = frames.ned2geodetic(m[0], m[1], m[2], lat[0], lon[0], h[0])
    cnt = x.shape[0]
    scatter = x.std(axis=0, ddof=1) if cnt > 1 else np.zeros(3)
    gst = np.column_stack([fixes.sd_n_m[idx], fixes.sd_e_m[idx], fixes.sd_d_m[idx]])
    gst_sd = np.sqrt(np.nanmean(gst**2, axis=0)) if np.any(np.isfinite(gst)) else np.full(3, np.nan)
    if cnt >= 5 * n_batches and n_batches >= 2:
        k = cnt // n_batches
        bm = x[: k * n_batches].reshape(n_batches, k, 3).mean(axis=1)
        se_b = bm.std(axis=0, ddof=1) / np.sqrt(n_batches)
        se_iid = scatter / np.sqrt(cnt)
        n_eff = np.clip(cnt * (se_iid / np.maximum(se_b, 1e-12)) ** 2, 1.0, float(cnt))
        sd = np.fmax(se_b, gst_sd / np.sqrt(n_eff))
    else:
        se_b = np.full(3, np.nan)
        n_eff = np.ones(3)
        sd = np.where(np.isfinite(gst_sd), gst_sd, scatter)
    t = fixes.t_gps_s[idx]
    return StaticGnss(
        lat_rad=float(lat0),
        lon_rad=float(lon0),
        h_m=float(h0),
        cov_ned_m2=np.diag(np.asarray(sd, dtype=np.float64) ** 2),
        scatter_sd_m=np.asarray(scatter, dtype=np.float64),
        gst_sd_m=np.asarray(gst_sd, dtype=np.float64),
        se_batch_m=np.asarray(se_b, dtype=np.float64),
        n_eff=np.asarray(n_eff, dtype=np.float64),
        n_used=int(cnt),
        n_total=int(len(fixes.t_gps_s)),
        quality=best,
        duration_s=float(t[-1] - t[0]) if t.size else 0.0,
    )


def run_mean_attitude(
    t_gps_s: ArrayLike, rpy_rad: ArrayLike, *, settle_s: float = DEFAULT_AHRS_SETTLE_S
) -> tuple[Float, Float, int]:
    """Circular mean and sd of one static AHRS run's roll, pitch, yaw.

    Parameters
    ----------
    t_gps_s : array_like of shape (N,), s
    rpy_rad : array_like of shape (N, 3), rad
    settle_s : float
        Samples within this time of the first one are dropped (the filter converging).

    Returns
    -------
    mean_rad : ndarray of shape (3,), rad (wrapped to [-pi, pi))
    sd_rad : ndarray of shape (3,), rad (sample sd about the mean; at least 1e-9 rad)
    n : int, samples used
    """
    t = np.asarray(t_gps_s, dtype=np.float64)
    r = np.asarray(rpy_rad, dtype=np.float64)
    keep = (t - t[0] >= settle_s) & np.all(np.isfinite(r), axis=1)
    r = r[keep]
    if r.shape[0] < 2:
        raise EstimationError(
            f"static AHRS run: {r.shape[0]} samples after the first {settle_s:g} s, expected >= 2"
        )
    ref = np.arctan2(np.mean(np.sin(r), axis=0), np.mean(np.cos(r), axis=0))
    d = np.asarray(frames.wrap_angle(r - ref), dtype=np.float64)
    mean = np.asarray(frames.wrap_angle(ref + d.mean(axis=0)), dtype=np.float64)
    sd = np.maximum(d.std(axis=0, ddof=1), 1e-9)
    return mean, sd, int(r.shape[0])


def attitude_covariance(
    run_rpy_rad: ArrayLike,
    average: AttitudeAverage,
    *,
    prior_run_sd_rad: ArrayLike,
    prior_runs: float = DEFAULT_AHRS_PRIOR_RUNS,
) -> Float:
    """Covariance (3, 3), rad^2, of the averaged attitude of K static runs.

    Each run's mean carries its own error (a gyro and accelerometer bias and an iron
    calibration per initialisation, 7.4), which its internal scatter does not show: the
    per-run sd of table 7.1 is no measure of it. The per-run error variance is estimated from
    the scatter of the run means, which with 4 runs has 3 degrees of freedom only (a normalised
    error would then follow Student's t with 3 dof, RMS 1.7); it is pooled with an a priori
    accuracy ``prior_run_sd_rad`` worth ``prior_runs`` runs (the posterior mean of a scaled
    inverse chi-square prior):

    ``s^2 = (nu0 sd0^2 + sum_i (x_i - m)^2) / (nu0 + K_used - 1)``, then
    ``var(mean) = sum_i w_i^2 s^2`` for the normalised weights ``w_i``, at least the internal
    variance of :class:`AttitudeAverage`.

    Parameters
    ----------
    run_rpy_rad : array_like of shape (K, 3), rad
    average : AttitudeAverage
    prior_run_sd_rad : array_like of shape (3,), rad
    prior_runs : float
        nu0, the pseudo-runs of the prior (0: the scatter alone, needs 2 runs).

    Returns
    -------
    ndarray of shape (3, 3), diagonal.
    """
    x = np.asarray(run_rpy_rad, dtype=np.float64)
    sd0 = triple(prior_run_sd_rad, "prior_run_sd_rad")
    var = np.empty(3)
    for j in range(3):
        u = average.used[:, j]
        d = np.asarray(frames.wrap_angle(x[u, j] - average.mean_rad[j]), dtype=np.float64)
        dof = prior_runs + d.size - 1
        if dof <= 0:
            raise EstimationError(
                "attitude covariance: one run and no prior (prior_runs = 0) give no run error"
            )
        s2 = (prior_runs * sd0[j] ** 2 + float(np.sum(d**2))) / dof
        var[j] = max(float(np.sum(average.weights[u, j] ** 2)) * s2, average.sd_mean_rad[j] ** 2)
    return np.diag(var)


def triple(v: Any, what: str) -> Float:
    """Three finite numbers (one is repeated): a vector option or argument.

    Raises
    ------
    ConfigError
        Not 3 finite numbers or one.
    """
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{what}: expected 3 finite numbers (or one), found {v!r}")
    return a
