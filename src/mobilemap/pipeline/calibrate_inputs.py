"""The readers and the latency source of the calibrate step, as ProjectInputs uses them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mobilemap.errors import ConfigError
from mobilemap.io.nmea import read_nmea
from mobilemap.io.report import OnError, ReadReport, ReadResult
from mobilemap.io.targets_csv import read_targets_csv
from mobilemap.io.ubx import read_ubx
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.records import Calibration, TargetObservations

__all__ = ["gnss_reader", "station_latency", "targets_reader"]


def targets_reader(path: Path, *, on_error: str) -> ReadResult[TargetObservations]:
    """read_targets_csv as a reader of :meth:`ProjectInputs.read` (it stops at a bad row)."""
    t = read_targets_csv(path)
    rep = ReadReport(source=str(path), format="targets-csv", on_error=on_error)  # type: ignore[arg-type]
    rep.accept("target", len(t))
    return ReadResult(t, rep)


def gnss_reader(inputs: ProjectInputs) -> Any:
    """The static GNSS log's reader for its ``[sensors.rtk] format`` (nmea or ubx)."""
    sensor = inputs.setting("sensors.rtk")
    fmt = sensor.format if sensor is not None else "nmea"
    if fmt == "ubx" or inputs.paths["rtk"].suffix.lower() == ".ubx":
        week = inputs.setting("gps_week")

        def read_ubx_fixes(path: Path, *, on_error: OnError) -> Any:
            return read_ubx(path, week=week, on_error=on_error)

        return read_ubx_fixes
    if fmt != "nmea":
        raise ConfigError(f"[sensors.rtk] format {fmt!r}: a static GNSS log is nmea or ubx")
    return read_nmea


def station_latency(
    inputs: ProjectInputs, prior: Calibration | None, prior_name: str
) -> tuple[float, float, str]:
    """Scanner latency: options.calibration, options.sync, the prior file, the product, default."""
    opt = inputs.options("calibration")
    if "scanner_latency_s" in opt:
        sd = float(opt.get("sd_scanner_latency_s", Calibration().sd_scanner_latency_s))
        return float(opt["scanner_latency_s"]), sd, "options.calibration"
    sync = inputs.options("sync")
    if "latency_s" in sync:
        sd = float(sync.get("sd_latency_s", Calibration().sd_scanner_latency_s))
        return float(sync["latency_s"]), sd, "options.sync"
    if prior is not None:
        return prior.scanner_latency_s, prior.sd_scanner_latency_s, prior_name
    d = Calibration()
    return d.scanner_latency_s, d.sd_scanner_latency_s, "default"
