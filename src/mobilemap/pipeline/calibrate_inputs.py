"""Inputs of the calibrate step (thesis 7.4): the station's files and options, read and reduced.

- ``raw/targets.csv``: :func:`read_targets_csv` -> :class:`TargetObservations`;
- the static GNSS log: :func:`static_gnss_mean` -> :class:`StaticGnss` (mean antenna position,
  batch-means standard error);
- the static AHRS runs: :func:`run_mean_attitude` (circular mean and sd of one run) and
  :func:`attitude_covariance` (covariance of their weighted mean);
- the project's ``[options.calibration]``, the prior calibration file, the scanner latency, the
  GNSS log and the CRS -> geodetic conversion of the known coordinates (private helpers of
  :func:`mobilemap.pipeline.calibrate_step.run_calibration`).

The defaults (``DEFAULT_*``) are the a priori accuracies the step falls back on; see
:mod:`mobilemap.pipeline.calibrate_step` for the order in which the sources are tried.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.calib.attitude_average import AttitudeAverage
from mobilemap.errors import ConfigError, EstimationError, ParseError
from mobilemap.project import ProjectConfig, resolve_scanner_latency
from mobilemap.records import Calibration, FixQuality, GnssFixes

__all__ = [
    "DEFAULT_AHRS_PRIOR_RUNS",
    "DEFAULT_AHRS_RUN_SD_DEG",
    "DEFAULT_AHRS_SETTLE_S",
    "DEFAULT_ANTENNA_SD_M",
    "DEFAULT_GNSS_BATCHES",
    "DEFAULT_TARGET_SD_M",
    "StaticGnss",
    "TargetObservations",
    "attitude_covariance",
    "read_targets_csv",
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


# --- project options and files --------------------------------------------------------------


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
    from mobilemap.io.calibration_toml import read_calibration_toml

    files: list[tuple[str, Callable[[], Calibration]]] = []
    if prior is not None:
        files.append((prior_name, lambda: prior))
    p = root / "products" / "calibration.toml"
    if p.is_file():
        files.append(("products/calibration.toml", lambda: read_calibration_toml(p)))
    return resolve_scanner_latency(cfg, files)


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
