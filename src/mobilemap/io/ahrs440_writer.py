"""Writer of Crossbow AHRS440 / NAV440 A1 and N1 packets (:func:`write_ahrs440`).

Encodes the rows with the payload tables of :mod:`mobilemap.io.ahrs440_tables` and frames them
(preamble, type, length, payload, CRC) as described in :mod:`mobilemap.io.ahrs440`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap.errors import ValidationError
from mobilemap.io.ahrs440_tables import (
    _TARGETS,
    _WEEK_MS,
    FRAMING,
    PACKET_TABLES,
    crc16_ccitt_rows,
)
from mobilemap.io.atomic import atomic_write_bytes
from mobilemap.records import AhrsSolution, ImuSamples
from mobilemap.timebase import gps2week_tow

__all__ = ["write_ahrs440"]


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
        atomic_write_bytes(dest, data)
    return data
