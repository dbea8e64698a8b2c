"""The laptop clock against GPS time from the arrival stamps of a GPS-timed stream (7.5.1).

The laptop stamps the arrival of the AHRS packets and of the RTK receiver's NMEA sentences. Both
carry GPS time, so each record whose arrival was logged gives a pair (laptop arrival, GPS time +
modelled delay) that :func:`mobilemap.sync.clock.fit_laptop_clock` fits:

- **AHRS** (:func:`ahrs_clock`): the packet's GPS time, its wire time at the AHRS baud rate and
  the logger delay;
- **ZDA** (:func:`zda_clock`): the ZDA sentence's GPS time, the receiver's output delay after its
  epoch, the wire time of the epoch's burst up to the ZDA's end and the logger delay.

Records are joined to their arrival stamps on their byte offset in the raw log
(:func:`join_arrivals`), which is robust to records a reader rejected or the logger missed.

Defaults of the delays (used where the project gives none):

- logger delay after a record's last byte :data:`DEFAULT_LOGGER_DELAY_S` = 2 ms, sd
  :data:`DEFAULT_SD_LOGGER_DELAY_S` = 1 ms (driver and USB adapter latency, typically 1-3 ms);
- RTK receiver's output delay :data:`DEFAULT_RTK_OUTPUT_DELAY_S` = 40 ms, the middle of the
  20-60 ms typical of RTK receivers at 10 Hz, with the sd of a uniform over that range,
  :data:`DEFAULT_SD_RTK_OUTPUT_DELAY_S` = 11.5 ms. That sd goes whole into the offset of a
  ZDA-fitted clock (about 12 ms, against < 1 ms from the AHRS);
- RTK link :data:`DEFAULT_RTK_BAUD` = 115200 baud.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobilemap.errors import EstimationError
from mobilemap.sync.clock import ClockFit, fit_laptop_clock

__all__ = [
    "DEFAULT_LOGGER_DELAY_S",
    "DEFAULT_RTK_BAUD",
    "DEFAULT_RTK_OUTPUT_DELAY_S",
    "DEFAULT_SD_LOGGER_DELAY_S",
    "DEFAULT_SD_RTK_OUTPUT_DELAY_S",
    "ahrs_clock",
    "join_arrivals",
    "zda_clock",
]

DEFAULT_LOGGER_DELAY_S = 0.002
DEFAULT_SD_LOGGER_DELAY_S = 0.001
DEFAULT_RTK_OUTPUT_DELAY_S = 0.040
DEFAULT_SD_RTK_OUTPUT_DELAY_S = 0.040 / math.sqrt(12.0)
DEFAULT_RTK_BAUD = 115200


def join_arrivals(
    arrival_offset: ArrayLike, record_offset: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Join records to their arrival stamps on the byte offset.

    Parameters
    ----------
    arrival_offset : array_like of shape (M,), int
        Byte offsets of the arrival log, strictly increasing.
    record_offset : array_like of shape (N,), int
        Byte offset of every record read from the raw log.

    Returns
    -------
    hit : ndarray of shape (N,), bool
        Records with an arrival stamp.
    row : ndarray of shape (hit.sum(),), int64
        Row of the arrival log of each hit.
    """
    off = np.asarray(arrival_offset, dtype=np.int64)
    rec = np.asarray(record_offset, dtype=np.int64)
    if off.size == 0:
        return np.zeros(rec.size, bool), np.zeros(0, np.int64)
    j = np.minimum(np.searchsorted(off, rec), off.size - 1)
    hit = off[j] == rec
    return hit, j[hit]


def _fit(
    what: str,
    arrival_offset: ArrayLike,
    arrival_t_pc_s: ArrayLike,
    record_offset: ArrayLike,
    record_t_gps_s: ArrayLike,
    record_bytes: ArrayLike,
    **delays: Any,
) -> ClockFit:
    hit, j = join_arrivals(arrival_offset, record_offset)
    n = int(np.sum(hit))
    if n < 2:
        raise EstimationError(
            f"only {n} of {hit.size} {what} have an arrival stamp; at least 2 are needed to fit"
            " the laptop clock"
        )
    return fit_laptop_clock(
        np.asarray(arrival_t_pc_s, dtype=np.float64)[j],
        np.asarray(record_t_gps_s, dtype=np.float64)[hit],
        packet_bytes=np.asarray(record_bytes)[hit],
        **delays,
    )


def ahrs_clock(
    arrival_offset: ArrayLike,
    arrival_t_pc_s: ArrayLike,
    packet_offset: ArrayLike,
    packet_t_gps_s: ArrayLike,
    packet_bytes: ArrayLike,
    *,
    baud: float,
    logger_delay_s: float = DEFAULT_LOGGER_DELAY_S,
    sd_logger_delay_s: float = DEFAULT_SD_LOGGER_DELAY_S,
) -> ClockFit:
    """The laptop clock from AHRS packets' GPS tags and their arrival stamps.

    Parameters
    ----------
    arrival_offset, arrival_t_pc_s : array_like of shape (M,)
        The arrival log: byte offset of each stamped packet and its laptop time, s.
    packet_offset, packet_t_gps_s, packet_bytes : array_like of shape (N,)
        Every packet read: byte offset, GPS time (s) and size on the wire (bytes).
    baud : float
        The AHRS link's baud rate.
    logger_delay_s, sd_logger_delay_s : float, s
        The logger's delay after a packet's last byte and its sd.

    Raises
    ------
    EstimationError
        Fewer than 2 packets with an arrival stamp.
    """
    return _fit(
        "AHRS packets",
        arrival_offset,
        arrival_t_pc_s,
        packet_offset,
        packet_t_gps_s,
        packet_bytes,
        baud=baud,
        logger_delay_s=logger_delay_s,
        sd_logger_delay_s=sd_logger_delay_s,
    )


def zda_clock(
    arrival_offset: ArrayLike,
    arrival_t_pc_s: ArrayLike,
    zda_offset: ArrayLike,
    zda_t_gps_s: ArrayLike,
    burst_bytes: ArrayLike,
    *,
    baud: float = DEFAULT_RTK_BAUD,
    output_delay_s: float = DEFAULT_RTK_OUTPUT_DELAY_S,
    sd_output_delay_s: float = DEFAULT_SD_RTK_OUTPUT_DELAY_S,
    logger_delay_s: float = DEFAULT_LOGGER_DELAY_S,
    sd_logger_delay_s: float = DEFAULT_SD_LOGGER_DELAY_S,
) -> ClockFit:
    """The laptop clock from the RTK receiver's ZDA sentences and their arrival stamps.

    Each ZDA arrives at ``t_zda + output delay + wire(burst start .. ZDA end) + logger delay``
    plus a one-sided jitter; the fit's offset sd includes the delays' sds.

    Parameters
    ----------
    arrival_offset, arrival_t_pc_s : array_like of shape (M,)
        The arrival log: byte offset of each stamped sentence (its ``$``) and its laptop time, s.
    zda_offset, zda_t_gps_s : array_like of shape (N,)
        Every ZDA sentence read: byte offset and GPS time, s.
    burst_bytes : array_like of shape (N,)
        Bytes from the start of the sentence's epoch burst to the end of the ZDA.
    baud : float
        The RTK link's baud rate.
    output_delay_s, sd_output_delay_s, logger_delay_s, sd_logger_delay_s : float, s

    Raises
    ------
    EstimationError
        Fewer than 2 ZDA sentences with an arrival stamp.
    """
    return _fit(
        "ZDA sentences",
        arrival_offset,
        arrival_t_pc_s,
        zda_offset,
        zda_t_gps_s,
        burst_bytes,
        baud=baud,
        logger_delay_s=logger_delay_s,
        sd_logger_delay_s=sd_logger_delay_s,
        sender_delay_s=output_delay_s,
        sd_sender_delay_s=sd_output_delay_s,
    )
