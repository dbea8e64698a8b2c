"""The laptop clock against GPS time, from the project's files (thesis 7.5.1).

The laptop stamps the network capture of the scanner link; it also stamps the arrival of the
AHRS packets (``raw/ahrs_arrival.csv``) and of the RTK receiver's NMEA sentences
(``raw/rtk_arrival.csv``). Both streams carry GPS time, so each gives pairs (laptop arrival,
GPS time + modelled delay) that :func:`mobilemap.sync.clock.fit_laptop_clock` fits:

- **AHRS** (:func:`ahrs_clock`): the packet's GPS time of week, its wire time at
  ``[sensors.ahrs] baud`` and the logger delay.
- **ZDA** (:func:`zda_clock`): the ZDA sentence's UTC time and date turned into GPS time
  (:mod:`mobilemap.timebase`), plus the receiver's output delay after its epoch, the wire time
  of the epoch's burst up to the ZDA's end (:func:`mobilemap.io.nmea.read_zda`) at the RTK
  link's baud, and the logger delay.

Arrival logs (:func:`read_arrival_csv`): a CSV with a header naming at least ``byte_offset``
(of the packet's first byte, or the sentence's ``$``, in the raw log) and ``t_pc_s`` (laptop
clock, s), one row per packet or sentence (``packet_index`` / ``sentence_index`` columns are
allowed and ignored). Rows are joined to the raw log's records on the byte offset.

Options (``[options.sync]`` of ``project.toml``; a function argument wins over the option):

- ``clock_source = "auto" | "ahrs" | "zda"`` (default ``"auto"``): auto takes the AHRS when its
  files are named and the arrival log exists, else the ZDA sentences. When both sources are
  available the other one is fitted too and the two fits' GPS times are compared at the
  middle of the survey (:class:`~mobilemap.sync.clock.ClockCrossCheck`).
- ``ahrs_logger_delay_s, sd_ahrs_logger_delay_s``: default :data:`DEFAULT_LOGGER_DELAY_S`,
  :data:`DEFAULT_SD_LOGGER_DELAY_S`.
- ``rtk_output_delay_s, sd_rtk_output_delay_s``: the receiver's delay between its epoch and
  the first byte of the epoch's sentences. Receivers do not publish it; it depends on the model,
  the rate and the sentences enabled (20-60 ms is typical of RTK receivers at 10 Hz). The
  default :data:`DEFAULT_RTK_OUTPUT_DELAY_S` = 40 ms has the sd of a uniform over 20-60 ms,
  :data:`DEFAULT_SD_RTK_OUTPUT_DELAY_S` = 11.5 ms, and that sd goes whole into the offset of a
  ZDA-fitted clock: **a ZDA clock's offset sd is then about 12 ms** (against < 1 ms from the
  AHRS), which becomes the shot times' sd. Measure the delay (e.g. the receiver's PPS on the
  laptop's serial line against the ZDA arrival) to do better. A delay given without its sd
  gets the default sd.
- ``rtk_logger_delay_s, sd_rtk_logger_delay_s``: the logger's delay after a sentence's last
  byte; default the AHRS logger's options (the same laptop logger), else the defaults above.
- ``rtk_baud``: baud rate of the RTK receiver's serial link (default :data:`DEFAULT_RTK_BAUD`).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mobilemap.errors import ConfigError, EstimationError, MobilemapError, ParseError
from mobilemap.io.ahrs440 import Ahrs440Data, read_ahrs440
from mobilemap.io.ahrs440_tables import FRAMING, PACKET_TABLES
from mobilemap.io.nmea import read_zda
from mobilemap.io.report import OnError, ReadReport, check_on_error
from mobilemap.project import ProjectConfig, number_option
from mobilemap.sync.clock import ClockCrossCheck, ClockFit, compare_clock_fits, fit_laptop_clock

__all__ = [
    "CLOCK_SOURCES",
    "DEFAULT_LOGGER_DELAY_S",
    "DEFAULT_RTK_BAUD",
    "DEFAULT_RTK_OUTPUT_DELAY_S",
    "DEFAULT_SD_LOGGER_DELAY_S",
    "DEFAULT_SD_RTK_OUTPUT_DELAY_S",
    "ClockSource",
    "LaptopClockFit",
    "ahrs_clock",
    "laptop_clock",
    "read_arrival_csv",
    "zda_clock",
]

#: Delay of a laptop serial logger after a packet's last byte, and its sd, s (driver and USB
#: adapter latency, typically 1-3 ms).
DEFAULT_LOGGER_DELAY_S = 0.002
DEFAULT_SD_LOGGER_DELAY_S = 0.001
#: RTK receiver's output delay after its epoch (before the first byte of the epoch's sentences),
#: s: the middle of the typical 20-60 ms, with the sd of a uniform over that range.
DEFAULT_RTK_OUTPUT_DELAY_S = 0.040
DEFAULT_SD_RTK_OUTPUT_DELAY_S = 0.040 / math.sqrt(12.0)
#: Baud rate of the RTK receiver's NMEA link.
DEFAULT_RTK_BAUD = 115200

ClockSource = Literal["auto", "ahrs", "zda"]
CLOCK_SOURCES: tuple[str, ...] = ("auto", "ahrs", "zda")


@dataclass(frozen=True, eq=False)
class LaptopClockFit:
    """The laptop clock the pipeline uses, and the other fit when there is one.

    Attributes
    ----------
    fit : ClockFit
        The fit of the chosen source.
    source : {"ahrs", "zda"}
        The chosen source.
    logger_delay_source : str
        Where the chosen source's logger delay came from (``"argument"``, ``"options"``,
        ``"default"``; ``"options (ahrs)"`` for a ZDA fit using the AHRS logger's).
    fits : dict of str to ClockFit
        Every fit made (``"ahrs"``, ``"zda"``).
    delay_sources : dict of str to str
        Where each delay came from, by option name (``"rtk_output_delay_s"``...).
    cross_check : ClockCrossCheck or None
        AHRS minus ZDA GPS time at the middle of the survey, when both were fitted.
    warnings : list of str
        The other source's failure (under ``on_error`` "warn"/"skip"), or an inconsistent
        cross-check.
    """

    fit: ClockFit
    source: str
    logger_delay_source: str
    fits: dict[str, ClockFit]
    delay_sources: dict[str, str] = field(default_factory=dict)
    cross_check: ClockCrossCheck | None = None
    warnings: list[str] = field(default_factory=list)


def read_arrival_csv(path: str | Path, *, what: str = "packet") -> tuple[np.ndarray, np.ndarray]:
    """An arrival log (``raw/ahrs_arrival.csv``, ``raw/rtk_arrival.csv``): offsets and stamps.

    Parameters
    ----------
    path : path
    what : str
        What a row stamps (``"packet"``, ``"sentence"``), for the messages.

    Returns
    -------
    byte_offset : ndarray of shape (N,), int64
        Offset of each logged record in its raw log, strictly increasing.
    t_pc_s : ndarray of shape (N,), s
        Its arrival stamp on the laptop clock.

    Raises
    ------
    ParseError
        Not ASCII, no header or a header without ``byte_offset`` and ``t_pc_s``, a row with the
        wrong number of fields or a field that is not a number, a byte offset that is negative,
        not an integer or not increasing, a stamp that is not finite (with the line).
    """
    p = Path(path)
    try:
        text = p.read_bytes().decode("ascii")
    except UnicodeDecodeError as exc:
        raise ParseError(
            f"non-ASCII byte {exc.object[exc.start : exc.start + 1]!r}; expected a CSV of"
            f" {what} arrival stamps",
            source=str(p),
            offset=exc.start,
        ) from None
    lines = text.splitlines()
    expected = f"expected a header line with byte_offset and t_pc_s ({what}_index optional)"
    if not lines or not lines[0].strip():
        raise ParseError(f"empty first line; {expected}", source=str(p), line=1)
    header = [c.strip() for c in lines[0].split(",")]
    missing = [c for c in ("byte_offset", "t_pc_s") if c not in header]
    if missing:
        raise ParseError(
            f"header {header} lacks columns {missing}; {expected}", source=str(p), line=1
        )
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if i > 0 and ln.strip()]
    ncol = len(header)
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0)
    line_no = np.array([i for i, _ in rows], dtype=np.int64)
    try:
        data = np.loadtxt(
            io.StringIO("\n".join(ln for _, ln in rows)),
            delimiter=",",
            ndmin=2,
            dtype=np.float64,
        )
        if data.shape[1] != ncol:
            raise ValueError("column count")
    except ValueError:
        for i, ln in rows:  # the slow way, to say where
            parts = ln.split(",")
            if len(parts) != ncol:
                raise ParseError(
                    f"{len(parts)} fields in {ln[:60]!r}, expected {ncol} ({', '.join(header)})",
                    source=str(p),
                    line=i,
                ) from None
            for name, v in zip(header, parts, strict=True):
                try:
                    float(v)
                except ValueError:
                    raise ParseError(
                        f"{name} {v.strip()!r} is not a number", source=str(p), line=i
                    ) from None
        raise  # pragma: no cover - loadtxt and float() disagree
    off_f = data[:, header.index("byte_offset")]
    t_pc = data[:, header.index("t_pc_s")]
    bad = ~np.isfinite(off_f) | (off_f < 0) | (off_f != np.round(off_f))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ParseError(
            f"byte_offset {off_f[k]!r}, expected a non-negative integer",
            source=str(p),
            line=int(line_no[k]),
        )
    if not np.all(np.isfinite(t_pc)):
        k = int(np.flatnonzero(~np.isfinite(t_pc))[0])
        raise ParseError(f"t_pc_s {t_pc[k]!r} is not finite", source=str(p), line=int(line_no[k]))
    off = off_f.astype(np.int64)
    dec = np.flatnonzero(np.diff(off) <= 0)
    if dec.size:
        k = int(dec[0]) + 1
        raise ParseError(
            f"byte_offset {off[k]} after {off[k - 1]} (line {line_no[k - 1]}): expected one row"
            f" per {what} in log order, offsets increasing",
            source=str(p),
            line=int(line_no[k]),
        )
    return off, t_pc


def _join(off: np.ndarray, record_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(hit mask over the records, row index in the arrival log of each hit)."""
    if off.size == 0:
        return np.zeros(record_offset.size, bool), np.zeros(0, np.int64)
    j = np.minimum(np.searchsorted(off, record_offset), off.size - 1)
    hit = off[j] == record_offset
    return hit, j[hit]


def ahrs_clock(
    cfg: ProjectConfig,
    root: Path,
    on_error: OnError,
    logger_delay_s: float | None,
    sd_logger_delay_s: float | None,
    reports: dict[str, ReadReport],
) -> tuple[ClockFit, str]:
    """The laptop clock from the AHRS packets' GPS tags and their arrival stamps.

    Parameters
    ----------
    cfg : ProjectConfig
    root : Path
        The project folder.
    on_error : {"raise", "warn", "skip"}
        Policy of the AHRS reader.
    logger_delay_s, sd_logger_delay_s : float or None, s
        Logger delay after a packet's last byte and its sd (None: options, else defaults).
    reports : dict
        Receives the AHRS reader's report as ``"ahrs"``.

    Returns
    -------
    (ClockFit, str)
        The fit and where the logger delay came from.

    Raises
    ------
    ConfigError
        ``[raw]`` lacks ``ahrs`` or ``ahrs_arrival``.
    EstimationError
        Fewer than 2 packets with an arrival stamp.
    ParseError
        Damaged AHRS log (under "raise") or arrival log.
    """
    raw = cfg.raw
    if raw.ahrs is None or raw.ahrs_arrival is None:
        raise ConfigError(
            "project.toml: [raw] needs ahrs and ahrs_arrival (the AHRS packets and their laptop"
            " arrival stamps) to relate the laptop clock of the capture to GPS time"
        )
    fit, src, _ = fit_ahrs_arrivals(
        cfg,
        cfg.resolve(raw.ahrs, root),
        cfg.resolve(raw.ahrs_arrival, root),
        on_error,
        logger_delay_s,
        sd_logger_delay_s,
        reports,
    )
    return fit, src


def fit_ahrs_arrivals(
    cfg: ProjectConfig,
    ahrs_path: Path,
    arrival_path: Path,
    on_error: OnError,
    logger_delay_s: float | None,
    sd_logger_delay_s: float | None,
    reports: dict[str, ReadReport],
) -> tuple[ClockFit, str, Ahrs440Data]:
    """The laptop clock from an AHRS log and its arrival log (the survey's or a bench's).

    The logger delay comes from the arguments, else ``[options.sync] ahrs_logger_delay_s`` /
    ``sd_ahrs_logger_delay_s``, else the defaults; the wire time from ``[sensors.ahrs] baud``.

    Returns
    -------
    (ClockFit, str, Ahrs440Data)
        The fit, where the logger delay came from, and the AHRS log as read.

    Raises
    ------
    EstimationError
        Fewer than 2 packets with an arrival stamp.
    ParseError
        Damaged AHRS log (under "raise") or arrival log.
    """
    res = read_ahrs440(ahrs_path, week=cfg.gps_week, on_error=on_error)
    reports["ahrs"] = res.report
    d = res.data
    off, t_pc = read_arrival_csv(arrival_path, what="packet")
    # join on the byte offset: robust to packets the reader rejected or the logger missed
    hit, j = _join(off, np.asarray(d.byte_offset, dtype=np.int64))
    if int(np.sum(hit)) < 2:
        raise EstimationError(
            f"{arrival_path}: only {int(np.sum(hit))} of {len(d)} AHRS packets have an arrival"
            " stamp; at least 2 are needed to fit the laptop clock"
        )
    sizes = np.array([PACKET_TABLES[str(t)].size + FRAMING for t in d.packet_type[hit]])
    opt = cfg.stage_options("sync")
    if logger_delay_s is not None:
        ld, src = float(logger_delay_s), "argument"
        sd_ld = float(sd_logger_delay_s) if sd_logger_delay_s is not None else 0.0
    elif "ahrs_logger_delay_s" in opt:
        ld, src = float(opt["ahrs_logger_delay_s"]), "options"
        sd_ld = float(opt.get("sd_ahrs_logger_delay_s", 0.0))
    else:
        ld, src = DEFAULT_LOGGER_DELAY_S, "default"
        sd_ld = DEFAULT_SD_LOGGER_DELAY_S if sd_logger_delay_s is None else float(sd_logger_delay_s)
    baud = float(cfg.sensors.ahrs.baud) if cfg.sensors.ahrs is not None else 38400.0
    fit = fit_laptop_clock(
        t_pc[j],
        d.solution.t_gps_s[hit],
        packet_bytes=sizes,
        baud=baud,
        logger_delay_s=ld,
        sd_logger_delay_s=sd_ld,
    )
    return fit, src, d


def _rtk_delays(
    opt: dict[str, Any],
    output_delay_s: float | None,
    sd_output_delay_s: float | None,
    logger_delay_s: float | None,
    sd_logger_delay_s: float | None,
) -> tuple[float, float, float, float, float, dict[str, str]]:
    """(output delay, its sd, logger delay, its sd, baud, sources) for a ZDA fit."""
    src: dict[str, str] = {}
    if output_delay_s is not None:
        d_out, src["rtk_output_delay_s"] = float(output_delay_s), "argument"
    elif "rtk_output_delay_s" in opt:
        d_out, src["rtk_output_delay_s"] = (
            number_option(opt, "rtk_output_delay_s", section="sync"),
            "options",
        )
    else:
        d_out, src["rtk_output_delay_s"] = DEFAULT_RTK_OUTPUT_DELAY_S, "default"
    if sd_output_delay_s is not None:
        sd_out = float(sd_output_delay_s)
    elif "sd_rtk_output_delay_s" in opt:
        sd_out = number_option(opt, "sd_rtk_output_delay_s", section="sync")
    else:
        sd_out = DEFAULT_SD_RTK_OUTPUT_DELAY_S  # also for a delay given without its sd
    if logger_delay_s is not None:
        ld, src["rtk_logger_delay_s"] = float(logger_delay_s), "argument"
        sd_ld = float(sd_logger_delay_s) if sd_logger_delay_s is not None else 0.0
    else:
        for key, name in (("rtk", "options"), ("ahrs", "options (ahrs)")):
            if f"{key}_logger_delay_s" in opt:
                ld, src["rtk_logger_delay_s"] = (
                    number_option(opt, f"{key}_logger_delay_s", section="sync"),
                    name,
                )
                sd_key = f"sd_{key}_logger_delay_s"
                sd_ld = number_option(opt, sd_key, section="sync") if sd_key in opt else 0.0
                break
        else:
            ld, src["rtk_logger_delay_s"] = DEFAULT_LOGGER_DELAY_S, "default"
            sd_ld = DEFAULT_SD_LOGGER_DELAY_S
        if sd_logger_delay_s is not None:
            sd_ld = float(sd_logger_delay_s)
    if "rtk_baud" in opt:
        baud, src["rtk_baud"] = number_option(opt, "rtk_baud", section="sync"), "options"
    else:
        baud, src["rtk_baud"] = float(DEFAULT_RTK_BAUD), "default"
    for name, v in (("rtk_output_delay_s", d_out), ("rtk_logger_delay_s", ld), ("rtk_baud", baud)):
        if not (math.isfinite(v) and v >= 0.0) or (name == "rtk_baud" and v <= 0.0):
            raise ConfigError(f"{name} = {v!r}: expected a non-negative number (baud > 0)")
    if not (sd_out >= 0.0 and sd_ld >= 0.0):
        raise ConfigError(f"delay sds must be non-negative, got {sd_out!r} and {sd_ld!r}")
    return d_out, sd_out, ld, sd_ld, baud, src


def zda_clock(
    cfg: ProjectConfig,
    root: Path,
    on_error: OnError,
    reports: dict[str, ReadReport],
    *,
    output_delay_s: float | None = None,
    sd_output_delay_s: float | None = None,
    logger_delay_s: float | None = None,
    sd_logger_delay_s: float | None = None,
) -> tuple[ClockFit, dict[str, str]]:
    """The laptop clock from the RTK receiver's ZDA sentences and their arrival stamps.

    Each ZDA arrives at ``t_zda + output delay + wire(burst start .. ZDA end) + logger delay``
    plus a one-sided jitter (see the module docstring for the delays' sources).

    Parameters
    ----------
    cfg : ProjectConfig
    root : Path
    on_error : {"raise", "warn", "skip"}
        Policy of the NMEA reader.
    reports : dict
        Receives the ZDA reader's report as ``"rtk"``.
    output_delay_s, sd_output_delay_s : float, optional, s
        Receiver output delay and its sd (override ``[options.sync]``).
    logger_delay_s, sd_logger_delay_s : float, optional, s
        Logger delay after a sentence's last byte and its sd.

    Returns
    -------
    (ClockFit, dict)
        The fit (its offset sd includes the output and logger delays' sds) and where each delay
        came from.

    Raises
    ------
    ConfigError
        ``[raw]`` lacks ``rtk`` or ``rtk_arrival``, the RTK log is not NMEA, a bad option.
    EstimationError
        Fewer than 2 ZDA sentences with an arrival stamp.
    ParseError
        Damaged NMEA log (under "raise") or arrival log.
    """
    raw = cfg.raw
    if raw.rtk is None or raw.rtk_arrival is None:
        raise ConfigError(
            "project.toml: [raw] needs rtk and rtk_arrival (the RTK receiver's NMEA log with ZDA"
            " sentences and their laptop arrival stamps) to fit the laptop clock on ZDA"
        )
    fmt = cfg.sensors.rtk.format if cfg.sensors.rtk is not None else "nmea"
    if fmt != "nmea":
        raise ConfigError(
            f"project.toml: [sensors.rtk] format is {fmt!r}; a ZDA clock fit needs an NMEA log"
        )
    d_out, sd_out, ld, sd_ld, baud, src = _rtk_delays(
        cfg.stage_options("sync"),
        output_delay_s,
        sd_output_delay_s,
        logger_delay_s,
        sd_logger_delay_s,
    )
    res = read_zda(cfg.resolve(raw.rtk, root), on_error=on_error)
    reports["rtk"] = res.report
    z = res.data
    arr_path = cfg.resolve(raw.rtk_arrival, root)
    off, t_pc = read_arrival_csv(arr_path, what="sentence")
    hit, j = _join(off, z.byte_offset)
    if int(np.sum(hit)) < 2:
        raise EstimationError(
            f"{arr_path}: only {int(np.sum(hit))} of {len(z)} ZDA sentences of {raw.rtk} have an"
            " arrival stamp; at least 2 are needed to fit the laptop clock"
        )
    fit = fit_laptop_clock(
        t_pc[j],
        z.t_gps_s[hit],
        packet_bytes=(z.end_offset - z.burst_offset)[hit],
        baud=baud,
        logger_delay_s=ld,
        sd_logger_delay_s=sd_ld,
        sender_delay_s=d_out,
        sd_sender_delay_s=sd_out,
    )
    return fit, src


def _available(cfg: ProjectConfig, root: Path) -> dict[str, str | None]:
    """Per source: None when usable, else what is missing."""
    raw = cfg.raw
    out: dict[str, str | None] = {}
    for name, log, arr in (
        ("ahrs", raw.ahrs, raw.ahrs_arrival),
        ("zda", raw.rtk, raw.rtk_arrival),
    ):
        key = "ahrs" if name == "ahrs" else "rtk"
        if log is None or arr is None:
            out[name] = f"[raw] {key} and {key}_arrival"
        elif not cfg.resolve(arr, root).is_file():
            out[name] = f"the file {arr} (named by [raw] {key}_arrival)"
        else:
            out[name] = None
    return out


def laptop_clock(
    cfg: ProjectConfig,
    root: Path,
    on_error: OnError = "raise",
    *,
    clock_source: str | None = None,
    ahrs_logger_delay_s: float | None = None,
    sd_ahrs_logger_delay_s: float | None = None,
    rtk_output_delay_s: float | None = None,
    sd_rtk_output_delay_s: float | None = None,
    reports: dict[str, ReadReport] | None = None,
) -> LaptopClockFit:
    """Fit the laptop clock from the AHRS packets or the ZDA sentences, and cross-check.

    Parameters
    ----------
    cfg : ProjectConfig
    root : Path
        The project folder.
    on_error : {"raise", "warn", "skip"}
        Policy of the readers. Under "warn"/"skip" a failure of the source *not* chosen only
        drops the cross-check (with a warning).
    clock_source : {"auto", "ahrs", "zda"}, optional
        Overrides ``[options.sync] clock_source`` (default ``"auto"``: the AHRS when its arrival
        log exists, else ZDA).
    ahrs_logger_delay_s, sd_ahrs_logger_delay_s : float, optional, s
        AHRS logger delay and its sd.
    rtk_output_delay_s, sd_rtk_output_delay_s : float, optional, s
        RTK receiver output delay and its sd.
    reports : dict, optional
        Receives the readers' reports (``"ahrs"``, ``"rtk"``).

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
    pol = check_on_error(on_error)
    reps = reports if reports is not None else {}
    opt = cfg.stage_options("sync")
    choice = clock_source if clock_source is not None else opt.get("clock_source", "auto")
    if choice not in CLOCK_SOURCES:
        raise ConfigError(f"clock_source {choice!r}: expected one of {CLOCK_SOURCES}")
    avail = _available(cfg, root)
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
            fits["ahrs"], delay_sources["ahrs_logger_delay_s"] = ahrs_clock(
                cfg, root, pol, ahrs_logger_delay_s, sd_ahrs_logger_delay_s, reps
            )
        else:
            fits["zda"], src = zda_clock(
                cfg,
                root,
                pol,
                reps,
                output_delay_s=rtk_output_delay_s,
                sd_output_delay_s=sd_rtk_output_delay_s,
            )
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
