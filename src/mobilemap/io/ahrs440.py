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
from numba import njit

from mobilemap.errors import ChecksumError, ParseError, TruncatedRecordError, ValidationError
from mobilemap.io.binlayout import BinField, FieldTable, find_all, report_events
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error, source_name
from mobilemap.records import AhrsSolution, ImuSamples
from mobilemap.timebase import gps2week_tow, week_tow2gps

__all__ = [
    "A1",
    "G0",
    "N1",
    "PACKET_TABLES",
    "Ahrs440Data",
    "crc16_ccitt",
    "crc16_ccitt_rows",
    "read_ahrs440",
    "write_ahrs440",
]

#: Standard gravity used to convert the packets' accelerations from g to m/s^2.
G0 = 9.80665
PREAMBLE = b"\x55\x55"
CRC_POLY = 0x1021
CRC_INIT = 0x1D0F
#: Bytes of framing around a payload: preamble 2, type 2, length 1, CRC 2.
FRAMING = 7
_WEEK_MS = 604_800_000

_ANGLE = 2 * np.pi / 2**16  # rad per count
_RATE = 7 * np.pi / 2**16  # rad/s per count
_ACCEL = 20 / 2**16  # g per count
_MAG = 2 / 2**16  # gauss per count
_TEMP = 200 / 2**16  # degC per count
_VEL = 512 / 2**16  # m/s per count
_LATLON = 2 * np.pi / 2**32  # rad per count
_ALT = 2**14 / 2**16  # m per count


def _f(name: str, code: str, scale: float | None, unit: str, desc: str, **kw: Any) -> BinField:
    return BinField(name, code, scale, unit, desc, **kw)


_COMMON_HEAD = (
    _f("rollAngle", ">i2", _ANGLE, "rad", "roll", wrap=True),
    _f("pitchAngle", ">i2", _ANGLE, "rad", "pitch", wrap=True),
)
_RATES_ACCELS = (
    _f("xRateCorrected", ">i2", _RATE, "rad/s", "corrected angular rate x"),
    _f("yRateCorrected", ">i2", _RATE, "rad/s", "corrected angular rate y"),
    _f("zRateCorrected", ">i2", _RATE, "rad/s", "corrected angular rate z"),
    _f("xAccel", ">i2", _ACCEL, "g", "acceleration x"),
    _f("yAccel", ">i2", _ACCEL, "g", "acceleration y"),
    _f("zAccel", ">i2", _ACCEL, "g", "acceleration z"),
)

#: Packet A1 (angle 1), annex B: 32-byte payload.
A1 = FieldTable(
    "A1",
    (
        *_COMMON_HEAD,
        _f("yawAngleMag", ">i2", _ANGLE, "rad", "yaw (magnetic heading)", wrap=True),
        *_RATES_ACCELS,
        _f("xMag", ">i2", _MAG, "gauss", "magnetometer x"),
        _f("yMag", ">i2", _MAG, "gauss", "magnetometer y"),
        _f("zMag", ">i2", _MAG, "gauss", "magnetometer z"),
        _f("xRateTemp", ">i2", _TEMP, "degC", "rate sensor temperature"),
        _f("timeITOW", ">u4", None, "ms", "GPS time of week"),
        _f("BITstatus", ">u2", None, "", "built-in test word"),
    ),
)

#: Packet N1 (navigation 1), annex B: 40-byte payload.
N1 = FieldTable(
    "N1",
    (
        *_COMMON_HEAD,
        _f("yawAngleTrue", ">i2", _ANGLE, "rad", "yaw (true heading)", wrap=True),
        *_RATES_ACCELS,
        _f("nVel", ">i2", _VEL, "m/s", "velocity north"),
        _f("eVel", ">i2", _VEL, "m/s", "velocity east"),
        _f("dVel", ">i2", _VEL, "m/s", "velocity down"),
        _f("longitudeGPS", ">i4", _LATLON, "rad", "GNSS longitude", wrap=True),
        _f("latitudeGPS", ">i4", _LATLON, "rad", "GNSS latitude"),
        _f("altitudeGPS", ">i2", _ALT, "m", "GNSS altitude"),
        _f("xRateTemp", ">i2", _TEMP, "degC", "rate sensor temperature"),
        _f("timeITOW", ">u4", None, "ms", "GPS time of week"),
    ),
)

assert A1.size == 32 and A1.offsets["BITstatus"] == 30
assert N1.size == 40 and N1.offsets["timeITOW"] == 36

#: Packet type -> payload table. Adding a packet type is adding an entry.
PACKET_TABLES: dict[str, FieldTable] = {"A1": A1, "N1": N1}

#: Field name -> (output array, column, factor from table unit to SI). Shared by all packets.
_TARGETS: dict[str, tuple[str, int | None, float]] = {
    "rollAngle": ("rpy", 0, 1.0),
    "pitchAngle": ("rpy", 1, 1.0),
    "yawAngleMag": ("rpy", 2, 1.0),
    "yawAngleTrue": ("rpy", 2, 1.0),
    "xRateCorrected": ("gyro", 0, 1.0),
    "yRateCorrected": ("gyro", 1, 1.0),
    "zRateCorrected": ("gyro", 2, 1.0),
    "xAccel": ("accel", 0, G0),
    "yAccel": ("accel", 1, G0),
    "zAccel": ("accel", 2, G0),
    "xMag": ("mag", 0, 1.0),
    "yMag": ("mag", 1, 1.0),
    "zMag": ("mag", 2, 1.0),
    "nVel": ("vel", 0, 1.0),
    "eVel": ("vel", 1, 1.0),
    "dVel": ("vel", 2, 1.0),
    "longitudeGPS": ("lon", None, 1.0),
    "latitudeGPS": ("lat", None, 1.0),
    "altitudeGPS": ("h", None, 1.0),
    "xRateTemp": ("temp", None, 1.0),
    "timeITOW": ("tow_ms", None, 1.0),
    "BITstatus": ("status", None, 1.0),
}
for _t in PACKET_TABLES.values():
    assert set(_t.names) <= set(_TARGETS), _t.name
    assert {"rpy", "gyro", "accel"} <= {_TARGETS[f][0] for f in _t.names}, _t.name


# --- CRC ---------------------------------------------------------------------------------------


def _crc_table(poly: int = CRC_POLY) -> np.ndarray:
    table = np.zeros(256, dtype=np.uint16)
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ poly) if c & 0x8000 else (c << 1)
        table[b] = c & 0xFFFF
    return table


#: Byte-wise lookup table of the CRC-16-CCITT polynomial 0x1021 (MSB first).
CRC_TABLE = _crc_table()
_CRC_TABLE_LIST = [int(v) for v in CRC_TABLE]


def crc16_ccitt(data: bytes | bytearray | memoryview, init: int = CRC_INIT) -> int:
    """CRC-16-CCITT (poly 0x1021, no reflection, no final xor) of ``data``.

    ``crc16_ccitt(b"123456789") == 0xE5CC`` with the AHRS440 initial value 0x1D0F.
    """
    crc = init
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE_LIST[((crc >> 8) ^ b) & 0xFF]
    return crc


def crc16_ccitt_rows(rows: np.ndarray, init: int = CRC_INIT) -> np.ndarray:
    """CRC-16-CCITT of every row of an (N, L) uint8 array, vectorised over the rows.

    Returns
    -------
    ndarray of uint16, shape (N,)
    """
    rows = np.asarray(rows, dtype=np.uint8)
    crc = np.full(rows.shape[0], init, dtype=np.uint16)
    for j in range(rows.shape[1]):
        idx = (crc >> 8) ^ rows[:, j]
        crc = (crc << 8) ^ CRC_TABLE[idx]
    return crc


def _crc_table16(poly: int = CRC_POLY) -> np.ndarray:
    """Table for two bytes at a time: ``crc' = T16[crc ^ (b0 << 8 | b1)]``."""
    x: np.ndarray = np.arange(65536, dtype=np.uint32)
    for _ in range(16):
        x = np.where(x & 0x8000, (x << 1) ^ poly, x << 1) & 0xFFFF
    return x.astype(np.uint16)


#: Two-byte lookup table (128 KB) used by the reader's scan kernel.
CRC_TABLE16 = _crc_table16()

#: Status codes of :func:`_scan` per candidate preamble.
_ST_INSIDE, _ST_FRAMED, _ST_CHECKSUM, _ST_TRUNCATED = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def _scan(
    buf: np.ndarray, cand: np.ndarray, t8: np.ndarray, t16: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """One pass over the candidate preambles, in file order.

    A candidate at or after the end of the last valid packet is checked (header fits, claimed
    length fits, CRC); a valid one is framed and the scan jumps past it, a failed one consumes
    nothing (the next candidate is examined even if it lies inside the failed one's claimed
    extent). Candidates inside a framed packet are its payload. Bytes that neither a framed packet
    nor a failed candidate's claimed extent (clipped at the next framed packet) explains are
    returned as garbage runs.

    Returns
    -------
    status : uint8 array, one per candidate (_ST_* codes)
    hole_start, hole_len : int64 arrays, the garbage runs
    """
    size = buf.size
    n = cand.size
    status = np.zeros(n, dtype=np.uint8)
    hs = np.empty(n + 1, dtype=np.int64)
    hl = np.empty(n + 1, dtype=np.int64)
    nh = 0
    pos = 0  # end of the last framed packet
    covered = 0  # every byte before this is explained
    for k in range(n):
        c = cand[k]
        if c < pos:
            continue  # _ST_INSIDE
        if c > covered:
            hs[nh] = covered
            hl[nh] = c - covered
            nh += 1
            covered = c
        if c + 5 > size:
            status[k] = _ST_TRUNCATED
            covered = size
            continue
        L = np.int64(buf[c + 4])
        end = c + 7 + L
        if end > size:
            status[k] = _ST_TRUNCATED
            covered = size
            continue
        crc = np.int64(0x1D0F)
        j = c + 2
        stop = c + 5 + L
        while j + 1 < stop:
            w = (np.int64(buf[j]) << 8) | np.int64(buf[j + 1])
            crc = np.int64(t16[crc ^ w])
            j += 2
        if j < stop:
            crc = ((crc << 8) & 0xFFFF) ^ np.int64(t8[((crc >> 8) ^ np.int64(buf[j])) & 0xFF])
        stored = (np.int64(buf[stop]) << 8) | np.int64(buf[stop + 1])
        if crc == stored:
            status[k] = _ST_FRAMED
            pos = end
            covered = end  # a failed candidate's extent is clipped at this packet
        else:
            status[k] = _ST_CHECKSUM
            if end > covered:
                covered = end
    if size > covered:
        hs[nh] = covered
        hl[nh] = size - covered
        nh += 1
    return status, hs[:nh].copy(), hl[:nh].copy()  # copies: free the (N + 1) work arrays


# --- decoding plan, generated from the tables ------------------------------------------------

#: Float output arrays of the reader, and their number of columns.
_FLOAT_OUT: dict[str, int] = {
    "rpy": 3,
    "gyro": 3,
    "accel": 3,
    "mag": 3,
    "vel": 3,
    "lat": 1,
    "lon": 1,
    "h": 1,
    "temp": 1,
}
#: Integer output arrays (raw counts), one column each.
_INT_OUT = ("tow_ms", "status")


@dataclass(frozen=True)
class _Plan:
    """:data:`PACKET_TABLES` and :data:`_TARGETS` flattened into arrays for :func:`_decode`.

    Fields of type ``t`` are rows ``first[t]:first[t + 1]`` of the field arrays; ``pos`` counts
    from the packet's preamble. Outputs that a type does not fill (velocity for A1, the magnetic
    field for N1) are the fill rows ``fill_first[t]:fill_first[t + 1]``: NaN for float outputs,
    0 for integer ones.
    """

    first: np.ndarray
    pos: np.ndarray
    nbytes: np.ndarray
    signed: np.ndarray
    big: np.ndarray
    is_int: np.ndarray
    dst: np.ndarray
    col: np.ndarray
    scale: np.ndarray
    fill_first: np.ndarray
    fill_int: np.ndarray
    fill_dst: np.ndarray
    fill_col: np.ndarray
    #: per type, the float outputs its fields write
    writes: tuple[frozenset[str], ...]

    def ints(self) -> tuple[np.ndarray, ...]:
        """The integer arrays as int64, in the order :func:`_decode` unpacks them."""
        return tuple(
            np.asarray(a, dtype=np.int64)
            for a in (
                self.first, self.pos, self.nbytes, self.signed, self.big, self.is_int, self.dst,
                self.col, self.fill_first, self.fill_int, self.fill_dst, self.fill_col,
            )
        )  # fmt: skip


def _make_plan(tables: dict[str, FieldTable]) -> _Plan:
    float_names = list(_FLOAT_OUT)
    cols: dict[str, list[Any]] = {
        k: [] for k in ("pos", "nbytes", "signed", "big", "is_int", "dst", "col", "scale")
    }
    fills: dict[str, list[int]] = {"int": [], "dst": [], "col": []}
    first, fill_first = [0], [0]
    writes: list[frozenset[str]] = []
    for table in tables.values():
        lay = table.int_layout()
        filled: set[tuple[str, int]] = set()
        for k, f in enumerate(table.fields):
            target, col, factor = _TARGETS[f.name]
            is_int = target in _INT_OUT
            if is_int and (f.scale is not None or factor != 1.0):
                raise ValueError(f"{table.name}.{f.name}: integer output {target} needs raw")
            cols["pos"].append(5 + int(lay["offset"][k]))
            cols["nbytes"].append(int(lay["nbytes"][k]))
            cols["signed"].append(bool(lay["signed"][k]))
            cols["big"].append(bool(lay["big_endian"][k]))
            cols["is_int"].append(is_int)
            cols["dst"].append(_INT_OUT.index(target) if is_int else float_names.index(target))
            cols["col"].append(0 if col is None else col)
            # the same product as ``raw * scale * factor`` of the reference decoding
            cols["scale"].append((1.0 if f.scale is None else f.scale) * factor)
            filled.add((target, 0 if col is None else col))
        for name in float_names:
            for c in range(_FLOAT_OUT[name]):
                if (name, c) not in filled:
                    fills["int"].append(0)
                    fills["dst"].append(float_names.index(name))
                    fills["col"].append(c)
        for i, name in enumerate(_INT_OUT):
            if (name, 0) not in filled:
                fills["int"].append(1)
                fills["dst"].append(i)
                fills["col"].append(0)
        first.append(len(cols["pos"]))
        fill_first.append(len(fills["dst"]))
        writes.append(frozenset(t for t, _ in filled if t in _FLOAT_OUT))
    i64 = np.int64
    return _Plan(
        first=np.array(first, dtype=i64),
        pos=np.array(cols["pos"], dtype=i64),
        nbytes=np.array(cols["nbytes"], dtype=i64),
        signed=np.array(cols["signed"], dtype=np.bool_),
        big=np.array(cols["big"], dtype=np.bool_),
        is_int=np.array(cols["is_int"], dtype=np.bool_),
        dst=np.array(cols["dst"], dtype=i64),
        col=np.array(cols["col"], dtype=i64),
        scale=np.array(cols["scale"], dtype=np.float64),
        fill_first=np.array(fill_first, dtype=i64),
        fill_int=np.array(fills["int"], dtype=np.bool_),
        fill_dst=np.array(fills["dst"], dtype=i64),
        fill_col=np.array(fills["col"], dtype=i64),
        writes=tuple(writes),
    )


_PLAN = _make_plan(PACKET_TABLES)
_PLAN_INTS = _PLAN.ints()
assert len(PACKET_TABLES) < 128  # type index is int8


@njit(cache=True, nogil=True, inline="always")
def _put(
    d: int,
    i: int,
    c: int,
    x: float,
    rpy: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    mag: np.ndarray,
    vel: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    temp: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``out[d][i, c] = x`` over the float outputs, in :data:`_FLOAT_OUT` order (a branch chain:
    indexing a tuple of arrays at run time costs reference counting on every access)."""
    if d == 0:
        rpy[i, c] = x
    elif d == 1:
        gyro[i, c] = x
    elif d == 2:
        accel[i, c] = x
    elif d == 3:
        mag[i, c] = x
    elif d == 4:
        vel[i, c] = x
    elif d == 5:
        lat[i, c] = x
    elif d == 6:
        lon[i, c] = x
    elif d == 7:
        h[i, c] = x
    else:
        temp[i, c] = x


@njit(cache=True, nogil=True)
def _decode(
    buf: np.ndarray,
    start: np.ndarray,
    tix: np.ndarray,
    iplan: tuple[np.ndarray, ...],
    scale: np.ndarray,
    active: np.ndarray,
    rpy: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    mag: np.ndarray,
    vel: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    temp: np.ndarray,
    tow_ms: np.ndarray,
    status: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Decode packet ``i`` (preamble at ``start[i]``, type index ``tix[i]``) into row ``i``.

    ``iplan`` holds the :class:`_Plan` integer arrays (:meth:`_Plan.ints`), ``scale`` its
    scales. Float outputs are (N, C) arrays in :data:`_FLOAT_OUT` order (one-column ones
    reshaped); one with ``active`` False is not written (no packet of the file fills it).
    Integer outputs follow :data:`_INT_OUT`. One pass over the buffer, fields straight into
    the outputs.
    """
    first, pos, nbytes, signed, big, is_int, dst, col, fill_first, fill_int, fill_dst, fill_col = (
        iplan
    )
    for i in range(start.size):
        p = start[i]
        t = np.int64(tix[i])
        for k in range(first[t], first[t + 1]):
            o = p + pos[k]
            nb = nbytes[k]
            v = np.int64(0)
            if big[k]:
                for b in range(nb):
                    v = (v << 8) | np.int64(buf[o + b])
            else:
                for b in range(nb - 1, -1, -1):
                    v = (v << 8) | np.int64(buf[o + b])
            if signed[k]:
                sh = 64 - 8 * nb  # sign extension without a branch (signs are unpredictable)
                v = (v << sh) >> sh
            if is_int[k]:
                if dst[k] == 0:
                    tow_ms[i] = v
                else:
                    status[i] = v
            else:
                x = np.float64(v) * scale[k]
                _put(dst[k], i, col[k], x, rpy, gyro, accel, mag, vel, lat, lon, h, temp)
        for k in range(fill_first[t], fill_first[t + 1]):
            d = fill_dst[k]
            if fill_int[k]:
                if d == 0:
                    tow_ms[i] = 0
                else:
                    status[i] = 0
            elif active[d]:
                _put(d, i, fill_col[k], np.nan, rpy, gyro, accel, mag, vel, lat, lon, h, temp)


@njit(cache=True, nogil=True)
def _times(tow_ms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """Time of week, unwrapped relative time and time checks of the decoded packets.

    Exactly :func:`mobilemap.timebase.unwrap_tow` over the packets with a valid time of week
    (the identity when every time is valid and non-decreasing), fused in one pass.

    Returns
    -------
    tow_s : float64 (N,), ``tow_ms / 1000``
    t_rel : float64 (N,), s since the start of the first valid packet's week (0 for bad times)
    flag : uint8 (N,), 0 valid, 1 ``bad_time`` (tow >= one week), 2 ``time_order`` (before the
        latest earlier valid time)
    """
    n = tow_ms.size
    week_ms = 604_800_000
    tow_s = np.empty(n)
    t_rel = np.empty(n)
    flag = np.zeros(n, dtype=np.uint8)
    nbad = 0
    monotone = True
    for i in range(n):
        tow_s[i] = tow_ms[i] / 1000.0
        if tow_ms[i] >= week_ms:
            flag[i] = 1
            nbad += 1
        if i and tow_s[i] < tow_s[i - 1]:
            monotone = False
    if nbad == 0 and monotone:
        t_rel[:] = tow_s
        return tow_s, t_rel, flag  # no wrap, no packet late
    k = np.int64(0)
    prev = -1
    runmax = -np.inf
    for i in range(n):
        if flag[i]:
            t_rel[i] = 0.0
            continue
        if prev >= 0:
            k -= np.int64(np.rint((tow_s[i] - tow_s[prev]) / 604800.0))
        t = tow_s[i] + np.float64(k * 604800)
        t_rel[i] = t
        if prev >= 0 and t < runmax:
            flag[i] = 2
        if t > runmax:
            runmax = t
        prev = i
    return tow_s, t_rel, flag


# --- data --------------------------------------------------------------------------------------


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
        if os.fstat(fh.fileno()).st_size == 0:
            return np.zeros(0, dtype=np.uint8), str(path)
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


# --- writer ------------------------------------------------------------------------------------


def _need_finite(name: str, arr: np.ndarray, packet: str) -> np.ndarray:
    if not np.all(np.isfinite(arr)):
        i = int(np.argwhere(~np.isfinite(np.atleast_1d(arr)))[0][0])
        raise ValidationError(
            f"write_ahrs440: {name} is not finite at row {i}; packet {packet} needs a value"
        )
    return arr


def write_ahrs440(
    dest: str | Path | None,
    solution: AhrsSolution,
    imu: ImuSamples,
    *,
    packet: str = "A1",
    tow_s: np.ndarray | None = None,
) -> bytes:
    """Write one packet per row, all of type ``packet``.

    Values are rounded to the nearest count of their field; angles wrap into [-pi, pi); other
    out-of-range values are clipped to the type range with a
    :class:`~mobilemap.io.binlayout.ClippingWarning` giving the count per field. Reading the
    result back gives the same quantised records, bit for bit.

    Parameters
    ----------
    dest : path or None
        File to write; None only returns the bytes.
    solution : AhrsSolution, N rows
        Attitude; for N1 also velocity and position (rows with NaN latitude, longitude and height
        are written as "no position", three zero counts).
    imu : ImuSamples, N rows
        Rates, accelerations, temperature; for A1 also the magnetic field.
    packet : {"A1", "N1"}
    tow_s : ndarray of shape (N,), optional
        GPS time of week, s (rounded to the ms). Default: from ``solution.t_gps_s``.

    Returns
    -------
    bytes
        The file content (also written to ``dest`` when given).

    Raises
    ------
    ValidationError
        Lengths that differ, or a value the packet needs that is NaN.
    """
    if packet not in PACKET_TABLES:
        raise ValidationError(
            f"write_ahrs440: packet {packet!r} unknown, expected one of {list(PACKET_TABLES)}"
        )
    table = PACKET_TABLES[packet]
    n = len(solution)
    if len(imu) != n:
        raise ValidationError(
            f"write_ahrs440: solution has {n} rows, imu {len(imu)}; expected the same number"
        )
    if tow_s is None:
        tow = np.asarray(gps2week_tow(solution.t_gps_s)[1], dtype=np.float64).reshape(n)
    else:
        tow = np.asarray(tow_s, dtype=np.float64)
        if tow.shape != (n,):
            raise ValidationError(f"write_ahrs440: tow_s has shape {tow.shape}, expected ({n},)")
    _need_finite("tow_s", tow, packet)
    src: dict[str, np.ndarray] = {
        "rpy": solution.rpy_rad,
        "gyro": imu.gyro_radps,
        "accel": imu.accel_mps2,
        "mag": imu.mag_gauss,
        "vel": solution.vel_ned_mps,
        "lat": solution.lat_rad,
        "lon": solution.lon_rad,
        "h": solution.h_m,
        "temp": imu.temp_c,
        "tow_ms": np.mod(np.rint(tow * 1000.0), _WEEK_MS),
        "status": solution.status,
    }
    if "latitudeGPS" in table:
        pos = np.column_stack([solution.lat_rad, solution.lon_rad, solution.h_m])
        nopos = np.all(np.isnan(pos), axis=1)
        partial = np.isnan(pos).any(axis=1) & ~nopos
        if partial.any():
            raise ValidationError(
                f"write_ahrs440: row {int(np.argmax(partial))} has a partly missing position;"
                " expected all of lat, lon, h or none"
            )
        src["lat"] = np.where(nopos, 0.0, solution.lat_rad)
        src["lon"] = np.where(nopos, 0.0, solution.lon_rad)
        src["h"] = np.where(nopos, 0.0, solution.h_m)
    values: dict[str, np.ndarray] = {}
    for fname in table.names:
        target, col, factor = _TARGETS[fname]
        v = src[target] if col is None else src[target][:, col]
        v = _need_finite(f"{target}[{fname}]", np.asarray(v, dtype=np.float64), packet)
        values[fname] = v / factor if factor != 1.0 else v
    records, _ = table.encode(values, n)
    L = table.size
    body = np.empty((n, 3 + L), dtype=np.uint8)
    body[:, 0:2] = np.frombuffer(packet.encode("ascii"), dtype=np.uint8)
    body[:, 2] = L
    body[:, 3:] = records.view(np.uint8).reshape(n, L)
    crc = crc16_ccitt_rows(body)
    pk = np.empty((n, FRAMING + L), dtype=np.uint8)
    pk[:, 0:2] = 0x55
    pk[:, 2 : 5 + L] = body
    pk[:, 5 + L] = crc >> 8
    pk[:, 6 + L] = crc & 0xFF
    data = pk.tobytes()
    if dest is not None:
        Path(dest).write_bytes(data)
    return data
