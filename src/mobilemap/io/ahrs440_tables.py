"""Crossbow AHRS440 packet layout: framing constants, the annex B payload tables, the CRC.

The tables :data:`A1` and :data:`N1` (:class:`~mobilemap.io.binlayout.FieldTable`) are the single
declaration of the payload layouts; :data:`_TARGETS` maps every field to its output array, column
and unit factor, for the reader (:mod:`mobilemap.io.ahrs440`, through the decoding plan of
:mod:`mobilemap.io.ahrs440_decode`) and the writer (:mod:`mobilemap.io.ahrs440_writer`). The
framing and the conversions are described in :mod:`mobilemap.io.ahrs440`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mobilemap.io.binlayout import BinField, FieldTable

__all__ = [
    "A1",
    "CRC_INIT",
    "CRC_POLY",
    "CRC_TABLE",
    "CRC_TABLE16",
    "FRAMING",
    "G0",
    "N1",
    "PACKET_TABLES",
    "PREAMBLE",
    "crc16_ccitt",
    "crc16_ccitt_rows",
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
