"""A figure of the synchronisation: announcements, runs and pauses, residuals, the clock fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap.sync.clock import ClockFit
from mobilemap.sync.latency import LatencyEstimate
from mobilemap.sync.shots import ShotTiming

__all__ = ["plot_latency_bench", "plot_sync"]


def plot_sync(
    timing: ShotTiming, path_png: str | Path, *, clock_fit: ClockFit | None = None
) -> Path:
    """Write a PNG summarising the synchronisation.

    Panels: (1) announcement intervals against the pair duration their shot count implies, with
    the pauses marked; (2) each file's announcement residual about its run (latency jitter), with
    the column pairs' spans; (3) residuals of the laptop clock fit on the AHRS arrivals.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_pan = 3 if clock_fit is not None else 2
    fig, ax = plt.subplots(n_pan, 1, figsize=(10, 3.2 * n_pan), constrained_layout=True)
    e = timing.announcement_gps_s - timing.latency_s
    ok = np.isfinite(e)
    t_ref = float(e[ok][0])
    te = e[ok] - t_ref
    iv = np.diff(te)
    exp = np.diff(timing.end_slot[ok]) * timing.shot_period_s
    a0 = ax[0]
    a0.plot(te[1:], iv, ".", ms=3, label="announcement interval")
    a0.plot(te[1:], exp, "-", lw=0.8, label="pair duration from the shot count")
    for p0, p1 in timing.pauses_gps_s - t_ref:
        a0.axvspan(p0, p1, color="tab:red", alpha=0.2)
    a0.set_ylabel("s")
    a0.set_title(
        f"{timing.file_index.size} files, {timing.n_runs} runs, "
        f"{timing.pauses_gps_s.shape[0]} pauses (red)"
    )
    a0.legend(loc="upper right", fontsize=8)
    a1 = ax[1]
    # column pairs: span of every file from its first to its last shot
    shots = timing.shots
    fin = np.isfinite(shots.t_gps_s)
    if fin.any():
        f = shots.file_index[fin].astype(np.int64)
        t = shots.t_gps_s[fin] - t_ref
        first = np.searchsorted(f, np.unique(f), side="left")
        last = np.searchsorted(f, np.unique(f), side="right") - 1
        for k, (i, j) in enumerate(zip(first.tolist(), last.tolist(), strict=True)):
            a1.axvspan(t[i], t[j], color="0.85" if k % 2 else "0.7", lw=0)
    a1.plot(
        te, timing.residual_s[ok] * 1e3, ".", ms=3, color="tab:blue", label="announcement residual"
    )
    late = np.isin(timing.file_index[ok], timing.late_files)
    if late.any():
        a1.plot(te[late], timing.residual_s[ok][late] * 1e3, "x", color="tab:red", label="late")
    a1.set_ylabel("ms")
    a1.set_title(
        f"residuals about the runs (rms {timing.fit_rms_s * 1e3:.3f} ms); grey: column pairs"
    )
    a1.legend(loc="upper right", fontsize=8)
    if clock_fit is not None:
        a2 = ax[2]
        tp = clock_fit.t_pc_s - clock_fit.t_pc_s[0]
        a2.plot(tp, clock_fit.residual_s * 1e3, ".", ms=2)
        m = clock_fit.model
        a2.set_title(
            f"laptop clock fit: drift {m.drift_ppm:+.2f} ppm, {m.n_rejected} rejected,"
            f" envelope shift {clock_fit.envelope_shift_s * 1e3:.3f} ms"
        )
        a2.set_xlabel("laptop time since first AHRS stamp, s")
        a2.set_ylabel("ms")
    ax[min(1, n_pan - 1)].set_xlabel("GPS time since first announcement, s")
    p = Path(path_png)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def plot_latency_bench(
    t_sample_gps_s: np.ndarray,
    accel_y_mps2: np.ndarray,
    announce_gps_s: np.ndarray,
    estimate: LatencyEstimate,
    path_png: str | Path,
    *,
    window_s: float = 1.2,
) -> Path:
    """Write a PNG of the latency bench, like thesis fig. 7.10.

    Panels: (1) the y accelerations (black) around the first file-ending turn detected, with the
    announcement (PSH) instants (red) and the detected turns (blue); (2) the per-file delays
    from the last shot to the announcement against time, with the estimate and its sd.

    Parameters
    ----------
    t_sample_gps_s, accel_y_mps2 : ndarray of shape (N,)
        AHRS sample times, s, and y accelerations, m/s^2.
    announce_gps_s : ndarray of shape (F,), s
        Announcements in GPS time.
    estimate : LatencyEstimate
    path_png : path
    window_s : float
        Span of the first panel, s.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(t_sample_gps_s, dtype=np.float64)
    a = np.asarray(accel_y_mps2, dtype=np.float64)
    ann = np.asarray(announce_gps_s, dtype=np.float64)
    t_c = float(estimate.pair_turn_gps_s[0]) if estimate.n_pairs_used else float(t[t.size // 2])
    lo, hi = t_c - 0.5 * window_s, t_c + 0.5 * window_s
    fig, ax = plt.subplots(2, 1, figsize=(10, 6.4), constrained_layout=True)
    a0 = ax[0]
    sel = (t >= lo) & (t <= hi)
    a0.step(t[sel] - t_c, a[sel], where="post", color="k", lw=0.8, label="y acceleration")
    for k, ta in enumerate(ann[(ann >= lo) & (ann <= hi)]):
        a0.axvline(ta - t_c, color="tab:red", lw=1.0, label="PSH" if k == 0 else None)
    tt = estimate.turn_gps_s
    for k, tu in enumerate(tt[(tt >= lo) & (tt <= hi)]):
        a0.axvline(tu - t_c, color="tab:blue", ls=":", lw=1.0, label="turn" if k == 0 else None)
    a0.set_xlabel("s from a file-ending turn")
    a0.set_ylabel("m/s^2")
    a0.set_title(
        f"AHRS y accelerations and announcements ({estimate.n_turns_detected} turns detected,"
        f" noise {estimate.noise_sd_mps2:.3f} m/s^2)"
    )
    a0.legend(loc="upper right", fontsize=8)
    a1 = ax[1]
    if estimate.n_pairs_used:
        tp = estimate.pair_turn_gps_s - estimate.pair_turn_gps_s[0]
        a1.plot(tp, estimate.pair_latency_s * 1e3, "o", ms=4, label="per file")
    a1.axhline(estimate.latency_s * 1e3, color="tab:red", lw=1.0, label="latency")
    a1.axhspan(
        (estimate.latency_s - estimate.sd_latency_s) * 1e3,
        (estimate.latency_s + estimate.sd_latency_s) * 1e3,
        color="tab:red",
        alpha=0.15,
    )
    a1.set_xlabel("s since the first file-ending turn")
    a1.set_ylabel("ms")
    a1.set_title(
        f"latency {estimate.latency_s * 1e3:.3f} ms, sd {estimate.sd_latency_s * 1e3:.3f} ms,"
        f" {estimate.n_pairs_used} files"
    )
    a1.legend(loc="upper right", fontsize=8)
    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
