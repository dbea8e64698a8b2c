"""Shared wiring of ``mobilemap assess``: reading clouds and references into the cloud's CRS, one
reference's assessment, figures and the cloud with its per-point distances."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError, MobilemapError
from mobilemap.io.reference import read_reference, reference_format
from mobilemap.project import AssessOptions
from mobilemap.qa.assess import Assessment, assess_against_cloud, assess_against_plan
from mobilemap.qa.overlap import to_crs
from mobilemap.qa.segments import range_band_labels, segment_labels
from mobilemap.records import Cloud, Footprints

CLOUD_DEFAULT = ("c2c", "c2m", "normalised", "icp", "m3c2", "planes")
PLAN_DEFAULT = ("plan",)

__all__ = [
    "CLOUD_DEFAULT",
    "PLAN_DEFAULT",
    "assess_one",
    "clean",
    "extra_name",
    "in_crs",
    "project_extras",
    "read_cloud",
    "write_cloud_with_distances",
    "write_figures",
]


def clean(x: Any) -> Any:
    """JSON-safe: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(float(x)) else None
    return x


def read_cloud(path: Path) -> Cloud:
    res = read_reference(path)
    if not isinstance(res.data, Cloud):
        raise ConfigError(f"{path}: a plan, expected a point cloud to assess")
    return res.data


def in_crs(name: str, path: Path, data: Cloud | Footprints, crs_wkt: str) -> Cloud | Footprints:
    """The reference in the cloud's CRS (errors name the file)."""
    try:
        if isinstance(data, Footprints):
            if not data.crs_wkt and not crs_wkt:
                return data
            rings = [to_crs(r, data.crs_wkt, crs_wkt, what=f"plan {path}") for r in data.rings]
            return Footprints(rings=rings, ids=data.ids, crs_wkt=crs_wkt)
        if not data.crs_wkt and not crs_wkt:
            return data  # neither has a CRS: the same local frame (reported)
        xyz = to_crs(data.xyz_m, data.crs_wkt, crs_wkt, what=f"reference {path}")
    except MobilemapError as exc:
        raise type(exc)(f"{path}: {exc}" if str(path) not in str(exc) else str(exc)) from None
    return data.replace(xyz_m=xyz, crs_wkt=crs_wkt)


def assess_one(
    name: str,
    path: Path,
    cloud: Cloud,
    methods: tuple[str, ...] | None,
    opts: AssessOptions,
    *,
    plan_crs_wkt: str,
    range_label: np.ndarray | None = None,
    segment: np.ndarray | None = None,
    core_m: np.ndarray | None = None,
) -> Assessment:
    res = read_reference(path, plan_crs_wkt=plan_crs_wkt)
    data = in_crs(name, path, res.data, cloud.crs_wkt)
    try:
        if isinstance(data, Footprints):
            want = methods or PLAN_DEFAULT
            if "plan" not in want:
                out = Assessment()
                out.block["skipped"] = f"a plan: only 'plan' applies (asked {', '.join(want)})"
            else:
                out = assess_against_plan(
                    cloud, data, opts, range_label=range_label, segment=segment
                )
        else:
            want = methods or CLOUD_DEFAULT
            out = assess_against_cloud(
                cloud, data, want, opts, range_label=range_label, segment=segment, core_m=core_m
            )
    except MobilemapError as exc:
        raise type(exc)(f"{path}: {exc}") from None
    rep = res.report
    out.block["source"] = {
        "path": str(path),
        "format": reference_format(path),
        "records": rep.records,
        "rejected": rep.rejected,
        "crs_transformed": bool(
            getattr(res.data, "crs_wkt", "") and res.data.crs_wkt != cloud.crs_wkt
        ),
        "crs_missing_both": not getattr(res.data, "crs_wkt", "") and not cloud.crs_wkt,
    }
    return out


def project_extras(
    root: Path, cloud: Cloud, opts: AssessOptions
) -> tuple[np.ndarray | None, np.ndarray | None, list[str]]:
    """Range band and straight / curved label of each point, from the project's products."""
    from mobilemap.records import Trajectory

    notes = []
    rl = sg = None
    shots = root / "products" / "shots.npz"
    if shots.exists() and cloud.shot_id is not None:
        with np.load(shots) as z:
            sid, rng = z["shot_id"].astype(np.int64), z["range_m"].astype(float)
        pos = np.clip(np.searchsorted(sid, cloud.shot_id.astype(np.int64)), 0, sid.size - 1)
        hit = sid[pos] == cloud.shot_id
        r = np.where(hit, rng[pos], np.nan)
        rl = range_band_labels(r)
    else:
        notes.append("no products/shots.npz: no range bands")
    trajs = sorted((root / "products").glob("trajectory-*.npz"))
    if trajs and cloud.t_gps_s is not None:
        tr = Trajectory.load(trajs[0])
        sg = segment_labels(
            tr.t_gps_s,
            tr.rpy_rad[:, 2],
            cloud.t_gps_s,
            curved_rate_rad_s=math.radians(opts.curved_rate_deg_s),
        )
        notes.append(f"segments from {trajs[0].name}")
    else:
        notes.append("no trajectory: no straight / curved segments")
    return rl, sg, notes


def write_figures(folder: Path, name: str, cloud: Cloud, a: Assessment) -> list[str]:
    import matplotlib.pyplot as plt

    from mobilemap.qa import plot

    folder.mkdir(parents=True, exist_ok=True)
    figs = {}
    f = a.figures
    if "c2c" in f:
        figs[f"{name}-c2c-histogram"] = plot.distance_histogram(f["c2c"], f"{name}: cloud to cloud")
        figs[f"{name}-c2c-plan"] = plot.plan_view(cloud.xyz_m, f["c2c"], f"{name}: cloud to cloud")
    if "c2m" in f:
        figs[f"{name}-c2m-histogram"] = plot.distance_histogram(
            f["c2m"], f"{name}: cloud to local surface", signed=True
        )
        figs[f"{name}-c2m-plan"] = plot.plan_view(
            cloud.xyz_m, f["c2m"], f"{name}: signed distance to the reference surface"
        )
        d_s, sig_s = f["c2m_sigma"]
        figs[f"{name}-distance-vs-sigma"] = plot.distance_vs_sigma(
            d_s, sig_s, f"{name}: distance against the stated sigma"
        )
    if "plan" in f:
        figs[f"{name}-plan-histogram"] = plot.distance_histogram(
            f["plan"], f"{name}: distance to the footprint edges", signed=True
        )
        figs[f"{name}-plan-plan"] = plot.plan_view(cloud.xyz_m, f["plan"], f"{name}: plan")
    if "normalised" in f:
        figs[f"{name}-normalised"] = plot.normalised_histogram(f["normalised"], name)
    if "icp" in f:
        figs[f"{name}-icp-residuals"] = plot.residual_histogram(
            f["icp"], f"{name}: ICP point-to-plane residuals"
        )
    if "m3c2" in f:
        figs[f"{name}-m3c2-histogram"] = plot.distance_histogram(
            f["m3c2"].distance_m, f"{name}: M3C2", signed=True
        )
    written = []
    for stem, fig in figs.items():
        p = folder / f"{stem}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(str(p))
    return written


def extra_name(key: str, reference: str, n_references: int) -> str:
    """Extra-bytes name of a per-point distance: ``c2c_m``, or ``c2c_<reference>_m`` when
    several references are assessed (LAS names: at most 32 characters)."""
    if n_references <= 1:
        return key
    stem = key[:-2] if key.endswith("_m") else key
    ref = "".join(c if c.isalnum() else "_" for c in reference)
    return f"{stem}_{ref}"[:30] + "_m"


def write_cloud_with_distances(src: Path, dst: Path, per_point: dict[str, np.ndarray]) -> None:
    from mobilemap.io.las_extra import copy_las_with_extra

    copy_las_with_extra(src, dst, per_point)
