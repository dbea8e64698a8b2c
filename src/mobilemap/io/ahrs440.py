"""Crossbow AHRS440 / NAV440 binary packets A1 and N1 (thesis annex B): reader and writer.

Packet framing
--------------
====================  =====================================================================
bytes                 content
====================  =====================================================================
0-1                   preamble ``0x55 0x55``
2-3                   packet type, two ASCII characters (``b"A1"``, ``b"N1"``)
4                     payload length L, bytes
5 .. 5+L-1            payload, big-endian fields (tables :data:`A1` and :data:`N1`)
5+L .. 6+L            CRC-16-CCITT of bytes 2 .. 5+L-1 (type, length, payload), big-endian:
                      polynomial 0x1021, initial value 0x1D0F, no reflection, no final xor
====================  =====================================================================

A1 (32-byte payload, the AHRS default output) carries attitude with a *magnetic* heading, corrected
rates, accelerations, the corrected magnetic field, a temperature, the GPS time of week in ms and
the built-in-test word. N1 (40-byte payload, as tabulated in annex B: no BIT word) carries attitude
with a *true* heading, rates, accelerations, NED velocity, GNSS longitude/latitude/altitude, a
temperature and the time of week. The tables below are the annex B tables verbatim (field names,
types, offsets and scale factors); print them with ``A1.describe()``.

Conversions and rules (all documented choices of this module):

- accelerations are in g in the packet; they are converted to m/s^2 with the standard gravity
  :data:`G0` = 9.80665 m/s^2 (the manufacturer's "g" is the conventional standard gravity, not the
  local one);
- angles wrap: a raw count covers [-pi, pi); the writer wraps angles into that interval rather
  than clipping them (+pi and -pi are the same attitude);
- **N1 without GNSS** (thesis 8.1: without a GPS signal the AHRS gives no position): a packet whose
  raw longitude, latitude and altitude are all exactly zero has *no position*; the reader returns
  NaN for ``lat_rad``, ``lon_rad`` and ``h_m`` (parameter ``zero_position_is_missing``, default
  True) and the writer writes rows whose latitude, longitude and height are all NaN as three zero
  counts. A genuine position at exactly (0, 0, 0 m) therefore reads back as missing;
- rows of A1 have no velocity/position (NaN); rows of N1 no magnetic field (NaN) and, since the
  annex B N1 table has no BIT word, a ``status`` of 0; ``packet_type`` tells the rows apart.
  ``AhrsSolution.yaw_is_true`` is True only when every row is an N1 packet;
- time: ``timeITOW`` (ms of the GPS week) -> ``tow_s``; the sequence is unwrapped across the end of
  week with :func:`mobilemap.timebase.unwrap_tow` and turned into GPS seconds with
  :func:`mobilemap.timebase.week_tow2gps` when ``week`` is given. Without ``week`` the times stay
  seconds since the start of the first packet's week and ``report.extra["time_scale"]`` is
  ``"gps_tow"`` (``"gps"`` otherwise).

Layout: :mod:`~mobilemap.io.ahrs440_tables` (framing constants, payload tables, CRC),
:mod:`~mobilemap.io.ahrs440_decode` (the numba kernels), this module (the reader,
:func:`read_ahrs440`) and :mod:`~mobilemap.io.ahrs440_writer` (:func:`write_ahrs440`).

Reading (vectorised, no per-packet Python)
------------------------------------------
A file is memory-mapped, not copied.

1. every ``0x55 0x55`` pair is a candidate packet start (overlapping pairs included);
2. for every candidate whose header and claimed length fit in the file, the CRC is checked (a numba
   kernel over all candidates at once);
3. CRC-valid candidates are taken greedily in file order, each one skipping the candidates inside
   it. A candidate whose CRC fails consumes nothing: the scan resumes at the next candidate after
   its first byte, so a false preamble in garbage never swallows the valid packet that follows;
4. one numba pass decodes every accepted packet, whatever its type, straight from the buffer into
   the preallocated output arrays, in file order. The kernel is generic: its field offsets, sizes,
   byte orders, signs, scales and destinations are arrays generated at import from the tables
   (:meth:`~mobilemap.io.binlayout.FieldTable.int_layout` and the field -> output map), so the
   tables stay the single declaration of the layout. Outputs that no packet type of the file
   fills (velocity and position of an A1-only file, the magnetic field of an N1-only one, and
   ``packet_type`` when there is a single type) are read-only constant views, not arrays;
5. one more pass converts and checks the times (end-of-week unwrapping, as
   :func:`mobilemap.timebase.unwrap_tow`).

Rejection reasons counted in the report: ``"checksum"`` (a preamble between packets whose CRC
fails), ``"truncated"`` (a packet cut by the end of the file), ``"garbage"`` (one per run of bytes
between packets that no candidate explains), ``"unknown_type"`` (valid CRC, no table; counts by
type in ``report.extra["unknown_types"]``), ``"bad_length"`` (a known type with a payload length
other than its table's), ``"bad_time"`` (a time of week beyond 604800 s) and ``"time_order"`` (a
packet whose time precedes an earlier packet's). Every error carries the byte offset. Every byte
of the file is either in an accepted packet or counted in ``report.bytes_skipped``.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ChecksumError, ParseError, TruncatedRecordError
from mobilemap.io.ahrs440_decode import (
    _FLOAT_OUT,
    _PLAN,
    _PLAN_INTS,
    _ST_CHECKSUM,
    _ST_FRAMED,
    _decode,
    _scan,
    _times,
)
from mobilemap.io.ahrs440_tables import (
    _WEEK_MS,
    CRC_TABLE,
    CRC_TABLE16,
    FRAMING,
    PACKET_TABLES,
    PREAMBLE,
    crc16_ccitt,
)
from mobilemap.io.binlayout import find_all, report_events
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_not_empty,
    check_on_error,
    source_name,
)
from mobilemap.records import AhrsSolution, ImuSamples
from mobilemap.timebase import week_tow2gps

__all__ = ["Ahrs440Data", "read_ahrs440"]


@dataclass(frozen=True, eq=False)
class Ahrs440Data:
    """What :func:`read_ahrs440` returns, one row per accepted packet, in file order.

    Attributes
    ----------
    solution : AhrsSolution
        Attitude (roll, pitch, yaw), and for N1 rows velocity and position (NaN otherwise and
        when the N1 has no GNSS position), BIT status (A1 rows; 0 for N1).
    imu : ImuSamples
        Corrected rates (rad/s), accelerations (m/s^2), magnetic field (gauss, NaN for N1),
        temperature (degC).
    packet_type : ndarray of str, shape (N,)
        ``"A1"`` or ``"N1"``.
    tow_s : ndarray of float64, shape (N,)
        The packets' GPS time of week, s (as stored, not unwrapped).
    byte_offset : ndarray of int64, shape (N,)
        Offset of each packet's preamble in the source.

    Columns that no packet of the source carries (all NaN, e.g. ``solution.vel_ned_mps`` of an
    A1-only file) and ``packet_type`` of a single-type file are read-only constant views
    (``np.broadcast_to``): copy them before writing into them.
    """

    solution: AhrsSolution
    imu: ImuSamples
    packet_type: np.ndarray
    tow_s: np.ndarray
    byte_offset: np.ndarray

    def __len__(self) -> int:
        return int(self.tow_s.size)


def _load(source: str | Path | bytes | bytearray | memoryview) -> tuple[np.ndarray, str]:
    """The bytes of ``source`` as a uint8 array: a view of bytes given, a read-only memory map of
    a file (no copy of the file in memory; the map closes when the array is freed)."""
    if isinstance(source, bytes | bytearray | memoryview):
        return np.frombuffer(source, dtype=np.uint8), "<bytes>"
    path = Path(source)
    with path.open("rb") as fh:
        check_not_empty(os.fstat(fh.fileno()).st_size, path, "an AHRS440 binary log")
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    return np.frombuffer(mm, dtype=np.uint8), str(path)


def _const(value: Any, shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
    """A read-only array of ``shape`` holding ``value`` everywhere, without its memory."""
    return np.broadcast_to(np.array(value, dtype=dtype), shape)


def _type_code(t: str) -> int:
    b = t.encode("ascii")
    return (b[0] << 8) | b[1]


def _type_name(code: int) -> str:
    b = bytes([code >> 8, code & 0xFF])
    return b.decode("ascii") if all(0x20 <= c < 0x7F for c in b) else f"0x{code:04X}"


_REASONS = (
    "checksum",
    "truncated",
    "garbage",
    "unknown_type",
    "bad_length",
    "bad_time",
    "time_order",
)
_R = {name: i for i, name in enumerate(_REASONS)}


def read_ahrs440(
    source: str | Path | bytes | bytearray | memoryview,
    *,
    on_error: OnError = "raise",
    week: int | None = None,
    zero_position_is_missing: bool = True,
) -> ReadResult[Ahrs440Data]:
    """Read Crossbow AHRS440/NAV440 A1 and N1 packets.

    Parameters
    ----------
    source : path or bytes
        A file (memory-mapped, not copied), or its content.
    on_error : {"raise", "warn", "skip"}
        Policy for rejected packets and garbage (see the module docstring for the reasons).
    week : int, optional
        Full GPS week of the first packet. Without it, times are seconds since the start of the
        first packet's week and ``report.extra["time_scale"] == "gps_tow"``.
    zero_position_is_missing : bool
        N1 packets whose raw longitude, latitude and altitude are all zero have no GNSS
        position: return NaN for them (thesis 8.1). False keeps them as (0, 0, 0 m).

    Returns
    -------
    ReadResult of Ahrs440Data
        Rows in file order; ``report.by_type`` counts the accepted packets per type.

    Raises
    ------
    ChecksumError, TruncatedRecordError, ParseError
        Under ``on_error="raise"``, at the first problem in file order, with its byte offset.
    """
    policy = check_on_error(on_error)
    buf, name = _load(source)
    if not isinstance(source, bytes | bytearray | memoryview):
        name = source_name(source)
    report = ReadReport(source=name, format="ahrs440", on_error=policy)
    size = int(buf.size)
    report.bytes_read = size

    # candidates, then one sequential pass: CRC, framing, garbage runs
    cand = find_all(buf, PREAMBLE)
    status, g_start, g_len = _scan(buf, cand, CRC_TABLE, CRC_TABLE16)
    fs = cand[status == _ST_FRAMED]
    failed = status >= _ST_CHECKSUM
    fail_off, fail_st = cand[failed], status[failed]
    del cand, status, failed
    ftype = (buf[fs + 2].astype(np.uint16) << 8) | buf[fs + 3]
    flen = buf[fs + 4]
    hdr_ok = fail_off + 5 <= size

    def length_at(off: int) -> int:
        return int(buf[off + 4])

    # framed packets: known type and length -> accepted
    names = list(PACKET_TABLES)
    is_type = [ftype == _type_code(t) for t in names]
    known = np.zeros(fs.size, dtype=bool)
    bad_len = np.zeros(fs.size, dtype=bool)
    for is_t, table in zip(is_type, PACKET_TABLES.values(), strict=True):
        len_ok = flen == table.size
        known |= is_t & len_ok
        bad_len |= is_t & ~len_ok
    unknown = ~known & ~bad_len
    if unknown.any():
        codes, counts = np.unique(ftype[unknown], return_counts=True)
        report.extra["unknown_types"] = {
            _type_name(int(c)): int(n) for c, n in zip(codes, counts, strict=True)
        }
    all_known = bool(known.all())
    acc: Any = slice(None) if all_known else np.flatnonzero(known)
    a_off = fs[acc]  # a view when every framed packet is accepted (the normal case)
    n = int(a_off.size)
    # type index of every accepted packet, in PACKET_TABLES order
    tix = np.zeros(n, dtype=np.int8)
    present: list[int] = []
    for ti, is_t in enumerate(is_type):
        sel = is_t[acc]
        cnt = int(np.count_nonzero(sel))
        if cnt:
            present.append(ti)
            if ti:
                tix[sel] = ti
    # what the messages need; the per-packet work arrays are freed before the outputs exist
    unknown_i = np.flatnonzero(unknown)
    bad_len_i = np.flatnonzero(bad_len)
    unknown_code, bad_len_code = ftype[unknown_i], ftype[bad_len_i]
    del is_type, is_t, sel, len_ok, ftype, flen, known, bad_len, unknown

    # decode every accepted packet straight from the buffer into the outputs. Outputs that no
    # type present fills (velocity of an A1-only file) are constant NaN views, not arrays.
    informative = set().union(*(_PLAN.writes[ti] for ti in present))
    fout = [np.empty((n, c) if k in informative else (0, c)) for k, c in _FLOAT_OUT.items()]
    tow_ms = np.empty(n, dtype=np.int64)
    status = np.empty(n, dtype=np.uint16)
    active = np.array([k in informative for k in _FLOAT_OUT], dtype=np.bool_)
    rpy, gyro, accel, mag, vel, lat, lon, h, temp = fout
    _decode(
        buf, a_off, tix, _PLAN_INTS, _PLAN.scale, active,
        rpy, gyro, accel, mag, vel, lat, lon, h, temp, tow_ms, status,
    )  # fmt: skip
    del rpy, gyro, accel, mag, vel, lat, lon, h, temp
    out: dict[str, np.ndarray] = {}
    for (k, c), arr in zip(_FLOAT_OUT.items(), fout, strict=True):
        out[k] = (
            (arr if c > 1 else arr.reshape(n))
            if k in informative
            else _const(np.nan, (n, c) if c > 1 else (n,))
        )
    del fout
    if "N1" in PACKET_TABLES and names.index("N1") in present and zero_position_is_missing:
        nopos = (out["lat"] == 0) & (out["lon"] == 0) & (out["h"] == 0)
        if len(present) > 1:
            nopos &= tix == names.index("N1")
        for key in ("lat", "lon", "h"):
            out[key][nopos] = np.nan
        del nopos

    # time checks
    tow_s, t_rel, tflag = _times(tow_ms)
    bad_time = np.flatnonzero(tflag == 1)
    late = np.flatnonzero(tflag == 2)
    bad_tow_ms = tow_ms[bad_time]  # for the messages; the full array is no longer needed
    del tow_ms

    # report every rejection in file order
    ev_off = np.concatenate(
        [fail_off, g_start, fs[unknown_i], fs[bad_len_i], a_off[bad_time], a_off[late]]
    )
    ev_reason = np.concatenate(
        [
            np.where(fail_st == _ST_CHECKSUM, _R["checksum"], _R["truncated"]),
            np.full(g_start.size, _R["garbage"]),
            np.full(unknown_i.size, _R["unknown_type"]),
            np.full(bad_len_i.size, _R["bad_length"]),
            np.full(bad_time.size, _R["bad_time"]),
            np.full(late.size, _R["time_order"]),
        ]
    ).astype(np.int64)
    ev_aux = np.concatenate(
        [
            np.arange(fail_off.size),
            g_len,
            np.arange(unknown_i.size),
            np.arange(bad_len_i.size),
            np.arange(bad_time.size),
            late,
        ]
    ).astype(np.int64)

    def make_error(reason: str, i: int) -> ParseError:
        off, aux = int(ev_off[i]), int(ev_aux[i])
        if reason == "garbage":
            return ParseError(
                f"{aux} bytes of garbage skipped, expected a 0x55 0x55 packet preamble",
                source=name,
                offset=off,
            )
        if reason in ("checksum", "truncated"):
            tname = _type_name(int(buf[off + 2]) << 8 | int(buf[off + 3])) if hdr_ok[aux] else "?"
            if reason == "truncated":
                need = f"{FRAMING + length_at(off)} bytes" if hdr_ok[aux] else "a 5-byte header"
                return TruncatedRecordError(
                    f"packet {tname} cut at end of file: needs {need}, {size - off} bytes remain",
                    source=name,
                    offset=off,
                )
            L = length_at(off)
            calc = crc16_ccitt(buf[off + 2 : off + 5 + L].tobytes())
            stored = int(buf[off + 5 + L]) << 8 | int(buf[off + 6 + L])
            return ChecksumError(
                f"packet {tname} ({L}-byte payload): stored CRC 0x{stored:04X}, computed"
                f" 0x{calc:04X}",
                source=name,
                offset=off,
            )
        if reason == "unknown_type":
            tname = _type_name(int(unknown_code[aux]))
            return ParseError(
                f"packet type {tname!r} (valid CRC, {length_at(off)}-byte payload) has no"
                f" table; known types: {', '.join(PACKET_TABLES)}",
                source=name,
                offset=off,
            )
        if reason == "bad_length":
            tname = _type_name(int(bad_len_code[aux]))
            return ParseError(
                f"packet {tname} with a {length_at(off)}-byte payload, expected"
                f" {PACKET_TABLES[tname].size} bytes",
                source=name,
                offset=off,
            )
        if reason == "bad_time":
            return ParseError(
                f"timeITOW {int(bad_tow_ms[aux])} ms, expected less than one week ({_WEEK_MS} ms)",
                source=name,
                offset=off,
            )
        ok_before = tflag[:aux] != 1
        earlier = float(np.max(t_rel[:aux][ok_before]))
        return ParseError(
            f"packet time {t_rel[aux]:.3f} s precedes an earlier packet's {earlier:.3f} s"
            " (seconds from the first week); expected non-decreasing time",
            source=name,
            offset=off,
        )

    report_events(report, ev_off, ev_reason, _REASONS, make_error)

    # accepted rows
    everything = bad_time.size == 0 and late.size == 0
    keep = None if everything else np.flatnonzero(tflag == 0)
    n_keep = n if keep is None else int(keep.size)

    def rows(a: np.ndarray) -> np.ndarray:
        if keep is None:
            return a
        if a.strides and a.strides[0] == 0:  # a constant view stays one
            return _const(a.flat[0] if a.size else np.nan, (n_keep, *a.shape[1:]), a.dtype)
        return a[keep]

    tix = rows(tix)
    if len(present) == 1:
        only = names[present[0]]
        ptype = _const(np.str_(only), (n_keep,), np.dtype("<U2"))
        report.accept(only, n_keep)
        used = n_keep * (FRAMING + PACKET_TABLES[only].size)
    else:
        type_names = np.array(names, dtype="<U2")
        ptype = type_names[tix]
        used = 0
        for ti in present:
            cnt = int(np.count_nonzero(tix == ti))
            if cnt:
                report.accept(names[ti], cnt)
                used += cnt * (FRAMING + PACKET_TABLES[names[ti]].size)
    del tix
    report.bytes_skipped = size - used
    t_gps = rows(t_rel)
    if week is None:
        report.extra["time_scale"] = "gps_tow"
    else:
        # week_tow2gps(week, t) is ``week * 604800.0 + t``: the same sum, in place
        np.add(t_gps, float(week_tow2gps(week, 0.0)), out=t_gps)
        report.extra["time_scale"] = "gps"
    all_n1 = bool(n_keep) and len(present) == 1 and names[present[0]] == "N1"
    solution = AhrsSolution(
        t_gps_s=t_gps,
        rpy_rad=rows(out.pop("rpy")),
        vel_ned_mps=rows(out.pop("vel")),
        lat_rad=rows(out.pop("lat")),
        lon_rad=rows(out.pop("lon")),
        h_m=rows(out.pop("h")),
        status=rows(status),
        yaw_is_true=all_n1,
        source=name,
    )
    del status
    imu = ImuSamples(
        t_gps_s=t_gps,
        gyro_radps=rows(out.pop("gyro")),
        accel_mps2=rows(out.pop("accel")),
        mag_gauss=rows(out.pop("mag")),
        temp_c=rows(out.pop("temp")),
        source=name,
    )
    data = Ahrs440Data(
        solution=solution,
        imu=imu,
        packet_type=ptype,
        tow_s=rows(tow_s),
        byte_offset=rows(a_off).astype(np.int64, copy=False),
    )
    return ReadResult(data, report)
