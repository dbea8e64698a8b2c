"""Validation report of a calibration (thesis 7.4, tables 7.1 and 7.2) as text, and its plot.

Everything here takes estimator results and arrays and returns strings or a matplotlib figure;
nothing opens a file (the pipeline step writes them). Tables are Markdown, angles in degrees and
lengths in millimetres at this edge.

- :func:`attitude_table`: table 7.1, the mean and sd of every static AHRS run and their
  weighted mean with its internal and external sd, rejected values marked.
- :func:`residual_table`: table 7.2, "known - computed" target residuals dE, dN, dU, 3D and RMS
  after the recomputation by eq. 7.10.
- :func:`fit_table`: statistics of the rigid target fit (sigma0, chi-square test, RMS).
- :func:`calibration_table`: the boresight and lever arms with their one-sigma.
- :func:`plot_calibration`: residuals per target, AHRS runs and their mean, targets in plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobilemap.calib.attitude_average import ANGLE_NAMES, AttitudeAverage
from mobilemap.calib.boresight import BoresightResult
from mobilemap.calib.rigid import RigidFit
from mobilemap.calib.validation import TargetResiduals
from mobilemap.records import Calibration

__all__ = [
    "attitude_table",
    "calibration_table",
    "fit_table",
    "plot_calibration",
    "residual_table",
]


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = [_row(header), _row(["---:"] * len(header))]
    lines += [_row(r) for r in rows]
    return "\n".join(lines)


def attitude_table(
    run_rpy_rad: ArrayLike,
    run_sd_rad: ArrayLike,
    average: AttitudeAverage,
    *,
    run_names: Sequence[str] | None = None,
) -> str:
    """Table 7.1: per-run mean and sd of roll, pitch, yaw, then the weighted mean.

    Parameters
    ----------
    run_rpy_rad, run_sd_rad : array_like of shape (K, 3), rad
        Mean attitude of each static run and its sd (what entered the average).
    average : AttitudeAverage
    run_names : sequence of K str, optional
        Labels of the runs (default 1..K). Values left out of the mean are marked ``*``.
    """
    x = np.rad2deg(np.asarray(run_rpy_rad, dtype=np.float64))
    s = np.rad2deg(np.asarray(run_sd_rad, dtype=np.float64))
    names = [str(i + 1) for i in range(x.shape[0])] if run_names is None else list(run_names)
    header = ["run"]
    for a in ANGLE_NAMES:
        header += [f"{a} deg", "sd deg"]
    rows = []
    for i in range(x.shape[0]):
        r = [names[i]]
        for j in range(3):
            mark = "" if average.used[i, j] else " *"
            r += [f"{x[i, j]:.4f}{mark}", f"{s[i, j]:.4f}"]
        rows.append(r)
    mean, sd_i, sd_e = (
        average.mean_deg,
        average.sd_mean_deg,
        np.rad2deg(average.sd_mean_external_rad),
    )
    rows.append(
        [f"weighted mean ({average.weighting})"]
        + [c for j in range(3) for c in (f"{mean[j]:.4f}", f"{sd_i[j]:.4f}")]
    )
    rows.append(
        ["sd of the mean, external"] + [c for j in range(3) for c in ("", f"{sd_e[j]:.4f}")]
    )
    text = _table(header, rows)
    if average.rejected:
        text += "\n\n" + "\n".join(f"\\* {r.reason}" for r in average.rejected)
    return text


def residual_table(res: TargetResiduals, target_names: Sequence[str] | None = None) -> str:
    """Table 7.2: "known - computed" per target, mm, with the RMS row."""
    names = [str(int(i)) for i in res.target_id] if target_names is None else list(target_names)
    d = res.d_enu * 1e3
    rows = [
        [names[i], f"{d[i, 0]:.1f}", f"{d[i, 1]:.1f}", f"{d[i, 2]:.1f}", f"{res.d_3d[i] * 1e3:.1f}"]
        for i in range(d.shape[0])
    ]
    r = res.rms_enu * 1e3
    rows.append(["RMS", f"{r[0]:.1f}", f"{r[1]:.1f}", f"{r[2]:.1f}", f"{res.rms_3d * 1e3:.1f}"])
    return _table(["target", "dE mm", "dN mm", "dU mm", "3D mm"], rows)


def fit_table(fit: RigidFit, *, target_sd_m: float) -> str:
    """Statistics of the rigid target fit (scanner frame -> local NED)."""
    chi2 = fit.chi2_statistic
    rows = [
        ["a priori sd of a target coordinate", f"{target_sd_m * 1e3:.2f} mm"],
        ["degrees of freedom", f"{fit.dof}"],
        ["sigma0 (a posteriori / a priori)", f"{np.sqrt(fit.sigma0_sq):.3f}"],
        ["chi-square v'Pv", f"{chi2:.2f}"],
        [
            "two-sided p-value",
            f"{fit.chi2_pvalue:.3f} ({'passed' if fit.chi2_passed() else 'FAILED'} at 5 %)",
        ],
        ["RMS 3D residual", f"{fit.rms * 1e3:.2f} mm"],
        ["max 3D residual", f"{float(np.max(fit.residual_norm)) * 1e3:.2f} mm"],
    ]
    return _table(["target fit", "value"], rows)


def calibration_table(bres: BoresightResult, cal: Calibration) -> str:
    """Boresight (omega, phi, kappa) and lever arms with one-sigma, and the latency."""
    b = np.rad2deg(bres.boresight_rad)
    sb = np.rad2deg(bres.sd_boresight_rad)
    rows = [
        [n, f"{b[i]:.4f} deg", f"{sb[i]:.4f} deg"] for i, n in enumerate(("omega", "phi", "kappa"))
    ]
    for name, v, s in (
        ("lever arm", cal.lever_arm_m, cal.sd_lever_arm_m),
        ("antenna lever arm", cal.antenna_lever_arm_m, cal.sd_antenna_lever_arm_m),
    ):
        for i, ax in enumerate("xyz"):
            rows.append([f"{name} {ax}", f"{v[i] * 1e3:.1f} mm", f"{s[i] * 1e3:.1f} mm"])
    rows.append(
        [
            "scanner latency",
            f"{cal.scanner_latency_s * 1e3:.2f} ms",
            f"{cal.sd_scanner_latency_s * 1e3:.2f} ms",
        ]
    )
    return _table(["parameter", "value", "sd"], rows)


def plot_calibration(
    res: TargetResiduals,
    target_names: Sequence[str],
    known_ned: ArrayLike,
    scanner_centre_ned: ArrayLike,
    run_rpy_rad: ArrayLike,
    run_sd_rad: ArrayLike,
    average: AttitudeAverage | None,
) -> Any:
    """Figure: target residuals, static AHRS runs with their weighted mean, targets in plan.

    With ``average`` None (attitude not from AHRS runs) the bottom row is left out.

    Returns
    -------
    matplotlib.figure.Figure (not saved; ``fig.savefig(path)``).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 7.5 if average is not None else 4.0), layout="constrained")
    gs = fig.add_gridspec(2 if average is not None else 1, 3)
    ax = fig.add_subplot(gs[0, :2])
    d = res.d_enu * 1e3
    idx = np.arange(d.shape[0])
    for j, (lab, off) in enumerate((("dE", -0.25), ("dN", 0.0), ("dU", 0.25))):
        ax.bar(idx + off, d[:, j], width=0.25, label=lab)
    ax.set_xticks(idx, list(target_names))
    ax.set_ylabel("known - computed, mm")
    ax.set_title(f"target residuals (eq. 7.10), RMS 3D {res.rms_3d * 1e3:.1f} mm")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.legend()

    axp = fig.add_subplot(gs[0, 2])
    k = np.asarray(known_ned, dtype=np.float64)
    c = np.asarray(scanner_centre_ned, dtype=np.float64)
    axp.plot(k[:, 1], k[:, 0], "o", label="targets")
    for name, p in zip(target_names, k, strict=True):
        axp.annotate(name, (p[1], p[0]), fontsize=8)
    axp.plot(c[1], c[0], "k^", label="scanner")
    axp.set_xlabel("east, m")
    axp.set_ylabel("north, m")
    axp.set_aspect("equal", adjustable="datalim")
    axp.set_title("station (local NED)")
    axp.legend(fontsize=8)

    fig.suptitle("calibration (thesis 7.4)")
    if average is None:
        return fig
    x = np.rad2deg(np.asarray(run_rpy_rad, dtype=np.float64))
    s = np.rad2deg(np.asarray(run_sd_rad, dtype=np.float64))
    runs = np.arange(1, x.shape[0] + 1)
    for j in range(3):
        a = fig.add_subplot(gs[1, j])
        a.errorbar(runs, x[:, j], yerr=s[:, j], fmt="o", capsize=3, label="runs")
        m = float(average.mean_deg[j])
        sd = float(np.rad2deg(average.cov("conservative")[j, j] ** 0.5))
        a.axhline(m, color="C3", label="weighted mean")
        a.axhspan(m - sd, m + sd, color="C3", alpha=0.2)
        a.set_xticks(runs)
        a.set_xlabel("static AHRS run")
        a.set_ylabel(f"{ANGLE_NAMES[j]}, deg")
        if j == 0:
            a.legend(fontsize=8)
    return fig


def plot_static_scan(
    station_ned: ArrayLike, computed_ned: ArrayLike, *, title: str = "", max_points: int = 20000
) -> Any:
    """Figure 7.7: a static scan by the station (black) and by GNSS/AHRS (red), and their gap.

    Parameters
    ----------
    station_ned, computed_ned : array_like of shape (N, 3), m
        The same shots, matched row by row, in the station's NED frame.
    title : str
    max_points : int
        At most this many points drawn (every k-th).

    Returns
    -------
    matplotlib.figure.Figure (not saved).
    """
    from matplotlib.figure import Figure

    a = np.asarray(station_ned, dtype=np.float64)
    b = np.asarray(computed_ned, dtype=np.float64)
    step = max(1, a.shape[0] // max(max_points, 1))
    a, b = a[::step], b[::step]
    fig = Figure(figsize=(12, 5), layout="constrained")
    ax1 = fig.add_subplot(1, 2, 1)
    ax2 = fig.add_subplot(1, 2, 2)
    for p, c, lab in ((a, "k", "station (targets)"), (b, "tab:red", "GNSS/AHRS (eq. 7.10)")):
        ax1.plot(p[:, 1], p[:, 0], ".", ms=0.6, color=c, label=lab)
    ax1.set_xlabel("east, m")
    ax1.set_ylabel("north, m")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.set_title("plan")
    # the separation of matched points grows with range when the attitude differs
    rng = np.linalg.norm(a, axis=1)
    sep = np.linalg.norm(a - b, axis=1) * 1e2
    ax2.plot(rng, sep, ".", ms=0.8, color="tab:red")
    ax2.set_xlabel("distance from the station origin, m")
    ax2.set_ylabel("station - GNSS/AHRS, cm")
    ax2.set_title("separation of the same shots")
    ax2.set_ylim(bottom=0.0)
    ax1.legend(markerscale=15, loc="best")
    if title:
        fig.suptitle(title)
    return fig
