"""NMEA 0183 reader and writer (thesis annex A): GGA, VTG, RMC, GST and ZDA sentences.

Sentences read (any two-letter talker: GP, GN, GL, GA, BD, IN, ...):

=====  ===================================================================================
GGA    UTC time, latitude, longitude, fix quality (0-8 -> :class:`~mobilemap.records.FixQuality`),
       satellites used, HDOP, altitude above mean sea level, geoid separation. One output row
       per GGA. ``h_m = altitude + separation`` (ellipsoidal), ``undulation_m = separation``;
       an empty separation is read as 0 (the receivers that leave it empty report an
       ellipsoidal altitude), leaves ``undulation_m`` NaN and is counted in
       ``report.extra["geoid_separation_missing"]``.
VTG    true course over ground and speed (km/h field, else knots) -> ``vel_ned_mps`` north and
       east; the down component is NaN. VTG has no time field: it belongs to the epoch of the
       last timed sentence before it (receivers emit it after RMC or GGA), or to the first
       epoch when it comes before any.
RMC    UTC time and date; speed and course (used for the velocity when the epoch has no VTG
       and the status is A, valid).
GST    ``sd_n_m`` = standard deviation of latitude error, ``sd_e_m`` = of longitude error,
       ``sd_d_m`` = of altitude error.
ZDA    UTC time and date.
=====  ===================================================================================

Epochs. Sentences with the same UTC time of day, consecutive in the stream, form one epoch
(with VTG as above); each epoch that has a GGA gives one row of
:class:`~mobilemap.records.GnssFixes`. The date of an epoch is that of its RMC or ZDA, else it
is carried from the nearest dated epoch (forward, or backward for epochs before the first
dated one), adding (subtracting) a day where the time of day steps back (forward) by more
than 12 h: a midnight crossing. With no RMC/ZDA the ``date`` argument is the date of the first
epoch. With no date at all, under ``on_error="raise"`` a :class:`~mobilemap.errors.ConfigError`
is raised; under ``"skip"``/``"warn"`` ``t_gps_s`` holds UTC seconds since 00:00 of the first
epoch's day (beyond 86400 after a midnight) and ``report.extra["time_scale"]`` is
``"utc_seconds_of_day"`` (otherwise ``"gps"``). UTC is converted to GPS time with
:mod:`mobilemap.timebase` (leap seconds).

Problems and how they are reported (reason in ``report.rejected_by_reason``):
``checksum`` (``*hh`` missing or not the XOR of the characters between ``$`` and ``*``),
``not_ascii`` (a sentence holding bytes that are not printable ASCII text),
``malformed`` (unparseable address or fields in a sentence we read), ``truncated`` (a sentence
cut by the end of the data or by binary bytes), ``garbage`` (one per run of bytes that are
neither NMEA nor UBX), ``duplicate`` (a second sentence of one type in one epoch; the first is
kept), ``time_order`` (an epoch earlier than the previous row). Valid sentences of other types
are counted in ``report.extra["ignored_by_type"]``, and so are the UBX frames of a mixed stream,
by name (``"NAV-PVT"``; damaged ones as ``"UBX (damaged)"``; their totals also in
``extra["ubx_frames_ignored"]`` and ``extra["ubx_frames_damaged"]``), blank bytes
between sentences in ``extra["blank_bytes"]``; none of these is a rejection.

:func:`read_zda` gives the ZDA sentences' GPS times with their byte offsets and the start of
their epoch's burst, for fitting a computer clock on their arrival stamps (thesis 7.5.1).
"""

from __future__ import annotations

import datetime as _dt
import io
import math
import re
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pynmea2

from mobilemap import timebase
from mobilemap.errors import ChecksumError, ConfigError, ParseError, TruncatedRecordError
from mobilemap.io.atomic import atomic_write_bytes
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_on_error,
    in_time_order,
    source_name,
)
from mobilemap.io.ubx import UBX_DAMAGED_KEY, read_source, scan_frames, ubx_name
from mobilemap.records import GnssFixes

__all__ = [
    "ZdaTimes",
    "iter_nmea_sentences",
    "nmea_checksum",
    "read_nmea",
    "read_zda",
    "write_nmea",
]

USED_TYPES = ("GGA", "VTG", "RMC", "GST", "ZDA")
_TIMED = ("GGA", "RMC", "GST", "ZDA")
_KNOT_MPS = 1852.0 / 3600.0
_KMH_MPS = 1.0 / 3.6
_HALF_DAY = 43200.0
_ADDRESS = re.compile(r"[A-Z0-9]{2,10}\Z")
_HEX2 = re.compile(r"[0-9A-Fa-f]{2}\Z")
_TIME = re.compile(r"(\d{2})(\d{2})(\d{2}(?:\.\d*)?)\Z")
_NUM = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)\Z")


def nmea_checksum(body: str) -> int:
    """XOR of the characters of a sentence between ``$`` and ``*``."""
    # XOR-fold the bytes as one integer, halving its width: a few big-int operations, not a
    # Python loop over the characters
    raw = body.encode("ascii")
    x, width = int.from_bytes(raw, "little"), len(raw)
    while width > 1:
        half = (width + 1) // 2
        x = (x >> (8 * half)) ^ (x & ((1 << (8 * half)) - 1))
        width = half
    return x


def iter_nmea_sentences(
    source: str | Path | bytes | BinaryIO,
) -> Iterator[tuple[int, int, str]]:
    """The complete NMEA sentences of a stream (NMEA, or mixed with UBX), checksums unchecked.

    Yields
    ------
    (line_no, byte_offset, raw) : (int, int, str)
        1-based line number, byte offset of the ``$``, and the sentence without its line
        terminator.
    """
    for fr in scan_frames(read_source(source)):
        if fr.kind == "nmea":
            yield fr.line, fr.offset, fr.raw.rstrip(b"\r\n").decode("ascii")


# --- field conversion --------------------------------------------------------------------------


class _Bad(ValueError):
    """A field that does not hold what its sentence type says."""


def _num(s: str, what: str) -> float:
    if s == "":
        return math.nan
    if not _NUM.match(s):
        raise _Bad(f"{what} {s!r} is not a number")
    return float(s)


def _int(s: str, what: str) -> int | None:
    if s == "":
        return None
    if not (s.isascii() and s.isdigit()):
        raise _Bad(f"{what} {s!r} is not an integer")
    return int(s)


def _n_sats(s: str) -> int:
    """Satellites in use (0 when empty); more than 999 is not a count a receiver gives."""
    n = _int(s, "satellites") or 0
    if n > 999:
        raise _Bad(f"satellites {s!r}, expected 0-999")
    return n


def _tod(s: str) -> float | None:
    """hhmmss.ss -> seconds of day (None for an empty field)."""
    if s == "":
        return None
    m = _TIME.match(s)
    if not m:
        raise _Bad(f"time {s!r} is not hhmmss.ss")
    hh, mm, ss = int(m[1]), int(m[2]), float(m[3])
    if hh > 23 or mm > 59 or ss >= 61.0:
        raise _Bad(f"time {s!r} out of range")
    return hh * 3600 + mm * 60 + ss


def _angle(value: str, hemi: str, deg_digits: int, what: str) -> float:
    """(d)ddmm.mmmm + N/S/E/W -> radians (NaN when empty)."""
    if value == "" and hemi == "":
        return math.nan
    if hemi not in ("NS" if deg_digits == 2 else "EW") or len(value) < deg_digits + 2:
        raise _Bad(f"{what} {value!r},{hemi!r} is not {'d' * deg_digits}mm.mmm,hemisphere")
    deg = _int(value[:deg_digits], what)
    minutes = _num(value[deg_digits:], what)
    if deg is None or not (0.0 <= minutes < 60.0):
        raise _Bad(f"{what} {value!r}: minutes out of range")
    x = math.radians(deg + minutes / 60.0)
    return -x if hemi in "SW" else x


def _date_ddmmyy(s: str) -> _dt.date | None:
    if s == "":
        return None
    if len(s) != 6 or not s.isdigit():
        raise _Bad(f"date {s!r} is not ddmmyy")
    yy = int(s[4:])
    try:
        # NMEA two-digit years: 80-99 -> 19xx (GPS starts 1980), 00-79 -> 20xx.
        return _dt.date(1900 + yy if yy >= 80 else 2000 + yy, int(s[2:4]), int(s[:2]))
    except ValueError as exc:
        raise _Bad(f"date {s!r}: {exc}") from None


# --- reading -----------------------------------------------------------------------------------


@dataclass
class _Epoch:
    tod: float | None
    line: int
    offset: int
    date: _dt.date | None = None
    fields: dict[str, Any] = field(default_factory=dict)
    lines: dict[str, int] = field(default_factory=dict)


#: pynmea2's field positions of the sentence types read (pynmea2 stays the definition).
_FIELD_INDEX = {k: pynmea2.TalkerSentence.sentence_types[k].name_to_idx for k in USED_TYPES}


def _sentence_data(text: str, star: int) -> list[str]:
    """Data fields of a checksum-verified talker sentence ``$ttsss,...*hh``, split as pynmea2.

    Raises
    ------
    _Bad
        What pynmea2's sentence pattern refuses: no comma after the address, a ``*`` inside.
    """
    if text[6:7] != "," or "*" in text[7:star]:
        raise _Bad("not a talker sentence '$ttsss,...*hh'")
    return text[7:star].split(",")


def _decode(kind: str, data: list[str]) -> tuple[float | None, dict[str, Any]]:
    """(time of day or None, fields) of one sentence's data fields; raises _Bad."""
    index = _FIELD_INDEX[kind]

    def g(name: str) -> str:
        i = index[name]
        return data[i].strip() if i < len(data) else ""

    if kind == "GGA":
        q = _int(g("gps_qual"), "fix quality")
        if q is not None and q > 8:
            raise _Bad(f"fix quality {q}, expected 0-8")
        alt, sep = _num(g("altitude"), "altitude"), _num(g("geo_sep"), "geoid separation")
        return _tod(g("timestamp")), {
            "lat": _angle(g("lat"), g("lat_dir"), 2, "latitude"),
            "lon": _angle(g("lon"), g("lon_dir"), 3, "longitude"),
            "q": 0 if q is None else q,
            "ns": _n_sats(g("num_sats")),
            "hdop": _num(g("horizontal_dil"), "HDOP"),
            "alt": alt,
            "sep": sep,
        }
    if kind == "VTG":
        kmh = _num(g("spd_over_grnd_kmph"), "speed km/h")
        kts = _num(g("spd_over_grnd_kts"), "speed knots")
        speed = kmh * _KMH_MPS if math.isfinite(kmh) else kts * _KNOT_MPS
        return None, {"speed": speed, "course": _num(g("true_track"), "course")}
    if kind == "RMC":
        return _tod(g("timestamp")), {
            "date": _date_ddmmyy(g("datestamp")),
            "valid": g("status") == "A",
            "speed": _num(g("spd_over_grnd"), "speed") * _KNOT_MPS,
            "course": _num(g("true_course"), "course"),
        }
    if kind == "GST":
        return _tod(g("timestamp")), {
            "sdn": _num(g("std_dev_latitude"), "latitude sigma"),
            "sde": _num(g("std_dev_longitude"), "longitude sigma"),
            "sdd": _num(g("std_dev_altitude"), "altitude sigma"),
        }
    # ZDA
    d, mo, y = _int(g("day"), "day"), _int(g("month"), "month"), _int(g("year"), "year")
    date = None
    if d is not None and mo is not None and y is not None:
        try:
            date = _dt.date(y, mo, d)
        except ValueError as exc:
            raise _Bad(f"date {y}-{mo}-{d}: {exc}") from None
    return _tod(g("timestamp")), {"date": date}


def _velocity(speed: float, course_deg: float) -> tuple[float, float, float]:
    if speed == 0.0 and not math.isfinite(course_deg):
        return (0.0, 0.0, math.nan)  # receivers leave the course empty when standing still
    c = math.radians(course_deg)
    return (speed * math.cos(c), speed * math.sin(c), math.nan)


def read_nmea(
    source: str | Path | bytes | BinaryIO,
    *,
    on_error: OnError = "raise",
    date: _dt.date | None = None,
) -> ReadResult[GnssFixes]:
    """Read GNSS fixes from NMEA 0183 sentences (a text log, or a stream mixed with UBX).

    See the module docstring for the sentences, fields, epochs, dates and the reasons of
    rejection.

    Parameters
    ----------
    source : path, bytes or binary file
    on_error : {"raise", "warn", "skip"}
    date : datetime.date, optional
        UTC date of the first epoch, used when no RMC or ZDA gives one.

    Returns
    -------
    ReadResult of GnssFixes
        One row per GGA epoch; ``report.by_type`` counts the sentences read by type
        (``"GGA"``...), ``report.extra["talkers"]`` by talker.

    Raises
    ------
    ChecksumError, TruncatedRecordError, ParseError
        Under ``on_error="raise"``, the first problem met, with its line and byte offset.
    ConfigError
        Under ``"raise"``, GGA epochs but no date (no RMC/ZDA and ``date`` is None).
    """
    return read_nmea_data(read_source(source), source_name(source), on_error, date)


def read_nmea_data(
    data: bytes, name: str, on_error: OnError = "raise", date: _dt.date | None = None
) -> ReadResult[GnssFixes]:
    """:func:`read_nmea` of bytes already read, ``name`` being their source in messages."""
    pol = check_on_error(on_error)
    report = ReadReport(source=name, format="nmea", on_error=pol)
    ignored: Counter[str] = Counter()
    talkers: Counter[str] = Counter()
    extra: Counter[str] = Counter()
    epochs: list[_Epoch] = []
    pending: list[tuple[str, dict[str, Any], int, int]] = []  # untimed before any epoch
    skipped = 0

    def reject(reason: str, exc: ParseError, nbytes: int) -> None:
        nonlocal skipped
        skipped += nbytes
        report.reject(reason, exc)

    for fr in scan_frames(data):
        k = fr.kind
        where: dict[str, Any] = {"source": name, "offset": fr.offset, "line": fr.line}
        if k == "ubx":
            extra["ubx_frames_ignored"] += 1
            ignored[ubx_name(fr.raw)] += 1
            continue
        if k in ("ubx_checksum", "ubx_truncated"):
            extra["ubx_frames_damaged"] += 1
            ignored[UBX_DAMAGED_KEY] += 1
            continue
        if k == "blank":
            skipped += len(fr.raw)
            extra["blank_bytes"] += len(fr.raw)
            continue
        if k == "garbage":
            reject(
                "garbage",
                ParseError(
                    f"{len(fr.raw)} bytes that are neither an NMEA sentence nor a UBX frame"
                    f" (starting {fr.raw[:16]!r})",
                    **where,
                ),
                len(fr.raw),
            )
            continue
        if k == "nmea_bad_bytes":
            reject("not_ascii", _not_ascii(fr.raw, fr.offset, where), len(fr.raw))
            continue
        text = fr.raw.rstrip(b"\r\n").decode("ascii")
        if k == "nmea_truncated":
            reject(
                "truncated",
                TruncatedRecordError(
                    f"NMEA sentence cut short: {text[:40]!r} has no '*hh' checksum and line end",
                    **where,
                ),
                len(fr.raw),
            )
            continue
        star = text.rfind("*")
        if star < 0 or not _HEX2.match(text[star + 1 :]):
            reject(
                "checksum",
                ChecksumError(f"NMEA sentence without a '*hh' checksum: {text[:40]!r}", **where),
                len(fr.raw),
            )
            continue
        got, want = int(text[star + 1 :], 16), nmea_checksum(text[1:star])
        if got != want:
            reject(
                "checksum",
                ChecksumError(
                    f"NMEA checksum {got:02X} in {text[:40]!r}, expected {want:02X}", **where
                ),
                len(fr.raw),
            )
            continue
        address = text[1:star].split(",", 1)[0]
        if not _ADDRESS.match(address):
            reject(
                "malformed",
                ParseError(f"NMEA address {address!r} is not a talker and type", **where),
                len(fr.raw),
            )
            continue
        kind = address if address.startswith("P") else address[2:]
        if kind not in USED_TYPES:
            ignored[kind] += 1
            continue
        try:
            tod, vals = _decode(kind, _sentence_data(text, star))
        except (_Bad, ValueError, KeyError, IndexError) as exc:
            reject("malformed", ParseError(f"{kind} {text[:60]!r}: {exc}", **where), len(fr.raw))
            continue
        if tod is None and kind in _TIMED:
            extra[f"{kind.lower()}_without_time"] += 1  # valid sentence, no epoch to place it in
            report.accept(kind)
            talkers[address[:2]] += 1
            continue
        # Place it in an epoch.
        if tod is None:
            if not epochs:
                pending.append((kind, vals, fr.line, fr.offset))
                report.accept(kind)
                talkers[address[:2]] += 1
                continue
            ep = epochs[-1]
        elif epochs and epochs[-1].tod == tod:
            ep = epochs[-1]
        else:
            ep = _Epoch(tod, fr.line, fr.offset)
            epochs.append(ep)
            for pk, pv, pl, _po in pending:
                ep.fields[pk] = pv
                ep.lines[pk] = pl
            pending.clear()
        if kind in ep.fields:
            reject(
                "duplicate",
                ParseError(
                    f"second {kind} in the epoch of line {ep.line} (the one on line"
                    f" {ep.lines[kind]} is kept)",
                    **where,
                ),
                len(fr.raw),
            )
            continue
        ep.fields[kind] = vals
        ep.lines[kind] = fr.line
        if kind in ("RMC", "ZDA") and vals["date"] is not None:
            ep.date = vals["date"]
        report.accept(kind)
        talkers[address[:2]] += 1
    if pending:
        extra["vtg_without_epoch"] += len(pending)

    report.bytes_read = len(data)
    report.bytes_skipped = skipped
    report.extra["ignored_by_type"] = dict(ignored)
    report.extra["talkers"] = dict(talkers)
    for key in ("ubx_frames_ignored", "ubx_frames_damaged", "blank_bytes"):
        report.extra[key] = extra.pop(key, 0)
    report.extra.update(extra)

    fixes = _epochs2fixes(epochs, report, name, date, pol)
    return ReadResult(fixes, report)


def _not_ascii(raw: bytes, offset: int, where: dict[str, Any]) -> ParseError:
    """The error of a sentence holding bytes that are not printable ASCII."""
    bad = [i for i, b in enumerate(raw.rstrip(b"\r\n")) if not 0x20 <= b <= 0x7E]
    first = bad[0] if bad else 0
    text = raw.rstrip(b"\r\n").decode("ascii", errors="backslashreplace")
    return ParseError(
        f"NMEA sentence with {len(bad)} byte(s) that are not ASCII text (first 0x{raw[first]:02X}"
        f" at byte {offset + first}; NMEA 0183 is printable ASCII, is the log re-encoded?):"
        f" '{text[:60]}'",
        **where,
    )


def _assign_dates(epochs: list[_Epoch], first_date: _dt.date | None) -> list[_dt.date] | None:
    """A UTC date for every epoch (see the module docstring), or None if none is known."""
    n = len(epochs)
    if n == 0:
        return []
    dated = [i for i, e in enumerate(epochs) if e.date is not None]
    if not dated and first_date is None:
        return None
    out: list[_dt.date | None] = [e.date for e in epochs]
    if not dated:
        out[0] = first_date
        dated = [0]
    one = _dt.timedelta(days=1)
    i0 = dated[0]
    for i in range(i0 - 1, -1, -1):  # backward from the first dated epoch
        prev = out[i + 1]
        assert prev is not None
        out[i] = prev - one if _tod_of(epochs[i]) - _tod_of(epochs[i + 1]) > _HALF_DAY else prev
    for i in range(i0 + 1, n):
        if out[i] is None:
            prev = out[i - 1]
            assert prev is not None
            step = _tod_of(epochs[i]) - _tod_of(epochs[i - 1])
            out[i] = prev + one if step < -_HALF_DAY else prev
    return [d for d in out if d is not None]


def _tod_of(e: _Epoch) -> float:
    assert e.tod is not None
    return e.tod


def _epochs2fixes(
    epochs: list[_Epoch], report: ReadReport, name: str, date: _dt.date | None, pol: OnError
) -> GnssFixes:
    gga_epochs = [e for e in epochs if "GGA" in e.fields]
    report.extra["epochs_without_gga"] = len(epochs) - len(gga_epochs)
    dates = _assign_dates(epochs, date)
    if dates is None:
        if gga_epochs and pol == "raise":
            raise ConfigError(
                f"{name}: no RMC or ZDA sentence gives the date; pass date= (or"
                " on_error='skip' to keep UTC seconds of day)"
            )
        report.extra["time_scale"] = "utc_seconds_of_day"
        # Seconds since 00:00 of the first epoch's day, a day added at each midnight.
        tod = np.array([_tod_of(e) for e in epochs], dtype=np.float64)
        day = np.concatenate([[0], np.cumsum(np.diff(tod) < -_HALF_DAY)]) if tod.size else tod
        t_all = tod + timebase.SECONDS_PER_DAY * day
    else:
        report.extra["time_scale"] = "gps"
        t_all = np.array(
            [float(timebase.utc_tod2gps(d, _tod_of(e))) for d, e in zip(dates, epochs, strict=True)]
        )
    rows: list[dict[str, Any]] = []
    missing_sep = 0
    has_gga = np.array(["GGA" in e.fields for e in epochs], dtype=bool)
    in_order = np.zeros(len(epochs), dtype=bool)
    in_order[has_gga] = in_time_order(t_all[has_gga]) if has_gga.any() else []
    for e, t, ok in zip(epochs, t_all.tolist(), in_order.tolist(), strict=True):
        gga = e.fields.get("GGA")
        if gga is None:
            continue
        if not ok:
            # the GGA was counted as read; it is rejected instead (its epoch-mates stay read)
            report.records -= 1
            report.by_type["GGA"] -= 1
            report.reject(
                "time_order",
                ParseError(
                    f"GGA epoch at {t:.3f} s out of time order (the epochs around it are"
                    " kept); expected non-decreasing time",
                    source=name,
                    line=e.lines["GGA"],
                ),
            )
            continue
        sep = gga["sep"]
        if not math.isfinite(sep) and math.isfinite(gga["alt"]):
            missing_sep += 1
        vel = (math.nan, math.nan, math.nan)
        vtg, rmc = e.fields.get("VTG"), e.fields.get("RMC")
        if vtg is not None and math.isfinite(vtg["speed"]):
            vel = _velocity(vtg["speed"], vtg["course"])
        elif rmc is not None and rmc["valid"] and math.isfinite(rmc["speed"]):
            vel = _velocity(rmc["speed"], rmc["course"])
        gst = e.fields.get("GST", {})
        rows.append(
            {
                "t": t,
                "lat": gga["lat"],
                "lon": gga["lon"],
                "h": gga["alt"] + (sep if math.isfinite(sep) else 0.0),
                "und": sep,
                "q": gga["q"],
                "ns": gga["ns"],
                "hdop": gga["hdop"],
                "sdn": gst.get("sdn", math.nan),
                "sde": gst.get("sde", math.nan),
                "sdd": gst.get("sdd", math.nan),
                "vel": vel,
            }
        )
    report.extra["geoid_separation_missing"] = missing_sep
    if not rows:
        return GnssFixes.empty(source=name)

    def col(k: str, dtype: Any = np.float64) -> np.ndarray:
        return np.array([r[k] for r in rows], dtype=dtype)

    return GnssFixes(
        t_gps_s=col("t"),
        lat_rad=col("lat"),
        lon_rad=col("lon"),
        h_m=col("h"),
        quality=col("q", np.int8),
        n_sats=col("ns", np.int16),
        hdop=col("hdop", np.float32),
        sd_n_m=col("sdn"),
        sd_e_m=col("sde"),
        sd_d_m=col("sdd"),
        vel_ned_mps=np.array([r["vel"] for r in rows], dtype=np.float64).reshape(-1, 3),
        undulation_m=col("und"),
        source=name,
    )


# --- writing -----------------------------------------------------------------------------------

WRITABLE_SENTENCES = ("GGA", "GST", "VTG", "ZDA", "RMC")

#: Default decimals: minutes of lat/lon, seconds of the time, heights, sigmas, speeds (km/h
#: and knots), course (deg), HDOP.
DEFAULT_DECIMALS: dict[str, int] = {
    "minutes": 8,
    "time": 3,
    "height": 4,
    "sigma": 4,
    "speed": 4,
    "course": 4,
    "hdop": 2,
}


def _fmt(x: float, nd: int) -> str:
    return "" if not math.isfinite(x) else f"{x:.{nd}f}"


def _fmt_angle(rad: float, deg_digits: int, nd: int) -> tuple[str, str]:
    if not math.isfinite(rad):
        return "", ""
    hemi = ("N" if rad >= 0 else "S") if deg_digits == 2 else ("E" if rad >= 0 else "W")
    # Round in minutes first so that 59.999999999 becomes the next degree.
    total = round(abs(math.degrees(rad)) * 60.0, nd)
    deg = int(total // 60)
    minutes = total - deg * 60
    return f"{deg:0{deg_digits}d}{minutes:0{3 + nd if nd else 2}.{nd}f}", hemi


def write_nmea(
    dest: str | Path | BinaryIO,
    fixes: GnssFixes,
    *,
    sentences: Sequence[str] = ("GGA", "GST", "VTG", "ZDA"),
    talker: str = "GP",
    decimals: Mapping[str, int] | None = None,
) -> int:
    """Write GNSS fixes as NMEA 0183 sentences (rendered as pynmea2 does), CR LF ended.

    Parameters
    ----------
    dest : path or binary file
    fixes : GnssFixes
        ``t_gps_s`` GPS seconds (converted to UTC with the leap seconds of
        :mod:`mobilemap.timebase`).
    sentences : sequence of str
        Any of :data:`WRITABLE_SENTENCES`, written in this order for each row. GGA carries the
        position; ZDA or RMC the date (without one of them the file reads back only with
        ``read_nmea(date=...)``). GST is written when the row has a finite sigma, VTG when it
        has finite north and east velocity.
    talker : str
        Two-letter talker id.
    decimals : mapping, optional
        Overrides of :data:`DEFAULT_DECIMALS`.

    Returns
    -------
    int
        Bytes written.

    Notes
    -----
    Round trip: ``read_nmea`` gives back every value quantised to the decimals written: time
    (UTC) to ``10**-time`` s, lat/lon to ``10**-minutes`` arc-minutes, ``h_m`` and
    ``undulation_m`` to ``10**-height`` m (the altitude written is ``h - N``), sigmas, HDOP;
    the velocity is written as speed and course (its down component is lost, and north/east
    come back from the quantised polar form). A row with a NaN undulation is written with an
    empty separation field and reads back as such.
    """
    if len(talker) != 2 or not talker.isalnum() or not talker.isupper():
        raise ConfigError(f"write_nmea: talker must be two upper-case letters, got {talker!r}")
    bad = [s for s in sentences if s not in WRITABLE_SENTENCES]
    if bad:
        raise ConfigError(f"write_nmea: cannot write {bad}; expected some of {WRITABLE_SENTENCES}")
    nd = dict(DEFAULT_DECIMALS)
    if decimals:
        unknown = set(decimals) - set(nd)
        if unknown:
            raise ConfigError(f"write_nmea: unknown decimals keys {sorted(unknown)}")
        nd.update({k: int(v) for k, v in decimals.items()})
    t = np.asarray(fixes.t_gps_s, dtype=np.float64)
    if t.size and not np.all(np.isfinite(t)):
        raise ConfigError("write_nmea: non-finite t_gps_s")
    # UTC, quantised once in integer units of the time resolution so that a rounding up to
    # 24:00:00 moves to the next day.
    unit = 10 ** nd["time"]
    utc_units = np.round(np.asarray(timebase.gps2unix(t), dtype=np.float64) * unit).astype(np.int64)
    day_units = 86400 * unit
    out = io.StringIO()
    for i in range(len(fixes)):
        day, rem = divmod(int(utc_units[i]), day_units)
        date = _dt.date(1970, 1, 1) + _dt.timedelta(days=day)
        sec_whole, frac = divmod(rem, unit)
        hh, mmss = divmod(sec_whole, 3600)
        mm, ss = divmod(mmss, 60)
        hms = f"{hh:02d}{mm:02d}{ss:02d}" + (f".{frac:0{nd['time']}d}" if nd["time"] else "")
        for s in sentences:
            fields = _sentence_fields(s, fixes, i, hms, date, nd)
            if fields is not None:
                # pynmea2's TalkerSentence.render, without building the sentence object
                body = f"{talker}{s}," + ",".join(fields)
                out.write(f"${body}*{nmea_checksum(body):02X}\r\n")
    blob = out.getvalue().encode("ascii")
    if isinstance(dest, str | Path):
        atomic_write_bytes(dest, blob)
    else:
        dest.write(blob)
    return len(blob)


def _speed_course(vn: float, ve: float, nd: Mapping[str, int]) -> tuple[float, float]:
    speed = math.hypot(vn, ve)
    course = math.degrees(math.atan2(ve, vn)) % 360.0
    if round(course, nd["course"]) >= 360.0:
        course = 0.0
    return speed, course


def _sentence_fields(
    s: str, f: GnssFixes, i: int, hms: str, date: _dt.date, nd: Mapping[str, int]
) -> tuple[str, ...] | None:
    lat, lat_h = _fmt_angle(float(f.lat_rad[i]), 2, nd["minutes"])
    lon, lon_h = _fmt_angle(float(f.lon_rad[i]), 3, nd["minutes"])
    vn, ve = float(f.vel_ned_mps[i, 0]), float(f.vel_ned_mps[i, 1])
    if s == "GGA":
        und = float(f.undulation_m[i])
        h = float(f.h_m[i])
        alt = h - und if math.isfinite(und) else h
        return (
            hms, lat, lat_h, lon, lon_h, str(int(f.quality[i])), f"{int(f.n_sats[i]):02d}",
            _fmt(float(f.hdop[i]), nd["hdop"]), _fmt(alt, nd["height"]), "M",
            _fmt(und, nd["height"]), "M", "", "",
        )  # fmt: skip
    if s == "GST":
        sig = [float(f.sd_n_m[i]), float(f.sd_e_m[i]), float(f.sd_d_m[i])]
        if not any(math.isfinite(x) for x in sig):
            return None
        return (hms, "", "", "", "", *(_fmt(x, nd["sigma"]) for x in sig))
    if s == "VTG":
        if not (math.isfinite(vn) and math.isfinite(ve)):
            return None
        speed, course = _speed_course(vn, ve, nd)
        return (
            _fmt(course, nd["course"]), "T", "", "M", _fmt(speed / _KNOT_MPS, nd["speed"]), "N",
            _fmt(speed / _KMH_MPS, nd["speed"]), "K", "A",
        )  # fmt: skip
    if s == "ZDA":
        return (hms, f"{date.day:02d}", f"{date.month:02d}", f"{date.year:04d}", "00", "00")
    # RMC
    ok = math.isfinite(vn) and math.isfinite(ve)
    speed, course = _speed_course(vn, ve, nd) if ok else (math.nan, math.nan)
    status = "A" if int(f.quality[i]) > 0 else "V"
    return (
        hms, status, lat, lat_h, lon, lon_h, _fmt(speed / _KNOT_MPS, nd["speed"]),
        _fmt(course, nd["course"]), date.strftime("%d%m%y"), "", "", "A",
    )  # fmt: skip


# --- ZDA times with their place in the stream (laptop clock fit, thesis 7.5.1) -----------------


@dataclass(frozen=True, eq=False)
class ZdaTimes:
    """The ZDA sentences of an NMEA log: their time and where they are in the byte stream.

    The bytes locate a sentence in its epoch's burst (the sentences a receiver sends for one
    epoch, back to back): the wire time of a ZDA after the start of its burst is
    ``(end_offset - burst_offset) * 10 / baud``.

    Attributes
    ----------
    t_gps_s : ndarray of shape (Z,), s
        GPS time of the ZDA's UTC time and date (leap seconds of :mod:`mobilemap.timebase`).
    byte_offset : ndarray of shape (Z,), int64
        Offset of the ZDA's ``$`` in the log.
    end_offset : ndarray of shape (Z,), int64
        Offset just after its line terminator.
    burst_offset : ndarray of shape (Z,), int64
        Offset of the ``$`` of the first timed sentence of its epoch (the consecutive timed
        sentences with the ZDA's time of day).
    line : ndarray of shape (Z,), int64
        1-based line of the ZDA.
    """

    t_gps_s: np.ndarray
    byte_offset: np.ndarray
    end_offset: np.ndarray
    burst_offset: np.ndarray
    line: np.ndarray

    def __len__(self) -> int:
        return int(self.t_gps_s.size)


def read_zda(
    source: str | Path | bytes | BinaryIO, *, on_error: OnError = "raise"
) -> ReadResult[ZdaTimes]:
    """Read the ZDA sentences of an NMEA log with their byte offsets and epoch bursts.

    Every frame is checked as :func:`read_nmea` does (a damaged one could have been a ZDA):
    ``garbage``, ``truncated``, ``checksum``, ``malformed`` rejections, applied under
    ``on_error``. An epoch is a run of consecutive valid sentences with the same time of day
    (untimed ones such as VTG, and sentences of types :func:`read_nmea` does not read, stay in
    the epoch in progress); its burst starts at its first timed sentence. A ZDA with an empty
    time or date is valid and counted in ``report.extra["zda_without_time"]``; a ZDA whose
    time disagrees with the other sentences of its epoch starts its own epoch.

    Parameters
    ----------
    source : path, bytes or binary file
    on_error : {"raise", "warn", "skip"}

    Returns
    -------
    ReadResult of ZdaTimes
        ``report.records`` counts the ZDA sentences read (``report.by_type["ZDA"]``).

    Raises
    ------
    ChecksumError, TruncatedRecordError, ParseError
        Under ``on_error="raise"``, the first damaged frame, with its line and byte offset.
    """
    pol = check_on_error(on_error)
    name = source_name(source)
    data = read_source(source)
    report = ReadReport(source=name, format="nmea", on_error=pol)
    t_gps: list[float] = []
    rows: list[tuple[int, int, int, int]] = []  # offset, end, burst, line
    extra: Counter[str] = Counter()
    skipped = 0
    cur_tod: float | None = None
    burst = -1
    for fr in scan_frames(data):
        k = fr.kind
        where: dict[str, Any] = {"source": name, "offset": fr.offset, "line": fr.line}
        if k in ("ubx", "ubx_checksum", "ubx_truncated", "blank"):
            extra["other_bytes"] += len(fr.raw)
            continue
        err: tuple[str, ParseError] | None = None
        tod: float | None = None
        vals: dict[str, Any] = {}
        kind = ""
        text = fr.raw.rstrip(b"\r\n").decode("ascii", errors="replace")
        star = text.rfind("*")
        if k == "nmea_bad_bytes":
            err = ("not_ascii", _not_ascii(fr.raw, fr.offset, where))
        elif k == "garbage":
            msg = f"{len(fr.raw)} bytes that are not an NMEA sentence (starting {fr.raw[:16]!r})"
            err = ("garbage", ParseError(msg, **where))
        elif k == "nmea_truncated":
            err = (
                "truncated",
                TruncatedRecordError(f"NMEA sentence cut short: {text[:40]!r}", **where),
            )
        elif star < 0 or not _HEX2.match(text[star + 1 :]):
            err = (
                "checksum",
                ChecksumError(f"NMEA sentence without '*hh': {text[:40]!r}", **where),
            )
        elif int(text[star + 1 :], 16) != nmea_checksum(text[1:star]):
            want = nmea_checksum(text[1:star])
            msg = f"NMEA checksum {text[star + 1 :]} in {text[:40]!r}, expected {want:02X}"
            err = ("checksum", ChecksumError(msg, **where))
        if err is None:
            fields = text[1:star].split(",")
            address = fields[0]
            kind = address if address.startswith("P") else address[2:]
            try:
                if not _ADDRESS.match(address):
                    raise _Bad(f"address {address!r} is not a talker and type")
                tod = _tod(fields[1].strip()) if kind in _TIMED and len(fields) > 1 else None
                if kind == "ZDA":
                    tod, vals = _decode(kind, _sentence_data(text, star))
            except (_Bad, ValueError, KeyError, IndexError) as exc:
                err = ("malformed", ParseError(f"{text[:60]!r}: {exc}", **where))
        if err is not None:
            skipped += len(fr.raw)
            report.reject(*err)
            continue
        if tod is not None and tod != cur_tod:
            cur_tod, burst = tod, fr.offset
        if kind != "ZDA":
            continue
        report.accept("ZDA")
        if tod is None or vals["date"] is None:
            extra["zda_without_time"] += 1
            continue
        t_gps.append(float(timebase.utc_tod2gps(vals["date"], tod)))
        rows.append((fr.offset, fr.offset + len(fr.raw), burst, fr.line))
    report.bytes_read = len(data)
    report.bytes_skipped = skipped
    report.extra.update(extra)
    r = np.asarray(rows, dtype=np.int64).reshape(-1, 4)
    out = ZdaTimes(
        t_gps_s=np.asarray(t_gps, dtype=np.float64),
        byte_offset=r[:, 0].copy(),
        end_offset=r[:, 1].copy(),
        burst_offset=r[:, 2].copy(),
        line=r[:, 3].copy(),
    )
    return ReadResult(out, report)
