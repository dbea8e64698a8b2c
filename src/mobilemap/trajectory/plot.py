"""A figure comparing trajectories: track, position and attitude errors, GNSS quality, outages.

The errors are those of :func:`mobilemap.trajectory.evaluate.errors_vs_truth` (the reference is
interpolated onto each estimate's epochs inside the common span: linearly in NED for the
position, on SO(3) for the attitude; attitude differences wrapped). Without a truth the first
estimate is the reference and the panels show differences to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.records import FixQuality, GnssFixes, Trajectory
from mobilemap.trajectory.evaluate import errors_vs_truth

__all__ = ["QUALITY_CLASSES", "gnss_quality_class", "plot_trajectory_comparison"]

# GNSS quality classes of the strip, with their colours (fixed / float / single / none).
QUALITY_CLASSES: tuple[tuple[str, str], ...] = (
    ("fixed", "tab:green"),
    ("float", "tab:orange"),
    ("single", "tab:red"),
    ("none", "0.55"),
)
_FIXED, _FLOAT, _SINGLE, _NONE = range(4)
_OUTAGE_COLOUR = "tab:purple"
# method colours: the tab10 cycle without its grey, black being the truth
_METHOD_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
)


def gnss_quality_class(gnss: GnssFixes) -> np.ndarray:
    """Class of every fix for the quality strip: 0 fixed, 1 float, 2 single, 3 none.

    Code solutions (single, DGPS, PPS) and manual/simulation fixes count as "single" (no
    carrier-phase claim); invalid, dead-reckoning fixes and fixes without a position as "none".

    Returns
    -------
    ndarray of shape (N,), int8, indices into :data:`QUALITY_CLASSES`.
    """
    q = np.asarray(gnss.quality, dtype=np.int64)
    cls = np.full(q.shape, _SINGLE, dtype=np.int8)
    cls[q == FixQuality.RTK_FIXED] = _FIXED
    cls[q == FixQuality.RTK_FLOAT] = _FLOAT
    none = (q == FixQuality.INVALID) | (q == FixQuality.DEAD_RECKONING)
    none |= ~(np.isfinite(gnss.lat_rad) & np.isfinite(gnss.lon_rad))
    cls[none] = _NONE
    return cls


def _quality_runs(gnss: GnssFixes) -> list[tuple[int, float, float]]:
    """Runs ``(class, start, end)`` (GPS s) of equal quality; gaps longer than 2.5 fix periods
    between fixes are "none" (no solution logged)."""
    t = gnss.t_gps_s
    if t.size == 0:
        return []
    cls = gnss_quality_class(gnss).astype(np.int64)
    dt = np.diff(t)
    period = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 1.0
    # each fix stands for [t_i, t_i + period) unless the next one comes sooner
    end = np.minimum(np.append(t[1:], t[-1] + period), t + period)
    gaps = np.flatnonzero(dt > 2.5 * period)
    starts = np.concatenate([t, end[gaps]])
    ends = np.concatenate([end, t[gaps + 1]])
    kinds = np.concatenate([cls, np.full(gaps.size, _NONE)])
    order = np.argsort(starts, kind="stable")
    starts, ends, kinds = starts[order], ends[order], kinds[order]
    # merge consecutive pieces of one class into one bar
    brk = np.flatnonzero(np.diff(kinds) != 0) + 1
    first = np.concatenate([[0], brk])
    last = np.concatenate([brk, [kinds.size]]) - 1
    return [
        (int(kinds[i]), float(starts[i]), float(ends[j]))
        for i, j in zip(first.tolist(), last.tolist(), strict=True)
    ]


def _stride(n: int, max_points: int) -> slice:
    return slice(None, None, max(1, -(-n // max_points)))


def _break_gaps(t: np.ndarray, *ys: np.ndarray) -> list[np.ndarray]:
    """``[t, *ys]`` with a NaN inserted inside every time gap longer than 5 median steps, so
    that lines and bands are not drawn across epochs missing from a trajectory."""
    if t.size < 3:
        return [t, *ys]
    dt = np.diff(t)
    gaps = np.flatnonzero(dt > 5.0 * np.median(dt)) + 1
    return [np.insert(np.asarray(a, dtype=float), gaps, np.nan) for a in (t, *ys)]


def _sigmas(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(horizontal sqrt(var_n + var_e), per-axis sqrt(diag)) of (N, 3, 3) covariances."""
    d = np.diagonal(cov, axis1=1, axis2=2)
    with np.errstate(invalid="ignore"):
        return np.sqrt(d[:, 0] + d[:, 1]), np.sqrt(d)


def plot_trajectory_comparison(
    estimates: dict[str, Trajectory],
    truth: Trajectory | None,
    *,
    outages: Sequence[tuple[float, float]] = (),
    gnss: GnssFixes | None = None,
    path_png: str | Path,
    title: str | None = None,
    max_points: int = 20000,
) -> Path:
    """Write a PNG comparing trajectory estimates with a truth (or with the first estimate).

    Panels, top to bottom: horizontal track in local north/east metres about the first epoch of
    the reference (truth in black, one colour per method, GNSS fixes coloured by quality);
    horizontal error ``|d_NE|`` with the band ``[0, 2 sigma_h]``, ``sigma_h = sqrt(var_n +
    var_e)`` from ``cov_pos_ned_m2``; vertical error (up positive) with +/- 2 sigma; roll, pitch
    and yaw errors in degrees with +/- 2 sigma from ``cov_rpy_rad2``; a strip of the GNSS
    quality (fixed / float / single / none). GNSS outages are shaded on every time panel.

    Parameters
    ----------
    estimates : dict name -> Trajectory
        At least one; the names label the legend (insertion order fixes the colours).
    truth : Trajectory or None
        Reference trajectory (covariances unused). ``None``: errors are differences to the
        first estimate, with each estimate's own 2 sigma bands (the first one's dashed).
    outages : sequence of (start, end) GPS times, s
        GNSS outage intervals to shade.
    gnss : GnssFixes, optional
        Fixes for the quality strip and the track.
    path_png : path
        Output file (its folder is created).
    title : str, optional
        Figure title (default: the methods compared).
    max_points : int
        Longer series are decimated by a constant stride for drawing (not for the errors).

    Returns
    -------
    Path of the PNG written.

    Raises
    ------
    ValidationError
        ``estimates`` empty or an estimate without epochs.
    """
    from matplotlib.figure import Figure

    if not estimates:
        raise ValidationError("plot_trajectory_comparison: no estimate given, expected >= 1")
    for name, est in estimates.items():
        if len(est) == 0:
            raise ValidationError(f"estimate {name!r} has no epoch, expected >= 1")
    names = list(estimates)
    colours = {n: _METHOD_COLOURS[i % len(_METHOD_COLOURS)] for i, n in enumerate(names)}
    ref = truth if truth is not None and len(truth) else estimates[names[0]]
    ref_name = "truth" if ref is truth else names[0]
    lat0, lon0, h0 = float(ref.lat_rad[0]), float(ref.lon_rad[0]), float(ref.h_m[0])
    t0 = min(float(e.t_gps_s[0]) for e in estimates.values())

    fig = Figure(figsize=(12, 19), dpi=100, layout="constrained")
    gs = fig.add_gridspec(7, 1, height_ratios=[4.5, 2.0, 2.0, 2.0, 2.0, 2.0, 0.55])
    ax_trk = fig.add_subplot(gs[0])
    ax_h = fig.add_subplot(gs[1])
    axs_t = [ax_h] + [fig.add_subplot(gs[k], sharex=ax_h) for k in range(2, 7)]
    ax_v, ax_r, ax_p, ax_y, ax_q = axs_t[1:]

    # --- track --------------------------------------------------------------------------------
    def ne(tr: Trajectory | GnssFixes) -> tuple[np.ndarray, np.ndarray]:
        n, e, _ = frames.geodetic2ned(tr.lat_rad, tr.lon_rad, tr.h_m, lat0, lon0, h0)
        return np.asarray(n), np.asarray(e)

    if gnss is not None and len(gnss):
        gn, ge = ne(gnss)
        gcls = gnss_quality_class(gnss)
        for k, (label, colour) in enumerate(QUALITY_CLASSES[:3]):
            sel = np.flatnonzero(gcls == k)[_stride(int(np.sum(gcls == k)), max_points)]
            if sel.size:
                ax_trk.plot(
                    ge[sel],
                    gn[sel],
                    ".",
                    ms=2.5,
                    color=colour,
                    alpha=0.6,
                    zorder=1,
                    label=f"GNSS {label} (antenna)",
                )
    if truth is not None and len(truth):
        s = _stride(len(truth), max_points)
        tn, te = ne(truth)
        ax_trk.plot(te[s], tn[s], "-", color="k", lw=2.2, label="truth", zorder=2)
    for name in names:
        est = estimates[name]
        s = _stride(len(est), max_points)
        en, ee = ne(est)
        _, ee_b, en_b = _break_gaps(est.t_gps_s[s], ee[s], en[s])
        ax_trk.plot(ee_b, en_b, "-", color=colours[name], lw=1.1, label=name, zorder=3)
        ax_trk.plot(ee[0], en[0], "o", color=colours[name], ms=5, zorder=4)
        if outages:
            # the estimate's track inside outages, thicker: where it drifts unaided
            inside = np.zeros(len(est), dtype=bool)
            for oa, ob in outages:
                inside |= (est.t_gps_s >= oa) & (est.t_gps_s <= ob)
            ee_o = np.where(inside, ee, np.nan)[s]
            en_o = np.where(inside, en, np.nan)[s]
            ax_trk.plot(ee_o, en_o, "-", color=colours[name], lw=3.5, alpha=0.5, zorder=3)
    ax_trk.set_aspect("equal", adjustable="datalim")
    ax_trk.set_xlabel("east [m]")
    ax_trk.set_ylabel("north [m]")
    ax_trk.set_title(
        f"horizontal track about {np.degrees(lat0):.6f} N, {np.degrees(lon0):.6f} E"
        " (dots: start; thick: inside GNSS outages)",
        fontsize=10,
    )
    ax_trk.grid(True, lw=0.4, alpha=0.5)
    ax_trk.legend(loc="best", fontsize=8, markerscale=3)

    # --- errors -------------------------------------------------------------------------------
    vs = "truth" if ref is truth else f"{ref_name} (difference)"
    ax_h.set_ylabel("horizontal [m]")
    ax_v.set_ylabel("vertical, up [m]")
    ax_h.set_title(f"position error vs {vs}, shaded: 2 sigma of each estimate", fontsize=10)
    ax_r.set_title(f"attitude error vs {vs}, shaded: +/- 2 sigma", fontsize=10)
    for a, lab in zip((ax_r, ax_p, ax_y), ("roll", "pitch", "yaw"), strict=True):
        a.set_ylabel(f"{lab} [deg]")
    notes: list[str] = []
    err_axes = (ax_h, ax_v, ax_r, ax_p, ax_y)
    y_lim = [0.0] * 5
    for name in names:
        est = estimates[name]
        c = colours[name]
        is_ref = est is ref
        if is_ref:
            # the reference itself: no error, but its own uncertainty (dashed)
            t = est.t_gps_s
            dp = np.zeros((len(est), 3))
            drpy = np.zeros((len(est), 3))
            cp, ca = est.cov_pos_ned_m2, est.cov_rpy_rad2
        else:
            try:
                err = errors_vs_truth(est, ref)
            except ValidationError:
                notes.append(f"{name}: no epoch inside the {ref_name} span")
                continue
            inside = (est.t_gps_s >= ref.t_gps_s[0]) & (est.t_gps_s <= ref.t_gps_s[-1])
            t, dp, drpy = err.t_gps_s, err.pos_ned_m, err.rpy_rad
            cp, ca = est.cov_pos_ned_m2[inside], est.cov_rpy_rad2[inside]
        s = _stride(t.size, max_points)
        tt = t[s] - t0
        sh, sp = _sigmas(cp[s])
        _, sa = _sigmas(ca[s])
        two_sig = [2 * sh, 2 * sp[:, 2], *(np.degrees(2 * sa[:, k]) for k in range(3))]
        label = f"{name}: 2 sigma (reference)"
        vals: list[np.ndarray] | None = None
        if not is_ref:
            vals = [np.hypot(dp[s, 0], dp[s, 1]), -dp[s, 2]]
            vals += [np.degrees(drpy[s, k]) for k in range(3)]
            rms_a = np.degrees(np.sqrt(np.mean(drpy**2, axis=0)))
            label = (
                f"{name}: rms h {np.sqrt(np.mean(np.sum(dp[:, :2] ** 2, -1))):.3g} m, "
                f"v {np.sqrt(np.mean(dp[:, 2] ** 2)):.3g} m, roll/pitch/yaw "
                f"{rms_a[0]:.2g}/{rms_a[1]:.2g}/{rms_a[2]:.2g} deg"
            )
        cols = _break_gaps(tt, *two_sig, *(vals or []))
        tb, sig_b, val_b = cols[0], cols[1:6], cols[6:]
        for k, a in enumerate(err_axes):
            lo = np.zeros_like(sig_b[k]) if k == 0 else -sig_b[k]
            if is_ref:
                a.plot(tb, sig_b[k], "--", color=c, lw=0.9, label=label if k == 0 else None)
                if k:
                    a.plot(tb, lo, "--", color=c, lw=0.9)
            else:
                a.fill_between(tb, lo, sig_b[k], color=c, lw=0, alpha=0.18)
                a.plot(tb, val_b[k], "-", color=c, lw=0.9, label=label if k == 0 else None)
            # y range from the errors, so that a sigma exploding in an outage does not flatten them
            ref_v = vals[k] if vals is not None else two_sig[k]
            fin = ref_v[np.isfinite(ref_v)]
            sig_fin = two_sig[k][np.isfinite(two_sig[k])]
            if fin.size:
                lim = float(np.max(np.abs(fin)))
                if sig_fin.size:
                    lim = max(lim, float(np.median(sig_fin)))
                y_lim[k] = max(y_lim[k], 1.15 * lim)
    for k, a in enumerate(err_axes):
        if y_lim[k] > 0:
            a.set_ylim(0.0 if k == 0 else -y_lim[k], y_lim[k])
    if ax_h.get_legend_handles_labels()[0]:
        ax_h.legend(loc="upper left", fontsize=8, ncol=min(2, len(names)))
    if notes:
        ax_h.text(
            0.99,
            0.95,
            "; ".join(notes),
            transform=ax_h.transAxes,
            ha="right",
            va="top",
            fontsize=8,
            color="tab:red",
        )

    # --- GNSS quality strip and outages -------------------------------------------------------
    if gnss is not None and len(gnss):
        runs = _quality_runs(gnss)
        for k, (label, colour) in enumerate(QUALITY_CLASSES):
            bars = [(a - t0, b - a) for cls, a, b in runs if cls == k]
            if bars:
                ax_q.broken_barh(bars, (0.0, 1.0), facecolors=colour, label=label)
        ax_q.legend(loc="upper center", bbox_to_anchor=(0.5, -0.9), ncol=5, fontsize=8)
    else:
        ax_q.text(
            0.5,
            0.5,
            "no GNSS fixes given",
            ha="center",
            va="center",
            transform=ax_q.transAxes,
            fontsize=8,
        )
    ax_q.set_ylim(0, 1)
    ax_q.set_yticks([])
    ax_q.set_ylabel("GNSS", rotation=0, ha="right", va="center")
    for a in axs_t:
        for k, (oa, ob) in enumerate(outages):
            a.axvspan(
                oa - t0,
                ob - t0,
                facecolor="none",
                edgecolor=_OUTAGE_COLOUR,
                alpha=0.45,
                hatch="//",
                lw=0.8,
                label="GNSS outage" if (a is ax_v and k == 0) else None,
            )
        if a is not ax_q:
            a.grid(True, lw=0.4, alpha=0.5)
            a.tick_params(labelbottom=False)
    if outages:
        ax_v.legend(loc="upper left", fontsize=8)
    ax_q.set_xlabel(f"t - {t0:.3f} [s, GPS]")
    t1 = max(float(e.t_gps_s[-1]) for e in estimates.values())
    ax_q.set_xlim(0.0, max(t1 - t0, 1e-9))
    fig.suptitle(title or f"trajectories: {', '.join(names)} vs {vs}", fontsize=12)

    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    return out
