"""``products/photo-report.md``: what the photo stage did, in numbers (thesis 11.8 tables)."""

from __future__ import annotations

import numpy as np

from mobilemap.photo.strip import StripResult

__all__ = ["report_markdown"]


def _deg(a: np.ndarray) -> np.ndarray:
    return np.rad2deg(a)


def report_markdown(res: StripResult, *, method: str, figures: list[str] | None = None) -> str:
    """The report's Markdown text."""
    out = ["# Photogrammetric aid to navigation (thesis 11)", ""]
    n_dir = sum(s == "direct" for s in res.eo.source)
    n_adj = sum(s == "adjusted" for s in res.eo.source)
    out += [f"Trajectory: `{method}`. Photos oriented directly: {n_dir}; adjusted: {n_adj}.", ""]
    if res.skipped:
        out += ["## Skipped photos", ""]
        out += [f"- {n}: skipped, {why}" for n, why in res.skipped]
        out.append("")
    if res.warnings:
        out += ["## Warnings", ""] + [f"- {w}" for w in res.warnings] + [""]
    tr, b = res.tracks, res.bundle
    if tr is not None:
        pairs = [p for p in tr.pairs if p.inliers]
        out += [
            "## Tie points",
            "",
            f"{tr.n_points} tie points, {len(tr)} image observations,"
            f" {len(pairs)} overlapping pairs"
            + (" (manual tie list)" if res.manual_ties else " (SIFT, ratio test, RANSAC)")
            + f"; laser coordinates found for {res.n_laser_found}.",
            "",
            "| photos | matches | RANSAC inliers |",
            "|---|---:|---:|",
        ]
        names = res.names
        idx = res.strip_index
        out += [
            f"| {names[idx[p.i]]} - {names[idx[p.j]]} | {p.matches} | {p.inliers} |"
            for p in tr.pairs
        ]
        out.append("")
    if b is not None:
        out += [
            "## Strip adjustment",
            "",
            f"- observations: {b.n_obs} image points of {b.n_points} tie points, {b.n_laser} laser"
            f" coordinates, {b.n_ranges} laser ranges, {len(b.centre)} exterior orientations"
            " (priors)",
            f"- degrees of freedom {b.dof}, sigma0 {b.sigma0:.3f}, chi-square {b.chi2:.1f}"
            f" (p = {b.chi2_p:.3f}), image sd {b.sigma_px:.3f} px, {b.iterations} iterations",
            f"- blunders rejected: {len(b.rejected)} image observations, {b.laser_rejected} laser"
            f" coordinates, {b.ranges_rejected} laser ranges",
            "- interior orientation (f, x0, y0 mm; k1, k2): "
            + ", ".join(f"{v:.6g}" for v in b.io_params)
            + " (sd "
            + ", ".join(f"{v:.2g}" for v in b.io_sd)
            + ")",
            "",
        ]
        if b.rejected:
            out += ["Rejected observations:", ""] + [f"- {r}" for r in b.rejected[:200]]
            if len(b.rejected) > 200:
                out.append(f"- ... and {len(b.rejected) - 200} more")
            out.append("")
        eo = res.eo
        adj = [i for i, s in enumerate(eo.source) if s == "adjusted"]
        dirs = {
            n: i for i, (n, s) in enumerate(zip(eo.names, eo.source, strict=True)) if s == "direct"
        }
        out += [
            "## Adjusted minus direct (table 11.1) and posterior sd (table 11.2)",
            "",
            "| photo | dx cm | dy cm | dz cm | sd xyz mm | sd omega, phi, kappa deg |",
            "|---|---:|---:|---:|---|---|",
        ]
        for i in adj:
            j = dirs[eo.names[i]]
            dxyz = 100 * (eo.xyz_m[i] - eo.xyz_m[j])
            sd = eo.sd[i]
            out.append(
                f"| {eo.names[i]} | {dxyz[0]:.2f} | {dxyz[1]:.2f} | {dxyz[2]:.2f} |"
                f" {', '.join(f'{1000 * v:.1f}' for v in sd[:3])} |"
                f" {', '.join(f'{v:.4f}' for v in _deg(sd[3:]))} |"
            )
        out.append("")
    if res.fused is not None:
        sd = np.sqrt(np.clip(res.fused.cov_rpy_rad2[:, 2, 2], 0, None))
        out += [
            "## Photo/INS fusion (eq. 11.29)",
            "",
            f"Fused trajectory `{method}-photo`: yaw sd {_deg(sd.min()):.4f}"
            f"-{_deg(sd.max()):.4f} deg.",
            "",
        ]
    for f in figures or []:
        out += [f"![{f}]({f})", ""]
    return "\n".join(out)
