"""The RTK receiver's NMEA link as the laptop logs it: ``raw/rtk_arrival.csv`` (thesis 7.5.1).

The laptop logs the RTK receiver's NMEA stream (``raw/rtk.nmea``) and stamps each sentence's
arrival on its clock, as it does for the AHRS packets. The model, in GPS time, for the sentence
``i`` of the epoch ``k`` (epoch time ``t_k``, the time the sentences carry)::

    t_arrival = t_k + d_out + j_k + bytes(burst start .. end of sentence i) * 10 / baud
                + logger delay + logger jitter

``d_out`` is the receiver's output delay (drawn once per survey, uniformly in
:attr:`~mobilemap.sim.scenario.ClockConfig.rtk_output_delay_s_range`), ``j_k`` a one-sided
exponential jitter per epoch (the receiver's computing load), the wire time counts the epoch's
sentences in order from its first byte (line terminators included), and the logger adds a fixed
delay and the same one-sided jitter as the AHRS logger. The arrival is read on the laptop clock
(:class:`~mobilemap.sim.clocks.LaptopClock`, with its timestamping jitter) and the log is kept in
arrival order.

``raw/rtk_arrival.csv`` has the header ``sentence_index,byte_offset,t_pc_s``: the sentence's
0-based index in the file, the byte offset of its ``$`` and the arrival stamp (Unix seconds on
the laptop clock, microseconds), one row per sentence.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.sim.clocks import LaptopClock
from mobilemap.sim.scenario import ClockConfig

__all__ = ["RtkLink", "nmea_epochs", "write_rtk_arrival"]

#: Mean of the logger's one-sided jitter, s (the same as the AHRS logger's).
LOGGER_JITTER_S = 0.0005
#: Sentences that carry the epoch's time of day in their first field.
_TIMED = (b"GGA", b"RMC", b"GST", b"ZDA", b"GLL", b"GNS")


@dataclass(frozen=True)
class RtkLink:
    """The true RTK link delays of a simulated survey (``truth/clocks.toml`` ``[rtk_link]``).

    Attributes
    ----------
    baud : int
    output_delay_s : float, s
        Fixed part of the receiver's output delay after the epoch (before the first byte).
    output_jitter_s : float, s
        Mean of the one-sided exponential jitter added per epoch.
    logger_delay_s, logger_jitter_s : float, s
        Fixed delay of the logger after a sentence's last byte, and the mean of its jitter.
    """

    baud: int
    output_delay_s: float
    output_jitter_s: float
    logger_delay_s: float
    logger_jitter_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "baud": int(self.baud),
            "output_delay_s": float(self.output_delay_s),
            "output_jitter_s": float(self.output_jitter_s),
            "logger_delay_s": float(self.logger_delay_s),
            "logger_jitter_s": float(self.logger_jitter_s),
            "model": "t_arrival_gps = t_epoch + output_delay + exp(output_jitter)"
            " + bytes_from_epoch_start_to_sentence_end * 10 / baud + logger_delay"
            " + exp(logger_jitter)",
        }


def nmea_epochs(blob: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split an NMEA log (CR LF ended sentences) into sentences and epochs.

    Consecutive sentences with the same time of day form an epoch; an untimed sentence (VTG)
    belongs to the epoch in progress.

    Parameters
    ----------
    blob : bytes
        The log as written by :func:`mobilemap.io.nmea.write_nmea`.

    Returns
    -------
    offset : ndarray of shape (S,), int64
        Byte offset of each sentence's ``$``.
    end : ndarray of shape (S,), int64
        Byte offset just after its line terminator.
    epoch : ndarray of shape (S,), int64
        0-based epoch index of each sentence.
    """
    lines = blob.split(b"\r\n")
    if lines and lines[-1] == b"":
        lines = lines[:-1]
    n = len(lines)
    length = np.fromiter((len(s) + 2 for s in lines), dtype=np.int64, count=n)
    end = np.cumsum(length)
    offset = end - length
    epoch = np.empty(n, dtype=np.int64)
    k, tod = -1, None
    for i, s in enumerate(lines):
        if not s.startswith(b"$"):
            raise ConfigError(f"NMEA log: line {i + 1} does not start with '$': {s[:20]!r}")
        if s[3:6] in _TIMED:
            t = s.split(b",", 2)[1]
            if t != tod or k < 0:
                k, tod = k + 1, t
        elif k < 0:
            k = 0
        epoch[i] = k
    return offset, end, epoch


def write_rtk_arrival(
    path: Path,
    nmea_bytes: bytes,
    t_epoch_gps_s: np.ndarray,
    clock: LaptopClock,
    cfg: ClockConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, RtkLink]:
    """Write ``raw/rtk_arrival.csv``: the laptop arrival stamp of every NMEA sentence.

    Parameters
    ----------
    path : Path
    nmea_bytes : bytes
        The RTK log (``raw/rtk.nmea``).
    t_epoch_gps_s : ndarray of shape (E,), s
        GPS time of each epoch of the log, in order (the fixes written).
    clock : LaptopClock
    cfg : ClockConfig
    rng : numpy.random.Generator
        A generator of its own (the other files' draws do not depend on it).

    Returns
    -------
    t_pc_s : ndarray of shape (S,), s
        Arrival stamps, one per sentence.
    link : RtkLink
        The true delays.

    Raises
    ------
    ConfigError
        The log's epochs and ``t_epoch_gps_s`` differ in number.
    """
    d_out = float(rng.uniform(*cfg.rtk_output_delay_s_range))
    link = RtkLink(
        baud=int(cfg.rtk_baud),
        output_delay_s=d_out,
        output_jitter_s=float(cfg.rtk_output_jitter_s),
        logger_delay_s=float(cfg.rtk_delay_s),
        logger_jitter_s=LOGGER_JITTER_S,
    )
    header = b"sentence_index,byte_offset,t_pc_s\n"
    t_ep = np.asarray(t_epoch_gps_s, dtype=np.float64)
    offset, end, epoch = nmea_epochs(nmea_bytes)
    n_ep = int(epoch[-1]) + 1 if epoch.size else 0
    if n_ep != t_ep.size:
        raise ConfigError(f"NMEA log has {n_ep} epochs but {t_ep.size} epoch times were given")
    if offset.size == 0:
        path.write_bytes(header)
        return np.zeros(0), link
    # first byte of each epoch's burst: the sentences of an epoch are consecutive
    first = np.flatnonzero(np.r_[True, epoch[1:] != epoch[:-1]])
    burst_start = offset[first][epoch]
    jit_out = rng.exponential(cfg.rtk_output_jitter_s, n_ep) if cfg.rtk_output_jitter_s else 0.0
    t_send = t_ep + d_out + jit_out  # when each epoch's first byte leaves the receiver
    wire = (end - burst_start) * 10.0 / float(cfg.rtk_baud)
    t_arr = (
        np.asarray(t_send)[epoch]
        + wire
        + cfg.rtk_delay_s
        + rng.exponential(LOGGER_JITTER_S, offset.size)
    )
    t_pc = np.maximum.accumulate(clock.gps2pc(t_arr, rng))  # a log is written in arrival order
    n = offset.size  # > 0 here
    from mobilemap.io.csvfast import format_csv

    # compiled formatting: the bytes of Python's "%d" / "%.6f", one row a line
    body = format_csv(
        {"i": (np.arange(n), "%d"), "offset": (np.asarray(offset), "%d"), "t": (t_pc, "%.6f")}
    )
    path.write_bytes(header + body)
    return t_pc, link
