"""Pipeline step "calibrate": a calibration station's files -> ``products/calibration.toml``.

Thesis 7.4: the platform stands still where the scanner sees targets of known coordinates, the
RTK receiver logs static fixes and the AHRS is re-initialised several times.
:func:`run_calibration` reads ``[raw] targets`` (:mod:`mobilemap.io.targets_csv`), the static GNSS
log ``[raw] rtk`` (nmea or ubx), the static AHRS runs ``[raw] ahrs_runs`` (else ``[raw] ahrs``),
the optional static scan ``[raw] static_scan`` (table 7.3) and latency bench
``[raw.latency_bench]`` (7.5.4), calls :func:`mobilemap.calib.station.calibrate_station` (the
method and the precedence of the options are documented there) and writes
``products/calibration.toml``, ``calibration-report.md`` and the figures; with ``[raw]
photo_targets`` and ``[raw] camera``, the camera mounting (:mod:`.calibrate_camera`, 11.3).

The antenna lever arm has to be measured (the station fixes only the scanner -> antenna vector):
the ``antenna_lever_arm_m`` argument, ``[options.calibration] antenna_lever_arm_m``, or the
calibration file the project names. The scanner latency ([time]): ``[options.calibration]
scanner_latency_s, sd_scanner_latency_s``; ``[options.sync] latency_s, sd_latency_s``; the latency
bench; the calibration file the project names; the defaults of
:class:`mobilemap.records.Calibration` (0.015 s, sd 0.005 s, thesis 7.5.2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

from numpy.typing import ArrayLike

from mobilemap.calib.station import calibrate_station
from mobilemap.calib.station_result import CalibrationResult
from mobilemap.errors import ConfigError
from mobilemap.io.ahrs440 import read_ahrs440
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.gx import read_gx
from mobilemap.io.report import OnError
from mobilemap.pipeline import products
from mobilemap.pipeline.calibrate_camera import calibrate_camera
from mobilemap.pipeline.calibrate_inputs import gnss_reader, station_latency, targets_reader
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.latency_step import run_latency_bench
from mobilemap.records import AhrsSolution
from mobilemap.timebase import datetime2gps

__all__ = ["run_calibration"]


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
    inputs: ProjectInputs | None = None,
    on_error: OnError = "raise",
    allow_outside_paths: bool = False,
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
    inputs : ProjectInputs, optional
        The inputs of a whole run (default: loaded from ``project_dir`` with ``on_error``).
    on_error : {"raise", "warn", "skip"}
        The readers' policy when ``inputs`` is not given (a run passes its own).
    allow_outside_paths : bool
        Accept ``project.toml`` paths outside the project folder (when ``inputs`` is not given).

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
    if inputs is None:
        inputs = ProjectInputs.load(project_dir, on_error, allow_outside_paths=allow_outside_paths)
    root, cfg = inputs.root, inputs.cfg
    opt = inputs.options("calibration")
    where = str(root / "project.toml")
    prior, prior_name = None, ""
    cal_src = inputs.setting("calibration")
    if cal_src.source == "file" and inputs.has("calibration.path"):
        p = inputs.paths["calibration.path"]
        if p.is_file():
            prior, prior_name = (
                read_calibration_toml(inputs.path("calibration.path")),
                inputs.rel(p),
            )
    t_key = "targets" if inputs.has("targets") else None
    if t_key is None and cal_src.source == "targets" and inputs.has("calibration.path"):
        t_key = "calibration.path"
    if t_key is None:
        raise ConfigError(f"{where}: no targets file ([raw] targets)")
    targets = inputs.read(t_key, targets_reader)
    fixes = inputs.read("rtk", gnss_reader(inputs), need="GNSS fixes")
    runs: list[tuple[str, AhrsSolution]] = []
    if nav_attitude_rad is None:
        keys = [f"ahrs_runs.{i}" for i in range(len(cfg.raw.ahrs_runs))] or (
            ["ahrs"] if inputs.has("ahrs") else []
        )
        week = inputs.setting("gps_week")
        for k in keys:
            d = inputs.read(k, read_ahrs440, need="AHRS440 packets", week=week)
            runs.append((inputs.paths[k].stem, d.solution))
    warnings: list[str] = []
    bench = None
    if cfg.raw.latency_bench is not None and "scanner_latency_s" not in opt:
        png = root / "products" / "latency_bench.png" if plot else None
        bench = run_latency_bench(inputs, plot_path=png, on_error=inputs.on_error)
        latency = (bench.latency_s, bench.sd_latency_s, "latency bench (7.5.4)")
        warnings += [f"latency bench: {w}" for w in bench.warnings]
    else:
        latency = station_latency(inputs, prior, prior_name)
    static = None
    if inputs.has("static_scan"):
        gx = inputs.read("static_scan", read_gx, need="GX records")
        t_cols = [datetime2gps(c.scan_datetime) for c in gx.columns if c.scan_datetime]
        static = (inputs.paths["static_scan"].name, gx.shots, t_cols)
    result = calibrate_station(
        targets,
        fixes,
        crs_output=inputs.setting("crs").output,
        height=inputs.setting("crs").height,
        runs=runs,
        latency=latency,
        opt=opt,
        prior=prior,
        prior_name=prior_name,
        static_scan=static,
        weighting=weighting,
        target_sd_m=target_sd_m,
        antenna_lever_arm_m=antenna_lever_arm_m,
        sd_antenna_lever_arm_m=sd_antenna_lever_arm_m,
        scanner_lever_arm_m=scanner_lever_arm_m,
        sd_scanner_lever_arm_m=sd_scanner_lever_arm_m,
        nav_attitude_rad=nav_attitude_rad,
        sd_nav_attitude_rad=sd_nav_attitude_rad,
        ahrs_settle_s=ahrs_settle_s,
        reject_outliers=(
            opt.get("ahrs_reject_outliers", True) if reject_outliers is None else reject_outliers
        ),
        where=where,
    )
    result = dataclasses.replace(
        result, project_dir=root, latency_bench=bench, warnings=warnings + result.warnings
    )
    result = calibrate_camera(inputs, result, fixes)
    if bench is not None:
        result.products.update({f"latency_{k}": v for k, v in bench.products.items()})
    cal, sources, gnss, res = result.calibration, result.sources, result.gnss, result.residuals
    fit, attitude = result.fit, result.attitude
    run_rpy, run_sd, known_ned = result.run_rpy_rad, result.run_sd_rad, result.known_ned_m
    if write or plot:
        out = root / "products"
        out.mkdir(parents=True, exist_ok=True)
    if write:
        p_cal = products.write_calibration(
            root / "products" / products.CALIBRATION,
            cal,
            (
                f"computed by mobilemap calibrate (thesis 7.4) from {len(targets)} targets, "
                f"{gnss.n_used} static GNSS epochs and "
                f"{sources['attitude']}; antenna lever arm from {sources['antenna_lever_arm']}, "
                f"latency from {sources['latency']}"
            ),
        )
        result.products["calibration"] = p_cal
        p_rep = products.write_text(
            root / "products" / "calibration-report.md", result.report_markdown()
        )
        result.products["report"] = p_rep
    if plot:
        from mobilemap.calib.report import plot_calibration

        fig = plot_calibration(
            res, targets.target_id, known_ned, fit.translation, run_rpy, run_sd, attitude
        )
        p_png = root / "products" / "calibration.png"
        fig.savefig(p_png, dpi=100)
        result.products["plot"] = p_png
        if result.static_scan is not None:
            from mobilemap.calib.report import plot_static_scan

            scan = result.static_scan
            o = scan.offset
            fig = plot_static_scan(
                scan.sample_station_ned_m,
                scan.sample_computed_ned_m,
                title="static scan (fig. 7.7): mean offset "
                + "/".join(f"{v * 1e2:.1f}" for v in o.mean_offset_m)
                + f" cm N/E/D, RMS {o.rms_before_m * 1e2:.1f} cm",
            )
            p_scan = root / "products" / "static_scan.png"
            fig.savefig(p_scan, dpi=100)
            result.products["static_scan_plot"] = p_scan
    return result
