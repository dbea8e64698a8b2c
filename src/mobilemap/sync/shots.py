"""A GPS time for every laser shot from the ``.bin`` announcements (thesis 7.5.2, 7.7.2).

The Trimble GX gives no time per shot. What the capture of its link gives is the laptop-clock
time of each announcement of a ``.bin`` file, sent once the scanner has finished the file's pair
of columns, a constant latency after the pair's last shot (7.5.2: 0.01-0.02 s). The method:

1. Each shot gets a **slot**: its position on a regular time grid of one shot period ``dt``,
   ``slot = shot_id + turn_periods * column``. ``shot_id`` is the shot's index in the stream (zero
   shots included, so shots with no return keep their time) and ``column`` the column's index in
   the stream: the horizontal rotation between two successive columns lasts ``turn_periods`` shot
   periods (7.5.2's hypothesis: one). That rotation takes place between every two columns, the
   two of a pair and the last of a pair and the first of the next.
2. Announcement times are converted to GPS time with the laptop clock model and the latency is
   removed: ``E_j = pc2gps(A_j) - latency``, the GPS time of the last shot of file ``j``.
3. **Pauses** (7.5.2: the GX stops now and then between pairs). The shot period is first taken
   as the median over consecutive announcements of ``(E_b - E_a) / (slot_b - slot_a)`` (robust
   to the rare pauses); an interval longer than its slot count implies by more than a threshold
   (``pause_threshold_s``, default ``max(8 robust sigma, 4 dt)``) is a pause, and the stream is cut
   there into uninterrupted runs. An announcement late by a lot and followed by an interval
   short by as much is a late announcement, not a pause (it is left out of the fit).
4. Inside every run the scanner runs like a clock: ``E_j = e_r + dt * slot_j``. One least-squares
   fit gives the shot period ``dt`` (common to all runs: the scanner's constant) and the phase
   ``e_r`` of every run, with their covariance; outlying announcements are rejected iteratively.
   This is the thesis' linear interpolation inside each pair, with the pair's start taken from
   the run's regular rhythm instead of the previous announcement, so the first pair of a run
   lasts as long as the mean pair (7.5.2) and the latency jitter of single files averages out.
5. Every shot's time is ``e_r + dt * slot``; its standard deviation (eq. 7.20-7.23: the
   synchronisation error ``delta t`` that 7.7.2 propagates) combines the fit covariance, the
   latency's uncertainty and the clock model's.

Nothing is renumbered: the output keeps the input shots, in order, with their ``shot_id``; ids
missing from the stream (columns a reader had to reject) are counted in
:attr:`ShotTiming.n_missing_shot_ids`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mobilemap.errors import EstimationError, ValidationError
from mobilemap.records import DEFAULT_SCANNER_LATENCY_S, DEFAULT_SD_SCANNER_LATENCY_S, ScanShots
from mobilemap.timebase import ClockModel

__all__ = [
    "ShotClock",
    "ShotTiming",
    "StreamSlots",
    "StreamSummary",
    "estimate_shot_times",
    "fit_shot_clock",
    "shot_slots",
    "timestamp_shots",
]

#: Default announcement latency after the pair's last shot and its sd, s (7.5.2: 0.01-0.02 s,
#: taken as uniform over that range): the one default of :mod:`mobilemap.records`.
DEFAULT_LATENCY_S = DEFAULT_SCANNER_LATENCY_S
DEFAULT_SD_LATENCY_S = DEFAULT_SD_SCANNER_LATENCY_S


@dataclass(frozen=True, eq=False)
class ShotTiming:
    """The shots with their GPS times, and what the timing found.

    Attributes
    ----------
    shots : ScanShots
        The input shots, same order and ids, ``t_gps_s`` and ``sd_t_s`` filled (NaN for the shots
        of :attr:`untimed_files`); empty when the shots were timed by blocks
        (:func:`fit_shot_clock`, :meth:`ShotClock.times`).
    shot_period_s, sd_shot_period_s : float
        Estimated shot period and its sd, s (GPS seconds).
    turn_periods : float
        Duration of the rotation between columns, in shot periods (an input).
    latency_s, sd_latency_s : float
        Latency removed from the announcements and its sd, s.
    file_index : ndarray of int64, shape (F,)
        Files (``.bin``) of the stream.
    announcement_gps_s : ndarray of shape (F,), s
        Announcement times in GPS time (NaN: no announcement).
    end_slot : ndarray of shape (F,)
        Slot of each file's last shot.
    pair_end_gps_s : ndarray of shape (F,), s
        Fitted GPS time of each file's last shot.
    residual_s : ndarray of shape (F,), s
        ``announcement_gps_s - latency - pair_end_gps_s`` (the latency jitter and stamp noise).
    run_of_file : ndarray of int64, shape (F,)
        Uninterrupted run each file belongs to (-1: untimed).
    used_in_fit : ndarray of bool, shape (F,)
        Announcements kept in the fit.
    pauses_gps_s : ndarray of shape (P, 2), s
        Start (when the next pair would have started) and end (the first shot after the pause)
        of each pause.
    pause_after_file : ndarray of int64, shape (P,)
        Last file before each pause.
    late_files : ndarray of int64
        Files whose announcement came late (left out of the fit).
    short_intervals : ndarray of int64
        Files whose announcement came sooner after the previous one than their shot count
        allows (a file or shots missing, or a wrong count): the stream is cut there too.
    untimed_files : ndarray of int64
        Files without an announcement that lie between two runs (which run they belong to is
        unknown): their shots have NaN times.
    n_missing_shot_ids : int
        Shot ids absent from the stream between its first and last shot.
    fit_rms_s : float
        Scatter of the announcements about the fitted runs, s.
    pause_threshold_s : float
        Threshold used to detect pauses, s.
    n_shots : int
        Shots of the stream.
    """

    shots: ScanShots
    shot_period_s: float
    sd_shot_period_s: float
    turn_periods: float
    latency_s: float
    sd_latency_s: float
    file_index: np.ndarray
    announcement_gps_s: np.ndarray
    end_slot: np.ndarray
    pair_end_gps_s: np.ndarray
    residual_s: np.ndarray
    run_of_file: np.ndarray
    used_in_fit: np.ndarray
    pauses_gps_s: np.ndarray
    pause_after_file: np.ndarray
    late_files: np.ndarray
    short_intervals: np.ndarray
    untimed_files: np.ndarray
    n_missing_shot_ids: int
    fit_rms_s: float
    pause_threshold_s: float
    n_shots: int = -1

    @property
    def n_runs(self) -> int:
        r = self.run_of_file
        return int(r.max()) + 1 if r.size and r.max() >= 0 else 0

    def summary(self) -> str:
        return (
            f"{self.n_shots} shots in {self.file_index.size} files, {self.n_runs} runs,"
            f" {self.pauses_gps_s.shape[0]} pauses; shot period {self.shot_period_s * 1e6:.4f} us"
            f" (sd {self.sd_shot_period_s * 1e9:.3f} ns), latency {self.latency_s * 1e3:.2f} ms"
            f" (sd {self.sd_latency_s * 1e3:.2f} ms), announcement scatter"
            f" {self.fit_rms_s * 1e3:.3f} ms"
        )


def _column_ordinal(shots: ScanShots) -> np.ndarray:
    """Index of every shot's column in the stream, from 0 (gaps kept when ids are scan-wide)."""
    c = shots.column_id.astype(np.int64)
    if c.size == 0:
        return c
    if np.all(np.diff(c) >= 0):
        return c - c[0]
    # column ids restart (per-file numbering): count the changes of (file, column)
    f = shots.file_index.astype(np.int64)
    change = np.concatenate([[False], (c[1:] != c[:-1]) | (f[1:] != f[:-1])])
    return np.cumsum(change)


def shot_slots(shots: ScanShots, turn_periods: float = 1.0) -> np.ndarray:
    """Slot of every shot on the regular grid of shot periods (see the module docstring)."""
    sid = shots.shot_id.astype(np.int64)
    if sid.size == 0:
        return np.zeros(0)
    return (sid - sid[0]).astype(np.float64) + turn_periods * _column_ordinal(shots)


def estimate_shot_times(
    shots: ScanShots,
    announcements_t_pc_s: np.ndarray,
    *,
    clock: ClockModel,
    latency_s: float = DEFAULT_LATENCY_S,
    sd_latency_s: float = DEFAULT_SD_LATENCY_S,
    turn_periods: float = 1.0,
    shot_period_s: float | None = None,
    file_last_shot_id: np.ndarray | None = None,
    file_last_column_id: np.ndarray | None = None,
    pause_threshold_s: float | None = None,
    reject_sigma: float = 5.0,
) -> ShotTiming:
    """Time-stamp every shot of a scan stream (see the module docstring for the method).

    Parameters
    ----------
    shots : ScanShots
        Every shot of the stream, in stream order, with ``shot_id`` (stream index), ``column_id``
        (scan-wide column index, or per-file numbering) and ``file_index`` (index of the ``.bin``
        file, indexing ``announcements_t_pc_s``).
    announcements_t_pc_s : ndarray of shape (F,), s
        Laptop-clock time of the announcement of file ``k`` at index ``k`` (NaN: none).
    clock : ClockModel
        Laptop clock against GPS time (:func:`mobilemap.sync.clock.fit_laptop_clock`).
    latency_s, sd_latency_s : float, s
        Delay from a pair's last shot to its announcement, and its uncertainty.
    turn_periods : float
        Duration of the horizontal rotation between two columns, in shot periods.
    shot_period_s : float, optional
        Nominal shot period (``1 / shot_rate_hz``), used only when no run holds two
        announcements to estimate it from.
    file_last_shot_id, file_last_column_id : ndarray of shape (F,), optional
        ``shot_id`` and ``column_id`` of each file's last shot when the reader knows them
        (a rejected last column); default: from ``shots``.
    pause_threshold_s : float, optional
        Extra time between two announcements that makes a pause, s.
    reject_sigma : float
        Announcements farther than this many robust sigmas from the fitted run are rejected.

    Returns
    -------
    ShotTiming

    Raises
    ------
    ValidationError
        Shot ids not increasing, files out of order, a file index without announcement slot.
    EstimationError
        No usable announcement, or no interval to estimate the shot period from and no
        ``shot_period_s``.
    """
    slots = StreamSlots()
    slots.add(shots)
    timing, sclock = fit_shot_clock(
        slots.summary(), announcements_t_pc_s, clock=clock, latency_s=latency_s,
        sd_latency_s=sd_latency_s, turn_periods=turn_periods, shot_period_s=shot_period_s,
        file_last_shot_id=file_last_shot_id, file_last_column_id=file_last_column_id,
        pause_threshold_s=pause_threshold_s, reject_sigma=reject_sigma,
    )  # fmt: skip
    t, sd = sclock.times(shots.shot_id, shots.column_id, shots.file_index, sclock.ordinals())
    return dataclasses.replace(timing, shots=shots.replace(t_gps_s=t, sd_t_s=sd))


class _ColumnOrdinals:
    """:func:`_column_ordinal` of a stream fed block by block: both of its forms (column ids
    relative to the first; the count of (file, column) changes), carried across blocks."""

    def __init__(self) -> None:
        self.c_first: int | None = None
        self.prev: tuple[int, int] = (0, 0)
        self.count = 0

    def feed(self, c: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if c.size == 0:
            return c.copy(), c.copy()
        change = np.empty(c.size, bool)
        if self.c_first is None:
            self.c_first = int(c[0])
            change[0] = False
        else:
            change[0] = (c[0] != self.prev[0]) | (f[0] != self.prev[1])
        change[1:] = (c[1:] != c[:-1]) | (f[1:] != f[:-1])
        by_change = self.count + np.cumsum(change)
        self.count, self.prev = int(by_change[-1]), (int(c[-1]), int(f[-1]))
        return c - self.c_first, by_change


@dataclass(frozen=True, eq=False)
class StreamSummary:
    """What the timing reads of a stream's shots, per file (:class:`StreamSlots`).

    ``files`` (F,) the files in stream order; ``first_sid``, ``last_sid`` (F,) int64 their
    first and last shot ids; ``first_ord``, ``last_ord`` (F,) int64 the column ordinals
    (:func:`_column_ordinal`) of those shots; ``last_col`` (F,) the column id of each file's
    last shot; ``n``, ``sid0``, ``c_first``: shots, first shot id and first column id;
    ``monotone``: column ids never decrease along the stream.
    """

    n: int
    sid0: int
    sid_last: int
    c_first: int
    monotone: bool
    files: np.ndarray
    first_sid: np.ndarray
    first_ord: np.ndarray
    last_sid: np.ndarray
    last_ord: np.ndarray
    last_col: np.ndarray


class StreamSlots:
    """Accumulates, block by block in stream order, what :func:`fit_shot_clock` needs of the
    shots (per file: first and last shot id and column ordinal), checking the stream's order
    as :func:`estimate_shot_times` does."""

    def __init__(self) -> None:
        self.n = 0
        self._ord = _ColumnOrdinals()
        self._last: tuple[int, int, int] | None = None  # shot id, file, column of the last row
        self._monotone = True
        names = ("files", "first_sid", "first_a", "first_b", "last_sid", "last_a", "last_b")
        self._cols: dict[str, list[np.ndarray]] = {k: [] for k in (*names, "last_col")}

    def add(self, shots: ScanShots) -> None:
        """The next block of the stream."""
        sid = shots.shot_id.astype(np.int64)
        fi = shots.file_index.astype(np.int64)
        c = shots.column_id.astype(np.int64)
        if sid.size == 0:
            return
        p = self._last
        sid_p = sid if p is None else np.concatenate([[p[0]], sid])
        fi_p = fi if p is None else np.concatenate([[p[1]], fi])
        off = self.n - (0 if p is None else 1)  # row of sid_p[0] in the stream
        d = np.diff(sid_p)
        if np.any(d <= 0):
            i = int(np.flatnonzero(d <= 0)[0]) + 1
            raise ValidationError(
                f"shot_id must increase along the stream: row {off + i} has shot_id"
                f" {sid_p[i]} after {sid_p[i - 1]}"
            )
        df = np.diff(fi_p)
        if np.any(df < 0):
            i = int(np.flatnonzero(df < 0)[0]) + 1
            raise ValidationError(
                f"file_index must not decrease along the stream: row {off + i} (shot_id"
                f" {sid_p[i]}) is in file {fi_p[i]} after file {fi_p[i - 1]}"
            )
        c_p = c if p is None else np.concatenate([[p[2]], c])
        self._monotone &= bool(np.all(np.diff(c_p) >= 0))
        ord_a, ord_b = self._ord.feed(c, fi)
        starts = np.flatnonzero(np.diff(fi) != 0) + 1
        if p is None or fi[0] != p[1]:
            starts = np.concatenate([[0], starts])
        ends = np.concatenate([starts[1:], [sid.size]]) - 1
        s0 = int(starts[0]) if starts.size else sid.size
        last = {"last_sid": sid, "last_a": ord_a, "last_b": ord_b, "last_col": c}
        if s0 > 0:  # the open file goes on: its last row moves
            for k, v in last.items():
                self._cols[k][-1][-1] = v[s0 - 1]
        if starts.size:
            first = {"files": fi, "first_sid": sid, "first_a": ord_a, "first_b": ord_b}
            for k, v in first.items():
                self._cols[k].append(v[starts])
            for k, v in last.items():
                self._cols[k].append(v[ends])
        self.n += sid.size
        self._last = (int(sid[-1]), int(fi[-1]), int(c[-1]))

    def summary(self) -> StreamSummary:
        """The per-file summary of what was added."""
        v = {k: np.concatenate(x) if x else np.zeros(0, np.int64) for k, x in self._cols.items()}
        mono = self._monotone
        return StreamSummary(
            n=self.n, sid0=int(v["first_sid"][0]) if self.n else 0,
            sid_last=self._last[0] if self._last else 0,
            c_first=self._ord.c_first or 0, monotone=mono, files=v["files"],
            first_sid=v["first_sid"], first_ord=v["first_a"] if mono else v["first_b"],
            last_sid=v["last_sid"], last_ord=v["last_a"] if mono else v["last_b"],
            last_col=v["last_col"],
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class ShotClock:
    """The fitted shot clock of :func:`fit_shot_clock`: every shot's time and sd by blocks.

    :meth:`times` gives, for a block of the stream (fed in stream order, with the
    :meth:`ordinals` of one walk), what :func:`estimate_shot_times` gives those rows.
    """

    t0: float
    dt: float
    e_r: np.ndarray
    cov: np.ndarray
    run_of_file: np.ndarray
    files: np.ndarray
    var_clk: np.ndarray
    sd_latency_s: float
    turn_periods: float
    sid0: int
    monotone: bool

    def ordinals(self) -> _ColumnOrdinals:
        """The column-ordinal state of one walk over the stream (from its first shot)."""
        return _ColumnOrdinals()

    def times(
        self,
        shot_id: np.ndarray,
        column_id: np.ndarray,
        file_index: np.ndarray,
        ords: _ColumnOrdinals,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``t_gps_s``, ``sd_t_s`` (M,) s of the next block of the stream (NaN: untimed), from
        its shots' ids, column ids and file indices (M,)."""
        sid = np.asarray(shot_id).astype(np.int64)
        fi = np.asarray(file_index).astype(np.int64)
        ord_a, ord_b = ords.feed(np.asarray(column_id).astype(np.int64), fi)
        slot = (sid - self.sid0).astype(np.float64) + self.turn_periods * (
            ord_a if self.monotone else ord_b
        )
        row_file = np.searchsorted(self.files, fi)
        r_shot = self.run_of_file[row_file]
        ok = r_shot >= 0
        t = np.full(sid.size, np.nan)
        sd = np.full(sid.size, np.nan)
        rs = np.where(ok, r_shot, 0)
        t[ok] = self.t0 + self.e_r[rs[ok]] + self.dt * slot[ok]
        # fit variance: J C J^T with J = [slot, 1 at the run]
        cov = self.cov
        var_fit = cov[0, 0] * slot**2 + 2.0 * cov[0, 1 + rs] * slot + cov[1 + rs, 1 + rs]
        var = var_fit + float(self.sd_latency_s) ** 2 + self.var_clk[row_file]
        sd[ok] = np.sqrt(np.maximum(var[ok], 0.0))
        return t, sd


def fit_shot_clock(
    summary: StreamSummary,
    announcements_t_pc_s: np.ndarray,
    *,
    clock: ClockModel,
    latency_s: float = DEFAULT_LATENCY_S,
    sd_latency_s: float = DEFAULT_SD_LATENCY_S,
    turn_periods: float = 1.0,
    shot_period_s: float | None = None,
    file_last_shot_id: np.ndarray | None = None,
    file_last_column_id: np.ndarray | None = None,
    pause_threshold_s: float | None = None,
    reject_sigma: float = 5.0,
) -> tuple[ShotTiming, ShotClock]:
    """:func:`estimate_shot_times` from the per-file summary of a stream (:class:`StreamSlots`):
    the timing (its ``shots`` empty) and the clock that times the shots block by block.

    Parameters and errors as :func:`estimate_shot_times`.
    """
    ann = np.asarray(announcements_t_pc_s, dtype=np.float64).ravel()
    n = summary.n
    if n == 0:
        raise EstimationError("estimate_shot_times: the stream holds no shot")
    files = summary.files
    if files[-1] >= ann.size:
        raise ValidationError(
            f"shots of file {files[-1]} but only {ann.size} announcement times given"
        )
    tau = float(turn_periods)
    sid0 = summary.sid0
    # per file: last shot's slot (from the reader's counts when given), first shot's slot
    end_slot = (summary.last_sid - sid0).astype(np.float64) + tau * summary.last_ord
    if file_last_shot_id is not None:
        ls = np.asarray(file_last_shot_id, dtype=np.int64)[files]
        lc = (
            np.asarray(file_last_column_id, dtype=np.int64)[files]
            if file_last_column_id is not None
            else summary.last_col
        )
        # same offsets as shot_slots: shot ids and column ids relative to the first shot's
        c0 = summary.c_first
        if summary.monotone:
            end_slot = (ls - sid0) + tau * (lc - c0)
        else:
            end_slot = (ls - sid0) + tau * summary.last_ord
    first_slot = (summary.first_sid - sid0).astype(np.float64) + tau * summary.first_ord
    a_pc = ann[files]
    has = np.isfinite(a_pc)
    if not has.any():
        raise EstimationError(
            f"estimate_shot_times: none of the {files.size} files of the stream has an"
            " announcement time"
        )
    e = np.full(files.size, np.nan)
    e[has] = np.asarray(clock.pc2gps(a_pc[has])) - float(latency_s)
    ai = np.flatnonzero(has)
    t0 = float(e[ai[0]])
    y = e[ai] - t0
    s = end_slot[ai]
    # --- pauses: intervals between consecutive announcements against their slot counts
    iv = np.diff(y)
    ds = np.diff(s)
    if np.any(ds <= 0):
        k = int(np.flatnonzero(ds <= 0)[0])
        raise ValidationError(
            f"file {files[ai[k + 1]]} does not end after file {files[ai[k]]} in the stream"
        )
    if iv.size:
        dt0 = float(np.median(iv / ds))
    elif shot_period_s is not None:
        dt0 = float(shot_period_s)
    else:
        raise EstimationError(
            "one announced file only: the shot period cannot be estimated; give shot_period_s"
        )
    rho = iv - dt0 * ds
    sig = float(1.4826 * np.median(np.abs(rho - np.median(rho)))) if rho.size else 0.0
    thr = (
        float(pause_threshold_s)
        if pause_threshold_s is not None
        else max(8.0 * sig, 4.0 * abs(dt0), 1e-4)
    )
    late: list[int] = []
    cut = rho > thr  # cut after announcement k (between ai[k] and ai[k+1])
    short = rho < -thr
    for k in np.flatnonzero(cut & np.roll(short, -1)).tolist():
        if k + 1 < rho.size and abs(rho[k] + rho[k + 1]) <= thr:
            cut[k] = short[k + 1] = False
            late.append(k + 1)  # announcement ai[k+1] came late
    split = cut | short
    run_a = np.concatenate([[0], np.cumsum(split)]).astype(np.int64)
    n_run = int(run_a[-1]) + 1
    use = np.ones(ai.size, bool)
    use[late] = False
    # --- joint fit: y = e_r + dt * s
    dt, e_r, cov, rms = _fit_runs(y, s, run_a, n_run, use, reject_sigma, shot_period_s)
    # --- files -> runs (files without announcement join the run of their neighbours)
    run_f = np.full(files.size, -1, np.int64)
    run_f[ai] = run_a
    untimed: list[int] = []
    prev_r = np.full(files.size, -1, np.int64)
    next_r = np.full(files.size, -1, np.int64)
    last = -1
    for k in range(files.size):
        last = run_f[k] if run_f[k] >= 0 else last
        prev_r[k] = last
    last = -1
    for k in range(files.size - 1, -1, -1):
        last = run_f[k] if run_f[k] >= 0 else last
        next_r[k] = last
    for k in np.flatnonzero(run_f < 0).tolist():
        p, q = prev_r[k], next_r[k]
        if p >= 0 and (q < 0 or q == p):
            run_f[k] = p
        elif p < 0 and q >= 0:
            run_f[k] = q
        else:
            untimed.append(k)
    # --- per-file and pause summaries
    pe = np.full(files.size, np.nan)
    fr = run_f >= 0
    pe[fr] = t0 + e_r[run_f[fr]] + dt * end_slot[fr]
    resid = e - pe
    cut_k = np.flatnonzero(split)
    p_start = t0 + e_r[run_a[cut_k]] + dt * (s[cut_k] + 1.0 + tau)
    nxt = ai[cut_k + 1]
    p_end = t0 + e_r[run_a[cut_k + 1]] + dt * first_slot[nxt]
    pauses_mask = cut[cut_k]
    used = np.zeros(files.size, bool)
    used[ai] = use
    missing = int(summary.sid_last - sid0 + 1 - n)
    # clock model at the announcement of the file (or of the run's nearest one)
    a_ref = np.where(has, a_pc, np.interp(np.arange(files.size), ai, a_pc[ai]))
    var_clk = np.asarray(clock.sd_at(a_ref, include_scatter=False)) ** 2
    timing = ShotTiming(
        shots=ScanShots.empty(),
        shot_period_s=dt,
        sd_shot_period_s=float(np.sqrt(cov[0, 0])),
        turn_periods=tau,
        latency_s=float(latency_s),
        sd_latency_s=float(sd_latency_s),
        file_index=files,
        announcement_gps_s=e + float(latency_s),
        end_slot=end_slot,
        pair_end_gps_s=pe,
        residual_s=resid,
        run_of_file=run_f,
        used_in_fit=used,
        pauses_gps_s=np.stack([p_start, p_end], axis=-1)[pauses_mask].reshape(-1, 2),
        pause_after_file=files[ai[cut_k]][pauses_mask],
        late_files=files[ai[np.asarray(late, dtype=np.int64)]],
        short_intervals=files[ai[np.flatnonzero(short) + 1]],
        untimed_files=files[np.asarray(untimed, dtype=np.int64)],
        n_missing_shot_ids=missing,
        fit_rms_s=rms,
        pause_threshold_s=thr,
        n_shots=n,
    )
    sclock = ShotClock(
        t0=t0, dt=dt, e_r=e_r, cov=cov, run_of_file=run_f, files=files, var_clk=var_clk,
        sd_latency_s=float(sd_latency_s), turn_periods=tau, sid0=sid0, monotone=summary.monotone,
    )  # fmt: skip
    return timing, sclock


def _fit_runs(
    y: np.ndarray,
    s: np.ndarray,
    run: np.ndarray,
    n_run: int,
    use: np.ndarray,
    reject_sigma: float,
    shot_period_s: float | None,
) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Least squares ``y = e_run + dt * s`` with iterative rejection.

    Returns dt, e (R,), the covariance of (dt, e_0..e_R-1) and the scatter of the kept points.
    """
    m = y.size
    a = np.zeros((m, 1 + n_run))
    a[:, 0] = s
    a[np.arange(m), 1 + run] = 1.0
    keep = use.copy()
    sol = np.zeros(1 + n_run)
    for _ in range(10):
        # a run whose announcements were all rejected keeps its best one
        for r in range(n_run):
            inr = run == r
            if not (keep & inr).any():
                keep[np.flatnonzero(inr & use)[:1] if (inr & use).any() else inr] = True
        aa = a[keep]
        dof = int(keep.sum()) - np.linalg.matrix_rank(aa)
        if dof < 0 or np.linalg.matrix_rank(aa) < aa.shape[1]:
            if shot_period_s is None:
                raise EstimationError(
                    "no run holds two announcements: the shot period cannot be estimated;"
                    " give shot_period_s"
                )
            # fix dt at the nominal value, fit only the phases
            sol = np.zeros(1 + n_run)
            sol[0] = float(shot_period_s)
            for r in range(n_run):
                sel = keep & (run == r)
                sol[1 + r] = float(np.mean(y[sel] - sol[0] * s[sel]))
            res = y - a @ sol
            rms = float(np.sqrt(np.mean(res[keep] ** 2))) if keep.sum() > n_run else 0.0
            cov = np.zeros((1 + n_run, 1 + n_run))
            for r in range(n_run):
                cov[1 + r, 1 + r] = rms**2 / max(int((keep & (run == r)).sum()), 1)
            return float(sol[0]), sol[1:], cov, rms
        sol, *_ = np.linalg.lstsq(aa, y[keep], rcond=None)
        res = y - a @ sol
        scale = 1.4826 * float(np.median(np.abs(res[keep] - np.median(res[keep]))))
        scale = max(scale, 1e-7)
        new = use & (np.abs(res) <= reject_sigma * scale)
        if np.array_equal(new, keep):
            break
        keep = new
    aa = a[keep]
    res = y - a @ sol
    dof = max(int(keep.sum()) - aa.shape[1], 0)
    rms = float(np.sqrt(np.sum(res[keep] ** 2) / dof)) if dof > 0 else 0.0
    cov = rms**2 * np.linalg.inv(aa.T @ aa)
    return float(sol[0]), sol[1:], cov, rms


def timestamp_shots(
    shots: ScanShots,
    announcements_t_pc_s: np.ndarray,
    *,
    clock: ClockModel,
    latency_s: float = DEFAULT_LATENCY_S,
    sd_latency_s: float = DEFAULT_SD_LATENCY_S,
    turn_periods: float = 1.0,
    shot_period_s: float | None = None,
) -> ScanShots:
    """The shots with ``t_gps_s`` and ``sd_t_s`` filled (:func:`estimate_shot_times`)."""
    return estimate_shot_times(
        shots,
        announcements_t_pc_s,
        clock=clock,
        latency_s=latency_s,
        sd_latency_s=sd_latency_s,
        turn_periods=turn_periods,
        shot_period_s=shot_period_s,
    ).shots
