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

import dataclasses
import math
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from mobilemap import frames
from mobilemap.calib.attitude_average import AttitudeAverage, average_attitude_runs
from mobilemap.calib.boresight import boresight_from_fit, enu2ned
from mobilemap.calib.lever_arm import join_measured_lever_arm
from mobilemap.calib.rigid import fit_rigid_transform
from mobilemap.calib.validation import target_residuals
from mobilemap.errors import ConfigError, EstimationError
from mobilemap.pipeline.calibrate_inputs import (
    _TARGET_COLUMNS as _TARGET_COLUMNS,
)
from mobilemap.pipeline.calibrate_inputs import (
    DEFAULT_AHRS_PRIOR_RUNS,
    DEFAULT_AHRS_RUN_SD_DEG,
    DEFAULT_AHRS_SETTLE_S,
    DEFAULT_ANTENNA_SD_M,
    DEFAULT_TARGET_SD_M,
    StaticGnss,
    TargetObservations,
    _crs2geodetic,
    _latency,
    _measured_lever_arm,
    _prior_calibration,
    _read_gnss,
    _triple,
    attitude_covariance,
    read_targets_csv,
    run_mean_attitude,
    static_gnss_mean,
)
from mobilemap.pipeline.calibrate_inputs import (
    DEFAULT_GNSS_BATCHES as DEFAULT_GNSS_BATCHES,
)
from mobilemap.pipeline.calibrate_inputs import (
    Float as Float,
)
from mobilemap.pipeline.calibrate_result import CalibrationResult, _static_scan_offset
from mobilemap.pipeline.calibrate_result import (
    StaticScanCheck as StaticScanCheck,
)
from mobilemap.pipeline.latency_step import run_latency_bench
from mobilemap.project import load_project
from mobilemap.records import Calibration, FixQuality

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


# --- the step -------------------------------------------------------------------------------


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
    reject_outliers: bool | None = None,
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
    reject_outliers : bool, optional
        Robust rejection of AHRS run values (:func:`average_attitude_runs`); default
        ``[options.calibration] ahrs_reject_outliers`` (true). Table 7.1 keeps all eight runs:
        ``ahrs_reject_outliers = false`` with ``--weighting inverse_sd``.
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
    opt = cfg.stage_options("calibration")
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
        # table 7.1 keeps all runs: [options.calibration] ahrs_reject_outliers = false
        reject = (
            opt.get("ahrs_reject_outliers", True) if reject_outliers is None else reject_outliers
        )
        if not isinstance(reject, bool):
            raise ConfigError(
                f"project.toml: [options.calibration] ahrs_reject_outliers must be true or false,"
                f" found {reject!r}"
            )
        attitude = average_attitude_runs(
            run_rpy, run_sd, weighting=weighting, reject_outliers=reject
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
        if static is not None:
            from mobilemap.calib.report import plot_static_scan

            o = static.offset
            fig = plot_static_scan(
                static.sample_station_ned_m,
                static.sample_computed_ned_m,
                title="static scan (fig. 7.7): mean offset "
                + "/".join(f"{v * 1e2:.1f}" for v in o.mean_offset_m)
                + f" cm N/E/D, RMS {o.rms_before_m * 1e2:.1f} cm",
            )
            p_scan = root / "products" / "static_scan.png"
            fig.savefig(p_scan, dpi=100)
            result.products["static_scan_plot"] = p_scan
    return result
