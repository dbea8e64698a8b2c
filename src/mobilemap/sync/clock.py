"""The laptop clock against GPS time, from the AHRS packets' arrival stamps (thesis 7.5.1).

The AHRS tags each packet with GPS time (its time of week); the laptop's serial logger stamps the
packet's arrival on the laptop clock, the same clock that stamps the network capture of the
scanner link. A packet tagged ``t_gps`` arrives at GPS time::

    t_gps + transport delay = t_gps + bytes * bits_per_byte / baud + logger delay + jitter >= 0

The wire time is known from the packet size and the baud rate; the logger delay (serial driver,
USB adapter) is a configured constant with its uncertainty; the jitter is one-sided (a packet is
never early). The clock is fitted on (``t_pc``, ``t_gps + wire + logger delay``) with
:meth:`mobilemap.timebase.ClockModel.fit`; with ``one_sided=True`` the offset is then moved to
the lower envelope of the delays (the ``envelope_quantile`` of the residuals), since the
least-squares line passes through the *mean* delay, not its fixed part. The uncertainty of the
logger delay enters the offset's variance (it shifts every converted time alike).

NMEA ZDA sentences against their arrival stamps give the same kind of pairs: a receiver sends
an epoch's sentences after the epoch, with its own output delay (``sender_delay_s``, unknown to
the user within tens of ms, so its sd dominates the offset's), then the sentences back to back
(``packet_bytes`` counts the burst's bytes up to the ZDA's end). Two fits of the same laptop
clock from independent sources are compared with :func:`compare_clock_fits`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.errors import ValidationError
from mobilemap.timebase import ClockModel

__all__ = [
    "ClockCrossCheck",
    "ClockFit",
    "compare_clock_fits",
    "fit_laptop_clock",
    "serial_wire_time_s",
]


def serial_wire_time_s(
    n_bytes: np.ndarray | int, baud: float, bits_per_byte: int = 10
) -> np.ndarray:
    """Time to send ``n_bytes`` on an asynchronous serial line (start + 8 data + stop bits), s."""
    if baud <= 0:
        raise ValidationError(f"baud must be positive, got {baud}")
    return np.asarray(n_bytes, dtype=np.float64) * bits_per_byte / float(baud)


@dataclass(frozen=True, eq=False)
class ClockFit:
    """The fitted laptop clock and what it was fitted on.

    Attributes
    ----------
    model : ClockModel
        ``pc2gps`` converts laptop stamps to GPS time; its covariance includes the logger delay's
        uncertainty on the offset.
    t_pc_s : ndarray of shape (N,), s
        Arrival stamps (laptop clock).
    t_event_gps_s : ndarray of shape (N,), s
        GPS time of the arrivals implied by the packets' tags and the modelled delay.
    residual_s : ndarray of shape (N,), s
        ``t_event_gps_s - model.pc2gps(t_pc_s)``: the unmodelled delay jitter (<= ~0 on the lower
        envelope when one-sided), s.
    transport_delay_s : ndarray of shape (N,), s
        Modelled delay of every packet (wire time + logger delay), s.
    sd_logger_delay_s : float
        Uncertainty of the logger delay, s.
    envelope_shift_s : float
        Offset correction moving the line to the lower envelope of the delays, s (0 when not
        one-sided): about the mean of the one-sided jitter, which the least-squares line had
        absorbed.
    sd_sender_delay_s : float
        Uncertainty of the sender's delay before the first byte (a receiver's output delay), s
        (also in the offset's variance).
    """

    model: ClockModel
    t_pc_s: np.ndarray
    t_event_gps_s: np.ndarray
    residual_s: np.ndarray
    transport_delay_s: np.ndarray
    sd_logger_delay_s: float
    envelope_shift_s: float
    sd_sender_delay_s: float = 0.0

    def summary(self) -> str:
        m = self.model
        return (
            f"laptop clock: GPS - PC = {m.offset_s:.6f} s at PC {m.t_ref_pc_s:.3f} s, drift"
            f" {m.drift_ppm:+.3f} ppm (sd {m.sd_offset_s * 1e3:.3f} ms, {m.sd_drift * 1e6:.3f}"
            f" ppm), {m.n_used} stamps ({m.n_rejected} rejected), jitter rms"
            f" {m.residual_rms_s * 1e3:.3f} ms"
        )


def fit_laptop_clock(
    t_pc_s: np.ndarray,
    t_gps_s: np.ndarray,
    *,
    packet_bytes: np.ndarray | int = 0,
    baud: float | None = None,
    logger_delay_s: float = 0.0,
    sd_logger_delay_s: float = 0.0,
    one_sided: bool = True,
    envelope_quantile: float = 0.98,
    robust: bool = True,
    sender_delay_s: float = 0.0,
    sd_sender_delay_s: float = 0.0,
) -> ClockFit:
    """Fit the laptop clock from packets tagged in GPS time and stamped on arrival.

    Parameters
    ----------
    t_pc_s : ndarray of shape (N,), s
        Arrival stamps on the laptop clock.
    t_gps_s : ndarray of shape (N,), s
        GPS time tag of each packet (the AHRS's time of week turned into GPS seconds).
    packet_bytes : int or ndarray of shape (N,)
        Size of each packet on the wire, bytes (0: wire time not modelled).
    baud : float, optional
        Serial baud rate (needed when ``packet_bytes`` is non-zero).
    logger_delay_s, sd_logger_delay_s : float, s
        Fixed delay of the logging chain after the last byte, and its uncertainty.
    one_sided : bool
        The jitter is a non-negative extra delay: move the offset to the lower envelope.
    envelope_quantile : float
        Quantile of the residuals taken as the envelope (robust to a few outliers).
    robust : bool
        Outlier rejection in :meth:`ClockModel.fit`.
    sender_delay_s, sd_sender_delay_s : float, s
        Fixed delay between the tagged time and the first byte on the wire (a GNSS receiver's
        output delay after its epoch; 0 for the AHRS, whose tag is its send time), and its
        uncertainty.

    Returns
    -------
    ClockFit

    Raises
    ------
    ValidationError
        Shapes differ, or packet sizes given without a baud rate.
    EstimationError
        Fewer than two distinct stamps (from :meth:`ClockModel.fit`).
    """
    tpc = np.asarray(t_pc_s, dtype=np.float64)
    tg = np.asarray(t_gps_s, dtype=np.float64)
    if tpc.shape != tg.shape or tpc.ndim != 1:
        raise ValidationError(
            f"t_pc_s and t_gps_s must be 1-D of equal length, got {tpc.shape} and {tg.shape}"
        )
    nb = np.broadcast_to(np.asarray(packet_bytes, dtype=np.float64), tpc.shape)
    if np.any(nb != 0) and baud is None:
        raise ValidationError("fit_laptop_clock: packet_bytes given without baud")
    wire = serial_wire_time_s(nb, baud) if baud is not None else np.zeros_like(tpc)
    delay = float(sender_delay_s) + wire + float(logger_delay_s)
    t_event = tg + delay
    m = ClockModel.fit(tpc, t_event, robust=robust)
    resid = t_event - np.asarray(m.pc2gps(tpc))
    shift = 0.0
    if one_sided and tpc.size > 2:
        # the fitted line runs through the mean delay; the fixed part is the lower envelope,
        # where the event GPS time exceeds the line the most
        shift = float(np.quantile(resid, envelope_quantile))
    cov = np.array(m.cov, dtype=np.float64, copy=True)
    # both fixed delays shift every converted time alike
    cov[0, 0] += float(sd_logger_delay_s) ** 2 + float(sd_sender_delay_s) ** 2
    model = ClockModel(
        offset_s=m.offset_s + shift,
        drift=m.drift,
        t_ref_pc_s=m.t_ref_pc_s,
        cov=cov,
        residual_rms_s=m.residual_rms_s,
        n_used=m.n_used,
        n_rejected=m.n_rejected,
    )
    return ClockFit(
        model=model,
        t_pc_s=tpc,
        t_event_gps_s=t_event,
        residual_s=t_event - np.asarray(model.pc2gps(tpc)),
        transport_delay_s=delay,
        sd_logger_delay_s=float(sd_logger_delay_s),
        envelope_shift_s=shift,
        sd_sender_delay_s=float(sd_sender_delay_s),
    )


@dataclass(frozen=True)
class ClockCrossCheck:
    """Two fits of the laptop clock compared at one laptop time.

    Attributes
    ----------
    sources : tuple of str
        Names of the two fits (``("ahrs", "zda")``).
    t_pc_s : float, s
        Laptop time of the comparison (the survey's middle).
    difference_s : float, s
        GPS time of the first fit minus that of the second at ``t_pc_s``.
    sd_s : float, s
        Its standard deviation: the two fitted lines' uncertainties (fixed delays included),
        independent.
    normalised : float
        ``difference_s / sd_s``: within about +/-3 when the fits and their sds agree.
    """

    sources: tuple[str, str]
    t_pc_s: float
    difference_s: float
    sd_s: float
    normalised: float

    @property
    def consistent(self) -> bool:
        """The difference is within 3 sd."""
        return bool(abs(self.normalised) <= 3.0)

    def summary(self) -> str:
        a, b = self.sources
        return (
            f"clock cross-check: {a} - {b} = {self.difference_s * 1e3:+.3f} ms at PC"
            f" {self.t_pc_s:.3f} s (sd {self.sd_s * 1e3:.3f} ms, {self.normalised:+.2f} sd,"
            f" {'consistent' if self.consistent else 'INCONSISTENT'})"
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "sources": list(self.sources),
            "t_pc_s": self.t_pc_s,
            "difference_s": self.difference_s,
            "sd_s": self.sd_s,
            "normalised": self.normalised,
            "consistent": self.consistent,
        }


def compare_clock_fits(
    a: ClockFit, b: ClockFit, t_pc_s: float, sources: tuple[str, str] = ("a", "b")
) -> ClockCrossCheck:
    """Difference of two laptop-clock fits' GPS times at ``t_pc_s``, with its sd.

    Parameters
    ----------
    a, b : ClockFit
        Fits from independent stamps (e.g. AHRS packets and NMEA ZDA sentences).
    t_pc_s : float, s
        Laptop time of the comparison.
    sources : (str, str)
        Names of ``a`` and ``b`` for the report.

    Returns
    -------
    ClockCrossCheck
    """
    d = float(a.model.pc2gps(t_pc_s)) - float(b.model.pc2gps(t_pc_s))
    va = float(a.model.sd_at(t_pc_s, include_scatter=False)) ** 2
    vb = float(b.model.sd_at(t_pc_s, include_scatter=False)) ** 2
    sd = float(np.sqrt(va + vb))
    return ClockCrossCheck(
        sources=(str(sources[0]), str(sources[1])),
        t_pc_s=float(t_pc_s),
        difference_s=d,
        sd_s=sd,
        normalised=d / sd if sd > 0 else float("inf") if d else 0.0,
    )
