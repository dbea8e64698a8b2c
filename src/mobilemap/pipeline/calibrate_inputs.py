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
from mobilemap.project import resolve_scanner_latency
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
    """Scanner latency by :func:`mobilemap.project.resolve_scanner_latency`: options, then the
    prior (the latency bench's result or the calibration file the project names), then the
    default; never the step's own earlier product (its result would depend on past runs)."""
    inputs.options("calibration")
    inputs.options("sync")
    files = [(prior_name, lambda: prior)] if prior is not None else []
    return resolve_scanner_latency(inputs.cfg, files)
