"""Results of the calibration of a station (thesis 7.4) and their reports.

:class:`CalibrationResult` is what :func:`mobilemap.calib.station.calibrate_station` returns
(and the pipeline's :func:`mobilemap.pipeline.calibrate_step.run_calibration`): the calibration
with its covariance, the target fit, the static GNSS and AHRS statistics, tables 7.1 and 7.2,
rendered as ``products/calibration-report.md`` (:meth:`CalibrationResult.report_markdown`), CLI
lines and a JSON summary. :class:`StaticScanCheck` is table 7.3 (7.4.1), computed by
:func:`mobilemap.calib.static_scan.static_scan_check`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.calib.attitude_average import AttitudeAverage
from mobilemap.calib.boresight import BoresightResult
from mobilemap.calib.lever_arm import LeverArmJoin
from mobilemap.calib.rigid import RigidFit
from mobilemap.calib.static import Float, StaticGnss
from mobilemap.calib.validation import CloudOffset, TargetResiduals
from mobilemap.records import Calibration, FixQuality, TargetObservations

__all__ = ["CalibrationResult", "StaticScanCheck"]


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """What :func:`run_calibration` computed.

    Attributes
    ----------
    project_dir : Path
    calibration : Calibration
        The result written to ``products/calibration.toml``.
    boresight : BoresightResult
        Boresight and scanner lever arm with their joint covariance (6 x 6).
    fit : RigidFit
        Scanner -> station NED fit of the targets.
    targets : TargetObservations
    known_ned_m : ndarray of shape (N, 3), m
        Known target coordinates in the station's NED frame (origin: mean antenna).
    gnss : StaticGnss
    run_rpy_rad, run_sd_rad : ndarray of shape (K, 3), rad
        Mean and sd of every static AHRS run (table 7.1), empty with ``nav_attitude_rad``.
    run_names : list of str
    attitude : AttitudeAverage or None
        Their weighted mean (None when the attitude was given).
    rpy_nav_rad : ndarray of shape (3,), rad
    cov_rpy_nav : ndarray of shape (3, 3), rad^2
    nav_position_ned_m : ndarray of shape (3,), m
        Navigation centre in the station frame, ``r_ant - R_b^n a_ant^b``.
    residuals : TargetResiduals
        Table 7.2 (eq. 7.10).
    convergence_rad : float
        Meridian convergence of the output CRS at the station.
    grid_check_max_m : float
        Largest difference between the exact conversion and :func:`enu2ned` with the
        convergence (scale factor and curvature), m.
    target_sd_m : float
        A priori sd of a scanner-frame target coordinate used.
    covariance_kind : str
        "apriori" or "aposteriori" (the fit's covariance used; a posteriori when the chi-square
        test fails with sigma0 > 1).
    sources : dict of str to str
        Where the antenna lever arm, the attitude, the latency and the target sd came from.
    products : dict of str to Path
    warnings : list of str
    lever_arm_check : LeverArmJoin or None
        The measured scanner lever arm against the station's (when one was measured).
    static_scan : StaticScanCheck or None
        Table 7.3, when the project has a static validation scan.
    latency_bench : LatencyBenchResult or None
        (:class:`mobilemap.pipeline.latency_step.LatencyBenchResult`)
        The scanner latency measured on the bench of 7.5.4, when the project has one
        (``[raw.latency_bench]``) and ``[options.calibration] scanner_latency_s`` is not set.
    """

    project_dir: Path
    calibration: Calibration
    boresight: BoresightResult
    fit: RigidFit
    targets: TargetObservations
    known_ned_m: Float
    gnss: StaticGnss
    run_rpy_rad: Float
    run_sd_rad: Float
    run_names: list[str]
    attitude: AttitudeAverage | None
    rpy_nav_rad: Float
    cov_rpy_nav: Float
    nav_position_ned_m: Float
    residuals: TargetResiduals
    convergence_rad: float
    grid_check_max_m: float
    target_sd_m: float
    covariance_kind: str
    sources: dict[str, str] = field(default_factory=dict)
    products: dict[str, Path] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    lever_arm_check: LeverArmJoin | None = None
    static_scan: StaticScanCheck | None = None
    latency_bench: Any = None
    #: the camera mounting (:class:`mobilemap.photo.resection.CameraStation`, 11.3), if any
    camera: Any = None

    @property
    def failed_checks(self) -> list[str]:
        """The statistical cross-checks that failed: the target fit's chi-square test, the
        measured scanner lever arm against the station's."""
        out = []
        if not self.fit.chi2_passed():
            out.append(
                f"calibration: target fit sigma0 {math.sqrt(self.fit.sigma0_sq):.2f} fails the"
                f" chi-square test (p {self.fit.chi2_pvalue:.3g})"
            )
        j = self.lever_arm_check
        if j is not None and not j.passed():
            out.append(
                f"calibration: measured scanner lever arm and the station's differ (chi2"
                f" {j.chi2:.1f}, p {j.pvalue:.2g})"
            )
        return out

    def _lever_arm_check_line(self) -> str:
        j = self.lever_arm_check
        if j is None:
            return ""
        return (
            "measured scanner lever arm - station's: "
            + ", ".join(
                f"{d * 1e3:.1f} +/- {s * 1e3:.1f}"
                for d, s in zip(j.difference_m, j.sd_difference_m, strict=True)
            )
            + f" mm (chi2 {j.chi2:.2f}, 3 dof, p {j.pvalue:.3f})"
        )

    def report_markdown(self) -> str:
        """The validation report (tables 7.1, 7.2, fit statistics, calibration)."""
        from mobilemap.calib import report

        g = self.gnss
        sd = g.sd_ned_m * 1e3
        parts = [
            f"# Calibration of {self.project_dir.name or self.project_dir}",
            "",
            "Thesis 7.4. Boresight `R_s^b = (R_b^n)^T R_s^n`, lever arm "
            "`a^b = R_n^b (r_s - r_ant) + a_ant^b`; uncertainties are one sigma, propagated to "
            "first order.",
            "",
            "## Calibration",
            "",
            report.calibration_table(self.boresight, self.calibration),
            "",
            "Sources: " + ", ".join(f"{k}: {v}" for k, v in self.sources.items()) + ".",
            "",
            *(
                [
                    "The measured (tacheometer) scanner lever arm is joined to the station's "
                    "estimate, which checks it (7.4): " + self._lever_arm_check_line() + ".",
                    "",
                ]
                if self.lever_arm_check is not None
                else []
            ),
            "## Static AHRS attitude (table 7.1)",
            "",
        ]
        if self.attitude is not None:
            parts.append(
                report.attitude_table(
                    self.run_rpy_rad, self.run_sd_rad, self.attitude, run_names=self.run_names
                )
            )
        else:
            r = np.rad2deg(self.rpy_nav_rad)
            parts.append(f"attitude given: roll {r[0]:.4f}, pitch {r[1]:.4f}, yaw {r[2]:.4f} deg")
        sdr = np.rad2deg(np.sqrt(np.diag(self.cov_rpy_nav)))
        parts += [
            "",
            f"sd used for the boresight: roll {sdr[0]:.4f}, pitch {sdr[1]:.4f}, "
            f"yaw {sdr[2]:.4f} deg",
            "",
            "## Static GNSS",
            "",
            f"{g.n_used} of {g.n_total} epochs (quality {FixQuality(g.quality).name}) over "
            f"{g.duration_s:.0f} s; scatter N/E/D "
            f"{np.array2string(g.scatter_sd_m * 1e3, precision=1)}"
            f" mm, GST {np.array2string(g.gst_sd_m * 1e3, precision=1)} mm, effective sample size "
            f"{np.array2string(g.n_eff, precision=0)}; sd of the mean {sd[0]:.1f} / {sd[1]:.1f} / "
            f"{sd[2]:.1f} mm.",
            "",
            "## Target fit",
            "",
            report.fit_table(self.fit, target_sd_m=self.target_sd_m),
            "",
            f"Meridian convergence {math.degrees(self.convergence_rad):.4f} deg; the grid -> NED "
            f"conversion is exact (geodetic), it differs from enu2ned with the convergence by up "
            f"to {self.grid_check_max_m * 1e3:.1f} mm (scale factor).",
            "",
            "## Targets recomputed by eq. 7.10 (table 7.2)",
            "",
            report.residual_table(self.residuals, self.targets.target_id),
            "",
            (
                "The lever arm and boresight are joined to the measured lever arm, which carries "
                "information on the AHRS attitude error: these residuals (AHRS attitude, joined "
                "calibration) show that error times the target range, as table 7.2 does."
                if self.lever_arm_check is not None
                else "With the lever arm computed from the same station these residuals equal "
                "the fit's: they check the chain of frames, not the AHRS (whose error the "
                "boresight absorbs)."
            ),
        ]
        if self.latency_bench is not None:
            parts += ["", "## Scanner latency bench (7.5.4)", ""]
            parts += [f"- {line}" for line in self.latency_bench.summary_lines()]
        if self.static_scan is not None:
            parts += ["", "## Static scan: station against GNSS/AHRS (table 7.3)", ""]
            parts += self.static_scan.report_lines()
        if self.camera is not None:
            parts += ["", "## Camera (thesis 11.3)", ""] + [
                f"- {line}" for line in self.camera.summary_lines()
            ]
            parts += (
                ["- covariance (boresight rad; lever arm m):", "", "```"]
                + [" ".join(f"{v: .3e}" for v in row) for row in self.camera.result.cov6]
                + ["```"]
            )
        if self.warnings:
            parts += ["", "## Warnings", ""] + [f"- {w}" for w in self.warnings]
        return "\n".join(parts) + "\n"

    def summary_lines(self) -> list[str]:
        """Lines for the CLI."""
        c = self.calibration
        b = np.rad2deg(c.boresight_rad)
        sb = np.rad2deg(c.sd_boresight_rad)
        a = np.asarray(c.lever_arm_m) * 1e3
        sa = np.asarray(c.sd_lever_arm_m) * 1e3
        lines = [
            f"targets: {len(self.targets)}, fit RMS {self.fit.rms * 1e3:.2f} mm, sigma0 "
            f"{math.sqrt(self.fit.sigma0_sq):.2f} (chi2 p {self.fit.chi2_pvalue:.3f})",
            f"static GNSS: {self.gnss.n_used} epochs, sd of the mean "
            + "/".join(f"{v * 1e3:.1f}" for v in self.gnss.sd_ned_m)
            + " mm (N/E/D)",
            f"AHRS: {len(self.run_names)} static runs" if self.attitude else "AHRS: attitude given",
            f"boresight omega {b[0]:.4f} +/- {sb[0]:.4f}, phi {b[1]:.4f} +/- {sb[1]:.4f}, "
            f"kappa {b[2]:.4f} +/- {sb[2]:.4f} deg",
            "lever arm "
            + ", ".join(f"{v:.1f} +/- {s:.1f}" for v, s in zip(a, sa, strict=True))
            + " mm (body x y z)",
            f"target residuals (eq. 7.10) RMS 3D {self.residuals.rms_3d * 1e3:.1f} mm",
        ]
        if self.lever_arm_check is not None:
            lines.append(self._lever_arm_check_line())
        if self.static_scan is not None:
            lines.append(self.static_scan.summary())
        if self.latency_bench is not None:
            lines.append("latency bench: " + self.latency_bench.summary_lines()[0])
        if self.camera is not None:
            lines += self.camera.summary_lines()
        lines += [f"warning: {w}" for w in self.warnings]
        lines += [f"wrote {p}" for p in self.products.values()]
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (for ``--json``); angles in degrees, lengths in metres."""
        c = self.calibration
        return {
            "project_dir": str(self.project_dir),
            "boresight_deg": np.rad2deg(c.boresight_rad).tolist(),
            "sd_boresight_deg": np.rad2deg(c.sd_boresight_rad).tolist(),
            "lever_arm_m": list(c.lever_arm_m),
            "sd_lever_arm_m": list(c.sd_lever_arm_m),
            "antenna_lever_arm_m": list(c.antenna_lever_arm_m),
            "sd_antenna_lever_arm_m": list(c.sd_antenna_lever_arm_m),
            "scanner_latency_s": c.scanner_latency_s,
            "sd_scanner_latency_s": c.sd_scanner_latency_s,
            "cov_boresight_lever_arm": self.boresight.cov.tolist(),
            "n_targets": len(self.targets),
            "fit": {
                "rms_m": self.fit.rms,
                "sigma0": math.sqrt(self.fit.sigma0_sq),
                "chi2": self.fit.chi2_statistic,
                "dof": self.fit.dof,
                "chi2_pvalue": self.fit.chi2_pvalue,
                "covariance": self.covariance_kind,
                "target_sd_m": self.target_sd_m,
            },
            "residuals": [
                {"target": n, **{k: v for k, v in r.items() if k != "id"}}
                for n, r in zip(
                    [*self.targets.target_id, "RMS"], self.residuals.rows(), strict=True
                )
            ],
            "ahrs_runs": [
                {
                    "run": name,
                    "rpy_deg": np.rad2deg(self.run_rpy_rad[i]).tolist(),
                    "sd_deg": np.rad2deg(self.run_sd_rad[i]).tolist(),
                }
                for i, name in enumerate(self.run_names)
            ],
            "rpy_nav_deg": np.rad2deg(self.rpy_nav_rad).tolist(),
            "sd_rpy_nav_deg": np.rad2deg(np.sqrt(np.diag(self.cov_rpy_nav))).tolist(),
            "rejected_runs": [r.reason for r in self.attitude.rejected] if self.attitude else [],
            "gnss": {
                "lat_deg": math.degrees(self.gnss.lat_rad),
                "lon_deg": math.degrees(self.gnss.lon_rad),
                "h_m": self.gnss.h_m,
                "sd_ned_m": self.gnss.sd_ned_m.tolist(),
                "n_used": self.gnss.n_used,
                "n_eff": self.gnss.n_eff.tolist(),
            },
            "convergence_deg": math.degrees(self.convergence_rad),
            "sources": dict(self.sources),
            "lever_arm_check": None
            if self.lever_arm_check is None
            else {
                "station_lever_arm_m": self.lever_arm_check.station_lever_arm_m.tolist(),
                "measured_lever_arm_m": self.lever_arm_check.measured_lever_arm_m.tolist(),
                "difference_m": self.lever_arm_check.difference_m.tolist(),
                "sd_difference_m": self.lever_arm_check.sd_difference_m.tolist(),
                "chi2": self.lever_arm_check.chi2,
                "pvalue": self.lever_arm_check.pvalue,
            },
            "static_scan": None if self.static_scan is None else self.static_scan.to_dict(),
            "latency_bench": None if self.latency_bench is None else self.latency_bench.to_dict(),
            "warnings": list(self.warnings),
            "products": {k: str(v) for k, v in self.products.items()},
        }


@dataclass(frozen=True, eq=False)
class StaticScanCheck:
    """Table 7.3: a static scan georeferenced by the station and by GNSS/AHRS (7.4.1).

    Attributes
    ----------
    source : str
        The GX file.
    n_points : int
        Shots with a return compared (zero shots have no point).
    n_shots : int
        Shots in the file.
    attitude_source : str
        The AHRS run logged during the scan (found from the columns' times), or what was used.
    rpy_rad : ndarray of shape (3,), rad
        Attitude used for the GNSS/AHRS cloud.
    nav_position_ned_m : ndarray of shape (3,), m
        Navigation centre used (static GNSS during the scan, minus the antenna lever arm).
    offset : CloudOffset
        Rigid offset taking the GNSS/AHRS cloud onto the station's.
    sample_station_ned_m, sample_computed_ned_m : ndarray of shape (M, 3), m
        Every k-th point of both clouds (at most 20,000), for the figure.
    """

    source: str
    n_points: int
    n_shots: int
    attitude_source: str
    rpy_rad: Float
    nav_position_ned_m: Float
    offset: CloudOffset
    sample_station_ned_m: Float = field(default_factory=lambda: np.zeros((0, 3)))
    sample_computed_ned_m: Float = field(default_factory=lambda: np.zeros((0, 3)))

    def summary(self) -> str:
        o = self.offset
        return (
            f"static scan ({self.n_points} points, attitude of {self.attitude_source}): mean "
            "offset N/E/D "
            + "/".join(f"{v * 1e2:.1f}" for v in o.mean_offset_m)
            + f" cm, RMS {o.rms_before_m * 1e2:.1f} cm before and {o.rms_after_m * 1e3:.1f} mm "
            "after the rigid fit"
        )

    def report_lines(self) -> list[str]:
        o = self.offset
        ang = np.rad2deg(np.asarray(frames.wrap_angle(o.rotation_angles_rad), dtype=np.float64))
        return [
            f"{self.n_points} points of {self.source} (of {self.n_shots} shots, zero shots have "
            f"no point); the GNSS/AHRS cloud uses the attitude of {self.attitude_source}.",
            "",
            "| dT_N (cm) | dT_E (cm) | dT_D (cm) | RMS before (cm) | RMS after (mm) |",
            "|---|---|---|---|---|",
            "| "
            + " | ".join(f"{v * 1e2:.1f}" for v in o.mean_offset_m)
            + f" | {o.rms_before_m * 1e2:.1f} | {o.rms_after_m * 1e3:.1f} |",
            "",
            "Mean offset of the station's cloud minus the GNSS/AHRS one (NED of the station); "
            "the rigid fit's rotation is "
            + ", ".join(f"{v:.4f}" for v in ang)
            + " deg (omega, phi, kappa). The offset is the calibration's and the AHRS attitude's "
            "error as a mobile cloud would carry it at these ranges.",
        ]

    def to_dict(self) -> dict[str, Any]:
        o = self.offset
        return {
            "source": self.source,
            "n_points": self.n_points,
            "n_shots": self.n_shots,
            "attitude_source": self.attitude_source,
            "rpy_deg": np.rad2deg(self.rpy_rad).tolist(),
            "mean_offset_m": o.mean_offset_m.tolist(),
            "translation_m": o.translation_m.tolist(),
            "rotation_deg": np.rad2deg(o.rotation_angles_rad).tolist(),
            "rms_before_m": o.rms_before_m,
            "rms_after_m": o.rms_after_m,
        }
