"""What the synchronisation step returns: :class:`SyncResult` (thesis 7.5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.io.report import ReadReport
from mobilemap.pipeline.photo_result import PhotoTimesResult
from mobilemap.records import ScanShots
from mobilemap.sync.clock import ClockCrossCheck, ClockFit
from mobilemap.sync.columns import ColumnCheck
from mobilemap.sync.shots import ShotTiming

__all__ = ["ShotStats", "SyncResult", "timing_warnings"]


@dataclass(frozen=True)
class ShotStats:
    """Shots, timed shots, zero shots, and the median and largest finite time sd (s, NaN when
    none) of a stream: what the sync stage reports of its shots."""

    n: int
    n_timed: int
    n_zero: int
    n_sd: int
    sd_median_s: float
    sd_max_s: float

    @classmethod
    def of(cls, shots: ScanShots) -> ShotStats:
        timed = int(np.isfinite(shots.t_gps_s).sum())
        return cls.from_sd(len(shots), timed, shots.sd_t_s, int(shots.is_zero.sum()))

    @classmethod
    def from_sd(cls, n: int, n_timed: int, sd_t_s: np.ndarray, n_zero: int) -> ShotStats:
        """From the counts and every shot's time sd (s, NaN: untimed)."""
        sd = sd_t_s[np.isfinite(sd_t_s)]
        return cls(
            n=n, n_timed=n_timed, n_zero=n_zero, n_sd=int(sd.size),
            sd_median_s=float(np.median(sd)) if sd.size else float("nan"),
            sd_max_s=float(np.max(sd)) if sd.size else float("nan"),
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class SyncResult:
    """What :func:`run_sync` produced.

    Attributes
    ----------
    project_dir : Path
    shots : ScanShots
        Every shot, in stream order, with ``t_gps_s`` and ``sd_t_s``.
    timing : ShotTiming
        Shot period, runs, pauses, per-file residuals (:mod:`mobilemap.sync.shots`).
    clock_fit : ClockFit
        Laptop clock against GPS time from the AHRS arrival stamps.
    column_check : ColumnCheck or None
        File-marker columns against the horizontal-angle jumps (None when it could not run).
    file_names : tuple of str
        ``.bin`` files of the stream, in stream order (index = ``file_index``).
    latency_source, logger_delay_source : str
        Where the latency and the AHRS logger delay came from (``"argument"``, ``"options"``,
        ``"calibration"``, ``"default"``).
    products : dict of str to Path
        Files written (``"shots"``, ``"plot"``).
    warnings : list of str
        Problems that did not stop the step (column disagreements, files missing under
        ``on_error`` "warn"/"skip", rejected records).
    reports : dict of str to ReadReport
        The readers' reports (``"scanner"``, ``"ahrs"``, ``"rtk"``, ``"gx"`` summed over files).
    clock_source : {"ahrs", "zda"}
        What the laptop clock was fitted on (:mod:`mobilemap.pipeline.clock_step`).
    clock_cross_check : ClockCrossCheck or None
        AHRS minus ZDA GPS time at the middle of the survey with its sd, when both fitted.
    photo_times : PhotoTimesResult or None
        GPS time of every photo (:mod:`mobilemap.pipeline.photo_step`), when the project has
        photos; written to ``products/photos.csv``.
    """

    project_dir: Path
    shots: ScanShots
    timing: ShotTiming
    clock_fit: ClockFit
    column_check: ColumnCheck | None
    file_names: tuple[str, ...]
    latency_source: str
    logger_delay_source: str
    products: dict[str, Path] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reports: dict[str, ReadReport] = field(default_factory=dict)
    clock_source: str = "ahrs"
    clock_cross_check: ClockCrossCheck | None = None
    photo_times: PhotoTimesResult | None = None
    stats: ShotStats | None = None

    @property
    def shot_stats(self) -> ShotStats:
        """The counts and time sd of the shots (``stats``, else from ``shots``)."""
        return self.stats if self.stats is not None else ShotStats.of(self.shots)

    @property
    def failed_checks(self) -> list[str]:
        """The cross-checks that failed: the AHRS and ZDA clock fits disagreeing."""
        x = self.clock_cross_check
        return [] if x is None or x.consistent else [f"sync: {x.summary()}"]

    def accounting(self) -> dict[str, int]:
        """Shots timed, untimed (no time), zero (no return)."""
        s = self.shot_stats
        return {
            "shots": s.n,
            "shots_timed": s.n_timed,
            "shots_untimed": s.n - s.n_timed,
            "shots_zero": s.n_zero,
        }

    def timing_doc(self) -> dict[str, Any]:
        """The shot timing and the clock model (``products/sync.json``)."""
        t, m = self.timing, self.clock_fit.model
        return {
            "latency_s": t.latency_s,
            "sd_latency_s": t.sd_latency_s,
            "shot_period_s": t.shot_period_s,
            "sd_shot_period_s": t.sd_shot_period_s,
            "turn_periods": t.turn_periods,
            "pauses_gps_s": t.pauses_gps_s.tolist(),
            "clock_source": self.clock_source,
            "clock": m.to_dict(),
            "clock_offset_s": m.offset_s,
            "clock_drift": m.drift,
            "clock_t_ref_pc_s": m.t_ref_pc_s,
            "clock_cov": np.asarray(m.cov).tolist(),
            "clock_residual_rms_s": m.residual_rms_s,
        }

    def summary_lines(self) -> list[str]:
        """Lines for the CLI."""
        t = self.timing
        s = self.shot_stats
        lines = [
            f"scanner: {s.n} shots ({s.n_zero} zero) in {len(self.file_names)}"
            f" .bin files, {t.n_runs} uninterrupted runs, {t.pauses_gps_s.shape[0]} pauses",
            f"{self.clock_fit.summary()} [{self.clock_source}]",
            *([self.clock_cross_check.summary()] if self.clock_cross_check is not None else []),
            f"shot period {t.shot_period_s * 1e6:.4f} us, latency {t.latency_s * 1e3:.2f} ms"
            f" (sd {t.sd_latency_s * 1e3:.2f} ms, {self.latency_source}), announcement scatter"
            f" {t.fit_rms_s * 1e3:.3f} ms",
            f"shot time sd: median {s.sd_median_s * 1e3:.2f} ms, max {s.sd_max_s * 1e3:.2f} ms"
            if s.n_sd
            else "shot time sd: none",
        ]
        for a, b in t.pauses_gps_s.tolist():
            lines.append(f"pause {b - a:.3f} s from GPS {a:.3f} s")
        if self.column_check is not None:
            lines.append(self.column_check.summary())
        if self.photo_times is not None:
            lines.append(self.photo_times.summary_lines()[0])
        lines += [f"warning: {w}" for w in self.warnings]
        lines += [f"wrote {p}" for p in self.products.values()]
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (for ``--json``)."""
        t, m = self.timing, self.clock_fit.model
        return {
            "project_dir": str(self.project_dir),
            "n_shots": self.shot_stats.n,
            "n_zero_shots": self.shot_stats.n_zero,
            "n_files": len(self.file_names),
            "n_runs": t.n_runs,
            "pauses_gps_s": t.pauses_gps_s.tolist(),
            "shot_period_s": t.shot_period_s,
            "sd_shot_period_s": t.sd_shot_period_s,
            "latency_s": t.latency_s,
            "sd_latency_s": t.sd_latency_s,
            "latency_source": self.latency_source,
            "announcement_rms_s": t.fit_rms_s,
            "clock": m.to_dict(),
            "clock_envelope_shift_s": self.clock_fit.envelope_shift_s,
            "clock_source": self.clock_source,
            "clock_cross_check": None
            if self.clock_cross_check is None
            else self.clock_cross_check.to_dict(),
            "median_sd_t_s": self.shot_stats.sd_median_s,
            "n_missing_shot_ids": t.n_missing_shot_ids,
            "columns_agree": None if self.column_check is None else self.column_check.agrees,
            "photos": None if self.photo_times is None else self.photo_times.to_dict(),
            "warnings": list(self.warnings),
            "products": {k: str(v) for k, v in self.products.items()},
        }


def timing_warnings(
    timing: ShotTiming, names: list[str] | tuple[str, ...], period_s: float | None
) -> list[str]:
    """What the shot timing found wrong: untimed files, early announcements, another period.

    ``names`` are the ``.bin`` files in stream order; ``period_s`` the project's shot period.
    """
    out = []
    if timing.untimed_files.size:
        out.append(
            f"{timing.untimed_files.size} files between runs have no announcement: their shots"
            f" have no time (first: {names[int(timing.untimed_files[0])]})"
        )
    if timing.short_intervals.size:
        out.append(
            f"{timing.short_intervals.size} announcements came sooner than their shot count"
            f" allows (first: {names[int(timing.short_intervals[0])]}): shots or files missing"
        )
    if period_s is not None and abs(timing.shot_period_s / period_s - 1.0) > 0.01:
        out.append(
            f"estimated shot period {timing.shot_period_s * 1e6:.3f} us differs from the"
            f" project's {period_s * 1e6:.3f} us by more than 1 %"
        )
    return out
