"""Figures of the photo stage (like those of thesis 11.8): footprints on the track, tie-point
residuals in image space, attitude before/after the photos with sigma bands."""

from __future__ import annotations

from typing import Any

import numpy as np

from mobilemap.photo.strip import StripResult
from mobilemap.records import Trajectory

__all__ = ["photo_figures"]


def photo_figures(res: StripResult, traj: Trajectory) -> dict[str, Any]:
    """Matplotlib figures by name (``footprints``, ``residuals``, ``attitude``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, Any] = {}
    if res.frame is None or res.direct is None:
        return figs
    fr = res.frame
    pos = fr.from_geodetic(traj.lat_rad, traj.lon_rad, traj.h_m)
    c = fr.from_geodetic(res.direct.lat_rad, res.direct.lon_rad, res.direct.h_m)
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(pos[:, 1], pos[:, 0], "-", color="0.6", lw=1, label="trajectory")
    ax.plot(c[:, 1], c[:, 0], "o", color="C3", ms=4, label="photo stations")
    # the optical axis 15 m out
    look = np.einsum("kij,j->ki", res.direct.r_c_n, [0.0, 0.0, -15.0])
    for k in range(len(c)):
        ax.plot(
            [c[k, 1], c[k, 1] + look[k, 1]],
            [c[k, 0], c[k, 0] + look[k, 0]],
            "-",
            color="C3",
            lw=0.6,
        )
    if res.bundle is not None:
        xyz = res.bundle.xyz
        ok = np.isfinite(xyz[:, 0])
        ax.plot(xyz[ok, 1], xyz[ok, 0], ".", ms=1, color="C0", label="tie points")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("photo stations, optical axes and tie points")
    figs["footprints"] = fig
    b, tr = res.bundle, res.tracks
    if b is not None and tr is not None:
        fig, ax = plt.subplots(figsize=(7, 5))
        ok = b.kept
        r = b.residual_px[ok]
        scale = 50.0
        ax.quiver(
            tr.px[ok, 0],
            tr.px[ok, 1],
            scale * r[:, 0],
            -scale * r[:, 1],
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.002,
        )
        ax.invert_yaxis()
        ax.set_title(f"image residuals x{scale:.0f} (all photos), sd {b.sigma_px:.2f} px")
        ax.set_xlabel("column (px)")
        ax.set_ylabel("row (px)")
        figs["residuals"] = fig
    if res.fused is not None:
        fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        t0 = traj.t_gps_s[0]
        for a, name, i in zip(axs, ("roll", "pitch", "yaw"), range(3), strict=True):
            for tj, lab, col in ((traj, "GNSS/AHRS", "C0"), (res.fused, "photo-fused", "C3")):
                y = np.rad2deg(np.unwrap(tj.rpy_rad[:, i]))
                s = np.rad2deg(np.sqrt(np.clip(tj.cov_rpy_rad2[:, i, i], 0, None)))
                a.plot(tj.t_gps_s - t0, y, color=col, lw=0.8, label=lab)
                a.fill_between(tj.t_gps_s - t0, y - s, y + s, color=col, alpha=0.2)
            a.set_ylabel(f"{name} (deg)")
            a.vlines(res.direct.t_gps_s - t0, *a.get_ylim(), color="0.7", lw=0.5)
        axs[0].legend(fontsize=8)
        axs[-1].set_xlabel("time (s)")
        fig.suptitle("attitude before and after the photos, 1-sigma bands")
        figs["attitude"] = fig
    return figs
