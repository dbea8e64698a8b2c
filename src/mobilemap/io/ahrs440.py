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
:mod:`~mobilemap.io.ahrs440_decode` (the numba kernels), :mod:`~mobilemap.io.ahrs440_reader`
(:func:`read_ahrs440`; its module docstring describes the vectorised reading and the rejection
reasons) and :mod:`~mobilemap.io.ahrs440_writer` (:func:`write_ahrs440`); this module re-exports
them.
"""

from __future__ import annotations

from mobilemap.io.ahrs440_reader import Ahrs440Data, read_ahrs440
from mobilemap.io.ahrs440_tables import (
    A1,
    G0,
    N1,
    PACKET_TABLES,
    crc16_ccitt,
    crc16_ccitt_rows,
)
from mobilemap.io.ahrs440_tables import CRC_INIT as CRC_INIT  # re-exported: importable as before
from mobilemap.io.ahrs440_tables import CRC_POLY as CRC_POLY
from mobilemap.io.ahrs440_tables import CRC_TABLE as CRC_TABLE
from mobilemap.io.ahrs440_tables import CRC_TABLE16 as CRC_TABLE16
from mobilemap.io.ahrs440_tables import FRAMING as FRAMING
from mobilemap.io.ahrs440_tables import PREAMBLE as PREAMBLE
from mobilemap.io.ahrs440_writer import write_ahrs440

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
