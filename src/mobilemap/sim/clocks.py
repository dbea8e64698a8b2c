"""The laptop's clock, which time-stamps the network capture and the AHRS packets' arrival.

The laptop clock reads Unix seconds (as a pcap timestamp does) but runs wrong:

``t_pc_s = gps2unix(t_gps_s) + offset_s + drift_ppm * 1e-6 * (t_gps_s - t0_gps_s) + jitter``

``offset_s`` is the clock error at ``t0_gps_s`` (a time zone set wrong gives whole hours, plus
some seconds of plain error); ``drift_ppm`` a few tens of ppm; the jitter a few microseconds of
timestamping noise. Every timestamp is quantised to the microsecond, as a pcap stores it.

The AHRS packets carry GPS time (time of week in the packet); the laptop's serial logger also
records when each packet arrived: ``t_arrival = t_packet + bytes * 10 / baud + delay`` in GPS
time, read on the laptop clock. These pairs are what the synchronisation stage fits the laptop
clock with (``raw/ahrs_arrival.csv``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.sim.scenario import ClockConfig

__all__ = ["LaptopClock", "draw_clock", "quantise_us"]


def quantise_us(t_s: np.ndarray) -> np.ndarray:
    """Round times to the microsecond (what a pcap or the arrival log keeps)."""
    return np.round(np.asarray(t_s, dtype=np.float64) * 1e6) / 1e6


@dataclass(frozen=True)
class LaptopClock:
    """A laptop clock with a constant offset and drift against GPS time.

    Attributes
    ----------
    t0_gps_s : float, s, reference epoch of the offset.
    offset_s : float, s, laptop clock minus true UTC (Unix) at ``t0_gps_s``.
    drift_ppm : float, rate error, parts per million (positive: the laptop runs fast).
    jitter_s : float, s, one-sigma timestamping noise.
    """

    t0_gps_s: float
    offset_s: float
    drift_ppm: float
    jitter_s: float = 0.0

    def gps2pc(self, t_gps_s: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Laptop clock reading (Unix seconds, microsecond-quantised) at GPS times.

        With ``rng`` the timestamping jitter is added; without it the exact clock is returned.
        """
        from mobilemap.timebase import gps2unix

        t = np.asarray(t_gps_s, dtype=np.float64)
        pc = np.asarray(gps2unix(t), dtype=np.float64) + self.offset_s
        pc = pc + self.drift_ppm * 1e-6 * (t - self.t0_gps_s)
        if rng is not None and self.jitter_s > 0.0:
            pc = pc + rng.standard_normal(t.shape) * self.jitter_s
        return quantise_us(pc)

    def pc2gps(self, t_pc_s: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`gps2pc` without jitter (exact up to float rounding)."""
        from mobilemap.timebase import gps2unix

        pc = np.asarray(t_pc_s, dtype=np.float64)
        # unix = gps + c with c constant over a survey (no leap second inside): solve linearly
        c = float(np.asarray(gps2unix(self.t0_gps_s))) - self.t0_gps_s
        k = 1.0 + self.drift_ppm * 1e-6
        return np.asarray((pc - c - self.offset_s + self.drift_ppm * 1e-6 * self.t0_gps_s) / k)

    def to_dict(self) -> dict[str, float]:
        return {
            "t0_gps_s": self.t0_gps_s,
            "offset_s": self.offset_s,
            "drift_ppm": self.drift_ppm,
            "jitter_s": self.jitter_s,
        }


def draw_clock(cfg: ClockConfig, t0_gps_s: float, rng: np.random.Generator) -> LaptopClock:
    """Draw the laptop clock's offset and drift from ``cfg``."""
    off = cfg.offset_hours * 3600.0 + float(rng.uniform(*cfg.offset_s_range))
    drift = float(rng.uniform(*cfg.drift_ppm_range)) * (1.0 if rng.random() < 0.5 else -1.0)
    return LaptopClock(
        t0_gps_s=float(t0_gps_s), offset_s=off, drift_ppm=drift, jitter_s=cfg.jitter_s
    )
