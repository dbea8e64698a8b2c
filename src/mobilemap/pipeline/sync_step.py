"""The synchronisation step: project files -> ``products/shots.npz`` (thesis 7.5, DESIGN.md 7).

:func:`run_sync` reads the project's scanner capture and AHRS log, fits the laptop clock
(:mod:`mobilemap.sync.clock`), decodes every announced ``.bin`` file in announcement order with
``shot_id`` running across files, checks the file markers' columns against the horizontal-angle
jumps (:mod:`mobilemap.sync.columns`), time-stamps every shot (:mod:`mobilemap.sync.shots`) and
writes ``products/shots.npz`` (and ``products/sync.png`` when asked). When the project has
photos, their GPS times (thesis 11.2: file times or EXIF, :mod:`mobilemap.pipeline.photo_step`)
go to ``products/photos.csv`` on the same clock fit.

Option sources, first found wins:

- latency (announcement after the pair's last shot): the one table of
  :func:`mobilemap.project.resolve_scanner_latency` (argument, ``[options.calibration]``,
  ``[options.sync]``, ``products/calibration.toml`` then the project's calibration file, the
  thesis' default 0.015 s with the sd of a uniform 0.01-0.02 s); a latency given without its
  sd gets that default sd.
- AHRS logger delay (after the packet's last byte; the wire time is computed from the packet
  size and ``[sensors.ahrs] baud``): ``ahrs_logger_delay_s`` argument; ``[options.sync]
  ahrs_logger_delay_s, sd_ahrs_logger_delay_s``; default :data:`DEFAULT_LOGGER_DELAY_S`.
- laptop clock: ``clock_source`` argument or ``[options.sync] clock_source`` ("auto", "ahrs",
  "zda"), the RTK link's delays: :mod:`mobilemap.pipeline.clock_step`.
- rotation between columns, in shot periods: ``turn_periods`` argument or
  ``[options.sync] turn_periods``; default 1 (7.5.2).

``products/shots.npz`` holds, one row per shot in stream order (zero shots included): ``shot_id``
(uint64), ``t_gps_s``, ``sd_t_s``, ``column_id`` (uint32), ``file_index`` (uint32), ``xyz_s_m``
(N, 3), ``h_angle_rad``, ``v_angle_rad``, ``range_m``, ``intensity`` (uint8), ``is_zero`` (bool);
and the scalars ``latency_s``, ``sd_latency_s``, ``shot_period_s``, ``sd_shot_period_s``,
``turn_periods``, ``clock_offset_s``, ``clock_drift``, ``clock_t_ref_pc_s``, ``clock_cov`` (2, 2),
``clock_residual_rms_s``, ``pauses_gps_s`` (P, 2). It also carries the ``__header__`` of
:meth:`mobilemap.records.ScanShots.save`, so ``ScanShots.load`` reads it back.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import CaptureGapError, ConfigError, EstimationError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.gx import GxFile, GxLayout, read_gx
from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.report import OnError, ReadReport, check_on_error
from mobilemap.pipeline.clock_step import DEFAULT_LOGGER_DELAY_S, laptop_clock
from mobilemap.pipeline.clock_step import DEFAULT_SD_LOGGER_DELAY_S as DEFAULT_SD_LOGGER_DELAY_S
from mobilemap.pipeline.clock_step import ahrs_clock as _clock  # noqa: F401 (moved there)
from mobilemap.pipeline.clock_step import read_arrival_csv as _read_arrival_csv  # noqa: F401
from mobilemap.pipeline.photo_step import (
    PHOTOS_CSV,
    PhotoTimesResult,
    photo_times_for_project,
    project_has_photos,
    write_photos_csv,
)
from mobilemap.project import ProjectConfig, load_project, resolve_scanner_latency
from mobilemap.records import ScanShots
from mobilemap.sync.clock import ClockCrossCheck, ClockFit
from mobilemap.sync.columns import ColumnCheck, check_columns, split_columns
from mobilemap.sync.shots import (
    ShotTiming,
    estimate_shot_times,
)

__all__ = ["DEFAULT_LOGGER_DELAY_S", "SyncResult", "run_sync", "write_shots_npz"]


@dataclass(frozen=True, eq=False)
class SyncResult:
    """What :func:`run_sync` produced.

    Attributes
    ----------
    project_dir : Path
    shots : ScanShots
        Every shot, in stream order, with ``t_gps_s`` and ``sd_t_s``.
    timing : ShotTiming
        Shot period, runs, pauses, per-file residuals (:mod:`mobilemap.sync.shots`).
    clock_fit : ClockFit
        Laptop clock against GPS time from the AHRS arrival stamps.
    column_check : ColumnCheck or None
        File-marker columns against the horizontal-angle jumps (None when it could not run).
    file_names : tuple of str
        ``.bin`` files of the stream, in stream order (index = ``file_index``).
    latency_source, logger_delay_source : str
        Where the latency and the AHRS logger delay came from (``"argument"``, ``"options"``,
        ``"calibration"``, ``"default"``).
    products : dict of str to Path
        Files written (``"shots"``, ``"plot"``).
    warnings : list of str
        Problems that did not stop the step (column disagreements, files missing under
        ``on_error`` "warn"/"skip", rejected records).
    reports : dict of str to ReadReport
        The readers' reports (``"scanner"``, ``"ahrs"``, ``"rtk"``, ``"gx"`` summed over files).
    clock_source : {"ahrs", "zda"}
        What the laptop clock was fitted on (:mod:`mobilemap.pipeline.clock_step`).
    clock_cross_check : ClockCrossCheck or None
        AHRS minus ZDA GPS time at the middle of the survey with its sd, when both fitted.
    photo_times : PhotoTimesResult or None
        GPS time of every photo (:mod:`mobilemap.pipeline.photo_step`), when the project has
        photos; written to ``products/photos.csv``.
    """

    project_dir: Path
    shots: ScanShots
    timing: ShotTiming
    clock_fit: ClockFit
    column_check: ColumnCheck | None
    file_names: tuple[str, ...]
    latency_source: str
    logger_delay_source: str
    products: dict[str, Path] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reports: dict[str, ReadReport] = field(default_factory=dict)
    clock_source: str = "ahrs"
    clock_cross_check: ClockCrossCheck | None = None
    photo_times: PhotoTimesResult | None = None

    def summary_lines(self) -> list[str]:
        """Lines for the CLI."""
        t = self.timing
        s = self.shots
        fin = np.isfinite(s.sd_t_s)
        lines = [
            f"scanner: {len(s)} shots ({int(s.is_zero.sum())} zero) in {len(self.file_names)}"
            f" .bin files, {t.n_runs} uninterrupted runs, {t.pauses_gps_s.shape[0]} pauses",
            f"{self.clock_fit.summary()} [{self.clock_source}]",
            *([self.clock_cross_check.summary()] if self.clock_cross_check is not None else []),
            f"shot period {t.shot_period_s * 1e6:.4f} us, latency {t.latency_s * 1e3:.2f} ms"
            f" (sd {t.sd_latency_s * 1e3:.2f} ms, {self.latency_source}), announcement scatter"
            f" {t.fit_rms_s * 1e3:.3f} ms",
            f"shot time sd: median {np.median(s.sd_t_s[fin]) * 1e3:.2f} ms, max"
            f" {np.max(s.sd_t_s[fin]) * 1e3:.2f} ms"
            if fin.any()
            else "shot time sd: none",
        ]
        for a, b in t.pauses_gps_s.tolist():
            lines.append(f"pause {b - a:.3f} s from GPS {a:.3f} s")
        if self.column_check is not None:
            lines.append(self.column_check.summary())
        if self.photo_times is not None:
            lines.append(self.photo_times.summary_lines()[0])
        lines += [f"warning: {w}" for w in self.warnings]
        lines += [f"wrote {p}" for p in self.products.values()]
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (for ``--json``)."""
        t, m = self.timing, self.clock_fit.model
        return {
            "project_dir": str(self.project_dir),
            "n_shots": len(self.shots),
            "n_zero_shots": int(self.shots.is_zero.sum()),
            "n_files": len(self.file_names),
            "n_runs": t.n_runs,
            "pauses_gps_s": t.pauses_gps_s.tolist(),
            "shot_period_s": t.shot_period_s,
            "sd_shot_period_s": t.sd_shot_period_s,
            "latency_s": t.latency_s,
            "sd_latency_s": t.sd_latency_s,
            "latency_source": self.latency_source,
            "announcement_rms_s": t.fit_rms_s,
            "clock": m.to_dict(),
            "clock_envelope_shift_s": self.clock_fit.envelope_shift_s,
            "clock_source": self.clock_source,
            "clock_cross_check": None
            if self.clock_cross_check is None
            else self.clock_cross_check.to_dict(),
            "median_sd_t_s": float(np.nanmedian(self.shots.sd_t_s)),
            "n_missing_shot_ids": t.n_missing_shot_ids,
            "columns_agree": None if self.column_check is None else self.column_check.agrees,
            "photos": None if self.photo_times is None else self.photo_times.to_dict(),
            "warnings": list(self.warnings),
            "products": {k: str(v) for k, v in self.products.items()},
        }


def _latency(
    cfg: ProjectConfig, root: Path, latency_s: float | None, sd_latency_s: float | None
) -> tuple[float, float, str]:
    paths = [root / "products" / "calibration.toml"]
    if cfg.calibration.source == "file" and cfg.calibration.path:
        paths.append(cfg.resolve(cfg.calibration.path, root))
    files = [(f"calibration ({p.name})", partial(read_calibration_toml, p)) for p in paths]
    return resolve_scanner_latency(
        cfg,
        [f for f, p in zip(files, paths, strict=True) if p.is_file()],
        latency_s=latency_s,
        sd_latency_s=sd_latency_s,
    )


def _decode_files(
    cap: Any, on_error: OnError, warnings: list[str], scan_name: str
) -> tuple[ScanShots, np.ndarray, np.ndarray, np.ndarray, list[str], ReadReport]:
    """Decode the stream's files in scan order; shot ids run across files."""
    ann = cap.announcements
    items: list[tuple[float, str, int, float]] = []  # (order key, name, file idx, t_ann)
    for k in range(len(ann)):
        fidx = int(ann.file_index[k])
        items.append((float(ann.t_pc_s[k]), str(ann.name[k]), fidx, float(ann.t_pc_s[k])))
    announced = {int(i) for i in ann.file_index.tolist() if i >= 0}
    for i, f in enumerate(cap.files):
        if i not in announced and f.name.lower().endswith(".bin"):
            # already rejected by the reader ("unmatched_transfer") unless on_error allows it
            warnings.append(f"{f.name}: transferred without an announcement; timed from its run")
            items.append((float(f.t_first_pc_s), f.name, i, float("nan")))
    items.sort(key=lambda x: x[0])
    gx_report = ReadReport(source=scan_name, format="gx", on_error=on_error)
    parts: list[ScanShots] = []
    t_ann: list[float] = []
    last_sid: list[int] = []
    last_col: list[int] = []
    names: list[str] = []
    next_id = 0
    prev_col: int | None = None
    col_len: list[int] = []
    for k, (_, name, fidx, ta) in enumerate(items):
        if fidx < 0:
            msg = f"{scan_name}: {name} is announced but its transfer is not in the capture"
            if on_error == "raise":
                raise CaptureGapError(msg, source=scan_name)
            warnings.append(msg + "; its shots are missing")
            gx = None
        else:
            f = cap.files[fidx]
            if not f.complete:
                msg = (
                    f"{scan_name}: {name} is incomplete in the capture (missing bytes"
                    f" {list(f.gaps)[:3]}; the data connection's start or end not captured)"
                )
                if on_error == "raise":
                    raise CaptureGapError(msg, source=scan_name)
                warnings.append(msg)
            res = read_gx(f.data, first_shot_id=next_id, file_index=k, on_error=on_error)
            if f.gaps and res.data.columns:
                res = type(res)(_drop_gap_shots(res.data, f.gaps, name, warnings), res.report)
            r = res.report
            gx_report.records += r.records
            gx_report.rejected_by_reason.update(r.rejected_by_reason)
            gx_report.bytes_read += r.bytes_read
            gx_report.bytes_skipped += r.bytes_skipped
            gx = res.data
        if gx is not None and gx.columns:
            c0 = gx.columns[0].index
            if prev_col is not None and c0 != prev_col + 1:
                gap = c0 - prev_col - 1
                msg = (
                    f"{scan_name}: {name} starts at column {c0} but the previous file ended at"
                    f" column {prev_col}: {gap} column(s) missing from the capture"
                )
                if on_error == "raise" or gap < 0 or not col_len:
                    raise EstimationError(msg)
                # keep the ids of what follows their index in the stream: reserve the missing
                # columns at the median column length (flagged)
                n_res = gap * int(np.median(col_len))
                warnings.append(msg + f"; {n_res} shot ids reserved for them")
                res = read_gx(f.data, first_shot_id=next_id + n_res, file_index=k, on_error="skip")
                gx = res.data
            col_len += [c.n_records for c in gx.columns]
            prev_col = gx.columns[-1].index
            parts.append(gx.shots)
            last_sid.append(gx.next_shot_id - 1)
            last_col.append(gx.columns[-1].index)
            next_id = gx.next_shot_id
        else:
            if gx is None and col_len:
                # a whole file lost: reserve two median columns so later ids stay stream ids
                n_res = 2 * int(np.median(col_len))
                next_id += n_res
                if prev_col is not None:
                    prev_col += 2
                warnings.append(f"{name}: {n_res} shot ids reserved for the missing file")
            last_sid.append(next_id - 1)
            last_col.append(prev_col if prev_col is not None else 0)
        t_ann.append(ta)
        names.append(name)
    if not parts:
        raise EstimationError(f"{scan_name}: no shot decoded from the {len(items)} .bin files")
    shots = ScanShots.concatenate(parts)
    return (
        shots,
        np.asarray(t_ann),
        np.asarray(last_sid, np.int64),
        np.asarray(last_col, np.int64),
        names,
        gx_report,
    )


def _drop_gap_shots(
    gx: GxFile, gaps: tuple[tuple[int, int], ...], name: str, warnings: list[str]
) -> GxFile:
    """Leave out the shots whose record bytes were never captured (zero-filled by the reader).

    Their ids stay reserved: the shots that remain keep their index in the stream.
    """
    lay = GxLayout()
    rs = int(gx.header.get("record_size", lay.record_sizes[0]))
    offs = np.concatenate(
        [
            c.byte_offset + len(lay.begin_marker) + lay.column_header_size
            + rs * np.arange(c.n_records, dtype=np.int64)
            for c in gx.columns
        ]
    )  # fmt: skip
    bad = np.zeros(offs.size, bool)
    for a, b in gaps:
        bad |= (offs < b) & (offs + rs > a)
    if not bad.any():
        return gx
    warnings.append(
        f"{name}: {int(bad.sum())} shots fall in bytes missing from the capture; left out"
        " (their shot ids stay reserved)"
    )
    return dataclasses.replace(gx, shots=gx.shots.select(~bad))


def write_shots_npz(path: str | Path, timing: ShotTiming, clock_fit: ClockFit) -> Path:
    """Write ``products/shots.npz`` (see the module docstring for its arrays)."""
    s = timing.shots
    m = clock_fit.model
    header = json.dumps({"container": "ScanShots", "attrs": {"source": s.source}})
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        p,
        __header__=np.array(header),
        shot_id=s.shot_id,
        t_gps_s=s.t_gps_s,
        sd_t_s=s.sd_t_s,
        column_id=s.column_id,
        file_index=s.file_index,
        xyz_s_m=s.xyz_s_m,
        h_angle_rad=s.h_angle_rad,
        v_angle_rad=s.v_angle_rad,
        range_m=s.range_m,
        intensity=s.intensity,
        rgb=s.rgb,
        flag=s.flag,
        is_zero=s.is_zero,
        latency_s=np.float64(timing.latency_s),
        sd_latency_s=np.float64(timing.sd_latency_s),
        shot_period_s=np.float64(timing.shot_period_s),
        sd_shot_period_s=np.float64(timing.sd_shot_period_s),
        turn_periods=np.float64(timing.turn_periods),
        clock_offset_s=np.float64(m.offset_s),
        clock_drift=np.float64(m.drift),
        clock_t_ref_pc_s=np.float64(m.t_ref_pc_s),
        clock_cov=np.asarray(m.cov, dtype=np.float64),
        clock_residual_rms_s=np.float64(m.residual_rms_s),
        pauses_gps_s=timing.pauses_gps_s,
    )
    return p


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

    Returns
    -------
    SyncResult

    Raises
    ------
    ConfigError
        No scanner capture or AHRS files in ``project.toml``.
    EstimationError
        No ``.bin`` file announced in the capture, no shot decoded, columns missing between two
        files (under "raise"), too few AHRS arrival stamps.
    CaptureGapError
        A ``.bin`` file with bytes missing from the capture, or announced and not transferred
        (under "raise"; the file is named).
    ParseError
        Damaged records in any raw file (under "raise").
    """
    policy = check_on_error(on_error)
    root = Path(project_dir)
    cfg = load_project(root)
    if cfg.raw.scanner is None:
        raise ConfigError(f"{root / 'project.toml'}: [raw] has no scanner capture")
    scan_path = cfg.resolve(cfg.raw.scanner, root)
    scan_name = cfg.raw.scanner
    warnings: list[str] = []
    reports: dict[str, ReadReport] = {}
    cap_res = read_scanner_capture(scan_path, on_error=policy)
    reports["scanner"] = cap_res.report
    cap = cap_res.data
    if len(cap.announcements) == 0:
        raise EstimationError(
            f"no .bin file announced in {scan_name} ({cap.n_packets} packets,"
            f" {len(cap.files)} transferred files): nothing to time-stamp"
        )
    clk = laptop_clock(
        cfg,
        root,
        policy,
        clock_source=clock_source,
        ahrs_logger_delay_s=ahrs_logger_delay_s,
        sd_ahrs_logger_delay_s=sd_ahrs_logger_delay_s,
        reports=reports,
    )
    clock_fit, ld_src = clk.fit, clk.logger_delay_source
    warnings.extend(clk.warnings)
    shots, t_ann, last_sid, last_col, names, gx_report = _decode_files(
        cap, policy, warnings, scan_name
    )
    reports["gx"] = gx_report
    if sum(gx_report.rejected_by_reason.values()):
        warnings.append(
            f"GX records rejected: {dict(gx_report.rejected_by_reason)} (shot ids reserved)"
        )
    # the file markers' columns are primary; the horizontal-angle jumps (7.5.2) check them
    column_check: ColumnCheck | None = None
    sc = cfg.sensors.scanner
    res_rad = abs(np.deg2rad(sc.h_step_deg)) if sc is not None and sc.h_step_deg else None
    try:
        split = split_columns(shots.h_angle_rad, is_zero=shots.is_zero, resolution_rad=res_rad)
        # the angle split can put a change one or two shots off where the noise is large
        column_check = check_columns(shots.column_id, split, tolerance=2)
        if not column_check.agrees:
            warnings.append(column_check.summary())
    except EstimationError as exc:
        warnings.append(f"column check by horizontal angle not possible: {exc}")
    lat, sd_lat, lat_src = _latency(cfg, root, latency_s, sd_latency_s)
    opt = cfg.stage_options("sync")
    tau = float(turn_periods if turn_periods is not None else opt.get("turn_periods", 1.0))
    period = 1.0 / sc.shot_rate_hz if sc is not None else None
    timing = estimate_shot_times(
        shots,
        t_ann,
        clock=clock_fit.model,
        latency_s=lat,
        sd_latency_s=sd_lat,
        turn_periods=tau,
        shot_period_s=period,
        file_last_shot_id=last_sid,
        file_last_column_id=last_col,
    )
    if timing.untimed_files.size:
        warnings.append(
            f"{timing.untimed_files.size} files between runs have no announcement: their shots"
            f" have no time (first: {names[int(timing.untimed_files[0])]})"
        )
    if timing.short_intervals.size:
        warnings.append(
            f"{timing.short_intervals.size} announcements came sooner than their shot count"
            f" allows (first: {names[int(timing.short_intervals[0])]}): shots or files missing"
        )
    if period is not None and abs(timing.shot_period_s / period - 1.0) > 0.01:
        warnings.append(
            f"estimated shot period {timing.shot_period_s * 1e6:.3f} us differs from the"
            f" project's {period * 1e6:.3f} us by more than 1 %"
        )
    # photos on the same GPS scale (11.2), from their file times or EXIF
    photos = None
    if project_has_photos(cfg):
        photos = photo_times_for_project(cfg, root, clock_fit.model, on_error=policy)
        reports["photos"] = photos.report
        warnings.extend(photos.warnings)
    products: dict[str, Path] = {}
    if write:
        products["shots"] = write_shots_npz(root / "products" / "shots.npz", timing, clock_fit)
        if photos is not None:
            products["photos"] = write_photos_csv(root / PHOTOS_CSV, photos)
    result = SyncResult(
        project_dir=root,
        shots=timing.shots,
        timing=timing,
        clock_fit=clock_fit,
        column_check=column_check,
        file_names=tuple(names),
        latency_source=lat_src,
        logger_delay_source=ld_src,
        products=products,
        warnings=warnings,
        reports=reports,
        clock_source=clk.source,
        clock_cross_check=clk.cross_check,
        photo_times=photos,
    )
    if plot:
        from mobilemap.sync.plot import plot_sync

        png = root / "products" / "sync.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        plot_sync(timing, png, clock_fit=clock_fit)
        products["plot"] = png
    return result
