"""What the trajectory step read, estimated and wrote: :class:`TrajectoryRun` (CLI, JSON, log)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mobilemap.records import Trajectory

if TYPE_CHECKING:
    from mobilemap.trajectory.mounting import RestAttitude
    from mobilemap.trajectory.time_align import TimeOffsetEstimate, VelocityLagEstimate

__all__ = ["TrajectoryRun"]


@dataclass
class TrajectoryRun:
    """What the step read, estimated and wrote.

    Attributes
    ----------
    trajectory : Trajectory
    csv_path : the trajectory CSV written
    method : the method run
    gnss_source, imu_source : the files and formats read
    lever_arm_m, lever_arm_source : antenna lever arm used (body, m) and where it came from
    time_offset_s : offset added to the IMU times, s (estimated when ``time_offset`` is set)
    time_offset : the estimate of ``time_offset_s = "auto"``, else None
    rest : levelled attitude at rest (None when no quiet window was found)
    warnings : what looked wrong but did not stop the step
    """

    trajectory: Trajectory
    csv_path: Path
    method: str
    gnss_source: str
    imu_source: str
    lever_arm_m: tuple[float, float, float]
    lever_arm_source: str
    time_offset_s: float
    time_offset: TimeOffsetEstimate | None
    rest: RestAttitude | None
    warnings: list[str] = field(default_factory=list)
    velocity_lag_s: float = 0.0
    velocity_lag: VelocityLagEstimate | None = None

    def summary_lines(self) -> list[str]:
        """Human-readable lines: epochs, inputs, time offset, rest attitude, warnings."""
        lines = [
            f"{self.method}: {len(self.trajectory)} epochs -> {self.csv_path}",
            f"GNSS: {self.gnss_source}; IMU: {self.imu_source}",
            "lever arm (antenna from IMU, body) "
            + ", ".join(f"{x:.3f}" for x in self.lever_arm_m)
            + f" m from {self.lever_arm_source}",
        ]
        if self.time_offset is not None:
            lines.append(self.time_offset.summary())
        else:
            lines.append(f"IMU time offset {self.time_offset_s * 1e3:+.1f} ms (given)")
        if self.velocity_lag is not None:
            used = "used" if self.velocity_lag_s else "not significant, not used"
            lines.append(f"{self.velocity_lag.summary()}: {used}")
        elif self.velocity_lag_s:
            lines.append(f"GNSS velocity lag {self.velocity_lag_s * 1e3:.1f} ms (given)")
        if self.rest is not None:
            lines.append(
                f"attitude at rest: roll {np.degrees(self.rest.roll_rad):+.2f} deg, pitch"
                f" {np.degrees(self.rest.pitch_rad):+.2f} deg"
            )
        lines.extend(f"warning: {w}" for w in self.warnings)
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready report."""
        est = self.time_offset
        doc: dict[str, Any] = {
            "method": self.method,
            "epochs": len(self.trajectory),
            "t_start": float(self.trajectory.t_gps_s[0]) if len(self.trajectory) else None,
            "t_end": float(self.trajectory.t_gps_s[-1]) if len(self.trajectory) else None,
            "csv": str(self.csv_path),
            "gnss": self.gnss_source,
            "imu": self.imu_source,
            "lever_arm_m": list(self.lever_arm_m),
            "lever_arm_source": self.lever_arm_source,
            "time_offset_s": self.time_offset_s,
            "time_offset_estimated": est is not None,
            "velocity_lag_s": self.velocity_lag_s,
            "velocity_lag_sd_s": None if self.velocity_lag is None else self.velocity_lag.sd_s,
            "warnings": list(self.warnings),
        }
        if est is not None:
            doc.update(
                time_offset_sd_s=est.sd_s,
                time_drift=est.drift,
                time_drift_sd=None if not np.isfinite(est.sd_drift) else est.sd_drift,
                time_drift_applied=est.drift_applied,
                time_offset_intervals=est.n_intervals,
                time_offset_correlation=est.correlation,
            )
        if self.rest is not None:
            doc["rest_roll_deg"] = float(np.degrees(self.rest.roll_rad))
            doc["rest_pitch_deg"] = float(np.degrees(self.rest.pitch_rad))
        return doc
