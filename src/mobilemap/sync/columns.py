"""Split a stream of laser shots into columns (scan profiles), thesis 7.5.2.

A column is scanned at a "quasi" constant horizontal angle; the head turns by the horizontal
resolution between two columns. The thesis finds the column changes from the derivative of the
horizontal angle with respect to the shot index, kept where it exceeds the horizontal resolution
given by the user.

Two refinements, both documented choices of this module:

- **noise**: the recorded angle carries noise comparable to the step (a few tens of microradians
  against a step of 0.005 deg = 87 urad). A single-shot difference then misses or invents column
  changes, so the statistic is the difference of the medians of the ``window`` valid shots after
  and before each position (``window=1`` is the thesis' plain derivative). A change is a local
  maximum of that statistic above ``threshold_fraction`` times the resolution.
- **zero shots**: a shot with no return has a range of zero; its angles are those the head had
  (mobilemap's GX variant keeps them) but an instrument may write 0 or garbage there. Zero-shot
  angles are used only when they agree with their valid neighbours (``zero_angles="auto"``);
  otherwise a column change that falls inside a run of zero shots is placed where the regular
  column length puts it (the median length of the unambiguous columns), else mid-run.

The GX files also mark the columns (begin/end words with a column header): when those column ids
are known they are the primary split and this module's angle split is a cross-check
(:func:`check_columns`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mobilemap.errors import EstimationError, ValidationError

__all__ = [
    "ColumnCheck",
    "ColumnCheckByBlocks",
    "ColumnSplit",
    "check_columns",
    "column_starts_from_ids",
    "split_columns",
]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class ColumnSplit:
    """Columns found from the horizontal angle.

    Attributes
    ----------
    column_index : ndarray of int64, shape (N,)
        Running column number of every shot, from 0.
    starts : ndarray of int64, shape (C,)
        Index of the first shot of every column (``starts[0] == 0``).
    resolution_rad : float
        Horizontal resolution used (given, or estimated from the data), rad.
    threshold_rad : float
        Detection threshold on the step statistic, rad.
    noise_rad : float
        Robust scatter of the step statistic inside columns, rad.
    ambiguous : ndarray of int64
        Starts placed inside a run of shots whose angle was not used (zero shots).
    ambiguous_lo, ambiguous_hi : ndarray of int64
        For each ambiguous start, the first and last shot index it could be.
    zero_angles_used : bool
        Whether zero-shot angles entered the statistic.
    """

    column_index: np.ndarray
    starts: np.ndarray
    resolution_rad: float
    threshold_rad: float
    noise_rad: float
    ambiguous: np.ndarray
    ambiguous_lo: np.ndarray
    ambiguous_hi: np.ndarray
    zero_angles_used: bool

    @property
    def n_columns(self) -> int:
        return int(self.starts.size)


def _sliding_median(x: np.ndarray, w: int, block: int = 1 << 20) -> np.ndarray:
    """``np.median(sliding_window_view(x, w), axis=1)`` of a finite ``x``, equal to the last
    bit (the mean of the middle pair is ``(a + b) / 2`` in both) at a third of its time: the
    windows are sorted (``block`` at a time, bounded memory), not partitioned one by one."""
    win = np.lib.stride_tricks.sliding_window_view(np.asarray(x, dtype=np.float64), w)
    out = np.empty(win.shape[0])
    h = w // 2
    for a in range(0, win.shape[0], block):
        s = np.sort(win[a : a + block], axis=1)
        out[a : a + block] = s[:, h] if w % 2 else (s[:, h - 1] + s[:, h]) / 2.0
    return out


def _max_filter(x: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.maximum_filter1d(x, size, mode="nearest")`` for an odd ``size``."""
    r = size // 2
    pad = np.concatenate([np.full(r, x[0]), x, np.full(r, x[-1])])
    return np.asarray(np.lib.stride_tricks.sliding_window_view(pad, size).max(axis=1))


def _step_statistic(h: np.ndarray, window: int) -> np.ndarray:
    """d[i] = median(h[i+1 : i+1+w]) - median(h[i+1-w : i+1]): the step between i and i+1."""
    n = h.size
    if n < 2:
        return np.zeros(0)
    w = max(1, min(window, n // 2 if n >= 2 else 1))
    # unwrap so that a column near +/-pi does not look like a 2 pi jump
    hu = np.unwrap(h)
    pad = np.concatenate([np.full(w - 1, hu[0]), hu, np.full(w - 1, hu[-1])])
    med = _sliding_median(pad, w)  # med[k] = median(pad[k : k+w]) = median(hu[k-w+1 : k+1])
    before = med[0 : n - 1]  # hu[i-w+1 .. i]
    after = med[w : w + n - 1]  # hu[i+1 .. i+w]
    return np.asarray(after - before)


def split_columns(
    h_angle_rad: np.ndarray,
    *,
    is_zero: np.ndarray | None = None,
    resolution_rad: float | None = None,
    window: int = 8,
    threshold_fraction: float = 0.5,
    zero_angles: Literal["auto", "use", "ignore"] = "auto",
) -> ColumnSplit:
    """Columns of a shot stream from the jumps of the horizontal angle (7.5.2).

    Parameters
    ----------
    h_angle_rad : ndarray of shape (N,), rad
        Horizontal angle of every shot, in stream order, zero shots included.
    is_zero : ndarray of bool, shape (N,), optional
        Shots with no return (their angle may be unreliable).
    resolution_rad : float, optional
        The horizontal resolution (angle between columns) the user set, rad, magnitude. Default:
        estimated from the data as the median size of the clear jumps.
    window : int
        Valid shots on each side whose medians are compared (1: the thesis' plain derivative).
    threshold_fraction : float
        A column change is a step larger than this fraction of the resolution.
    zero_angles : {"auto", "use", "ignore"}
        Whether zero-shot angles enter the statistic ("auto": when at least 95 % of them lie
        within two resolutions of the preceding valid shot).

    Returns
    -------
    ColumnSplit

    Raises
    ------
    ValidationError
        Arrays of different lengths, or no finite angle.
    EstimationError
        No resolution given and no clear jump to estimate it from (a single column cannot be
        told apart from a stream without a column change, so it is returned as one column only
        when ``resolution_rad`` is given).
    """
    h = np.asarray(h_angle_rad, dtype=np.float64)
    n = h.size
    zero = np.zeros(n, bool) if is_zero is None else np.asarray(is_zero, dtype=bool)
    if zero.shape != h.shape or h.ndim != 1:
        raise ValidationError(
            f"h_angle_rad and is_zero must be 1-D of equal length, got {h.shape} and {zero.shape}"
        )
    if n == 0:
        e = np.zeros(0, np.int64)
        r = float(resolution_rad) if resolution_rad is not None else np.nan
        return ColumnSplit(e, e, r, np.nan, np.nan, e, e, e, False)
    valid = np.isfinite(h) & ~zero
    if not valid.any():
        valid = np.isfinite(h)
    if not valid.any():
        raise ValidationError("split_columns: no finite horizontal angle in the stream")
    vi = np.flatnonzero(valid)
    # first guess of the resolution from the valid shots alone
    d_valid = _step_statistic(h[vi], window)
    res = resolution_rad
    noise = float(1.4826 * np.median(np.abs(d_valid - np.median(d_valid)))) if d_valid.size else 0
    noise = max(noise, 1e-9)
    if res is None:
        clear = np.abs(d_valid) > 8.0 * noise
        if d_valid.size and clear.any():
            peaks = _peaks(np.abs(d_valid), clear, window)
            res = float(np.median(np.abs(d_valid[peaks])))
        else:
            raise EstimationError(
                "split_columns: no clear jump of the horizontal angle to estimate the horizontal"
                f" resolution from ({n} shots, within-column scatter {noise:.3g} rad); give"
                " resolution_rad"
            )
    res = abs(float(res))
    use_zero = False
    if zero.any() and zero_angles != "ignore":
        zi = np.flatnonzero(zero & np.isfinite(h))
        if zero_angles == "use":
            use_zero = True
        elif zi.size:
            prev = np.searchsorted(vi, zi) - 1
            ok = prev >= 0
            near = np.abs(_wrap(h[zi[ok]] - h[vi[prev[ok]]])) <= 2.0 * res
            use_zero = bool(near.size and near.mean() >= 0.95)
    if use_zero:
        vi = np.flatnonzero(np.isfinite(h))
    d = _step_statistic(h[vi], window)
    noise = float(1.4826 * np.median(np.abs(d - np.median(d)))) if d.size else 0.0
    thr = threshold_fraction * res
    above = np.abs(d) > thr
    peaks = _peaks(np.abs(d), above, window) if d.size else np.zeros(0, np.int64)
    peaks = _refine(np.unwrap(h[vi]), peaks, window)
    # a change between valid shots vi[p] and vi[p+1]: the column starts somewhere in
    # (vi[p], vi[p+1]]; exactly at vi[p+1] when they are neighbours
    lo, hi = vi[peaks] + 1, vi[peaks + 1]
    starts = hi.copy()
    amb = np.flatnonzero(hi > lo)
    if amb.size:
        # regular column length from the middles of the possible ranges, then each ambiguous
        # start one length after the previous start when that falls in its range
        mids = 0.5 * (lo + hi)
        length = float(np.median(np.diff(np.concatenate([[0.0], mids]))))
        for k in amb.tolist():
            prev_start = 0 if k == 0 else int(starts[k - 1])
            guess = int(round(prev_start + length))
            starts[k] = guess if lo[k] <= guess <= hi[k] else (lo[k] + hi[k] + 1) // 2
    starts = np.concatenate([[0], starts]).astype(np.int64)
    col = np.zeros(n, np.int64)
    col[starts[1:]] = 1
    col = np.cumsum(col)
    return ColumnSplit(
        column_index=col,
        starts=starts,
        resolution_rad=res,
        threshold_rad=thr,
        noise_rad=noise,
        ambiguous=starts[1:][amb].astype(np.int64),
        ambiguous_lo=lo[amb].astype(np.int64),
        ambiguous_hi=hi[amb].astype(np.int64),
        zero_angles_used=use_zero,
    )


def _peaks(stat: np.ndarray, mask: np.ndarray, window: int) -> np.ndarray:
    """Indices where ``mask`` holds and ``stat`` is the maximum over +/- window."""
    loc = _max_filter(stat, 2 * window + 1)
    cand = np.flatnonzero(mask & (stat >= loc))
    if cand.size < 2:
        return cand
    # plateaus of equal maxima: keep the first of each run of close candidates
    keep = np.concatenate([[True], np.diff(cand) > window])
    return cand[keep]


def _refine(hv: np.ndarray, peaks: np.ndarray, w: int) -> np.ndarray:
    """Move each detected step to the split of +/- w samples that best fits two levels.

    The median statistic is flat over about w positions around a step; the level before is the
    median of the w samples before that zone, the level after that of the w samples after it,
    and the step goes where the sum of absolute deviations from the two levels is least.
    """
    n = hv.size
    if w <= 1 or peaks.size == 0:
        return peaks
    out = peaks.copy()
    offs = np.arange(-w + 1, w + 1)  # samples p-w+1 .. p+w around the step after sample p
    med = _sliding_median(hv, w)  # med[j] = median(hv[j : j + w])
    for k, p in enumerate(peaks.tolist()):
        idx = p + offs
        if idx[0] < w or idx[-1] + w >= n:
            continue
        b = float(med[idx[0] - w])
        a = float(med[idx[-1] + 1])
        x = hv[idx]
        cb = np.concatenate([[0.0], np.cumsum(np.abs(x - b))])  # cost of samples before q
        ca = np.concatenate([np.cumsum(np.abs(x - a)[::-1])[::-1], [0.0]])
        cost = cb + ca  # cost[m]: first m samples on the "before" level
        m = int(np.argmin(cost[1:-1])) + 1  # at least one sample on each side
        out[k] = idx[m - 1]
    return out


def column_starts_from_ids(column_id: np.ndarray) -> np.ndarray:
    """Index of the first shot of every run of equal ``column_id`` (the file markers' columns)."""
    c = np.asarray(column_id)
    if c.size == 0:
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.concatenate([[True], c[1:] != c[:-1]])).astype(np.int64)


@dataclass(frozen=True, eq=False)
class ColumnCheck:
    """Agreement between the marker columns and the angle columns.

    Attributes
    ----------
    n_marker, n_angle : int
        Columns found by each method.
    n_agree : int
        Marker column starts that the angle split finds within ``tolerance`` shots.
    marker_only : ndarray of int64
        Marker starts the angle split misses (shot indices in the stream).
    angle_only : ndarray of int64
        Angle starts with no marker start near them.
    """

    n_marker: int
    n_angle: int
    n_agree: int
    marker_only: np.ndarray
    angle_only: np.ndarray

    @property
    def agrees(self) -> bool:
        return self.marker_only.size == 0 and self.angle_only.size == 0

    def summary(self) -> str:
        if self.agrees:
            return f"{self.n_marker} columns: file markers and horizontal-angle jumps agree"
        return (
            f"file markers give {self.n_marker} columns, horizontal-angle jumps {self.n_angle};"
            f" {self.marker_only.size} marker starts without a jump (first at shot"
            f" {self.marker_only[:3].tolist()}), {self.angle_only.size} jumps without a marker"
            f" (first at shot {self.angle_only[:3].tolist()})"
        )


def check_columns(
    marker_column_id: np.ndarray, split: ColumnSplit, *, tolerance: int = 0
) -> ColumnCheck:
    """Compare the columns of the file markers with those of the angle jumps.

    An angle start matches a marker start within ``tolerance`` shots; an ambiguous angle start
    (placed inside a run of zero shots) matches any marker start inside that run.
    """
    m = column_starts_from_ids(marker_column_id)
    a = split.starts
    lo, hi = a - tolerance, a + tolerance
    if split.ambiguous.size:
        k = np.searchsorted(a, split.ambiguous)
        lo[k] = split.ambiguous_lo - tolerance
        hi[k] = split.ambiguous_hi + tolerance
    # angle start k confirmed iff a marker start lies in [lo_k, hi_k]
    n_in = np.searchsorted(m, hi, side="right") - np.searchsorted(m, lo, side="left")
    ok_a = n_in > 0
    # marker start found iff it lies in some angle start's interval (intervals are ordered)
    j = np.searchsorted(lo, m, side="right") - 1
    ok_m = (j >= 0) & (m <= hi[np.maximum(j, 0)])
    return ColumnCheck(
        n_marker=int(m.size),
        n_angle=int(a.size),
        n_agree=int(ok_m.sum()),
        marker_only=m[~ok_m],
        angle_only=a[~ok_a],
    )


class ColumnCheckByBlocks:
    """:func:`check_columns` of :func:`split_columns` over a stream fed in parts, in memory
    bounded by ``block_rows`` whatever the stream's length.

    Parts (:meth:`add`) must end at the end of a marker column (a ``.bin`` file holds whole
    columns). They are gathered into blocks of at least ``block_rows`` shots; each block is
    split with the last marker column of the previous block before it, so that the column
    start at the block's first shot is found by the angle jump like any other, and only the
    starts of the block's own shots are counted. With ``resolution_rad`` given, every start the
    whole-stream check finds is found (the statistic looks ``window`` shots each side, far less
    than a column); without it each block estimates its own.

    :meth:`result` gives the :class:`ColumnCheck` of the whole stream (shot indices in the
    stream); it raises the first block's :class:`EstimationError` (no resolution to be had).
    """

    def __init__(
        self, *, resolution_rad: float | None = None, tolerance: int = 0, block_rows: int = 1 << 16
    ) -> None:
        self.resolution_rad = resolution_rad
        self.tolerance = tolerance
        self.block_rows = block_rows
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._n_parts_rows = 0
        self._ctx: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._row0 = 0  # stream row of the first shot not yet checked
        self._found: list[tuple[int, int, int, np.ndarray, np.ndarray]] = []
        self._error: EstimationError | None = None

    def add(self, h_angle_rad: np.ndarray, is_zero: np.ndarray, column_id: np.ndarray) -> None:
        """The next shots of the stream (ending at a column's end): angle, zero flag, column."""
        if self._error is not None:
            return
        self._parts.append((np.array(h_angle_rad, np.float64), np.array(is_zero, bool),
                            np.array(column_id)))  # fmt: skip
        self._n_parts_rows += len(h_angle_rad)
        if self._n_parts_rows >= self.block_rows:
            try:
                self._check()
            except EstimationError as exc:  # raised by result(); nothing more to check
                self._error = exc
                self._parts = []

    def _check(self) -> None:
        if not self._parts:
            return
        own = [np.concatenate([p[k] for p in self._parts]) for k in range(3)]
        self._parts, self._n_parts_rows = [], 0
        ctx = self._ctx
        n_ctx = 0 if ctx is None else ctx[0].size
        h, z, c = own if ctx is None else [np.concatenate([ctx[k], own[k]]) for k in range(3)]
        split = split_columns(h, is_zero=z, resolution_rad=self.resolution_rad)
        chk = check_columns(c, split, tolerance=self.tolerance)
        m = column_starts_from_ids(c)
        m_own, a_own = m[m >= n_ctx], split.starts[split.starts >= n_ctx]
        mo, ao = chk.marker_only[chk.marker_only >= n_ctx], chk.angle_only[chk.angle_only >= n_ctx]
        off = self._row0 - n_ctx
        self._found.append((m_own.size, a_own.size, m_own.size - mo.size, mo + off, ao + off))
        self._row0 += own[0].size
        last = int(m[-1]) if m.size else 0  # the block's last marker column, before the next
        self._ctx = (h[last:], z[last:], c[last:])

    def result(self) -> ColumnCheck:
        """The check of everything added."""
        if self._error is not None:
            raise self._error
        self._check()
        f = self._found
        return ColumnCheck(
            n_marker=sum(x[0] for x in f), n_angle=sum(x[1] for x in f),
            n_agree=sum(x[2] for x in f),
            marker_only=np.concatenate([x[3] for x in f]) if f else np.zeros(0, np.int64),
            angle_only=np.concatenate([x[4] for x in f]) if f else np.zeros(0, np.int64),
        )  # fmt: skip
