"""The synchronisation step: project files -> ``products/shots.npz`` (thesis 7.5, DESIGN.md 7).

:func:`run_sync` reads the project's scanner capture and AHRS log, fits the laptop clock
(:mod:`mobilemap.sync.clock`), decodes every announced ``.bin`` file in announcement order with
``shot_id`` running across files, checks the file markers' columns against the horizontal-angle
jumps (:mod:`mobilemap.sync.columns`), time-stamps every shot (:mod:`mobilemap.sync.shots`) and
writes ``products/shots.npz`` (and ``products/sync.png`` when asked). When the project has
photos, their GPS times (thesis 11.2: file times or EXIF, :mod:`mobilemap.pipeline.photo_step`)
go to ``products/photos.csv`` on the same clock fit.

Option sources, first found wins:

- latency (announcement after the pair's last shot): :func:`mobilemap.project.
  resolve_scanner_latency`, the one table of precedence (the arguments; ``[options.calibration]
  scanner_latency_s``; ``[options.sync] latency_s``; ``[time]`` of ``products/calibration.toml``,
  else of the calibration file the project names; the thesis' default 0.015 s, sd 2.9 ms).
- AHRS logger delay (after the packet's last byte; the wire time is computed from the packet
  size and ``[sensors.ahrs] baud``): ``ahrs_logger_delay_s`` argument; ``[options.sync]
  ahrs_logger_delay_s, sd_ahrs_logger_delay_s``; default :data:`DEFAULT_LOGGER_DELAY_S`.
- laptop clock: ``clock_source`` argument or ``[options.sync] clock_source`` ("auto", "ahrs",
  "zda"), the RTK link's delays: :mod:`mobilemap.pipeline.clock_step`.
- rotation between columns, in shot periods: ``turn_periods`` argument or
  ``[options.sync] turn_periods``; default 1 (7.5.2).

``products/shots.npz`` is the saved :class:`~mobilemap.records.ScanShots`, one row per shot in
stream order (zero shots included: ``range_m`` 0), every field of the container
(``ScanShots.load`` reads it back). ``products/sync.json`` holds the scalars of the timing and the
clock model: ``latency_s``, ``sd_latency_s``, ``shot_period_s``, ``sd_shot_period_s``,
``turn_periods``, ``pauses_gps_s`` (P, 2), ``clock_offset_s``, ``clock_drift``,
``clock_t_ref_pc_s``, ``clock_cov`` (2, 2), ``clock_residual_rms_s``.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np

from mobilemap.errors import ConfigError, EstimationError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.report import OnError, check_on_error
from mobilemap.pipeline import products
from mobilemap.pipeline.clock_step import laptop_clock
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.photo_step import photo_times
from mobilemap.pipeline.sync_parts import decode_and_time
from mobilemap.pipeline.sync_result import SyncResult, timing_warnings
from mobilemap.project import resolve_scanner_latency
from mobilemap.sync.columns import ColumnCheck, check_columns, split_columns

__all__ = ["SyncResult", "run_sync"]


def _latency(
    inputs: ProjectInputs, latency_s: float | None, sd_latency_s: float | None
) -> tuple[float, float, str]:
    # the settings read go into the cache key; the precedence is resolve_scanner_latency's
    inputs.options("calibration")
    inputs.options("sync")
    paths = [inputs.product(products.CALIBRATION)]
    cal_src = inputs.setting("calibration")
    if cal_src.source == "file" and inputs.has("calibration.path"):
        paths.append(inputs.path("calibration.path"))
    files = [
        (
            f"calibration ({p.name})",
            partial(
                products.read_calibration if p.parent.name == "products" else read_calibration_toml,
                p,
            ),
        )
        for p in paths
        if p.is_file()
    ]
    return resolve_scanner_latency(
        inputs.cfg, files, latency_s=latency_s, sd_latency_s=sd_latency_s
    )


def run_sync(
    project_dir: str | Path,
    *,
    latency_s: float | None = None,
    sd_latency_s: float | None = None,
    ahrs_logger_delay_s: float | None = None,
    sd_ahrs_logger_delay_s: float | None = None,
    turn_periods: float | None = None,
    on_error: OnError = "raise",
    plot: bool = False,
    write: bool = True,
    clock_source: str | None = None,
    inputs: ProjectInputs | None = None,
    allow_outside_paths: bool = False,
    keep_shots: bool = True,
) -> SyncResult:
    """Time-stamp every laser shot of a project and write ``products/shots.npz``.

    Parameters
    ----------
    project_dir : path
        The survey folder (with ``project.toml``).
    latency_s, sd_latency_s : float, optional, s
        Announcement latency after a pair's last shot and its sd (see the module docstring for
        the default sources).
    ahrs_logger_delay_s, sd_ahrs_logger_delay_s : float, optional, s
        Delay of the AHRS arrival stamps after the packet's last byte, and its sd.
    turn_periods : float, optional
        Duration of the rotation between two columns, in shot periods (default 1, 7.5.2).
    on_error : {"raise", "warn", "skip"}
        Policy of the readers; under "warn"/"skip" files missing from the capture are flagged
        and their shot ids reserved (``SyncResult.warnings``) instead of stopping the step.
    plot : bool
        Also write ``products/sync.png``.
    write : bool
        Write ``products/shots.npz`` (False: only return the result).
    clock_source : {"auto", "ahrs", "zda"}, optional
        What the laptop clock is fitted on (default ``[options.sync] clock_source``, else
        "auto"; see :func:`mobilemap.pipeline.clock_step.laptop_clock`).
    inputs : ProjectInputs, optional
        The project's inputs of a whole run (default: loaded from ``project_dir`` with
        ``on_error``).
    allow_outside_paths : bool
        Accept ``project.toml`` paths outside the project folder (when ``inputs`` is not given).
    keep_shots : bool
        Return the shots in ``SyncResult.shots``. False (with ``write`` and not ``plot``):
        decode, time-stamp and write them by parts through ``products/shots.npz`` (the same
        file) in memory bounded but for the shot times (``SyncResult.shots`` then empty, the
        counts in ``SyncResult.stats``).

    Returns
    -------
    SyncResult

    Raises
    ------
    ConfigError
        No scanner capture or AHRS files in ``project.toml`` (MissingInputError: a file named
        and absent).
    EstimationError
        No ``.bin`` file announced, no shot decoded, columns missing between two files (under
        "raise"), too few arrival stamps.
    ParseError
        Damaged records in any raw file, a ``.bin`` file with bytes missing from the capture
        (CaptureGapError; under "raise").
    """
    if inputs is None:
        inputs = ProjectInputs.load(
            project_dir, check_on_error(on_error), allow_outside_paths=allow_outside_paths
        )
    root = inputs.root
    if not inputs.has("scanner"):
        raise ConfigError(f"{root / 'project.toml'}: [raw] has no scanner capture")
    scan_name = inputs.rel(inputs.paths["scanner"])
    warnings: list[str] = []
    cap = inputs.read("scanner", read_scanner_capture, need="packets")
    if len(cap.announcements) == 0:
        raise EstimationError(
            f"no .bin file announced in {scan_name} ({cap.n_packets} packets,"
            f" {len(cap.files)} transferred files): nothing to time-stamp"
        )
    clk = laptop_clock(
        inputs,
        clock_source=clock_source,
        ahrs_logger_delay_s=ahrs_logger_delay_s,
        sd_ahrs_logger_delay_s=sd_ahrs_logger_delay_s,
    )
    clock_fit, ld_src = clk.fit, clk.logger_delay_source
    warnings.extend(clk.warnings)
    written: dict[str, Path] = {}
    lat, sd_lat, lat_src = _latency(inputs, latency_s, sd_latency_s)
    opt = inputs.options("sync")
    tau = float(turn_periods if turn_periods is not None else opt.get("turn_periods", 1.0))
    sc = inputs.setting("sensors.scanner")
    period = 1.0 / sc.shot_rate_hz if sc is not None else None
    timing_kw = dict(
        clock=clock_fit.model, latency_s=lat, sd_latency_s=sd_lat, turn_periods=tau,
        shot_period_s=period,
    )  # fmt: skip
    res_rad = abs(np.deg2rad(sc.h_step_deg)) if sc is not None and sc.h_step_deg else None
    by_parts = write and not keep_shots and not plot  # bounded memory: through the file
    shots_path = root / "products" / products.SHOTS
    caps = [cap]  # handed over: decode_and_time drops the last reference once decoded
    del cap
    stream, timing, stats, col_check = decode_and_time(
        inputs, caps, scan_name, timing_kw, res_rad, shots_path if by_parts else None
    )
    if by_parts:
        written["shots"] = shots_path
    warnings.extend(stream.warnings)
    names = stream.names
    inputs.keep("scanner.gx", stream.report)
    gx_report = stream.report
    if sum(gx_report.rejected_by_reason.values()):
        warnings.append(
            f"GX records rejected: {dict(gx_report.rejected_by_reason)} (shot ids reserved)"
        )
    # the file markers' columns are primary; the horizontal-angle jumps (7.5.2) check them
    column_check: ColumnCheck | None = None
    try:
        if col_check is not None:
            column_check = col_check.result()
        else:
            sh = stream.shots
            split = split_columns(sh.h_angle_rad, is_zero=sh.is_zero, resolution_rad=res_rad)
            column_check = check_columns(sh.column_id, split, tolerance=2)
        if not column_check.agrees:
            warnings.append(column_check.summary())
    except EstimationError as exc:
        warnings.append(f"column check by horizontal angle not possible: {exc}")
    warnings.extend(timing_warnings(timing, names, period))
    # photos on the same GPS scale (11.2), from their file times or EXIF
    photos = None
    if inputs.has("photo_times") or inputs.has("photos"):
        photos = photo_times(inputs, clock_fit.model)
        warnings.extend(photos.warnings)
    result = SyncResult(
        project_dir=root,
        shots=timing.shots,
        timing=timing,
        clock_fit=clock_fit,
        column_check=column_check,
        file_names=tuple(names),
        latency_source=lat_src,
        logger_delay_source=ld_src,
        products=written,
        warnings=warnings,
        reports=dict(inputs.reports),
        clock_source=clk.source,
        clock_cross_check=clk.cross_check,
        photo_times=photos,
        stats=stats,
    )
    if write:
        out = root / "products"
        if "shots" not in written:
            written["shots"] = products.write_shots(out / products.SHOTS, timing.shots)
        written["timing"] = products.write_json(out / products.SYNC, result.timing_doc())
        if photos is not None:
            written["photos"] = products.write_photos(out / products.PHOTOS, photos.times)
    if plot:
        from mobilemap.sync.plot import plot_sync

        png = root / "products" / "sync.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        plot_sync(timing, png, clock_fit=clock_fit)
        written["plot"] = png
    return result
