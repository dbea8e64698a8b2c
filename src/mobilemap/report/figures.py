"""The report's figures (matplotlib, drawn off screen): each function takes arrays or containers
and returns a :class:`matplotlib.figure.Figure`; :func:`mobilemap.report.html.fig_html` inlines it.

- :func:`plan_quality`: the trajectory in plan coloured by GNSS quality, outages marked;
- :func:`trajectory_states`: position and attitude against time with their +/- 2 sigma;
- :func:`trajectory_sigmas`: their sigma against time (thesis figs. 10.12-10.13);
- :func:`trajectory_errors`: on a simulated project, the errors against the truth and 2 sigma;
- :func:`cloud_map`: a plan map of the points coloured by a value (sigma_3d: fig. 10.14);
- :func:`density_map`: points per square metre in plan;
- :func:`shares_bars`: each error source's share of sigma_3d (fig. 9.8);
- :func:`error_vs_sigma`: on a simulated project, the true error against sigma_3d and the
  normalised error's distribution;
- :func:`shot_sd`: the shots' time sd against time, pauses shaded.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from mobilemap.trajectory.plot import QUALITY_CLASSES

__all__ = [
    "cloud_map",
    "density_map",
    "error_vs_sigma",
    "plan_quality",
    "shares_bars",
    "shot_sd",
    "trajectory_errors",
    "trajectory_sigmas",
    "trajectory_states",
]

_OUTAGE = "tab:purple"


def _origin(xy_m: np.ndarray) -> np.ndarray:
    """A round origin near the data's centre for the plan axes' labels, m."""
    return np.asarray(np.round(np.nanmean(np.asarray(xy_m, float), axis=0), -1), dtype=float)


def _shade(ax: Any, spans: Sequence[tuple[float, float]], t0: float, label: str) -> None:
    for k, (a, b) in enumerate(spans):
        ax.axvspan(a - t0, b - t0, color=_OUTAGE, alpha=0.15, lw=0, label=label if k == 0 else None)


def plan_quality(
    xy_m: np.ndarray,
    quality: np.ndarray,
    t_gps_s: np.ndarray,
    outages: Sequence[tuple[float, float]],
    *,
    crs_label: str,
) -> Figure:
    """The trajectory in plan (output CRS), each epoch coloured by its GNSS quality class."""
    fig = Figure(figsize=(9.5, 6.0), layout="constrained")
    ax = fig.add_subplot()
    o = _origin(xy_m)
    x, y = xy_m[:, 0] - o[0], xy_m[:, 1] - o[1]
    ax.plot(x, y, "-", color="0.75", lw=0.8, zorder=1)
    for k, (label, colour) in enumerate(QUALITY_CLASSES):
        s = quality == k
        if s.any():
            ax.plot(x[s], y[s], ".", ms=3, color=colour, label=f"{label} ({int(s.sum())} epochs)")
    inside = np.zeros(t_gps_s.size, bool)
    for a, b in outages:
        inside |= (t_gps_s >= a) & (t_gps_s <= b)
    if inside.any():
        ax.plot(
            np.where(inside, x, np.nan),
            np.where(inside, y, np.nan),
            "-",
            color=_OUTAGE,
            lw=4,
            alpha=0.45,
            label=f"GNSS outage ({len(outages)})",
        )
    ax.plot(x[:1], y[:1], "k^", ms=7, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x - {o[0]:.0f} [m]")
    ax.set_ylabel(f"y - {o[1]:.0f} [m]")
    ax.set_title(f"trajectory in plan ({crs_label}), coloured by GNSS quality", fontsize=10)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(fontsize=8, loc="best", markerscale=2)
    return fig


def trajectory_states(
    t_gps_s: np.ndarray,
    ned_m: np.ndarray,
    rpy_rad: np.ndarray,
    sd_pos_ned_m: np.ndarray,
    sd_rpy_rad: np.ndarray,
    outages: Sequence[tuple[float, float]],
    *,
    method: str = "",
) -> Figure:
    """Position (north, east, up about the first epoch) and attitude against time, each with
    its +/- 2 sigma band (shaded; thin where the filter is sure)."""
    fig = Figure(figsize=(11, 8.5), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True)
    t0 = float(t_gps_s[0])
    tt = t_gps_s - t0
    pos = [ned_m[:, 0], ned_m[:, 1], -ned_m[:, 2]]
    att = [np.degrees(np.unwrap(rpy_rad[:, k])) for k in range(3)]
    sd_att = np.degrees(sd_rpy_rad)
    labels = (("north [m]", "east [m]", "up [m]"), ("roll [deg]", "pitch [deg]", "yaw [deg]"))
    for k in range(3):
        for col, (v, sd) in enumerate(((pos[k], sd_pos_ned_m[:, k]), (att[k], sd_att[:, k]))):
            ax = axs[k, col]
            ax.fill_between(tt, v - 2 * sd, v + 2 * sd, color="tab:blue", alpha=0.3, lw=0)
            ax.plot(tt, v, "-", color="k", lw=0.8)
            _shade(ax, outages, t0, "GNSS outage")
            ax.set_ylabel(labels[col][k])
            ax.grid(True, lw=0.4, alpha=0.5)
    axs[0, 0].set_title("position about the first epoch, +/- 2 sigma", fontsize=10)
    axs[0, 1].set_title("attitude, +/- 2 sigma", fontsize=10)
    for col in range(2):
        axs[2, col].set_xlabel(f"t - {t0:.1f} [s, GPS]")
    fig.suptitle(f"trajectory {method} against time", fontsize=11)
    return fig


def trajectory_sigmas(
    t_gps_s: np.ndarray,
    sd_pos_ned_m: np.ndarray,
    sd_rpy_rad: np.ndarray,
    outages: Sequence[tuple[float, float]],
    *,
    method: str = "",
) -> Figure:
    """The filter's sigma against time: position (N, E, D), roll and pitch (thesis fig. 10.12),
    yaw (fig. 10.13), GNSS outages shaded."""
    fig = Figure(figsize=(11, 8.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    t0 = float(t_gps_s[0])
    tt = t_gps_s - t0
    sd_att = np.degrees(sd_rpy_rad)
    for k, lab in enumerate(("north", "east", "down")):
        axs[0].plot(tt, sd_pos_ned_m[:, k], lw=1.0, label=lab)
    axs[0].set_ylabel("position sigma [m]")
    axs[0].set_title("position sigma", fontsize=10)
    for k, lab in enumerate(("roll", "pitch")):
        axs[1].plot(tt, sd_att[:, k], lw=1.0, label=lab)
    axs[1].set_ylabel("sigma [deg]")
    axs[1].set_title("roll and pitch sigma (fig. 10.12)", fontsize=10)
    axs[2].plot(tt, sd_att[:, 2], lw=1.0, color="tab:green", label="yaw")
    axs[2].set_ylabel("sigma [deg]")
    axs[2].set_title("yaw sigma (fig. 10.13)", fontsize=10)
    for ax in axs:
        _shade(ax, outages, t0, "GNSS outage")
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(fontsize=8, loc="upper left")
    axs[2].set_xlabel(f"t - {t0:.1f} [s, GPS]")
    fig.suptitle(f"trajectory {method}: the stated uncertainty against time", fontsize=11)
    return fig


def trajectory_errors(
    t_err_s: np.ndarray,
    err_pos_ned_m: np.ndarray,
    err_rpy_rad: np.ndarray,
    t_gps_s: np.ndarray,
    sd_pos_ned_m: np.ndarray,
    sd_rpy_rad: np.ndarray,
    outages: Sequence[tuple[float, float]],
    *,
    method: str = "",
) -> Figure:
    """On a simulated project: the errors against the truth inside the filter's +/- 2 sigma."""
    fig = Figure(figsize=(11, 9.5), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True)
    t0 = float(t_gps_s[0])
    names = (("north", "east", "down"), ("roll", "pitch", "yaw"))
    for col in range(2):
        sd = sd_pos_ned_m if col == 0 else np.degrees(sd_rpy_rad)
        err = err_pos_ned_m if col == 0 else np.degrees(err_rpy_rad)
        unit = "m" if col == 0 else "deg"
        for k in range(3):
            ax = axs[k, col]
            sd_e = np.interp(t_err_s, t_gps_s, sd[:, k])
            te = t_err_s - t0
            ax.fill_between(
                te, -2 * sd_e, 2 * sd_e, color="tab:blue", alpha=0.2, lw=0, label="+/- 2 sigma"
            )
            ax.plot(te, err[:, k], "-", color="k", lw=0.8, label="error vs truth")
            fin = np.abs(err[:, k][np.isfinite(err[:, k])])
            if fin.size:
                lim = 1.2 * max(float(fin.max()), float(np.nanmedian(2 * sd_e)))
                ax.set_ylim(-lim, lim)
            _shade(ax, outages, t0, "GNSS outage")
            ax.set_ylabel(f"{names[col][k]} [{unit}]")
            ax.grid(True, lw=0.4, alpha=0.5)
        axs[0, col].set_title(
            ("position" if col == 0 else "attitude") + " error and 2 sigma", fontsize=10
        )
        axs[2, col].set_xlabel(f"t - {t0:.1f} [s, GPS]")
    axs[0, 0].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"trajectory {method}: errors against the truth beside its sigma", fontsize=11)
    return fig


def cloud_map(
    xy_m: np.ndarray, value: np.ndarray, *, label: str, title: str, log: bool = False
) -> Figure:
    """Plan map of points coloured by ``value`` (2-98 % range)."""
    from matplotlib.colors import LogNorm, Normalize

    fig = Figure(figsize=(10, 6.0), layout="constrained")
    ax = fig.add_subplot()
    o = _origin(xy_m)
    v = np.asarray(value, float)
    fin = np.isfinite(v)
    lo, hi = np.percentile(v[fin], [2, 98]) if fin.any() else (0.0, 1.0)
    norm = LogNorm(max(lo, 1e-6), max(hi, lo * 1.01, 2e-6)) if log else Normalize(lo, hi)
    order = np.argsort(v)  # the largest drawn last: visible
    sc = ax.scatter(
        xy_m[order, 0] - o[0],
        xy_m[order, 1] - o[1],
        c=v[order],
        s=0.6,
        cmap="viridis",
        norm=norm,
        linewidths=0,
        rasterized=True,
    )
    fig.colorbar(sc, ax=ax, label=label, shrink=0.85)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x - {o[0]:.0f} [m]")
    ax.set_ylabel(f"y - {o[1]:.0f} [m]")
    ax.set_title(title, fontsize=10)
    return fig


def density_map(xy_m: np.ndarray, *, cell_m: float = 1.0, scale: float = 1.0) -> Figure:
    """Points per square metre in plan, on cells of ``cell_m`` (``scale``: file points per
    point drawn, when the points are a sample)."""
    from matplotlib.colors import LogNorm

    fig = Figure(figsize=(10, 6.0), layout="constrained")
    ax = fig.add_subplot()
    o = _origin(xy_m)
    x, y = xy_m[:, 0] - o[0], xy_m[:, 1] - o[1]
    nx = max(1, int(np.ceil((x.max() - x.min()) / cell_m)))
    ny = max(1, int(np.ceil((y.max() - y.min()) / cell_m)))
    h, xe, ye = np.histogram2d(x, y, bins=(min(nx, 2000), min(ny, 2000)))
    area = (xe[1] - xe[0]) * (ye[1] - ye[0])
    d = np.where(h > 0, h * scale / area, np.nan)
    im = ax.pcolormesh(xe, ye, d.T, cmap="magma", norm=LogNorm(), rasterized=True)
    fig.colorbar(im, ax=ax, label="points / m²", shrink=0.85)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x - {o[0]:.0f} [m]")
    ax.set_ylabel(f"y - {o[1]:.0f} [m]")
    ax.set_title(f"point density in plan ({xe[1] - xe[0]:.2f} m cells)", fontsize=10)
    return fig


def shares_bars(names: Sequence[str], rms_m: np.ndarray, sigma_3d_rms_m: float) -> Figure:
    """Each source's RMS share of the points' uncertainty, against the RMS sigma_3d."""
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    ax = fig.add_subplot()
    y = np.arange(len(names))
    ax.barh(y, np.asarray(rms_m) * 1e3, color="tab:blue")
    ax.axvline(sigma_3d_rms_m * 1e3, color="k", lw=1, ls="--", label="rms sigma_3d")
    ax.set_yticks(y, list(names))
    ax.invert_yaxis()
    ax.set_xlabel("rms share over the points [mm]")
    ax.set_title("share of each error source in the points' sigma_3d (fig. 9.8)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, axis="x", lw=0.4, alpha=0.5)
    return fig


def error_vs_sigma(err_m: np.ndarray, sigma_3d_m: np.ndarray, maha2: np.ndarray) -> Figure:
    """True 3D error against the stated sigma_3d, and the squared Mahalanobis distance's
    distribution against chi-square with 3 degrees of freedom."""
    from scipy import stats

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    a, b = fig.subplots(1, 2)
    ok = np.isfinite(err_m) & np.isfinite(sigma_3d_m)
    a.hexbin(sigma_3d_m[ok] * 1e3, err_m[ok] * 1e3, gridsize=60, bins="log", cmap="Blues", mincnt=1)
    m = float(np.nanpercentile(sigma_3d_m[ok], 99)) * 1e3 if ok.any() else 1.0
    a.plot([0, m], [0, m], "k--", lw=1, label="error = sigma_3d")
    a.set_xlabel("stated sigma_3d [mm]")
    a.set_ylabel("true 3D error [mm]")
    a.set_title("error against truth beside the stated uncertainty", fontsize=10)
    a.legend(fontsize=8)
    q = maha2[np.isfinite(maha2)]
    if q.size:
        hi = float(np.percentile(q, 99.5))
        b.hist(q, bins=80, range=(0, hi), density=True, color="tab:blue", alpha=0.7, label="points")
        xs = np.linspace(0, hi, 200)
        b.plot(xs, stats.chi2.pdf(xs, 3), "k-", lw=1, label="chi-square, 3 dof")
    b.set_xlabel("squared Mahalanobis distance of the error")
    b.set_title("normalised errors (honest covariance: mean 3)", fontsize=10)
    b.legend(fontsize=8)
    return fig


def shot_sd(
    t_gps_s: np.ndarray, sd_t_s: np.ndarray, pauses: Sequence[tuple[float, float]]
) -> Figure:
    """The shots' time sd against time (every shot, decimated for drawing), pauses shaded."""
    fig = Figure(figsize=(10, 3.4), layout="constrained")
    ax = fig.add_subplot()
    ok = np.isfinite(t_gps_s) & np.isfinite(sd_t_s)
    t, s = t_gps_s[ok], sd_t_s[ok]
    step = max(1, t.size // 50000)
    t0 = float(t[0]) if t.size else 0.0
    ax.plot(t[::step] - t0, s[::step] * 1e3, ".", ms=1, color="tab:blue", label="shot time sd")
    for k, (a, b) in enumerate(pauses):
        ax.axvspan(
            a - t0, b - t0, color="tab:red", alpha=0.2, lw=0, label="pause" if k == 0 else None
        )
    ax.set_xlabel(f"t - {t0:.1f} [s, GPS]")
    ax.set_ylabel("sd of the shot time [ms]")
    ax.set_title("uncertainty of every shot's time stamp", fontsize=10)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(fontsize=8, loc="upper right", markerscale=6)
    return fig
