"""Pipeline step "calibrate": a calibration station's files -> ``products/calibration.toml``.

Thesis 7.4: the platform stands still where the scanner sees targets of known coordinates, the
RTK receiver logs static fixes and the AHRS is re-initialised several times. :func:`run_calibration`

1. reads ``raw/targets.csv`` (``target_id, x_s_m, y_s_m, z_s_m`` scanner frame; ``x_m, y_m, z_m``
   known coordinates in the project's output CRS; optional ``sd_s_m`` and ``sd_m`` columns, the
   per-target sd of a scanner-frame and of a known coordinate);
2. averages the static GNSS antenna position (:func:`static_gnss_mean`) and takes its mean as the
   origin of the local NED frame of the station;
3. converts the known coordinates to that NED frame through geodetic coordinates (pyproj, then
   :func:`mobilemap.frames.geodetic2ned`). This is the exact form of
   :func:`mobilemap.calib.boresight.enu2ned` with the meridian convergence: it also removes the
   projection's scale factor (about 1e-4 in Lambert-93, 3 mm over 30 m) and the Earth's curvature.
   The convergence and the size of the scale effect are reported (``grid_check_max_m``);
4. computes each static AHRS run's circular mean and sd of roll, pitch, yaw (after dropping the
   first ``ahrs_settle_s`` of the run, the filter's convergence) and their weighted mean
   (:func:`mobilemap.calib.attitude_average.average_attitude_runs`, table 7.1); its covariance
   comes from the scatter of the run means pooled with an a priori per-run accuracy
   (:func:`attitude_covariance`; ``[options.calibration] ahrs_run_sd_deg``, ``ahrs_prior_runs``);
5. fits the scanner -> NED rigid transform on the targets weighted by their variance
   (:func:`mobilemap.calib.rigid.fit_rigid_transform`, eq. 7.1-7.7 plus the adjustment);
6. derives the boresight ``R_s^b = (R_b^n)^T R_s^n`` and the lever arm (eq. 7.8-7.9) with the
   propagated covariance (:func:`mobilemap.calib.boresight.boresight_from_fit`) and recomputes
   the targets by eq. 7.10 (table 7.2).

The navigation centre (the AHRS) is seen by neither the GNSS nor the scanner: the station fixes
only the scanner -> antenna vector. One lever arm has to be measured (the thesis measures them with
a tacheometer, 1 mm, 7.7.1), here the antenna's: ``a^b = R_n^b (r_s - r_ant) + a_ant^b``. It comes
from the ``antenna_lever_arm_m`` argument, ``[options.calibration] antenna_lever_arm_m`` (and
``sd_antenna_lever_arm_m``, default 1 mm), or a calibration file the project names; otherwise the
step stops and says so.

Sources of the other inputs, first found wins:

- target sd: ``target_sd_m`` argument; ``[options.calibration] target_sd_m``; the ``sd_s_m``
  column; 2 mm (a GX target centre at 10-35 m). Known-coordinate sd: ``known_sd_m`` option;
  ``sd_m`` column; 0.
- AHRS attitude: the ``nav_attitude_rad`` argument (an attitude known otherwise, e.g. a
  navigation-grade INS; with ``sd_nav_attitude_rad``); the project's ``[raw] ahrs_runs`` (else
  ``[raw] ahrs``).
- scanner latency ([time]): ``[options.calibration] scanner_latency_s, sd_scanner_latency_s``;
  ``[options.sync] latency_s, sd_latency_s``; the calibration file the project names (source
  "file"); an existing ``products/calibration.toml``; the defaults of
  :class:`mobilemap.records.Calibration` (0.015 s, sd 0.005 s, thesis 7.5.2).

The AHRS yaw is taken as a true heading (the AHRS440 applies its declination table) and every
attitude is NED: the target fit is done in NED, so the yaw of 7.4's warning (fig. 7.5) never
changes sign; a fit of ENU targets used as NED is caught by the scanner-up check of
:func:`mobilemap.calib.boresight.boresight_from_station`, and a left-handed mix by the fit.

Accuracy: the targets fix the scanner orientation to a few thousandths of a degree, but the
boresight relates the scanner to the AHRS body, so it is as good as the averaged static AHRS
attitude (thesis 7.4: "les erreurs de l'AHRS sont la seule source d'erreur de la calibration"),
typically a few tenths of a degree for the AHRS440, and the lever arm carries that error times
the scanner-antenna distance. The reported sigmas say so.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.calib.attitude_average import AttitudeAverage, average_attitude_runs
from mobilemap.calib.boresight import BoresightResult, boresight_from_fit, enu2ned
from mobilemap.calib.lever_arm import LeverArmJoin, join_measured_lever_arm
from mobilemap.calib.rigid import RigidFit, fit_rigid_transform
from mobilemap.calib.validation import (
    CloudOffset,
    TargetResiduals,
    cloud_offset,
    scanner2nav,
    target_residuals,
)
from mobilemap.errors import ConfigError, EstimationError, ParseError
from mobilemap.pipeline.latency_step import LatencyBenchResult, run_latency_bench
from mobilemap.project import ProjectConfig, load_project
from mobilemap.records import Calibration, FixQuality, GnssFixes

__all__ = [
    "DEFAULT_ANTENNA_SD_M",
    "DEFAULT_TARGET_SD_M",
    "CalibrationResult",
    "StaticGnss",
    "TargetObservations",
    "read_targets_csv",
    "run_calibration",
    "attitude_covariance",
    "run_mean_attitude",
    "static_gnss_mean",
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

_TARGET_COLUMNS = ("target_id", "x_s_m", "y_s_m", "z_s_m", "x_m", "y_m", "z_m")


# --- inputs ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TargetObservations:
    """Targets of ``raw/targets.csv``.

    Attributes
    ----------
    target_id : list of str
    xyz_s_m : ndarray of shape (N, 3), m
        Observed in the scanner frame.
    xyz_crs_m : ndarray of shape (N, 3), m
        Known coordinates in the output CRS (easting, northing, height).
    sd_s_m, sd_known_m : ndarray of shape (N,), m
        Per-target sd from the optional ``sd_s_m`` / ``sd_m`` columns (NaN when absent).
    line : ndarray of shape (N,), int
        1-based line number of every target in the file.
    source : str
    """

    target_id: list[str]
    xyz_s_m: Float
    xyz_crs_m: Float
    sd_s_m: Float
    sd_known_m: Float
    line: NDArray[np.int64]
    source: str = ""

    def __len__(self) -> int:
        return len(self.target_id)


def read_targets_csv(path: str | Path) -> TargetObservations:
    """Read a targets file (see the module docstring for the columns).

    Blank lines and lines starting with ``#`` are ignored. Every other row must have all
    columns, finite numbers and a target id not seen before.

    Raises
    ------
    ParseError
        Missing columns, a bad number, a duplicate id (with the line number).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: targets file cannot be read ({exc})") from None
    rows = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip()]
    rows = [(i, line) for i, line in rows if not line.lstrip().startswith("#")]
    if not rows:
        raise ParseError("targets file is empty", source=str(path))
    head_no, head = rows[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    missing = [c for c in _TARGET_COLUMNS if c not in header]
    if missing:
        raise ParseError(
            f"targets header lacks {', '.join(missing)}; found {', '.join(header)}, expected "
            f"{', '.join(_TARGET_COLUMNS)} (optional sd_s_m, sd_m)",
            source=str(path),
            line=head_no,
        )
    col = {c: header.index(c) for c in header}
    ids: list[str] = []
    vals: list[list[float]] = []
    lines: list[int] = []
    for no, line in rows[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            raise ParseError(
                f"{len(cells)} fields, expected {len(header)} like the header",
                source=str(path),
                line=no,
            )
        tid = cells[col["target_id"]]
        if not tid:
            raise ParseError("empty target_id", source=str(path), line=no)
        if tid in ids:
            raise ParseError(f"target {tid!r} appears twice", source=str(path), line=no)
        row = []
        for c in (*_TARGET_COLUMNS[1:], "sd_s_m", "sd_m"):
            if c not in col:
                row.append(math.nan)
                continue
            try:
                v = float(cells[col[c]])
            except ValueError:
                raise ParseError(
                    f"{c} = {cells[col[c]]!r} of target {tid!r} is not a number",
                    source=str(path),
                    line=no,
                ) from None
            if not math.isfinite(v) or (c.startswith("sd") and v <= 0):
                raise ParseError(
                    f"{c} = {v!r} of target {tid!r}, expected a finite"
                    f"{' positive' if c.startswith('sd') else ''} number",
                    source=str(path),
                    line=no,
                )
            row.append(v)
        ids.append(tid)
        vals.append(row)
        lines.append(no)
    a = np.asarray(vals, dtype=np.float64).reshape(-1, 8)
    return TargetObservations(
        target_id=ids,
        xyz_s_m=a[:, 0:3].copy(),
        xyz_crs_m=a[:, 3:6].copy(),
        sd_s_m=a[:, 6].copy(),
        sd_known_m=a[:, 7].copy(),
        line=np.asarray(lines, dtype=np.int64),
        source=str(path),
    )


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
    sd0 = _triple(prior_run_sd_rad, "prior_run_sd_rad")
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


# --- result ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """What :func:`run_calibration` computed.

    Attributes
    ----------
    project_dir : Path
    calibration : Calibration
        The result written to ``products/calibration.toml``.
    boresight : BoresightResult
        Boresight and scanner lever arm with their joint covariance (6 x 6).
    fit : RigidFit
        Scanner -> station NED fit of the targets.
    targets : TargetObservations
    known_ned_m : ndarray of shape (N, 3), m
        Known target coordinates in the station's NED frame (origin: mean antenna).
    gnss : StaticGnss
    run_rpy_rad, run_sd_rad : ndarray of shape (K, 3), rad
        Mean and sd of every static AHRS run (table 7.1), empty with ``nav_attitude_rad``.
    run_names : list of str
    attitude : AttitudeAverage or None
        Their weighted mean (None when the attitude was given).
    rpy_nav_rad : ndarray of shape (3,), rad
    cov_rpy_nav : ndarray of shape (3, 3), rad^2
    nav_position_ned_m : ndarray of shape (3,), m
        Navigation centre in the station frame, ``r_ant - R_b^n a_ant^b``.
    residuals : TargetResiduals
        Table 7.2 (eq. 7.10).
    convergence_rad : float
        Meridian convergence of the output CRS at the station.
    grid_check_max_m : float
        Largest difference between the exact conversion and :func:`enu2ned` with the
        convergence (scale factor and curvature), m.
    target_sd_m : float
        A priori sd of a scanner-frame target coordinate used.
    covariance_kind : str
        "apriori" or "aposteriori" (the fit's covariance used; a posteriori when the chi-square
        test fails with sigma0 > 1).
    sources : dict of str to str
        Where the antenna lever arm, the attitude, the latency and the target sd came from.
    products : dict of str to Path
    warnings : list of str
    lever_arm_check : LeverArmJoin or None
        The measured scanner lever arm against the station's (when one was measured).
    static_scan : StaticScanCheck or None
        Table 7.3, when the project has a static validation scan.
    latency_bench : LatencyBenchResult or None
        The scanner latency measured on the bench of 7.5.4, when the project has one
        (``[raw.latency_bench]``) and ``[options.calibration] scanner_latency_s`` is not set.
    """

    project_dir: Path
    calibration: Calibration
    boresight: BoresightResult
    fit: RigidFit
    targets: TargetObservations
    known_ned_m: Float
    gnss: StaticGnss
    run_rpy_rad: Float
    run_sd_rad: Float
    run_names: list[str]
    attitude: AttitudeAverage | None
    rpy_nav_rad: Float
    cov_rpy_nav: Float
    nav_position_ned_m: Float
    residuals: TargetResiduals
    convergence_rad: float
    grid_check_max_m: float
    target_sd_m: float
    covariance_kind: str
    sources: dict[str, str] = field(default_factory=dict)
    products: dict[str, Path] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    lever_arm_check: LeverArmJoin | None = None
    static_scan: StaticScanCheck | None = None
    latency_bench: LatencyBenchResult | None = None

    def _lever_arm_check_line(self) -> str:
        j = self.lever_arm_check
        if j is None:
            return ""
        return (
            "measured scanner lever arm - station's: "
            + ", ".join(
                f"{d * 1e3:.1f} +/- {s * 1e3:.1f}"
                for d, s in zip(j.difference_m, j.sd_difference_m, strict=True)
            )
            + f" mm (chi2 {j.chi2:.2f}, 3 dof, p {j.pvalue:.3f})"
        )

    def report_markdown(self) -> str:
        """The validation report (tables 7.1, 7.2, fit statistics, calibration)."""
        from mobilemap.calib import report

        g = self.gnss
        sd = g.sd_ned_m * 1e3
        parts = [
            f"# Calibration of {self.project_dir.name or self.project_dir}",
            "",
            "Thesis 7.4. Boresight `R_s^b = (R_b^n)^T R_s^n`, lever arm "
            "`a^b = R_n^b (r_s - r_ant) + a_ant^b`; uncertainties are one sigma, propagated to "
            "first order.",
            "",
            "## Calibration",
            "",
            report.calibration_table(self.boresight, self.calibration),
            "",
            "Sources: " + ", ".join(f"{k}: {v}" for k, v in self.sources.items()) + ".",
            "",
            *(
                [
                    "The measured (tacheometer) scanner lever arm is joined to the station's "
                    "estimate, which checks it (7.4): " + self._lever_arm_check_line() + ".",
                    "",
                ]
                if self.lever_arm_check is not None
                else []
            ),
            "## Static AHRS attitude (table 7.1)",
            "",
        ]
        if self.attitude is not None:
            parts.append(
                report.attitude_table(
                    self.run_rpy_rad, self.run_sd_rad, self.attitude, run_names=self.run_names
                )
            )
        else:
            r = np.rad2deg(self.rpy_nav_rad)
            parts.append(f"attitude given: roll {r[0]:.4f}, pitch {r[1]:.4f}, yaw {r[2]:.4f} deg")
        sdr = np.rad2deg(np.sqrt(np.diag(self.cov_rpy_nav)))
        parts += [
            "",
            f"sd used for the boresight: roll {sdr[0]:.4f}, pitch {sdr[1]:.4f}, "
            f"yaw {sdr[2]:.4f} deg",
            "",
            "## Static GNSS",
            "",
            f"{g.n_used} of {g.n_total} epochs (quality {FixQuality(g.quality).name}) over "
            f"{g.duration_s:.0f} s; scatter N/E/D "
            f"{np.array2string(g.scatter_sd_m * 1e3, precision=1)}"
            f" mm, GST {np.array2string(g.gst_sd_m * 1e3, precision=1)} mm, effective sample size "
            f"{np.array2string(g.n_eff, precision=0)}; sd of the mean {sd[0]:.1f} / {sd[1]:.1f} / "
            f"{sd[2]:.1f} mm.",
            "",
            "## Target fit",
            "",
            report.fit_table(self.fit, target_sd_m=self.target_sd_m),
            "",
            f"Meridian convergence {math.degrees(self.convergence_rad):.4f} deg; the grid -> NED "
            f"conversion is exact (geodetic), it differs from enu2ned with the convergence by up "
            f"to {self.grid_check_max_m * 1e3:.1f} mm (scale factor).",
            "",
            "## Targets recomputed by eq. 7.10 (table 7.2)",
            "",
            report.residual_table(self.residuals, self.targets.target_id),
            "",
            (
                "The lever arm and boresight are joined to the measured lever arm, which carries "
                "information on the AHRS attitude error: these residuals (AHRS attitude, joined "
                "calibration) show that error times the target range, as table 7.2 does."
                if self.lever_arm_check is not None
                else "With the lever arm computed from the same station these residuals equal "
                "the fit's: they check the chain of frames, not the AHRS (whose error the "
                "boresight absorbs)."
            ),
        ]
        if self.latency_bench is not None:
            parts += ["", "## Scanner latency bench (7.5.4)", ""]
            parts += [f"- {line}" for line in self.latency_bench.summary_lines()]
        if self.static_scan is not None:
            parts += ["", "## Static scan: station against GNSS/AHRS (table 7.3)", ""]
            parts += self.static_scan.report_lines()
        if self.warnings:
            parts += ["", "## Warnings", ""] + [f"- {w}" for w in self.warnings]
        return "\n".join(parts) + "\n"

    def summary_lines(self) -> list[str]:
        """Lines for the CLI."""
        c = self.calibration
        b = np.rad2deg(c.boresight_rad)
        sb = np.rad2deg(c.sd_boresight_rad)
        a = np.asarray(c.lever_arm_m) * 1e3
        sa = np.asarray(c.sd_lever_arm_m) * 1e3
        lines = [
            f"targets: {len(self.targets)}, fit RMS {self.fit.rms * 1e3:.2f} mm, sigma0 "
            f"{math.sqrt(self.fit.sigma0_sq):.2f} (chi2 p {self.fit.chi2_pvalue:.3f})",
            f"static GNSS: {self.gnss.n_used} epochs, sd of the mean "
            + "/".join(f"{v * 1e3:.1f}" for v in self.gnss.sd_ned_m)
            + " mm (N/E/D)",
            f"AHRS: {len(self.run_names)} static runs" if self.attitude else "AHRS: attitude given",
            f"boresight omega {b[0]:.4f} +/- {sb[0]:.4f}, phi {b[1]:.4f} +/- {sb[1]:.4f}, "
            f"kappa {b[2]:.4f} +/- {sb[2]:.4f} deg",
            "lever arm "
            + ", ".join(f"{v:.1f} +/- {s:.1f}" for v, s in zip(a, sa, strict=True))
            + " mm (body x y z)",
            f"target residuals (eq. 7.10) RMS 3D {self.residuals.rms_3d * 1e3:.1f} mm",
        ]
        if self.lever_arm_check is not None:
            lines.append(self._lever_arm_check_line())
        if self.static_scan is not None:
            lines.append(self.static_scan.summary())
        if self.latency_bench is not None:
            lines.append("latency bench: " + self.latency_bench.summary_lines()[0])
        lines += [f"warning: {w}" for w in self.warnings]
        lines += [f"wrote {p}" for p in self.products.values()]
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (for ``--json``); angles in degrees, lengths in metres."""
        c = self.calibration
        return {
            "project_dir": str(self.project_dir),
            "boresight_deg": np.rad2deg(c.boresight_rad).tolist(),
            "sd_boresight_deg": np.rad2deg(c.sd_boresight_rad).tolist(),
            "lever_arm_m": list(c.lever_arm_m),
            "sd_lever_arm_m": list(c.sd_lever_arm_m),
            "antenna_lever_arm_m": list(c.antenna_lever_arm_m),
            "sd_antenna_lever_arm_m": list(c.sd_antenna_lever_arm_m),
            "scanner_latency_s": c.scanner_latency_s,
            "sd_scanner_latency_s": c.sd_scanner_latency_s,
            "cov_boresight_lever_arm": self.boresight.cov.tolist(),
            "n_targets": len(self.targets),
            "fit": {
                "rms_m": self.fit.rms,
                "sigma0": math.sqrt(self.fit.sigma0_sq),
                "chi2": self.fit.chi2_statistic,
                "dof": self.fit.dof,
                "chi2_pvalue": self.fit.chi2_pvalue,
                "covariance": self.covariance_kind,
                "target_sd_m": self.target_sd_m,
            },
            "residuals": [
                {"target": n, **{k: v for k, v in r.items() if k != "id"}}
                for n, r in zip(
                    [*self.targets.target_id, "RMS"], self.residuals.rows(), strict=True
                )
            ],
            "ahrs_runs": [
                {
                    "run": name,
                    "rpy_deg": np.rad2deg(self.run_rpy_rad[i]).tolist(),
                    "sd_deg": np.rad2deg(self.run_sd_rad[i]).tolist(),
                }
                for i, name in enumerate(self.run_names)
            ],
            "rpy_nav_deg": np.rad2deg(self.rpy_nav_rad).tolist(),
            "sd_rpy_nav_deg": np.rad2deg(np.sqrt(np.diag(self.cov_rpy_nav))).tolist(),
            "rejected_runs": [r.reason for r in self.attitude.rejected] if self.attitude else [],
            "gnss": {
                "lat_deg": math.degrees(self.gnss.lat_rad),
                "lon_deg": math.degrees(self.gnss.lon_rad),
                "h_m": self.gnss.h_m,
                "sd_ned_m": self.gnss.sd_ned_m.tolist(),
                "n_used": self.gnss.n_used,
                "n_eff": self.gnss.n_eff.tolist(),
            },
            "convergence_deg": math.degrees(self.convergence_rad),
            "sources": dict(self.sources),
            "lever_arm_check": None
            if self.lever_arm_check is None
            else {
                "station_lever_arm_m": self.lever_arm_check.station_lever_arm_m.tolist(),
                "measured_lever_arm_m": self.lever_arm_check.measured_lever_arm_m.tolist(),
                "difference_m": self.lever_arm_check.difference_m.tolist(),
                "sd_difference_m": self.lever_arm_check.sd_difference_m.tolist(),
                "chi2": self.lever_arm_check.chi2,
                "pvalue": self.lever_arm_check.pvalue,
            },
            "static_scan": None if self.static_scan is None else self.static_scan.to_dict(),
            "latency_bench": None if self.latency_bench is None else self.latency_bench.to_dict(),
            "warnings": list(self.warnings),
            "products": {k: str(v) for k, v in self.products.items()},
        }


@dataclass(frozen=True, eq=False)
class StaticScanCheck:
    """Table 7.3: a static scan georeferenced by the station and by GNSS/AHRS (7.4.1).

    Attributes
    ----------
    source : str
        The GX file.
    n_points : int
        Shots with a return compared (zero shots have no point).
    n_shots : int
        Shots in the file.
    attitude_source : str
        The AHRS run logged during the scan (found from the columns' times), or what was used.
    rpy_rad : ndarray of shape (3,), rad
        Attitude used for the GNSS/AHRS cloud.
    nav_position_ned_m : ndarray of shape (3,), m
        Navigation centre used (static GNSS during the scan, minus the antenna lever arm).
    offset : CloudOffset
        Rigid offset taking the GNSS/AHRS cloud onto the station's.
    """

    source: str
    n_points: int
    n_shots: int
    attitude_source: str
    rpy_rad: Float
    nav_position_ned_m: Float
    offset: CloudOffset

    def summary(self) -> str:
        o = self.offset
        return (
            f"static scan ({self.n_points} points, attitude of {self.attitude_source}): mean "
            "offset N/E/D "
            + "/".join(f"{v * 1e2:.1f}" for v in o.mean_offset_m)
            + f" cm, RMS {o.rms_before_m * 1e2:.1f} cm before and {o.rms_after_m * 1e3:.1f} mm "
            "after the rigid fit"
        )

    def report_lines(self) -> list[str]:
        o = self.offset
        ang = np.rad2deg(np.asarray(frames.wrap_angle(o.rotation_angles_rad), dtype=np.float64))
        return [
            f"{self.n_points} points of {self.source} (of {self.n_shots} shots, zero shots have "
            f"no point); the GNSS/AHRS cloud uses the attitude of {self.attitude_source}.",
            "",
            "| dT_N (cm) | dT_E (cm) | dT_D (cm) | RMS before (cm) | RMS after (mm) |",
            "|---|---|---|---|---|",
            "| "
            + " | ".join(f"{v * 1e2:.1f}" for v in o.mean_offset_m)
            + f" | {o.rms_before_m * 1e2:.1f} | {o.rms_after_m * 1e3:.1f} |",
            "",
            "Mean offset of the station's cloud minus the GNSS/AHRS one (NED of the station); "
            "the rigid fit's rotation is "
            + ", ".join(f"{v:.4f}" for v in ang)
            + " deg (omega, phi, kappa). The offset is the calibration's and the AHRS attitude's "
            "error as a mobile cloud would carry it at these ranges.",
        ]

    def to_dict(self) -> dict[str, Any]:
        o = self.offset
        return {
            "source": self.source,
            "n_points": self.n_points,
            "n_shots": self.n_shots,
            "attitude_source": self.attitude_source,
            "rpy_deg": np.rad2deg(self.rpy_rad).tolist(),
            "mean_offset_m": o.mean_offset_m.tolist(),
            "translation_m": o.translation_m.tolist(),
            "rotation_deg": np.rad2deg(o.rotation_angles_rad).tolist(),
            "rms_before_m": o.rms_before_m,
            "rms_after_m": o.rms_after_m,
        }


def _static_scan_offset(
    path: Path,
    fit: RigidFit,
    cal: Calibration,
    fixes: GnssFixes,
    gnss: StaticGnss,
    a_ant: Float,
    rpy_station: Float,
    run_spans: list[tuple[float, float]],
    run_rpy: Float,
    run_names: list[str],
    warnings: list[str],
) -> StaticScanCheck:
    """Table 7.3 from the static scan file (see :class:`StaticScanCheck`)."""
    from mobilemap.io.gx import read_gx
    from mobilemap.timebase import datetime2gps

    if not path.is_file():
        raise ConfigError(f"{path}: static scan not found ([raw] static_scan)")
    gx = read_gx(path).data
    shots = gx.shots
    ok = ~np.asarray(shots.is_zero, dtype=bool)
    if int(np.sum(ok)) < 3:
        raise EstimationError(
            f"{path}: {int(np.sum(ok))} shots with a return, at least 3 needed for table 7.3"
        )
    xyz = np.asarray(shots.xyz_s_m, dtype=np.float64)[ok]
    t_cols = [datetime2gps(c.scan_datetime) for c in gx.columns if c.scan_datetime is not None]
    rpy = np.asarray(rpy_station, dtype=np.float64)
    att_src = "the station's attitude"
    r_ant = np.zeros(3)
    if t_cols:
        t0, t1 = min(t_cols), max(t_cols) + 1.0  # header times are whole seconds
        # the run logged during the scan, else the station's attitude (said so)
        hit = [k for k, (a, b) in enumerate(run_spans) if a - 1.0 <= t0 and t1 <= b + 1.0]
        if hit:
            rpy = np.asarray(run_rpy[hit[0]], dtype=np.float64)
            att_src = f"AHRS run {run_names[hit[0]]}"
        elif run_spans:
            warnings.append(
                f"{path.name}: no static AHRS run covers the scan ({t0:.0f}-{t1:.0f} GPS s); "
                "its GNSS/AHRS cloud uses the station's averaged attitude"
            )
        # static GNSS during the scan, about the station origin
        sel = (fixes.t_gps_s >= t0) & (fixes.t_gps_s <= t1) & np.isfinite(fixes.lat_rad)
        if np.any(sel):
            n, e, d = frames.geodetic2ned(
                fixes.lat_rad[sel],
                fixes.lon_rad[sel],
                fixes.h_m[sel],
                gnss.lat_rad,
                gnss.lon_rad,
                gnss.h_m,
            )
            r_ant = np.array([np.mean(n), np.mean(e), np.mean(d)])
    r_nav = r_ant - frames.rpy2dcm(rpy) @ a_ant
    station = xyz @ fit.rotation.T + fit.translation
    computed = scanner2nav(xyz, r_nav, rpy, cal)
    return StaticScanCheck(
        source=path.name,
        n_points=int(xyz.shape[0]),
        n_shots=len(shots),
        attitude_source=att_src,
        rpy_rad=rpy,
        nav_position_ned_m=r_nav,
        offset=cloud_offset(station, computed),
    )


# --- the step -------------------------------------------------------------------------------


def _options(cfg: ProjectConfig, name: str) -> dict[str, Any]:
    opt = cfg.options.get(name, {})
    if not isinstance(opt, dict):
        raise ConfigError(f"project.toml: [options.{name}] must be a table, found {opt!r}")
    return opt


def _triple(v: Any, what: str) -> Float:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{what}: expected 3 finite numbers (or one), found {v!r}")
    return a


def _measured_lever_arm(
    opt: dict[str, Any], value: ArrayLike | None, sd: ArrayLike | float | None
) -> tuple[Float, Float, str] | None:
    """The tacheometer-measured scanner lever arm, its sd and where it came from, if any."""
    if value is not None:
        a, src = _triple(value, "scanner_lever_arm_m"), "argument"
    elif "scanner_lever_arm_m" in opt:
        a = _triple(opt["scanner_lever_arm_m"], "[options.calibration] scanner_lever_arm_m")
        src = "options.calibration"
    else:
        return None
    sd_a = _triple(
        sd if sd is not None else opt.get("sd_scanner_lever_arm_m", DEFAULT_ANTENNA_SD_M),
        "sd_scanner_lever_arm_m",
    )
    if np.any(sd_a <= 0):
        raise ConfigError(f"sd_scanner_lever_arm_m must be positive, found {sd_a.tolist()}")
    return a, sd_a, src


def _prior_calibration(cfg: ProjectConfig, root: Path) -> tuple[Calibration | None, str]:
    if cfg.calibration.source == "file" and cfg.calibration.path:
        p = cfg.resolve(cfg.calibration.path, root)
        if p.is_file():
            from mobilemap.io.calibration_toml import read_calibration_toml

            return read_calibration_toml(p), str(
                p.relative_to(root) if p.is_relative_to(root) else p
            )
    return None, ""


def _latency(
    cfg: ProjectConfig, root: Path, prior: Calibration | None, prior_name: str
) -> tuple[float, float, str]:
    opt = _options(cfg, "calibration")
    if "scanner_latency_s" in opt:
        sd = float(opt.get("sd_scanner_latency_s", Calibration().sd_scanner_latency_s))
        return float(opt["scanner_latency_s"]), sd, "options.calibration"
    sync = _options(cfg, "sync")
    if "latency_s" in sync:
        sd = float(sync.get("sd_latency_s", Calibration().sd_scanner_latency_s))
        return float(sync["latency_s"]), sd, "options.sync"
    if prior is not None:
        return prior.scanner_latency_s, prior.sd_scanner_latency_s, prior_name
    p = root / "products" / "calibration.toml"
    if p.is_file():
        from mobilemap.io.calibration_toml import read_calibration_toml

        cal = read_calibration_toml(p)
        return cal.scanner_latency_s, cal.sd_scanner_latency_s, "products/calibration.toml"
    d = Calibration()
    return d.scanner_latency_s, d.sd_scanner_latency_s, "default"


def _read_gnss(cfg: ProjectConfig, root: Path) -> GnssFixes:
    if not cfg.raw.rtk:
        raise ConfigError(f"{root / 'project.toml'}: [raw] rtk (the static GNSS log) is missing")
    p = cfg.resolve(cfg.raw.rtk, root)
    if not p.is_file():
        raise ConfigError(f"{p}: static GNSS log not found ([raw] rtk)")
    fmt = cfg.sensors.rtk.format if cfg.sensors.rtk is not None else "nmea"
    if fmt == "ubx" or p.suffix.lower() == ".ubx":
        from mobilemap.io.ubx import read_ubx

        return read_ubx(p, week=cfg.gps_week, on_error="warn").data
    if fmt not in ("nmea",):
        raise ConfigError(f"{p}: static GNSS format {fmt!r} not supported here (nmea or ubx)")
    from mobilemap.io.nmea import read_nmea

    return read_nmea(p, on_error="warn").data


def _crs2geodetic(
    cfg: ProjectConfig, xyz: Float, undulation_m: float | None
) -> tuple[Float, Float, Float]:
    import pyproj

    tr = pyproj.Transformer.from_crs(cfg.crs.output, "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(xyz[:, 0], xyz[:, 1])
    h = xyz[:, 2].copy()
    if cfg.crs.height == "orthometric":
        if undulation_m is None or not math.isfinite(undulation_m):
            raise ConfigError(
                "targets have orthometric heights ([crs] height) but the GNSS log gives no geoid "
                "undulation to make them ellipsoidal"
            )
        h = h + undulation_m
    return (
        np.deg2rad(np.asarray(lat, dtype=np.float64)),
        np.deg2rad(np.asarray(lon, dtype=np.float64)),
        np.asarray(h, dtype=np.float64),
    )


def run_calibration(
    project_dir: str | Path,
    *,
    weighting: Literal["inverse_variance", "inverse_sd"] = "inverse_variance",
    target_sd_m: float | None = None,
    antenna_lever_arm_m: ArrayLike | None = None,
    sd_antenna_lever_arm_m: ArrayLike | float | None = None,
    scanner_lever_arm_m: ArrayLike | None = None,
    sd_scanner_lever_arm_m: ArrayLike | float | None = None,
    nav_attitude_rad: ArrayLike | None = None,
    sd_nav_attitude_rad: ArrayLike | float | None = None,
    ahrs_settle_s: float | None = None,
    reject_outliers: bool = True,
    plot: bool = False,
    write: bool = True,
) -> CalibrationResult:
    """Calibrate the platform from a calibration station's project folder (thesis 7.4).

    Parameters
    ----------
    project_dir : path
        Folder with ``project.toml``.
    weighting : {"inverse_variance", "inverse_sd"}
        Weights of the static AHRS runs (``inverse_sd`` is table 7.1's).
    target_sd_m : float, optional
        sd of a scanner-frame target coordinate, m (see the module docstring for the default).
    antenna_lever_arm_m : array_like of shape (3,), m, optional
        Measured GNSS antenna lever arm in b (overrides the project's).
    sd_antenna_lever_arm_m : float or array_like of shape (3,), m, optional
        Its sd (default ``[options.calibration] sd_antenna_lever_arm_m`` or 1 mm).
    scanner_lever_arm_m : array_like of shape (3,), m, optional
        Scanner lever arm measured in b (tacheometer, 7.7.1), joined to the station's
        (overrides ``[options.calibration] scanner_lever_arm_m``).
    sd_scanner_lever_arm_m : float or array_like of shape (3,), m, optional
        Its sd (default ``[options.calibration] sd_scanner_lever_arm_m`` or 1 mm).
    nav_attitude_rad : array_like of shape (3,), rad, optional
        Body attitude at the station known from elsewhere (replaces the AHRS runs).
    sd_nav_attitude_rad : float or array_like of shape (3,), rad, optional
        Its sd (default 0).
    ahrs_settle_s : float, optional
        Seconds dropped at the start of each AHRS run (default ``[options.calibration]
        ahrs_settle_s`` or 10 s).
    reject_outliers : bool
        Robust rejection of AHRS run values (:func:`average_attitude_runs`).
    plot : bool
        Also write ``products/calibration.png``.
    write : bool
        Write ``products/calibration.toml`` and ``products/calibration-report.md``.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ConfigError
        Missing file or setting (e.g. no antenna lever arm).
    ParseError
        Malformed targets file.
    EstimationError
        Degenerate geometry (fewer than 3 targets, collinear targets, opposite-handed frames),
        no static AHRS run, no valid GNSS fix; the message names the file.
    """
    root = Path(project_dir)
    cfg = load_project(root)
    opt = _options(cfg, "calibration")
    warnings: list[str] = []
    sources: dict[str, str] = {}
    prior, prior_name = _prior_calibration(cfg, root)

    # targets
    t_rel = cfg.raw.targets or (
        cfg.calibration.path if cfg.calibration.source == "targets" else None
    )
    if not t_rel:
        raise ConfigError(f"{root / 'project.toml'}: no targets file ([raw] targets)")
    t_path = cfg.resolve(t_rel, root)
    if not t_path.is_file():
        raise ConfigError(f"{t_path}: targets file not found")
    targets = read_targets_csv(t_path)

    # static GNSS: the station frame is NED at the mean antenna position
    fixes = _read_gnss(cfg, root)
    gnss = static_gnss_mean(fixes)
    if gnss.quality != FixQuality.RTK_FIXED:
        warnings.append(
            f"static GNSS has no RTK fixed epoch; averaged {FixQuality(gnss.quality).name} fixes"
        )
    und = fixes.undulation_m
    und_mean = float(np.nanmean(und)) if np.any(np.isfinite(und)) else None
    lat, lon, h = _crs2geodetic(cfg, targets.xyz_crs_m, und_mean)
    n, e, d = frames.geodetic2ned(lat, lon, h, gnss.lat_rad, gnss.lon_rad, gnss.h_m)
    known_ned = np.column_stack([n, e, d])
    gamma = float(frames.meridian_convergence(cfg.crs.output, gnss.lon_rad, gnss.lat_rad))
    # the grid route of enu2ned (convergence only) against the exact one, about the centroid
    c_grid = targets.xyz_crs_m - targets.xyz_crs_m.mean(axis=0)
    approx = enu2ned(c_grid, convergence_rad=gamma)
    grid_check = float(np.max(np.abs(approx - (known_ned - known_ned.mean(axis=0)))))

    # target weights
    if target_sd_m is not None:
        sd_s = np.full(len(targets), float(target_sd_m))
        sources["target_sd"] = "argument"
    elif "target_sd_m" in opt:
        sd_s = np.full(len(targets), float(opt["target_sd_m"]))
        sources["target_sd"] = "options.calibration"
    elif np.all(np.isfinite(targets.sd_s_m)) and len(targets):
        sd_s = targets.sd_s_m
        sources["target_sd"] = "targets file"
    else:
        sd_s = np.full(len(targets), DEFAULT_TARGET_SD_M)
        sources["target_sd"] = "default"
    if "known_sd_m" in opt:
        sd_k = np.full(len(targets), float(opt["known_sd_m"]))
    else:
        sd_k = np.where(np.isfinite(targets.sd_known_m), targets.sd_known_m, 0.0)
    var = sd_s**2 + sd_k**2
    if np.any(~np.isfinite(var)) or np.any(var <= 0):
        raise ConfigError(f"{t_path}: target sd must be positive, found {sd_s!r}")
    try:
        fit = fit_rigid_transform(targets.xyz_s_m, known_ned, weights=1.0 / var)
    except EstimationError as exc:
        raise EstimationError(f"{t_path}: {exc}") from exc
    kind: Literal["apriori", "aposteriori"] = "apriori"
    if not fit.chi2_passed() and fit.sigma0_sq > 1.0:
        kind = "aposteriori"
        warnings.append(
            f"target fit sigma0 {math.sqrt(fit.sigma0_sq):.2f} fails the chi-square test: the "
            "target sd is too small; the a posteriori covariance is used"
        )

    # attitude of the body at the station
    run_rpy = np.zeros((0, 3))
    run_sd = np.zeros((0, 3))
    run_names: list[str] = []
    run_spans: list[tuple[float, float]] = []
    attitude: AttitudeAverage | None = None
    if nav_attitude_rad is not None:
        rpy = _triple(nav_attitude_rad, "nav_attitude_rad")
        sda = _triple(0.0 if sd_nav_attitude_rad is None else sd_nav_attitude_rad, "sd")
        cov_rpy = np.diag(sda**2)
        sources["attitude"] = "argument"
    else:
        from mobilemap.io.ahrs440 import read_ahrs440

        runs = list(cfg.raw.ahrs_runs) or ([cfg.raw.ahrs] if cfg.raw.ahrs else [])
        if not runs:
            raise ConfigError(
                f"{root / 'project.toml'}: no static AHRS run ([raw] ahrs_runs or ahrs)"
            )
        settle = float(
            ahrs_settle_s
            if ahrs_settle_s is not None
            else opt.get("ahrs_settle_s", DEFAULT_AHRS_SETTLE_S)
        )
        means, sds = [], []
        for rel in runs:
            p = cfg.resolve(rel, root)
            if not p.is_file():
                raise ConfigError(f"{p}: static AHRS run not found ([raw] ahrs_runs)")
            sol = read_ahrs440(p, week=cfg.gps_week, on_error="warn").data.solution
            if len(sol):
                run_spans.append((float(sol.t_gps_s[0]), float(sol.t_gps_s[-1])))
            try:
                m_k, s_k, _ = run_mean_attitude(sol.t_gps_s, sol.rpy_rad, settle_s=settle)
            except EstimationError as exc:
                raise EstimationError(f"{p}: {exc}") from exc
            means.append(m_k)
            sds.append(s_k)
            run_names.append(Path(rel).stem)
        run_rpy, run_sd = np.asarray(means), np.asarray(sds)
        attitude = average_attitude_runs(
            run_rpy, run_sd, weighting=weighting, reject_outliers=reject_outliers
        )
        rpy = attitude.mean_rad
        cov_rpy = attitude_covariance(
            run_rpy,
            attitude,
            prior_run_sd_rad=np.deg2rad(
                _triple(opt.get("ahrs_run_sd_deg", DEFAULT_AHRS_RUN_SD_DEG), "ahrs_run_sd_deg")
            ),
            prior_runs=float(opt.get("ahrs_prior_runs", DEFAULT_AHRS_PRIOR_RUNS)),
        )
        if len(runs) == 1:
            warnings.append(
                "a single static AHRS run: its sd is the only attitude uncertainty (thesis 7.4 "
                "re-initialises the AHRS several times)"
            )
        sources["attitude"] = f"{len(runs)} static AHRS runs"
        warnings += [f"AHRS {r.reason}" for r in attitude.rejected]

    # antenna lever arm (measured: the nav centre is observed by neither sensor)
    if antenna_lever_arm_m is not None:
        a_ant = _triple(antenna_lever_arm_m, "antenna_lever_arm_m")
        sources["antenna_lever_arm"] = "argument"
        sd_ant_default = opt.get("sd_antenna_lever_arm_m", DEFAULT_ANTENNA_SD_M)
    elif "antenna_lever_arm_m" in opt:
        a_ant = _triple(opt["antenna_lever_arm_m"], "[options.calibration] antenna_lever_arm_m")
        sources["antenna_lever_arm"] = "options.calibration"
        sd_ant_default = opt.get("sd_antenna_lever_arm_m", DEFAULT_ANTENNA_SD_M)
    elif prior is not None:
        a_ant = np.asarray(prior.antenna_lever_arm_m, dtype=np.float64)
        sources["antenna_lever_arm"] = prior_name
        sd_ant_default = prior.sd_antenna_lever_arm_m
    else:
        raise ConfigError(
            f"{root / 'project.toml'}: the GNSS antenna lever arm is unknown. The station gives "
            "only the scanner-antenna vector (the AHRS centre is seen by neither the GNSS nor the "
            "scanner): measure the antenna lever arm (tacheometer, thesis 7.7.1) and set "
            "[options.calibration] antenna_lever_arm_m = [x, y, z] (body frame, m)"
        )
    sd_ant = _triple(
        sd_antenna_lever_arm_m if sd_antenna_lever_arm_m is not None else sd_ant_default,
        "sd_antenna_lever_arm_m",
    )
    cov_ant = np.diag(sd_ant**2)

    # boresight and the scanner -> antenna vector, then the lever arm from the nav centre
    try:
        b0 = boresight_from_fit(fit, np.zeros(3), gnss.cov_ned_m2, rpy, cov_rpy, kind=kind)
    except EstimationError as exc:
        raise EstimationError(f"{t_path}: {exc}") from exc
    cov = b0.cov.copy()
    cov_rv = b0.cov_rotvec.copy()
    cov[3:, 3:] += cov_ant
    cov_rv[3:, 3:] += cov_ant
    bres = dataclasses.replace(b0, lever_arm_m=b0.lever_arm_m + a_ant, cov=cov, cov_rotvec=cov_rv)
    join = None
    meas = _measured_lever_arm(opt, scanner_lever_arm_m, sd_scanner_lever_arm_m)
    if meas is not None:
        join = join_measured_lever_arm(bres, meas[0], np.diag(meas[1] ** 2))
        bres = join.result
        sources["lever_arm"] = f"measured ({meas[2]}) joined to the station"
        if not join.passed():
            warnings.append(
                "measured scanner lever arm and the station's differ by "
                + "/".join(f"{v * 1e3:.1f}" for v in join.difference_m)
                + f" mm (chi2 {join.chi2:.1f}, p {join.pvalue:.2g}): check the measurement "
                "(point measured, body axes) and the targets"
            )
    else:
        sources["lever_arm"] = "station (eq. 7.8)"
    bench = None
    if cfg.raw.latency_bench is not None and "scanner_latency_s" not in opt:
        bench = run_latency_bench(
            cfg, root, plot_path=root / "products" / "latency_bench.png" if plot else None
        )
        lat_s, sd_lat_s = bench.latency_s, bench.sd_latency_s
        sources["latency"] = "latency bench (7.5.4)"
        warnings += [f"latency bench: {w}" for w in bench.warnings]
    else:
        lat_s, sd_lat_s, sources["latency"] = _latency(cfg, root, prior, prior_name)
    base = dataclasses.replace(
        prior if prior is not None else Calibration(),
        antenna_lever_arm_m=(float(a_ant[0]), float(a_ant[1]), float(a_ant[2])),
        sd_antenna_lever_arm_m=(float(sd_ant[0]), float(sd_ant[1]), float(sd_ant[2])),
        scanner_latency_s=lat_s,
        sd_scanner_latency_s=sd_lat_s,
    )
    cal = bres.to_calibration(base)

    # validation: the targets recomputed by eq. 7.10 from the nav centre
    r_nav = -frames.rpy2dcm(rpy) @ a_ant
    res = target_residuals(
        targets.xyz_s_m, known_ned, r_nav, rpy, cal, target_id=np.arange(len(targets))
    )

    static = None
    if cfg.raw.static_scan:
        static = _static_scan_offset(
            cfg.resolve(cfg.raw.static_scan, root),
            fit,
            cal,
            fixes,
            gnss,
            a_ant,
            rpy,
            run_spans if len(run_spans) == len(run_rpy) else [],
            run_rpy,
            run_names,
            warnings,
        )

    result = CalibrationResult(
        project_dir=root,
        calibration=cal,
        boresight=bres,
        fit=fit,
        targets=targets,
        known_ned_m=known_ned,
        gnss=gnss,
        run_rpy_rad=run_rpy,
        run_sd_rad=run_sd,
        run_names=run_names,
        attitude=attitude,
        rpy_nav_rad=np.asarray(rpy, dtype=np.float64),
        cov_rpy_nav=np.asarray(cov_rpy, dtype=np.float64),
        nav_position_ned_m=np.asarray(r_nav, dtype=np.float64),
        residuals=res,
        convergence_rad=gamma,
        grid_check_max_m=grid_check,
        target_sd_m=float(np.sqrt(np.mean(sd_s**2))),
        covariance_kind=kind,
        sources=sources,
        warnings=warnings,
        lever_arm_check=join,
        static_scan=static,
        latency_bench=bench,
    )
    if bench is not None:
        result.products.update({f"latency_{k}": v for k, v in bench.products.items()})
    if write or plot:
        out = root / "products"
        out.mkdir(parents=True, exist_ok=True)
    if write:
        from mobilemap.io.calibration_toml import write_calibration_toml

        p_cal = root / "products" / "calibration.toml"
        write_calibration_toml(
            p_cal,
            cal,
            comment=(
                f"computed by mobilemap calibrate (thesis 7.4) from {len(targets)} targets, "
                f"{gnss.n_used} static GNSS epochs and "
                f"{sources['attitude']}; antenna lever arm from {sources['antenna_lever_arm']}, "
                f"latency from {sources['latency']}"
            ),
        )
        result.products["calibration"] = p_cal
        p_rep = root / "products" / "calibration-report.md"
        p_rep.write_text(result.report_markdown(), encoding="utf-8")
        result.products["report"] = p_rep
    if plot:
        from mobilemap.calib.report import plot_calibration

        fig = plot_calibration(
            res, targets.target_id, known_ned, fit.translation, run_rpy, run_sd, attitude
        )
        p_png = root / "products" / "calibration.png"
        fig.savefig(p_png, dpi=100)
        result.products["plot"] = p_png
    return result
