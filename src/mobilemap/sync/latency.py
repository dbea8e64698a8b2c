"""The scanner's announcement latency from the bench of thesis 7.5.4.

On the bench an AHRS is fixed on the front face of the scanner head, its y axis tangential to the
head's horizontal rotation, while the scanner scans a window without moving. Every horizontal turn
between two columns accelerates then decelerates the AHRS along y; the scanner announces each
``.bin`` file (PSH) a constant latency after the last shot of its pair of columns, just after the
turn that ends the pair (figure 7.10). The latency is the mean delay from those turns to the
announcements, turned into the delay from the pair's last shot.

**What an interval-mean accelerometer sees of a short turn.** An A1 sample is the mean of the
specific force over its sample period ``T`` (``(t_k - T, t_k]``, tagged ``t_k``), so its kinematic
part is ``(v(t_k) - v(t_k - T)) / T``. The head is at rest before and after a turn; a turn much
shorter than ``T`` (one shot period, 0.5 ms, against 10 ms at 100 Hz) is therefore invisible
unless a sample boundary ``t_k`` falls inside it: then sample ``k`` reads ``+v(t_k) / T`` and
sample ``k + 1`` reads ``-v(t_k) / T`` (a +/- pair whose sum is zero), and the turn's time is
pinned to that boundary to within the turn's duration (a fraction ``turn / T`` of the turns is
seen, about 5 % at 100 Hz). This module detects such pairs, and more generally any run of
samples off the baseline that starts and ends at rest; the time of a turn is the
velocity-weighted centroid of the run's inner boundaries (``v`` at a boundary is the running sum
of the samples times ``T``), which is the boundary itself for a +/- pair and the turn's centre for
turns longer than ``T``. Its uncertainty is ``min(turn, T) / sqrt(12)`` (uniform position).

**Pairing.** A detected turn at ``t_turn`` gives an estimated last shot ``t_turn - turn_offset``
(the turn is centred in the ``(1 + turn_periods)`` shot periods between a column's last shot and
the next column's first: ``turn_offset = (dt + turn) / 2``, the slot convention of
:mod:`mobilemap.sync.shots`). The first announcement after that (less a margin of the turn time's
uncertainty) is at ``delay``: a turn that ends a file has ``delay`` = the latency (less than one
column period); a turn inside a file (between the columns of a pair) has ``delay`` = latency + m
column periods (m = 1 .. columns_per_file - 1), which checks that each file holds
``columns_per_file`` columns (:attr:`LatencyEstimate.intra_delay_s`). A file's announcement lost
from the capture leaves its turn with a delay of at least one column period: it is not used. This
requires the latency to be shorter than one column period (0.01-0.02 s against 0.15-0.3 s).

**Uncertainty.** ``sd_latency_s`` combines the scatter of the per-file delays over the square
root of their number (latency jitter, turn-time pin, stamp noise), the clock fit's offset
uncertainty (it shifts every announcement alike: the AHRS logger delay's uncertainty dominates
it) and the uncertainty of the turn's position in the gap between columns (``dt / sqrt(12)`` by
default). Note: the logger delay's error enters the bench latency with the sign that cancels it
in a survey using the same laptop, logger and declared delay.

Limitations: the AHRS's time tag is taken as the end of the averaging interval (``tag_offset_s``
moves it); the head's turn is taken as symmetric in time about its centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.errors import EstimationError, ValidationError

__all__ = ["LatencyEstimate", "TurnDetection", "detect_turns", "estimate_latency"]

_MAD = 1.4826  # MAD to sd of a Gaussian


@dataclass(frozen=True, eq=False)
class TurnDetection:
    """Turns found in the y accelerations (see :func:`detect_turns`).

    Attributes
    ----------
    t_gps_s : ndarray of shape (K,), s
        Time of each detected turn (centroid of the velocity at the inner sample boundaries).
    peak_mps2 : ndarray of shape (K,), m/s^2
        Largest deviation from the baseline in the turn's samples (signed).
    first_sample : ndarray of int64, shape (K,)
        Index of the first sample of each turn.
    n_samples : ndarray of int64, shape (K,)
        Samples in each turn.
    noise_sd_mps2 : float
        Robust sd of the accelerations about the baseline.
    threshold_mps2 : float
        Detection threshold on the deviation from the baseline.
    n_candidates : int
        Runs of samples above the threshold (accepted or not).
    """

    t_gps_s: np.ndarray
    peak_mps2: np.ndarray
    first_sample: np.ndarray
    n_samples: np.ndarray
    noise_sd_mps2: float
    threshold_mps2: float
    n_candidates: int


@dataclass(frozen=True, eq=False)
class LatencyEstimate:
    """The announcement latency measured on the bench.

    Attributes
    ----------
    latency_s, sd_latency_s : float, s
        Mean delay from a file's last shot to its announcement, and its sd (all terms).
    n_turns_detected : int
        Turns found in the y accelerations.
    n_pairs_used : int
        Files whose ending turn was detected and whose delay was kept.
    residual_s : ndarray of shape (n_pairs_used,), s
        Per-file delay minus ``latency_s``.
    pair_latency_s : ndarray of shape (n_pairs_used,), s
        Per-file delay from the estimated last shot to the announcement.
    announce_index : ndarray of int64, shape (n_pairs_used,)
        Index (in the input order) of the announcement of every used file.
    pair_turn_gps_s : ndarray of shape (n_pairs_used,), s
        Time of the turn that ended every used file.
    turn_gps_s : ndarray of shape (n_turns_detected,), s
        Every detected turn.
    turn_is_file_end : ndarray of bool, shape (n_turns_detected,)
        Whether the turn is followed by an announcement within one column period.
    turn_delay_s : ndarray of shape (n_turns_detected,), s
        Delay from each turn's estimated last shot to the next announcement (inf: none).
    intra_delay_s : ndarray, s
        For the turns inside a file: delay less the whole column periods between the turn and
        the file's end; agrees with ``latency_s`` when files hold ``columns_per_file`` columns.
    n_rejected : int
        File-ending turns whose delay was an outlier (left out).
    sd_random_s, sd_clock_s, sd_turn_offset_s : float, s
        The terms of ``sd_latency_s``: scatter / sqrt(n), the clock offset, the turn's position.
    scatter_s : float, s
        Sample sd of the per-file delays.
    sd_turn_time_s : float, s
        Expected sd of one turn time (``min(turn, T) / sqrt(12)``).
    turn_offset_s : float, s
        Time from a column's last shot to the centre of the following turn.
    column_period_s : float, s
        Time from one column's start to the next's.
    noise_sd_mps2, threshold_mps2 : float, m/s^2
        Accelerometer noise about the baseline and detection threshold.
    n_announcements : int
    """

    latency_s: float
    sd_latency_s: float
    n_turns_detected: int
    n_pairs_used: int
    residual_s: np.ndarray
    pair_latency_s: np.ndarray
    announce_index: np.ndarray
    pair_turn_gps_s: np.ndarray
    turn_gps_s: np.ndarray
    turn_is_file_end: np.ndarray
    turn_delay_s: np.ndarray
    intra_delay_s: np.ndarray
    n_rejected: int
    sd_random_s: float
    sd_clock_s: float
    sd_turn_offset_s: float
    scatter_s: float
    sd_turn_time_s: float
    turn_offset_s: float
    column_period_s: float
    noise_sd_mps2: float
    threshold_mps2: float
    n_announcements: int

    def summary(self) -> str:
        intra = (
            f"; turns inside files give {np.mean(self.intra_delay_s) * 1e3:.2f} ms"
            f" ({self.intra_delay_s.size})"
            if self.intra_delay_s.size
            else ""
        )
        return (
            f"scanner latency {self.latency_s * 1e3:.3f} ms (sd {self.sd_latency_s * 1e3:.3f} ms:"
            f" scatter {self.sd_random_s * 1e3:.3f}, clock {self.sd_clock_s * 1e3:.3f}, turn"
            f" position {self.sd_turn_offset_s * 1e3:.3f}) from {self.n_pairs_used} files of"
            f" {self.n_announcements}, {self.n_turns_detected} turns detected"
            f" ({self.n_rejected} delays rejected), per-file scatter {self.scatter_s * 1e3:.3f}"
            f" ms{intra}"
        )


def _check_1d(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 1:
        raise ValidationError(f"{name}: expected a 1-D array, found shape {a.shape}")
    if not np.all(np.isfinite(a)):
        i = int(np.flatnonzero(~np.isfinite(a))[0])
        raise ValidationError(f"{name}: non-finite value at index {i}")
    return a


def detect_turns(
    t_sample_gps_s: np.ndarray,
    accel_y_mps2: np.ndarray,
    *,
    threshold_sigma: float = 6.0,
    baseline_window_s: float = 1.0,
    tag_offset_s: float = 0.0,
) -> TurnDetection:
    """Find the head's turns in interval-mean y accelerations (see the module docstring).

    Parameters
    ----------
    t_sample_gps_s : ndarray of shape (N,), s
        Time tag of every sample, increasing, on a regular grid (gaps allowed).
    accel_y_mps2 : ndarray of shape (N,), m/s^2
        Mean y specific force over each sample's period ``(t - T, t]``.
    threshold_sigma : float
        Detection threshold in robust sds of the noise about the baseline.
    baseline_window_s : float
        Length of the running median taken as the baseline (gravity leak, bias), s.
    tag_offset_s : float
        End of a sample's averaging interval minus its time tag, s.

    Returns
    -------
    TurnDetection

    Notes
    -----
    A candidate is a run of samples off the baseline by more than the threshold (one quiet
    sample between two such samples joins them); it is a turn when it holds at least two
    samples, sums to less than ``threshold * sqrt(n)`` (the head starts and ends at rest) and
    its velocity at the inner boundaries keeps one sign (one direction of rotation).

    Raises
    ------
    ValidationError
        Shapes differ, non-finite values, times not increasing, fewer than 8 samples.
    """
    from scipy.ndimage import median_filter

    t = _check_1d("t_sample_gps_s", t_sample_gps_s)
    a = _check_1d("accel_y_mps2", accel_y_mps2)
    if t.shape != a.shape:
        raise ValidationError(f"t_sample_gps_s {t.shape} and accel_y_mps2 {a.shape} differ")
    if t.size < 8:
        raise ValidationError(f"{t.size} AHRS samples; expected at least 8")
    dts = np.diff(t)
    if np.any(dts <= 0):
        i = int(np.flatnonzero(dts <= 0)[0])
        raise ValidationError(f"t_sample_gps_s not increasing at index {i + 1}")
    big_t = float(np.median(dts))
    win = max(int(round(baseline_window_s / big_t)) | 1, 5)
    base = median_filter(a, size=win, mode="nearest")
    dev = a - base
    sd = _MAD * float(np.median(np.abs(dev - np.median(dev))))
    thr = float(threshold_sigma) * sd
    hot = np.abs(dev) > thr
    # a turn longer than T has a near-zero sample where the head stops accelerating and starts
    # decelerating: one quiet sample between two hot ones belongs to the run
    hot[1:-1] |= hot[:-2] & hot[2:]
    # runs of consecutive samples above the threshold (a gap in time breaks a run)
    brk = np.concatenate([[True], ~hot[:-1] | ~hot[1:] | (dts > 1.5 * big_t)])
    starts = np.flatnonzero(hot & brk)
    run_id = np.cumsum(hot & brk) - 1
    ends = np.full(starts.size, -1, dtype=np.int64)
    idx = np.flatnonzero(hot)
    np.maximum.at(ends, run_id[idx], idx)
    t_turn, peak, first, count = [], [], [], []
    for i0, i1 in zip(starts.tolist(), ends.tolist(), strict=True):
        seg = dev[i0 : i1 + 1]
        n = seg.size
        if n < 2:
            continue
        # the head starts and ends at rest: the run sums to ~0, its velocity keeps one sign
        vel = np.cumsum(seg)[:-1] * big_t
        if abs(float(seg.sum())) > thr * np.sqrt(n) or np.any(np.sign(vel) != np.sign(vel[0])):
            continue
        tb = t[i0:i1] + tag_offset_s  # inner boundaries: ends of samples i0 .. i1-1
        t_turn.append(float(np.sum(vel * tb) / np.sum(vel)))
        peak.append(float(seg[np.argmax(np.abs(seg))]))
        first.append(i0)
        count.append(n)
    return TurnDetection(
        t_gps_s=np.asarray(t_turn, dtype=np.float64),
        peak_mps2=np.asarray(peak, dtype=np.float64),
        first_sample=np.asarray(first, dtype=np.int64),
        n_samples=np.asarray(count, dtype=np.int64),
        noise_sd_mps2=sd,
        threshold_mps2=thr,
        n_candidates=int(starts.size),
    )


def estimate_latency(
    t_sample_gps_s: np.ndarray,
    accel_y_mps2: np.ndarray,
    announce_gps_s: np.ndarray,
    *,
    shot_period_s: float,
    shots_per_column: int,
    columns_per_file: int = 2,
    turn_time_s: float | None = None,
    sd_clock_offset_s: float = 0.0,
    turn_offset_s: float | None = None,
    sd_turn_offset_s: float | None = None,
    tag_offset_s: float = 0.0,
    threshold_sigma: float = 6.0,
    outlier_sigma: float = 5.0,
    min_pairs: int = 3,
) -> LatencyEstimate:
    """Estimate the latency from a pair's last shot to its announcement (thesis 7.5.4).

    Parameters
    ----------
    t_sample_gps_s : ndarray of shape (N,), s
        GPS time tags of the AHRS samples (end of each averaging interval).
    accel_y_mps2 : ndarray of shape (N,), m/s^2
        The AHRS y accelerations (interval means), the axis tangential to the head's rotation.
    announce_gps_s : ndarray of shape (F,), s
        Announcement (PSH) times of the ``.bin`` files in GPS time (laptop stamps converted with
        the bench's clock fit).
    shot_period_s : float, s
        The scanner's shot period ``dt``.
    shots_per_column : int
        Shots in one column.
    columns_per_file : int
        Columns in one ``.bin`` file (2 for the GX).
    turn_time_s : float, optional, s
        Duration of a turn between columns (default one shot period, 7.5.2).
    sd_clock_offset_s : float, s
        Offset uncertainty of the clock that converted the announcements (common to all).
    turn_offset_s : float, optional, s
        Time from a column's last shot to the next turn's centre (default
        ``(shot_period_s + turn_time_s) / 2``: centred in the gap).
    sd_turn_offset_s : float, optional, s
        Its uncertainty (default ``shot_period_s / sqrt(12)``: anywhere in the gap).
    tag_offset_s : float, s
        End of a sample's averaging interval minus its tag.
    threshold_sigma : float
        Turn detection threshold, robust noise sds.
    outlier_sigma : float
        Per-file delays further than this many robust sds from their median are rejected.
    min_pairs : int
        Fewest usable files.

    Returns
    -------
    LatencyEstimate

    Raises
    ------
    ValidationError
        Bad shapes or values (non-positive periods, turns as long as a column).
    EstimationError
        No announcement, no turn detected, or fewer than ``min_pairs`` files whose ending turn
        was detected.
    """
    dt = float(shot_period_s)
    if not dt > 0 or not np.isfinite(dt):
        raise ValidationError(f"shot_period_s: expected a positive time, found {shot_period_s!r}")
    if int(shots_per_column) < 1 or int(columns_per_file) < 1:
        raise ValidationError(
            f"shots_per_column ({shots_per_column}) and columns_per_file ({columns_per_file})"
            " must be positive"
        )
    tau = dt if turn_time_s is None else float(turn_time_s)
    if not tau > 0:
        raise ValidationError(f"turn_time_s: expected a positive time, found {turn_time_s!r}")
    p_col = int(shots_per_column) * dt + tau
    if tau >= p_col - tau:
        # turns as long as a column's shots would merge in the accelerations
        raise ValidationError(
            f"turn time {tau} s is not shorter than a column ({p_col - tau:.6f} s of shots)"
        )
    off = 0.5 * (dt + tau) if turn_offset_s is None else float(turn_offset_s)
    sd_off = dt / np.sqrt(12.0) if sd_turn_offset_s is None else float(sd_turn_offset_s)
    ann = _check_1d("announce_gps_s", announce_gps_s)
    if ann.size == 0:
        raise EstimationError("no announcement (PSH) given: nothing to pair the turns with")
    det = detect_turns(
        t_sample_gps_s, accel_y_mps2, threshold_sigma=threshold_sigma, tag_offset_s=tag_offset_s
    )
    t_smp = np.asarray(t_sample_gps_s, dtype=np.float64)
    big_t = float(np.median(np.diff(t_smp)))
    sd_pin = min(tau, big_t) / np.sqrt(12.0)
    k = det.t_gps_s.size
    if k == 0:
        raise EstimationError(
            f"no turn detected in {t_smp.size} y accelerations (noise sd"
            f" {det.noise_sd_mps2:.3g} m/s^2, threshold {det.threshold_mps2:.3g} m/s^2,"
            f" {det.n_candidates} samples runs above it but none a +/- pair summing to zero);"
            f" a turn of {tau * 1e3:.3f} ms is seen only when a sample boundary falls inside it"
            f" (about {min(tau / big_t, 1.0):.1%} of the turns): record longer, or check that the"
            " AHRS y axis is tangential to the head's rotation"
        )
    order = np.argsort(ann, kind="stable")
    a_sorted = ann[order]
    t_last = det.t_gps_s - off
    margin = 3.0 * sd_pin + 3.0 * sd_off
    j = np.searchsorted(a_sorted, t_last - margin, side="left")
    has = j < a_sorted.size
    delay = np.full(k, np.inf)
    delay[has] = a_sorted[j[has]] - t_last[has]
    is_end = delay < p_col - margin
    intra_m = np.floor((delay + margin) / p_col)
    intra = (~is_end) & (intra_m >= 1) & (intra_m <= int(columns_per_file) - 1)
    intra_delay = delay[intra] - intra_m[intra] * p_col
    d_end = delay[is_end]
    idx_end = order[j[is_end]]
    # one turn per file at most: a file's ending turn is seen once (its boundary is unique)
    _, first_of = np.unique(idx_end, return_index=True)
    keep = np.zeros(d_end.size, dtype=bool)
    keep[first_of] = True
    # outliers (a noise run taken for a turn, a late announcement): robust cut about the median
    n_rej = 0
    if keep.sum() >= 3:
        med = float(np.median(d_end[keep]))
        rsd = _MAD * float(np.median(np.abs(d_end[keep] - med)))
        cut = outlier_sigma * max(rsd, sd_pin, 0.1 * dt)
        bad = keep & (np.abs(d_end - med) > cut)
        n_rej = int(bad.sum())
        keep &= ~bad
    n_used = int(keep.sum())
    if n_used < int(min_pairs):
        raise EstimationError(
            f"only {n_used} of {ann.size} announcements could be paired with the turn that ended"
            f" their file ({k} turns detected, {int(is_end.sum())} within one column period"
            f" ({p_col * 1e3:.1f} ms) before an announcement, {n_rej} rejected); expected at"
            f" least {min_pairs}: record a longer bench"
        )
    lat_i = d_end[keep]
    lat = float(lat_i.mean())
    scatter = float(lat_i.std(ddof=1)) if n_used > 1 else sd_pin
    sd_rand = scatter / np.sqrt(n_used)
    sd_clk = float(sd_clock_offset_s)
    sd = float(np.sqrt(sd_rand**2 + sd_clk**2 + sd_off**2))
    return LatencyEstimate(
        latency_s=lat,
        sd_latency_s=sd,
        n_turns_detected=k,
        n_pairs_used=n_used,
        residual_s=lat_i - lat,
        pair_latency_s=lat_i,
        announce_index=idx_end[keep].astype(np.int64),
        pair_turn_gps_s=det.t_gps_s[is_end][keep],
        turn_gps_s=det.t_gps_s,
        turn_is_file_end=is_end,
        turn_delay_s=delay,
        intra_delay_s=intra_delay,
        n_rejected=n_rej,
        sd_random_s=float(sd_rand),
        sd_clock_s=sd_clk,
        sd_turn_offset_s=float(sd_off),
        scatter_s=scatter,
        sd_turn_time_s=float(sd_pin),
        turn_offset_s=off,
        column_period_s=p_col,
        noise_sd_mps2=det.noise_sd_mps2,
        threshold_mps2=det.threshold_mps2,
        n_announcements=int(ann.size),
    )
