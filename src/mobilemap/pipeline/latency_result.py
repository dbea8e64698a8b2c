"""What the latency bench step returns: :class:`LatencyBenchResult` (thesis 7.5.4)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.io.report import ReadReport
from mobilemap.sync.clock import ClockFit
from mobilemap.sync.latency import LatencyEstimate

__all__ = ["LatencyBenchResult"]


@dataclass(frozen=True, eq=False)
class LatencyBenchResult:
    """What :func:`run_latency_bench` produced.

    Attributes
    ----------
    project_dir : Path
    estimate : LatencyEstimate
    clock_fit : ClockFit
        The bench's laptop clock against GPS time.
    shot_period_s, turn_time_s : float, s
    shots_per_column, columns_per_file : int
    sources : dict of str to str
        Where the shot period, column structure and logger delay came from.
    t_sample_gps_s, accel_y_mps2 : ndarray of shape (N,)
        The AHRS samples the estimate used (for plots).
    announce_gps_s : ndarray of shape (F,), s
        The announcements in GPS time.
    products : dict of str to Path
        Files written (``"plot"``).
    warnings : list of str
    reports : dict of str to ReadReport
        ``"scanner"``, ``"ahrs"``.
    """

    project_dir: Path
    estimate: LatencyEstimate
    clock_fit: ClockFit
    shot_period_s: float
    turn_time_s: float
    shots_per_column: int
    columns_per_file: int
    sources: dict[str, str]
    t_sample_gps_s: np.ndarray
    accel_y_mps2: np.ndarray
    announce_gps_s: np.ndarray
    products: dict[str, Path] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reports: dict[str, ReadReport] = field(default_factory=dict)

    @property
    def latency_s(self) -> float:
        return self.estimate.latency_s

    @property
    def sd_latency_s(self) -> float:
        return self.estimate.sd_latency_s

    def summary_lines(self) -> list[str]:
        """Lines for the CLI."""
        e = self.estimate
        lines = [
            e.summary(),
            self.clock_fit.summary(),
            f"bench scan: {e.n_announcements} files of {self.columns_per_file} columns of"
            f" {self.shots_per_column} shots, shot period {self.shot_period_s * 1e6:.3f} us"
            f" ({self.sources['shot_period']}), turn {self.turn_time_s * 1e3:.3f} ms; AHRS y"
            f" noise {e.noise_sd_mps2:.3f} m/s^2, threshold {e.threshold_mps2:.3f} m/s^2",
        ]
        lines += [f"warning: {w}" for w in self.warnings]
        lines += [f"wrote {p}" for p in self.products.values()]
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (for ``--json``)."""
        e = self.estimate
        return {
            "project_dir": str(self.project_dir),
            "scanner_latency_s": e.latency_s,
            "sd_scanner_latency_s": e.sd_latency_s,
            "sd_random_s": e.sd_random_s,
            "sd_clock_s": e.sd_clock_s,
            "sd_turn_offset_s": e.sd_turn_offset_s,
            "scatter_s": e.scatter_s,
            "n_turns_detected": e.n_turns_detected,
            "n_pairs_used": e.n_pairs_used,
            "n_rejected": e.n_rejected,
            "n_announcements": e.n_announcements,
            "intra_file_delay_s": float(np.mean(e.intra_delay_s)) if e.intra_delay_s.size else None,
            "shot_period_s": self.shot_period_s,
            "turn_time_s": self.turn_time_s,
            "shots_per_column": self.shots_per_column,
            "columns_per_file": self.columns_per_file,
            "sources": dict(self.sources),
            "clock": self.clock_fit.model.to_dict(),
            "warnings": list(self.warnings),
            "products": {k: str(v) for k, v in self.products.items()},
        }
