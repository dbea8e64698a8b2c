"""u-blox UBX binary protocol (thesis annex A): reader, writer, and the mixed UBX/NMEA scanner.

A u-blox serial log interleaves binary UBX frames (``0xB5 0x62``, class, id, little-endian
uint16 payload length, payload, two-byte Fletcher checksum over class..payload) with NMEA 0183
text sentences (``$...*hh\\r\\n``). :func:`scan_frames` walks such a stream once and classifies
every byte: a complete UBX frame, a UBX frame with a bad checksum, a UBX frame cut at the end
of the data, an NMEA sentence, an NMEA sentence cut short, a run of garbage, or a run of blank
bytes (CR, LF, space, tab) between frames; a sentence with bytes that are not printable ASCII
inside it but a ``*hh`` checksum and a line end after them is one ``nmea_bad_bytes`` frame.
The UBX reader here and the NMEA reader in :mod:`mobilemap.io.nmea` both use it, so the other
protocol's frames are recognised and counted, never mistaken for garbage. Payloads are decoded
with pyubx2.

Resynchronisation. A frame whose checksum fails is skipped by its length field only when the
byte after it starts another frame (``0xB5``, ``$``, CR or LF) or the data ends there;
otherwise its length field is taken to be corrupted and the scan resumes one byte after the
sync, so that a damaged length never swallows the frames after it. Likewise a frame whose
length runs past the end of the data is reported as truncated only if no other sync pattern
follows it.

Read messages (:func:`read_ubx`), merged into one :class:`~mobilemap.records.GnssFixes` row
per navigation epoch (same ``iTOW``):

==============  =====================================================================
NAV-POSLLH      lat, lon, height (ellipsoidal), hMSL (-> undulation = height - hMSL),
                hAcc, vAcc
NAV-VELNED      velN, velE, velD (cm/s), sAcc
NAV-STATUS      gpsFix, flags (gpsFixOk, diffSoln), flags2.carrSoln -> quality
NAV-PVT         date/time (-> GPS week), fixType, flags, numSV, lat, lon, height, hMSL,
                hAcc, vAcc, velN/E/D (mm/s), sAcc, flags3.invalidLlh
NAV-DOP         hDOP
NAV-TIMEGPS     week (when weekValid), used only to fix the GPS week
NAV-SOL         week (when wknSet) to fix the GPS week, numSV
==============  =====================================================================

Horizontal accuracy. u-blox documents ``hAcc`` as the "horizontal accuracy estimate", a single
2-D figure. We read it as the root-sum-square of the north and east one-sigma errors of a
circular error distribution, ``hAcc^2 = sd_n^2 + sd_e^2`` with ``sd_n = sd_e``, hence
``sd_n = sd_e = hAcc / sqrt(2)``; this keeps the total horizontal variance equal to ``hAcc^2``
instead of doubling it (which reading hAcc as a per-axis sigma would do), and is the inverse of
:func:`write_ubx`, which writes ``hAcc = sqrt(sd_n^2 + sd_e^2)``. ``sd_d = vAcc``,
``sd_vel = sAcc``. The heading accuracy ``cAcc`` / ``headAcc`` has no column in GnssFixes and
is only available through :func:`read_ubx_messages`. An accuracy of 0xFFFFFFFF (what the
writer emits for an unknown sigma) reads back as NaN.
"""

from __future__ import annotations

import datetime as _dt
import io
import math
import re
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from itertools import accumulate
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from pyubx2 import GET, POLL, SET, UBX_MSGIDS, UBXReader

from mobilemap import timebase
from mobilemap.errors import (
    ChecksumError,
    ConfigError,
    ParseError,
    TruncatedRecordError,
    ValidationError,
)
from mobilemap.io.atomic import atomic_write_bytes
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_not_empty,
    check_on_error,
    in_time_order,
    source_name,
)
from mobilemap.io.ubx_nav import fixed_layout, frame
from mobilemap.records import FixQuality, GnssFixes

__all__ = [
    "Frame",
    "read_source",
    "read_ubx",
    "read_ubx_messages",
    "scan_frames",
    "ubx_checksum",
    "write_ubx",
]

SYNC = b"\xb5\x62"
#: Longest NMEA sentence accepted (the standard says 82 characters; u-blox PUBX,03 is ~450).
MAX_SENTENCE = 1024
#: Frame kinds produced by :func:`scan_frames`.
FRAME_KINDS = (
    "ubx",
    "ubx_checksum",
    "ubx_truncated",
    "nmea",
    "nmea_truncated",
    "nmea_bad_bytes",
    "garbage",
    "blank",
)

_START = re.compile(rb"\xb5\x62|\xb5\Z|\$")
_PRINTABLE = re.compile(rb"[\x20-\x7e]*")
_NMEA_DONE = re.compile(rb"\$[\x20-\x7e]*\*[0-9A-Fa-f]{2}\Z")
_NMEA_ADDRESS = re.compile(rb"\$[A-Z][A-Z0-9]{1,9},")
_NMEA_END = re.compile(rb"\*[0-9A-Fa-f]{2}\r?\n")
_BLANK = frozenset(b" \t\r\n")
_NEXT_FRAME_BYTES = frozenset(b"\xb5$\r\n")


@dataclass(frozen=True, slots=True)
class Frame:
    """One classified piece of a GNSS byte stream.

    Attributes
    ----------
    kind : str
        One of :data:`FRAME_KINDS`.
    offset : int
        Byte offset of the first byte from the start of the data.
    raw : bytes
        The bytes (a sentence includes its line terminator when it has one).
    line : int
        1-based line number of the first byte (count of LF bytes before it, plus one).
    """

    kind: str
    offset: int
    raw: bytes
    line: int


def read_source(source: str | Path | bytes | bytearray | memoryview | BinaryIO) -> bytes:
    """All bytes of a path, a bytes-like object or a binary file object."""
    if isinstance(source, str | Path):
        data = Path(source).read_bytes()
        check_not_empty(len(data), source, "a UBX or NMEA log")
        return data
    if isinstance(source, bytes | bytearray | memoryview):
        return bytes(source)
    if hasattr(source, "read"):
        data = source.read()
        if not isinstance(data, bytes | bytearray):
            raise TypeError(f"expected a binary file object, its read() gave {type(data).__name__}")
        if hasattr(source, "name"):  # a file, not an in-memory buffer
            check_not_empty(len(data), source_name(source), "a UBX or NMEA log")
        return bytes(data)
    raise TypeError(f"expected a path, bytes or a binary file, got {type(source).__name__}")


def ubx_checksum(body: bytes) -> bytes:
    """8-bit Fletcher checksum (CK_A, CK_B) of a UBX frame's class, id, length and payload.

    ``CK_A = sum(b_i)``, ``CK_B = sum((n - i) b_i)`` (the closed form of the running sums),
    both modulo 256.
    """
    # CK_B is the sum of the running sums: C-level iterators, no per-frame numpy call
    return bytes((sum(body) & 0xFF, sum(accumulate(body)) & 0xFF))


def _try_ubx(data: bytes, i: int, n: int) -> tuple[str, int] | None:
    """(kind, end) of a UBX frame starting at ``i``, or None if it is not a frame."""
    if n - i < 6:
        return "ubx_truncated", n
    length = data[i + 4] | (data[i + 5] << 8)
    end = i + 8 + length
    if end > n:
        # Cut at the end, unless another frame follows (then the length field is corrupt).
        return ("ubx_truncated", n) if data.find(SYNC, i + 2) < 0 else None
    if data[end - 2 : end] == ubx_checksum(data[i + 2 : end - 2]):
        return "ubx", end
    if end == n or data[end] in _NEXT_FRAME_BYTES:
        return "ubx_checksum", end
    return None


def _try_nmea(data: bytes, i: int, n: int) -> tuple[str, int] | None:
    """(kind, end) of an NMEA sentence starting at ``i`` (a ``$``), or None."""
    m = _PRINTABLE.match(data, i + 1, min(n, i + MAX_SENTENCE + 1))
    j = m.end() if m else i + 1
    if j - i > MAX_SENTENCE:
        return None
    if j == n:
        return ("nmea" if _NMEA_DONE.match(data, i, j) else "nmea_truncated"), n
    c = data[j]
    if c == 0x0A:
        return "nmea", j + 1
    if c == 0x0D:
        return "nmea", j + 2 if j + 1 < n and data[j + 1] == 0x0A else j + 1
    # A non-printable byte before any line terminator.
    if _NMEA_DONE.match(data, i, j):
        return "nmea", j
    if not _NMEA_ADDRESS.match(data, i, j):
        return None
    # Bytes that are not ASCII text inside a sentence that still ends in '*hh' and a line end
    # (an encoding slip, a flipped bit): one damaged sentence, not a cut one plus garbage.
    eol = data.find(b"\n", j, min(n, i + MAX_SENTENCE + 1))
    if eol > 0 and data.find(b"$", j, eol) < 0 and data.find(SYNC, j, eol) < 0:
        star = data.rfind(b"*", j, eol)
        if star > 0 and _NMEA_END.match(data, star, eol + 1):
            return "nmea_bad_bytes", eol + 1
    return "nmea_truncated", j


def scan_frames(data: bytes) -> Iterator[Frame]:
    """Walk a UBX / NMEA byte stream and classify every byte (see the module docstring).

    Every byte of ``data`` belongs to exactly one yielded frame, in order.

    Parameters
    ----------
    data : bytes

    Yields
    ------
    Frame
    """
    n = len(data)
    pos = 0
    line = 1
    counted = 0  # bytes up to which LFs are counted in ``line``
    gstart: int | None = None

    def make(kind: str, start: int, end: int) -> Frame:
        nonlocal line, counted
        line += data.count(b"\n", counted, start)
        counted = start
        return Frame(kind, start, data[start:end], line)

    def flush(end: int) -> Iterator[Frame]:
        nonlocal gstart
        if gstart is not None and end > gstart:
            run = data[gstart:end]
            kind = "blank" if all(b in _BLANK for b in run) else "garbage"
            yield make(kind, gstart, end)
        gstart = None

    while pos < n:
        m = _START.search(data, pos)
        cand = m.start() if m else n
        if cand > pos and gstart is None:
            gstart = pos
        if m is None:
            break
        found = _try_ubx(data, cand, n) if data[cand] == 0xB5 else _try_nmea(data, cand, n)
        if found is None:
            if gstart is None:
                gstart = cand
            pos = cand + 1
            continue
        yield from flush(cand)
        kind, end = found
        yield make(kind, cand, end)
        pos = end
    yield from flush(n)


#: ``ignored_by_type`` key of an NMEA sentence (or a UBX frame) too damaged to be typed.
NMEA_DAMAGED_KEY = "NMEA (damaged)"
UBX_DAMAGED_KEY = "UBX (damaged)"


def nmea_type_key(address: str) -> str:
    """``ignored_by_type`` key of an NMEA sentence in a UBX stream (``"NMEA-GGA"``)."""
    kind = address if address.startswith("P") or len(address) < 3 else address[2:]
    return f"NMEA-{kind}"


def ubx_name(raw: bytes) -> str:
    """pyubx2's name of a UBX frame's class and id (``"NAV-PVT"``), or ``"UBX-01-FF"``."""
    key = raw[2:4]
    name = UBX_MSGIDS.get(key)
    if name is None and len(key) == 2:
        name = f"UBX-{key[0]:02X}-{key[1]:02X}"
    return name or "UBX-?"


# --- reading -----------------------------------------------------------------------------------

#: Payload lengths of the messages read_ubx decodes (pyubx2 pads or ignores wrong lengths).
_NAV_LENGTHS: dict[str, tuple[int, ...]] = {
    "NAV-POSLLH": (28,),
    "NAV-VELNED": (36,),
    "NAV-STATUS": (16,),
    "NAV-PVT": (84, 92),  # 84 bytes on u-blox 7 (protocol 14), 92 from u-blox 8
    "NAV-DOP": (18,),
    "NAV-TIMEGPS": (16,),
    "NAV-SOL": (52,),
}
#: Decoders of those whose pyubx2 definition has a fixed layout (the same values, ~30x faster).
_FIXED = {name: fixed_layout(name) for name in _NAV_LENGTHS}
_U4_UNKNOWN = 0xFFFFFFFF
_WEEK_S = timebase.SECONDS_PER_WEEK
_WEEK_MS = _WEEK_S * 1000


def _acc(value: int, unit_m: float) -> float:
    return math.nan if value == _U4_UNKNOWN else value * unit_m


def ubx2quality(fix_type: int, fix_ok: int, diff: int, carr: int) -> FixQuality:
    """Map u-blox fix type and flags to the NMEA GGA quality scale.

    ``fix_type`` (gpsFix / fixType): 0 no fix, 1 dead reckoning only, 2 2-D, 3 3-D, 4 GNSS +
    dead reckoning, 5 time only. A fix whose ``gpsFixOk`` flag is clear is INVALID (u-blox's
    own NMEA output does the same); carrier solution 2/1 is RTK fixed/float; differential
    corrections give DGPS.
    """
    if not fix_ok or fix_type in (0, 5) or fix_type > 5:
        return FixQuality.INVALID
    if fix_type == 1:
        return FixQuality.DEAD_RECKONING
    if carr == 2:
        return FixQuality.RTK_FIXED
    if carr == 1:
        return FixQuality.RTK_FLOAT
    if diff:
        return FixQuality.DGPS
    return FixQuality.SINGLE


def _parse_ubx(raw: bytes) -> Any:
    """pyubx2 decode of a checksum-verified frame.

    Receiver output is decoded as GET; a log of both directions also holds commands sent to
    the receiver (CFG-VALSET, polls), which pyubx2 only decodes as SET or POLL.
    """
    err: Exception | None = None
    for mode in (GET, SET, POLL):
        try:
            return UBXReader.parse(raw, msgmode=mode)
        except Exception as exc:  # noqa: BLE001 - pyubx2 raises many types on bad payloads
            err = err or exc
    assert err is not None
    raise err


@dataclass
class _Msg:
    offset: int
    name: str
    msg: Any


def _walk_ubx(
    data: bytes,
    report: ReadReport,
    name: str,
    wanted: frozenset[str] | None,
    nmea_out: list[_Msg] | None = None,
) -> list[_Msg]:
    """Scan, count and reject; decode the UBX frames named in ``wanted`` (None: all).

    Complete NMEA sentences go to ``nmea_out`` when given (else they are only counted).
    """
    out: list[_Msg] = []
    ignored: Counter[str] = Counter()
    nmea_ignored = nmea_damaged = 0
    skipped = 0
    for fr in scan_frames(data):
        k = fr.kind
        if k == "ubx":
            ident = ubx_name(fr.raw)
            if wanted is not None and ident not in wanted:
                ignored[ident] += 1
                continue
            want_len = _NAV_LENGTHS.get(ident)
            plen = len(fr.raw) - 8
            if want_len is not None and plen not in want_len:
                skipped += len(fr.raw)
                expected = " or ".join(map(str, want_len))
                report.reject(
                    "malformed",
                    ParseError(
                        f"{ident} with a {plen}-byte payload, expected {expected}",
                        source=name,
                        offset=fr.offset,
                    ),
                )
                continue
            try:
                layout = _FIXED.get(ident)
                if layout is not None and plen == layout.size:
                    msg = layout.decode(fr.raw[6:-2])
                else:
                    msg = _parse_ubx(fr.raw)
            except Exception as exc:  # noqa: BLE001 - pyubx2 raises many types on bad payloads
                skipped += len(fr.raw)
                report.reject(
                    "malformed",
                    ParseError(
                        f"{ident}: pyubx2 cannot decode it ({exc})", source=name, offset=fr.offset
                    ),
                )
                continue
            out.append(_Msg(fr.offset, getattr(msg, "identity", ident), msg))
        elif k == "ubx_checksum":
            skipped += len(fr.raw)
            got, want = fr.raw[-2:].hex(), ubx_checksum(fr.raw[2:-2]).hex()
            report.reject(
                "checksum",
                ChecksumError(
                    f"UBX {ubx_name(fr.raw)} ({len(fr.raw) - 8}-byte payload) checksum {got},"
                    f" expected {want}",
                    source=name,
                    offset=fr.offset,
                ),
            )
        elif k == "ubx_truncated":
            skipped += len(fr.raw)
            need = "?" if len(fr.raw) < 6 else str(8 + (fr.raw[4] | fr.raw[5] << 8))
            report.reject(
                "truncated",
                TruncatedRecordError(
                    f"UBX frame cut at the end of the data: {len(fr.raw)} bytes of {need}",
                    source=name,
                    offset=fr.offset,
                ),
            )
        elif k == "nmea":
            text = fr.raw.rstrip(b"\r\n").decode("ascii")
            addr = text[1:].split(",", 1)[0].split("*", 1)[0]
            if nmea_out is None:
                nmea_ignored += 1
                ignored[nmea_type_key(addr)] += 1
            else:
                nmea_out.append(_Msg(fr.offset, addr, text))
        elif k in ("nmea_truncated", "nmea_bad_bytes"):
            # the other protocol's damage: counted, not a UBX rejection
            nmea_damaged += 1
            ignored[NMEA_DAMAGED_KEY] += 1
        elif k == "garbage":
            skipped += len(fr.raw)
            report.reject(
                "garbage",
                ParseError(
                    f"{len(fr.raw)} bytes that are neither a UBX frame nor an NMEA sentence"
                    f" (starting {fr.raw[:8].hex()})",
                    source=name,
                    offset=fr.offset,
                ),
            )
        else:  # blank
            skipped += len(fr.raw)
            report.extra["blank_bytes"] = report.extra.get("blank_bytes", 0) + len(fr.raw)
    report.bytes_read = len(data)
    report.bytes_skipped += skipped
    report.extra["ignored_by_type"] = dict(ignored)
    report.extra["nmea_sentences_ignored"] = nmea_ignored
    report.extra["nmea_sentences_truncated"] = nmea_damaged
    return out


def read_ubx_messages(
    source: str | Path | bytes | BinaryIO, on_error: OnError = "raise"
) -> ReadResult[list[tuple[int, str, object]]]:
    """Every frame of a UBX (or mixed UBX/NMEA) stream, decoded, for inspection.

    Parameters
    ----------
    source : path, bytes or binary file
    on_error : {"raise", "warn", "skip"}
        Policy for bad checksums, truncated frames and garbage.

    Returns
    -------
    ReadResult
        ``data`` is a list of ``(byte offset, identity, parsed)``: for a UBX frame the identity
        is pyubx2's (``"NAV-PVT"``) and ``parsed`` the pyubx2 ``UBXMessage``; for an NMEA
        sentence the identity is its address field (``"GNGGA"``, ``"PUBX"``) and ``parsed`` the
        sentence text without its line terminator (checksum not verified here; see
        :func:`mobilemap.io.nmea.read_nmea`).

    Raises
    ------
    ChecksumError, TruncatedRecordError, ParseError
        Under ``on_error="raise"``: bad UBX checksum, frame cut at the end, garbage or a
        payload pyubx2 cannot decode.
    """
    pol = check_on_error(on_error)
    name = source_name(source)
    data = read_source(source)
    report = ReadReport(source=name, format="ubx", on_error=pol)
    nmea: list[_Msg] = []
    ubx = _walk_ubx(data, report, name, None, nmea)
    merged = sorted(ubx + nmea, key=lambda m: m.offset)  # both already in stream order
    for m in merged:
        report.accept(m.name)
    return ReadResult([(m.offset, m.name, m.msg) for m in merged], report)


@dataclass
class _Epoch:
    key: int  # unwrapped time of week, ms since the start of the first epoch's week
    first_offset: int
    msgs: dict[str, _Msg]


def _week_candidates(m: _Msg) -> float | None:
    """GPS time (s) of a message that fixes the week on its own, else None."""
    x = m.msg
    try:
        if m.name == "NAV-PVT":
            if not (x.validDate and x.validTime):
                return None
            utc = _dt.datetime(x.year, x.month, x.day, x.hour, x.min, x.second, tzinfo=_dt.UTC)
            return float(timebase.datetime2gps(utc)) + x.nano * 1e-9
        if m.name == "NAV-TIMEGPS" and x.weekValid:
            return float(timebase.week_tow2gps(x.week, x.iTOW / 1000.0 + x.fTOW * 1e-9))
        if m.name == "NAV-SOL" and x.wknSet:
            return float(timebase.week_tow2gps(x.week, x.iTOW / 1000.0 + x.fTOW * 1e-9))
    except (ValueError, OverflowError, AttributeError):
        return None
    return None


_WEEK_PRIORITY = ("NAV-PVT", "NAV-TIMEGPS", "NAV-SOL")
_POSITION_MSGS = ("NAV-PVT", "NAV-POSLLH")


def read_ubx(
    source: str | Path | bytes | BinaryIO,
    *,
    on_error: OnError = "raise",
    week: int | None = None,
) -> ReadResult[GnssFixes]:
    """Read GNSS fixes from a u-blox UBX stream.

    NMEA sentences in the stream are not read but counted by type in
    ``report.extra["ignored_by_type"]`` (``"NMEA-GGA"``...); for a log whose positions are NMEA
    sentences among UBX traffic, :func:`mobilemap.io.gnss_log.read_gnss_log` reads them.

    Messages with the same ``iTOW`` form one epoch, and every epoch with a position
    (NAV-PVT or NAV-POSLLH) gives one row, in stream order. Where an epoch has both, NAV-PVT's
    values take precedence (its velocity has mm/s resolution); the other messages fill what
    it lacks. See the module docstring for the fields and the accuracy conventions.

    Parameters
    ----------
    source : path, bytes or binary file
    on_error : {"raise", "warn", "skip"}
    week : int, optional
        Full GPS week of the first epoch, used only when no NAV-PVT (valid date), NAV-TIMEGPS
        (valid week) or NAV-SOL (week set) gives it.

    Returns
    -------
    ReadResult of GnssFixes
        Times are GPS seconds. When no week is known, under ``"skip"``/``"warn"``, ``t_gps_s``
        holds seconds since the start of the first epoch's GPS week (unwrapped across week
        ends) and ``report.extra["time_scale"] == "gps_tow"``; otherwise it is ``"gps"``.
        ``report.extra`` also has ``ignored_by_type`` (UBX messages not used), ``week_source``,
        ``nmea_sentences_ignored``, ``nmea_sentences_truncated``, ``epochs_without_position``.

    Raises
    ------
    ChecksumError
        A frame whose checksum does not match (reason ``"checksum"``).
    TruncatedRecordError
        A frame cut at the end of the data (reason ``"truncated"``).
    ParseError
        Garbage between frames (``"garbage"``), a payload of the wrong length (``"malformed"``),
        a second message of one type in an epoch (``"duplicate"``, the first is kept), an epoch
        earlier than the previous row (``"time_order"``).
    ConfigError
        Under ``"raise"``, no message gives the GPS week and ``week`` is None.

    Under ``"skip"`` every problem above is counted in ``report.rejected_by_reason`` instead.
    """
    pol = check_on_error(on_error)
    name = source_name(source)
    data = read_source(source)
    report = ReadReport(source=name, format="ubx", on_error=pol)
    nmea: list[_Msg] = []
    msgs = _walk_ubx(data, report, name, frozenset(_NAV_LENGTHS), nmea)

    timed = [m for m in msgs if isinstance(getattr(m.msg, "iTOW", None), int)]
    if timed:
        tow = np.array([m.msg.iTOW for m in timed], dtype=np.float64) / 1000.0
        keys = np.round(np.asarray(timebase.unwrap_tow(tow)) * 1000.0).astype(np.int64)
    else:
        keys = np.zeros(0, dtype=np.int64)

    epochs: dict[int, _Epoch] = {}
    for m, key in zip(timed, keys.tolist(), strict=True):
        ep = epochs.get(key)
        if ep is None:
            ep = epochs[key] = _Epoch(key, m.offset, {})
        if m.name in ep.msgs:
            report.reject(
                "duplicate",
                ParseError(
                    f"second {m.name} for iTOW {m.msg.iTOW} ms (the first, at byte"
                    f" {ep.msgs[m.name].offset}, is kept)",
                    source=name,
                    offset=m.offset,
                ),
            )
            continue
        ep.msgs[m.name] = m
        report.accept(m.name)

    # GPS week: the week of key 0, from the first message (in priority order) that gives it.
    week0: int | None = None
    for wanted in _WEEK_PRIORITY:
        for m, key in zip(timed, keys.tolist(), strict=True):
            if m.name == wanted and epochs.get(key, None) is not None:
                t_full = _week_candidates(m)
                if t_full is not None:
                    week0 = int(round((t_full - key / 1000.0) / _WEEK_S))
                    report.extra["week_source"] = wanted
                    break
        if week0 is not None:
            break
    if week0 is None and week is not None:
        week0 = int(week)
        report.extra["week_source"] = "argument"
    elif week0 is not None and week is not None and week0 != int(week):
        report.extra["week_argument_ignored"] = int(week)

    rows = [ep for ep in epochs.values() if any(p in ep.msgs for p in _POSITION_MSGS)]
    ignored = Counter(report.extra["ignored_by_type"])
    ignored.update(nmea_type_key(m.name) for m in nmea)
    report.extra["ignored_by_type"] = dict(ignored)
    report.extra["nmea_sentences_ignored"] += len(nmea)
    report.extra["epochs_without_position"] = len(epochs) - len(rows)
    if week0 is None:
        if rows and pol == "raise":
            raise ConfigError(
                f"{name}: no NAV-PVT with a valid date, NAV-TIMEGPS or NAV-SOL gives the GPS"
                " week; pass week= (or on_error='skip' to keep seconds of week)"
            )
        report.extra["time_scale"] = "gps_tow"
        base = 0.0
    else:
        report.extra["time_scale"] = "gps"
        report.extra["gps_week"] = week0
        base = float(week0) * _WEEK_S

    kept: list[dict[str, Any]] = []
    in_order = in_time_order(np.array([ep.key for ep in rows], dtype=np.float64))
    for ep, ok in zip(rows, in_order.tolist(), strict=True):
        if not ok:
            # its messages were read; the epoch as a whole is what is rejected
            report.records -= len(ep.msgs)
            report.by_type.subtract(ep.msgs.keys())
            report.reject(
                "time_order",
                ParseError(
                    f"epoch at tow {ep.key / 1000.0:.3f} s out of time order (the epochs around"
                    " it are kept); expected non-decreasing time",
                    source=name,
                    offset=ep.first_offset,
                ),
                n=len(ep.msgs),
            )
            continue
        row = _epoch2row(ep)
        row["t_gps_s"] = base + ep.key / 1000.0
        kept.append(row)
    report.by_type = +report.by_type  # drop the types whose every message was rejected

    fixes = _rows2fixes(kept, name)
    return ReadResult(fixes, report)


def _epoch2row(ep: _Epoch) -> dict[str, Any]:
    nan = math.nan
    r: dict[str, Any] = {
        "lat": nan, "lon": nan, "h": nan, "und": nan, "q": 0, "ns": 0, "hdop": nan,
        "sdn": nan, "sde": nan, "sdd": nan, "vel": (nan, nan, nan), "sdv": nan,
    }  # fmt: skip
    st = ep.msgs.get("NAV-STATUS")
    if st is not None:
        x = st.msg
        r["q"] = int(ubx2quality(x.gpsFix, x.gpsFixOk, x.diffSoln, x.carrSoln))
    dop = ep.msgs.get("NAV-DOP")
    if dop is not None:
        r["hdop"] = float(dop.msg.hDOP)
    sol = ep.msgs.get("NAV-SOL")
    if sol is not None:
        r["ns"] = int(sol.msg.numSV)
    pos = ep.msgs.get("NAV-POSLLH")
    if pos is not None:
        x = pos.msg
        r.update(lat=math.radians(x.lat), lon=math.radians(x.lon), h=x.height / 1000.0)
        r["und"] = (x.height - x.hMSL) / 1000.0
        r["sdn"] = r["sde"] = _acc(x.hAcc, 1e-3) / math.sqrt(2.0)
        r["sdd"] = _acc(x.vAcc, 1e-3)
    vel = ep.msgs.get("NAV-VELNED")
    if vel is not None:
        x = vel.msg
        r["vel"] = (x.velN / 100.0, x.velE / 100.0, x.velD / 100.0)
        r["sdv"] = _acc(x.sAcc, 1e-2)
    pvt = ep.msgs.get("NAV-PVT")
    if pvt is not None:
        x = pvt.msg
        r["q"] = int(ubx2quality(x.fixType, x.gnssFixOk, x.diffSoln, x.carrSoln))
        r["ns"] = int(x.numSV)
        if getattr(x, "invalidLlh", 0):
            r.update(lat=nan, lon=nan, h=nan, und=nan)
        else:
            r.update(lat=math.radians(x.lat), lon=math.radians(x.lon), h=x.height / 1000.0)
            r["und"] = (x.height - x.hMSL) / 1000.0
        r["sdn"] = r["sde"] = _acc(x.hAcc, 1e-3) / math.sqrt(2.0)
        r["sdd"] = _acc(x.vAcc, 1e-3)
        r["vel"] = (x.velN / 1000.0, x.velE / 1000.0, x.velD / 1000.0)
        r["sdv"] = _acc(x.sAcc, 1e-3)
    return r


def _rows2fixes(rows: list[dict[str, Any]], name: str) -> GnssFixes:
    def col(k: str, dtype: Any = np.float64) -> np.ndarray:
        return np.array([r[k] for r in rows], dtype=dtype)

    if not rows:
        return GnssFixes.empty(source=name)
    return GnssFixes(
        t_gps_s=col("t_gps_s"),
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
        sd_vel_mps=col("sdv"),
        undulation_m=col("und"),
        source=name,
    )


# --- writing -----------------------------------------------------------------------------------

WRITABLE_MESSAGES = ("NAV-POSLLH", "NAV-VELNED", "NAV-STATUS", "NAV-PVT", "NAV-DOP")

#: FixQuality -> (gpsFix, gpsFixOk, diffSoln, carrSoln). PPS, manual and simulation have no
#: UBX equivalent and are written as a 3-D fix (they read back as SINGLE).
_QUALITY2UBX: dict[int, tuple[int, int, int, int]] = {
    FixQuality.INVALID: (0, 0, 0, 0),
    FixQuality.SINGLE: (3, 1, 0, 0),
    FixQuality.DGPS: (3, 1, 1, 0),
    FixQuality.PPS: (3, 1, 0, 0),
    FixQuality.RTK_FIXED: (3, 1, 1, 2),
    FixQuality.RTK_FLOAT: (3, 1, 1, 1),
    FixQuality.DEAD_RECKONING: (1, 1, 0, 0),
    FixQuality.MANUAL: (3, 1, 0, 0),
    FixQuality.SIMULATION: (3, 1, 0, 0),
}


def _scaled(n: int, scale: float) -> float:
    """A value pyubx2 encodes as the integer ``n`` for a field of resolution ``scale``.

    pyubx2 stores ``int(value / scale)``, which truncates towards zero; a quarter unit away
    from zero makes that truncation land on ``n`` whatever the float rounding.
    """
    return (n + math.copysign(0.25, n)) * scale


def _i(x: float) -> int:
    return int(round(x)) if math.isfinite(x) else 0


def _acc_u4(sd_m: float, unit_m: float) -> int:
    if not math.isfinite(sd_m):
        return _U4_UNKNOWN
    return min(int(round(sd_m / unit_m)), _U4_UNKNOWN - 1)


def write_ubx(
    dest: str | Path | BinaryIO,
    fixes: GnssFixes,
    *,
    messages: Sequence[str] = ("NAV-POSLLH", "NAV-VELNED", "NAV-STATUS"),
) -> int:
    """Write GNSS fixes as UBX frames (pyubx2's layouts), one burst of messages per row.

    Parameters
    ----------
    dest : path or binary file
    fixes : GnssFixes
        ``t_gps_s`` must be GPS seconds (the week is taken from it; without NAV-PVT the week
        is not in the output and must be given to :func:`read_ubx`).
    messages : sequence of str
        Any of :data:`WRITABLE_MESSAGES`, written in this order for each row.

    Returns
    -------
    int
        Bytes written.

    Notes
    -----
    Quantisation: iTOW 1 ms; lat/lon 1e-7 deg; heights, hAcc and vAcc 1 mm; NAV-VELNED
    velocity and sAcc 1 cm/s, heading 1e-5 deg; NAV-PVT velocity and sAcc 1 mm/s; hDOP 0.01.
    ``hAcc = sqrt(sd_n^2 + sd_e^2)``, so sd_n = sd_e reads back exactly. UBX has no missing
    value: a NaN position is written as 0 (NAV-PVT also sets ``invalidLlh``, which reads back
    as NaN), a NaN sigma as 0xFFFFFFFF (reads back NaN), a NaN undulation as 0 (hMSL =
    height); NAV-VELNED is written only for rows with finite north and east velocity (a NaN
    down velocity is written as 0), NAV-DOP only for rows with a finite hdop.
    """
    bad = [m for m in messages if m not in WRITABLE_MESSAGES]
    if bad:
        raise ConfigError(f"write_ubx: cannot write {bad}; expected some of {WRITABLE_MESSAGES}")
    if len(fixes) and not np.all(np.isfinite(fixes.t_gps_s)):
        raise ValidationError("write_ubx: non-finite t_gps_s")
    out = io.BytesIO()
    for i in range(len(fixes)):
        for name in messages:
            frame = _build(name, fixes, i)
            if frame is not None:
                out.write(frame)
    blob = out.getvalue()
    if isinstance(dest, str | Path):
        atomic_write_bytes(dest, blob)
    else:
        dest.write(blob)
    return len(blob)


def _build(name: str, f: GnssFixes, i: int) -> bytes | None:
    ms = int(round(float(f.t_gps_s[i]) * 1000.0))
    itow = ms % _WEEK_MS
    lat_deg, lon_deg = math.degrees(f.lat_rad[i]), math.degrees(f.lon_rad[i])
    pos_ok = bool(np.isfinite([lat_deg, lon_deg, f.h_m[i]]).all())
    h_mm = _i(f.h_m[i] * 1000.0)
    und = float(f.undulation_m[i])
    hmsl_mm = h_mm - (_i(und * 1000.0) if math.isfinite(und) else 0)
    sdn, sde = float(f.sd_n_m[i]), float(f.sd_e_m[i])
    hacc = math.hypot(sdn, sde)
    vn, ve, vd = (float(v) for v in f.vel_ned_mps[i])
    q = _QUALITY2UBX.get(int(f.quality[i]), (3, 1, 0, 0))
    kw: dict[str, Any]
    if name == "NAV-POSLLH":
        kw = dict(
            iTOW=itow,
            lon=_scaled(_i(lon_deg * 1e7), 1e-7),
            lat=_scaled(_i(lat_deg * 1e7), 1e-7),
            height=h_mm,
            hMSL=hmsl_mm,
            hAcc=_acc_u4(hacc, 1e-3),
            vAcc=_acc_u4(float(f.sd_d_m[i]), 1e-3),
        )
    elif name == "NAV-VELNED":
        if not (math.isfinite(vn) and math.isfinite(ve)):
            return None
        n_cm, e_cm, d_cm = _i(vn * 100.0), _i(ve * 100.0), _i(vd * 100.0)
        heading = math.degrees(math.atan2(e_cm, n_cm)) % 360.0
        kw = dict(
            iTOW=itow,
            velN=n_cm,
            velE=e_cm,
            velD=d_cm,
            speed=_i(math.sqrt(n_cm**2 + e_cm**2 + d_cm**2)),
            gSpeed=_i(math.hypot(n_cm, e_cm)),
            heading=_scaled(_i(heading * 1e5) % 36000000, 1e-5),
            sAcc=_acc_u4(float(f.sd_vel_mps[i]), 1e-2),
            cAcc=_scaled(0, 1e-5),
        )
    elif name == "NAV-STATUS":
        kw = dict(
            iTOW=itow, gpsFix=q[0], gpsFixOk=q[1], diffSoln=q[2], wknSet=1, towSet=1, carrSoln=q[3]
        )
    elif name == "NAV-DOP":
        hdop = float(f.hdop[i])
        if not math.isfinite(hdop):
            return None
        kw = dict(iTOW=itow, hDOP=_scaled(min(_i(hdop * 100.0), 0xFFFF), 1e-2))
    else:  # NAV-PVT
        utc = timebase.gps2datetime(ms / 1000.0)
        v_mm = [_i(v * 1000.0) for v in (vn, ve, vd)]
        kw = dict(
            iTOW=itow,
            year=utc.year,
            month=utc.month,
            day=utc.day,
            hour=utc.hour,
            min=utc.minute,
            second=utc.second,
            validDate=1,
            validTime=1,
            fullyResolved=1,
            nano=utc.microsecond * 1000,
            fixType=q[0],
            gnssFixOk=q[1],
            diffSoln=q[2],
            carrSoln=q[3],
            numSV=int(np.clip(f.n_sats[i], 0, 255)),
            lon=_scaled(_i(lon_deg * 1e7) if pos_ok else 0, 1e-7),
            lat=_scaled(_i(lat_deg * 1e7) if pos_ok else 0, 1e-7),
            height=h_mm if pos_ok else 0,
            hMSL=hmsl_mm if pos_ok else 0,
            hAcc=_acc_u4(hacc, 1e-3),
            vAcc=_acc_u4(float(f.sd_d_m[i]), 1e-3),
            velN=v_mm[0],
            velE=v_mm[1],
            velD=v_mm[2],
            gSpeed=_i(math.hypot(v_mm[0], v_mm[1])),
            headMot=_scaled(
                _i((math.degrees(math.atan2(v_mm[1], v_mm[0])) % 360.0) * 1e5) % 36000000, 1e-5
            ),
            sAcc=_acc_u4(float(f.sd_vel_mps[i]), 1e-3),
            headAcc=_scaled(0, 1e-5),
            pDOP=_scaled(9999, 1e-2),  # PDOP unknown: u-blox's 99.99
            invalidLlh=0 if pos_ok else 1,
        )
    layout = _FIXED[name]
    return frame(layout, layout.encode(**kw))
