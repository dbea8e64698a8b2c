"""The laptop clock against GPS time, from the project's files (thesis 7.5.1).

:func:`laptop_clock` fits the laptop clock of the capture on the AHRS packets
(``[raw] ahrs`` with ``ahrs_arrival``) or on the RTK receiver's ZDA sentences (``[raw] rtk``
with ``rtk_arrival``) with the estimators of :mod:`mobilemap.sync.clock_sources`, and when both
are available fits the other one too and compares the two at the middle of the survey
(:class:`~mobilemap.sync.clock.ClockCrossCheck`).

Options (``[options.sync]``; a function argument wins over the option):

- ``clock_source = "auto" | "ahrs" | "zda"`` (default ``"auto"``: the AHRS when its files are
  named and the arrival log exists, else the ZDA sentences);
- ``ahrs_logger_delay_s, sd_ahrs_logger_delay_s``: the AHRS logger's delay after a packet's last
  byte; the wire time comes from ``[sensors.ahrs] baud``;
- ``rtk_output_delay_s, sd_rtk_output_delay_s``: the receiver's delay between its epoch and the
  first byte of the epoch's sentences (a delay given without its sd gets the default sd);
- ``rtk_logger_delay_s, sd_rtk_logger_delay_s``: default the AHRS logger's options (the same
  laptop logger); ``rtk_baud``: the RTK link.

The defaults are those of :mod:`mobilemap.sync.clock_sources`.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from mobilemap.errors import ConfigError, EstimationError, MobilemapError
from mobilemap.io.ahrs440 import Ahrs440Data, read_ahrs440
from mobilemap.io.ahrs440_tables import FRAMING, PACKET_TABLES
from mobilemap.io.arrival_csv import read_arrival_csv
from mobilemap.io.nmea import read_zda
from mobilemap.pipeline.clock_delays import LaptopClockFit, rtk_delays
from mobilemap.pipeline.inputs import ProjectInputs, key_label
from mobilemap.sync.clock import ClockCrossCheck, ClockFit, compare_clock_fits
from mobilemap.sync.clock_sources import (
    DEFAULT_LOGGER_DELAY_S,
    DEFAULT_SD_LOGGER_DELAY_S,
    ahrs_clock,
    zda_clock,
)

__all__ = ["CLOCK_SOURCES", "LaptopClockFit", "fit_ahrs_files", "laptop_clock"]

ClockSource = Literal["auto", "ahrs", "zda"]
CLOCK_SOURCES: tuple[str, ...] = ("auto", "ahrs", "zda")


def _arrivals(inputs: ProjectInputs, key: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    return inputs.read(key, _arrival_reader, what=what)  # type: ignore[no-any-return]


def _arrival_reader(path: Any, *, on_error: str, what: str) -> Any:
    """read_arrival_csv as a reader of :meth:`ProjectInputs.read` (it has no policy)."""
    from mobilemap.io.report import ReadReport, ReadResult

    off, t_pc = read_arrival_csv(path, what=what)
    rep = ReadReport(source=str(path), format="arrival-csv", on_error=on_error)  # type: ignore[arg-type]
    rep.accept(what, int(off.size))
    return ReadResult((off, t_pc), rep)


def _fit_error(inputs: ProjectInputs, arrival_key: str, exc: EstimationError) -> EstimationError:
    p = inputs.paths[arrival_key]
    return EstimationError(f"{inputs.rel(p)} ({key_label(arrival_key)}): {exc}")


def fit_ahrs_files(
    inputs: ProjectInputs,
    ahrs_key: str,
    arrival_key: str,
    logger_delay_s: float | None,
    sd_logger_delay_s: float | None,
) -> tuple[ClockFit, str, Ahrs440Data]:
    """The laptop clock from an AHRS log and its arrival log (the survey's or a bench's).

    The logger delay comes from the arguments, else ``[options.sync] ahrs_logger_delay_s`` /
    ``sd_ahrs_logger_delay_s``, else the defaults; the wire time from ``[sensors.ahrs] baud``.

    Returns
    -------
    (ClockFit, str, Ahrs440Data)
        The fit, where the logger delay came from, and the AHRS log as read.
    """
    d = inputs.read(ahrs_key, read_ahrs440, need="AHRS440 packets", week=inputs.setting("gps_week"))
    off, t_pc = _arrivals(inputs, arrival_key, "packet")
    opt = inputs.options("sync")
    if logger_delay_s is not None:
        ld, src = float(logger_delay_s), "argument"
        sd_ld = float(sd_logger_delay_s) if sd_logger_delay_s is not None else 0.0
    elif "ahrs_logger_delay_s" in opt:
        ld, src = float(opt["ahrs_logger_delay_s"]), "options"
        sd_ld = float(opt.get("sd_ahrs_logger_delay_s", 0.0))
    else:
        ld, src = DEFAULT_LOGGER_DELAY_S, "default"
        sd_ld = DEFAULT_SD_LOGGER_DELAY_S if sd_logger_delay_s is None else float(sd_logger_delay_s)
    sensor = inputs.setting("sensors.ahrs")
    baud = float(sensor.baud) if sensor is not None else 38400.0
    sizes = np.array([PACKET_TABLES[str(t)].size + FRAMING for t in d.packet_type])
    try:
        fit = ahrs_clock(
            off, t_pc, d.byte_offset, d.solution.t_gps_s, sizes,
            baud=baud, logger_delay_s=ld, sd_logger_delay_s=sd_ld,
        )  # fmt: skip
    except EstimationError as exc:
        raise _fit_error(inputs, arrival_key, exc) from None
    return fit, src, d


def _zda_fit(
    inputs: ProjectInputs,
    output_delay_s: float | None,
    sd_output_delay_s: float | None,
) -> tuple[ClockFit, dict[str, str]]:
    """The laptop clock from the ZDA sentences of ``[raw] rtk`` and ``rtk_arrival``."""
    sensor = inputs.setting("sensors.rtk")
    fmt = sensor.format if sensor is not None else "nmea"
    if fmt != "nmea":
        raise ConfigError(
            f"project.toml: [sensors.rtk] format is {fmt!r}; a ZDA clock fit needs an NMEA log"
        )
    d_out, sd_out, ld, sd_ld, baud, src = rtk_delays(
        inputs.options("sync"), output_delay_s, sd_output_delay_s, None, None
    )
    z = inputs.read("rtk", read_zda, need="ZDA sentences")
    off, t_pc = _arrivals(inputs, "rtk_arrival", "sentence")
    try:
        fit = zda_clock(
            off, t_pc, z.byte_offset, z.t_gps_s, z.end_offset - z.burst_offset,
            baud=baud, output_delay_s=d_out, sd_output_delay_s=sd_out,
            logger_delay_s=ld, sd_logger_delay_s=sd_ld,
        )  # fmt: skip
    except EstimationError as exc:
        raise _fit_error(inputs, "rtk_arrival", exc) from None
    return fit, src


def _available(inputs: ProjectInputs) -> dict[str, str | None]:
    """Per source: None when usable, else what is missing."""
    out: dict[str, str | None] = {}
    for name, key in (("ahrs", "ahrs"), ("zda", "rtk")):
        if not (inputs.has(key) and inputs.has(f"{key}_arrival")):
            out[name] = f"[raw] {key} and {key}_arrival"
        elif not inputs.paths[f"{key}_arrival"].is_file():
            rel = inputs.rel(inputs.paths[f"{key}_arrival"])
            out[name] = f"the file {rel} (named by [raw] {key}_arrival)"
        else:
            out[name] = None
    return out


def laptop_clock(
    inputs: ProjectInputs,
    *,
    clock_source: str | None = None,
    ahrs_logger_delay_s: float | None = None,
    sd_ahrs_logger_delay_s: float | None = None,
    rtk_output_delay_s: float | None = None,
    sd_rtk_output_delay_s: float | None = None,
) -> LaptopClockFit:
    """Fit the laptop clock from the AHRS packets or the ZDA sentences, and cross-check.

    Parameters
    ----------
    inputs : ProjectInputs
        The project; under its policy "warn"/"skip" a failure of the source *not* chosen only
        drops the cross-check (with a warning).
    clock_source : {"auto", "ahrs", "zda"}, optional
        Overrides ``[options.sync] clock_source`` (default ``"auto"``: the AHRS when its arrival
        log exists, else ZDA).
    ahrs_logger_delay_s, sd_ahrs_logger_delay_s : float, optional, s
        AHRS logger delay and its sd.
    rtk_output_delay_s, sd_rtk_output_delay_s : float, optional, s
        RTK receiver output delay and its sd.

    Returns
    -------
    LaptopClockFit

    Raises
    ------
    ConfigError
        Unknown clock source; the chosen source's files missing (the message says which files
        each source needs).
    EstimationError, ParseError
        From the chosen source's fit (and the other's under "raise").
    """
    pol = inputs.on_error
    root = inputs.root
    opt = inputs.options("sync")
    choice = clock_source if clock_source is not None else opt.get("clock_source", "auto")
    if choice not in CLOCK_SOURCES:
        raise ConfigError(f"clock_source {choice!r}: expected one of {CLOCK_SOURCES}")
    avail = _available(inputs)
    if choice == "auto":
        usable = [s for s in ("ahrs", "zda") if avail[s] is None]
        if not usable:
            raise ConfigError(
                f"{root / 'project.toml'}: no source to relate the laptop clock to GPS time: the"
                f" AHRS needs {avail['ahrs']}, the RTK receiver's ZDA sentences need"
                f" {avail['zda']}"
            )
        choice = usable[0]
    elif avail[choice] is not None:
        what = "AHRS packets" if choice == "ahrs" else "RTK receiver's ZDA sentences"
        raise ConfigError(
            f"{root / 'project.toml'}: clock_source = {choice!r} needs the {what} and their"
            f" arrival stamps; missing: {avail[choice]}"
        )
    fits: dict[str, ClockFit] = {}
    delay_sources: dict[str, str] = {}
    warnings: list[str] = []

    def fit_one(name: str) -> None:
        if name == "ahrs":
            fits["ahrs"], delay_sources["ahrs_logger_delay_s"], _ = fit_ahrs_files(
                inputs, "ahrs", "ahrs_arrival", ahrs_logger_delay_s, sd_ahrs_logger_delay_s
            )
        else:
            fits["zda"], src = _zda_fit(inputs, rtk_output_delay_s, sd_rtk_output_delay_s)
            delay_sources.update(src)

    fit_one(choice)
    other = "zda" if choice == "ahrs" else "ahrs"
    cross: ClockCrossCheck | None = None
    if avail[other] is None:
        try:
            fit_one(other)
        except MobilemapError as exc:
            if pol == "raise":
                raise
            warnings.append(f"laptop clock from {other} not fitted, no cross-check: {exc}")
        if other in fits:
            t = fits[choice].t_pc_s
            cross = compare_clock_fits(
                fits["ahrs"], fits["zda"], 0.5 * (float(t.min()) + float(t.max())), ("ahrs", "zda")
            )
            if not cross.consistent:
                warnings.append(cross.summary())
    ld_key = "ahrs_logger_delay_s" if choice == "ahrs" else "rtk_logger_delay_s"
    return LaptopClockFit(
        fit=fits[choice],
        source=choice,
        logger_delay_source=delay_sources[ld_key],
        fits=fits,
        delay_sources=delay_sources,
        cross_check=cross,
        warnings=warnings,
    )
