"""Overview plot of a simulated survey: the scene from above, the track coloured by GNSS quality,
and the spans where the sky is masked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_simulation"]

_QUALITY_COLOURS = {0: "#999999", 1: "#d62728", 2: "#ff7f0e", 4: "#2ca02c", 5: "#1f77b4"}
_QUALITY_NAMES = {0: "no fix", 1: "single", 2: "DGPS", 4: "RTK fixed", 5: "RTK float"}


def plot_simulation(source: str | Path | Any, path_png: str | Path) -> Path:
    """Draw the scene from above with the track and the GNSS outages; write a PNG.

    Parameters
    ----------
    source : path of a simulated project folder, or the SimSummary of one
    path_png : path of the PNG to write

    Returns
    -------
    Path of the PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mobilemap import frames
    from mobilemap.io.nmea import read_nmea
    from mobilemap.records import Motion

    root = Path(getattr(source, "out_dir", source))
    scene = np.load(root / "truth" / "scene.npz")
    motion = Motion.load(root / "truth" / "trajectory.npz")
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(10, 11), gridspec_kw={"height_ratios": [3, 1]}, constrained_layout=True
    )
    p0, u, v, mat = scene["p0"], scene["u"], scene["v"], scene["material"]
    vertical = np.abs(np.cross(u, v)[:, 2]) < 1e-9 * np.linalg.norm(u, axis=1) + 1e-12
    # vertical rectangles seen from above are segments (east on x, north on y)
    for k in np.flatnonzero(vertical):
        a = p0[k] if np.linalg.norm(u[k, :2]) > 1e-6 else p0[k]
        e = u[k] if np.linalg.norm(u[k, :2]) > 1e-6 else v[k]
        colour = {3: "k", 4: "#9ecae1", 11: "#555555", 2: "#bbbbbb", 7: "#8c564b"}.get(
            int(mat[k]), "#777777"
        )
        ax.plot([a[1], a[1] + e[1]], [a[0], a[0] + e[0]], color=colour, lw=0.8)
    for k in np.flatnonzero(np.isin(mat, (9, 10))):
        c = p0[k] + 0.5 * (u[k] + v[k])
        ax.plot(c[1], c[0], "s", ms=3, color="#2ca02c" if mat[k] == 9 else "#9467bd", alpha=0.4)
    for c, r in zip(scene["sphere_center"], scene["sphere_radius"], strict=True):
        ax.add_patch(plt.Circle((c[1], c[0]), r, color="#2ca02c", alpha=0.3))
    ax.plot(motion.pos_ned_m[:, 1], motion.pos_ned_m[:, 0], color="#cccccc", lw=3, zorder=1)
    rtk_path = root / "raw" / "rtk.nmea"
    t = motion.t_gps_s
    if rtk_path.exists():
        fixes = read_nmea(rtk_path, on_error="skip").data
        lat0, lon0, h0 = motion.lat0_rad, motion.lon0_rad, motion.h0_m
        n, e, _ = frames.geodetic2ned(fixes.lat_rad, fixes.lon_rad, fixes.h_m, lat0, lon0, h0)
        for q, col in _QUALITY_COLOURS.items():
            sel = fixes.quality == q
            if sel.any():
                ax.plot(e[sel], n[sel], ".", ms=2, color=col, label=f"RTK: {_QUALITY_NAMES[q]}")
        ax2.plot(fixes.t_gps_s - t[0], fixes.quality, ".", ms=2, color="k", label="RTK quality")
    sky = root / "truth" / "sky.npz"
    if sky.exists():
        z = np.load(sky)
        m = z["masked"].astype(int)
        d = np.diff(np.concatenate([[0], m, [0]]))
        for i0, i1 in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True):
            ax2.axvspan(t[i0] - t[0], t[i1] - t[0], color="#ff9896", alpha=0.5)
            ax.plot(
                motion.pos_ned_m[i0 : i1 + 1, 1],
                motion.pos_ned_m[i0 : i1 + 1, 0],
                color="#d62728",
                lw=1.5,
                zorder=3,
            )
    ax.set_aspect("equal")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_title(f"simulated survey {root.name}: scene, track (red: sky masked), RTK fixes")
    ax.legend(loc="best", fontsize=8)
    ax2.set_xlabel("time since start, s")
    ax2.set_ylabel("fix quality (GGA)")
    ax2.set_title("GNSS quality; shaded: sky masked by the scene")
    out = Path(path_png)
    fig.savefig(out, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return out
