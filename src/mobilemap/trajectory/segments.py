"""Straight/curve segmentation of a track from its yaw rate (thesis 10.3, fig. 10.20).

"Les parties rectilignes correspondent à un lacet de changement faible tandis que les parties
courbées correspondent à un changement rapide": the yaw is unwrapped, smoothed (the vibration
of the platform puts degrees per second of noise on the raw rate) and differentiated; epochs
whose absolute rate exceeds ``threshold_dps`` are curve, the others straight, static epochs
(when a ``moving`` mask is given) static. Runs shorter than ``min_duration_s`` are merged into
their neighbours (shortest first), so that a short wobble neither makes a curve nor splits a
straight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

__all__ = ["STATIC", "STRAIGHT", "CURVE", "Segment", "Segmentation", "segment_by_yaw_rate"]

STATIC, STRAIGHT, CURVE = 0, 1, 2
_NAMES = {STATIC: "static", STRAIGHT: "straight", CURVE: "curve"}


@dataclass(frozen=True)
class Segment:
    """One run of epochs ``[i0, i1]`` (inclusive) of a kind, from ``t0`` to ``t1`` (s)."""

    kind: str
    i0: int
    i1: int
    t0: float
    t1: float


@dataclass(frozen=True, kw_only=True)
class Segmentation:
    """Result of :func:`segment_by_yaw_rate`.

    Attributes
    ----------
    labels : (N,) int8, STATIC (0), STRAIGHT (1) or CURVE (2)
    yaw_rate_radps : (N,) smoothed yaw rate, rad/s
    segments : the runs, in time order
    """

    labels: np.ndarray
    yaw_rate_radps: np.ndarray
    segments: list[Segment]

    def intervals(self, kind: str) -> list[tuple[float, float]]:
        """(t0, t1) of the segments of ``kind`` ("straight", "curve" or "static")."""
        return [(s.t0, s.t1) for s in self.segments if s.kind == kind]


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    if labels.size == 0:
        return []
    cut = np.flatnonzero(np.diff(labels) != 0) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut - 1, [labels.size - 1]])
    return [(int(labels[a]), int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def segment_by_yaw_rate(
    t_gps_s: np.ndarray,
    yaw_rad: np.ndarray,
    *,
    threshold_dps: float = 0.5,
    min_duration_s: float = 3.0,
    smooth_s: float = 2.0,
    moving: np.ndarray | None = None,
) -> Segmentation:
    """Label every epoch straight, curve or static from the yaw rate (10.3).

    Parameters
    ----------
    t_gps_s : (N,) s, increasing and near-uniform (AHRS epochs)
    yaw_rad : (N,) rad, heading (wrapped or not)
    threshold_dps : yaw rate above which the platform is turning, deg/s
    min_duration_s : shortest run kept, s
    smooth_s : length of the Savitzky-Golay (quadratic) window that smooths the yaw, s
    moving : (N,) bool, optional; epochs not moving are static

    Returns
    -------
    Segmentation
    """
    t = np.asarray(t_gps_s, dtype=float)
    yaw = np.unwrap(np.asarray(yaw_rad, dtype=float))
    n = t.size
    if n < 5:
        raise ValueError(f"segmentation: {n} epochs, expected at least 5")
    dt = float(np.median(np.diff(t)))
    win = max(int(round(smooth_s / dt)) | 1, 5)
    win = min(win, n if n % 2 else n - 1)
    rate = savgol_filter(yaw, win, 2, deriv=1, delta=dt, mode="interp")
    labels = np.where(np.abs(rate) > np.radians(threshold_dps), CURVE, STRAIGHT).astype(np.int8)
    if moving is not None:
        labels[~np.asarray(moving, dtype=bool)] = STATIC
    # merge short runs into a neighbour, shortest first, until none is left
    min_n = max(int(round(min_duration_s / dt)), 1)
    while True:
        runs = _runs(labels)
        short = [(b - a + 1, k) for k, (_, a, b) in enumerate(runs) if b - a + 1 < min_n]
        if not short or len(runs) == 1:
            break
        _, k = min(short)
        lab, a, b = runs[k]
        nb = [runs[j] for j in (k - 1, k + 1) if 0 <= j < len(runs)]
        # the longer neighbour absorbs it; a static run is never created by absorption
        cand = [r for r in nb if r[0] != STATIC] or nb
        tgt = max(cand, key=lambda r: r[2] - r[1])
        labels[a : b + 1] = tgt[0]
    segs = [Segment(_NAMES[lab], a, b, float(t[a]), float(t[b])) for lab, a, b in _runs(labels)]
    return Segmentation(labels=labels, yaw_rate_radps=np.asarray(rate), segments=segs)
