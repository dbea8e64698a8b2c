"""``mobilemap assess``: files in, :mod:`mobilemap.qa` calls, products out (wiring only).

Project mode reads ``products/cloud.laz``, the references of ``[reference]`` (or those named),
``products/shots.npz`` (ranges, for the range bands) and the trajectory (straight / curved
segments), and writes ``products/assessment.json`` and, with ``plot``, ``products/assessment/``.
File mode compares any two clouds and writes only what is asked (``out_csv``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError, MobilemapError
from mobilemap.io.reference import read_points_text, read_reference, reference_format
from mobilemap.project import AssessOptions
from mobilemap.qa.assess import METHODS, Assessment, assess_against_cloud, assess_against_plan
from mobilemap.qa.overlap import to_crs
from mobilemap.qa.segments import range_band_labels, segment_labels
from mobilemap.records import Cloud, Footprints

__all__ = ["assess_files", "assess_project", "parse_methods"]

CLOUD_DEFAULT = ("c2c", "c2m", "normalised", "icp", "m3c2", "planes")
PLAN_DEFAULT = ("plan",)


def parse_methods(methods: list[str] | None) -> tuple[str, ...] | None:
    """Methods from ``--methods`` (repeated and/or comma separated); None for the defaults."""
    if not methods:
        return None
    out = [m.strip().lower() for s in methods for m in s.split(",") if m.strip()]
    bad = [m for m in out if m not in METHODS]
    if bad:
        raise ConfigError(f"--methods {', '.join(bad)}: unknown (known: {', '.join(METHODS)})")
    return tuple(out)


def _clean(x: Any) -> Any:
    """JSON-safe: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(float(x)) else None
    return x


def _read_cloud(path: Path) -> Cloud:
    res = read_reference(path)
    if not isinstance(res.data, Cloud):
        raise ConfigError(f"{path}: a plan, expected a point cloud to assess")
    return res.data


def _in_crs(name: str, path: Path, data: Cloud | Footprints, crs_wkt: str) -> Cloud | Footprints:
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


def _assess_one(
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
    data = _in_crs(name, path, res.data, cloud.crs_wkt)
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


def _project_extras(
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


def _write_figures(folder: Path, name: str, cloud: Cloud, a: Assessment) -> list[str]:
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


def _extra_name(key: str, reference: str, n_references: int) -> str:
    """Extra-bytes name of a per-point distance: ``c2c_m``, or ``c2c_<reference>_m`` when
    several references are assessed (LAS names: at most 32 characters)."""
    if n_references <= 1:
        return key
    stem = key[:-2] if key.endswith("_m") else key
    ref = "".join(c if c.isalnum() else "_" for c in reference)
    return f"{stem}_{ref}"[:30] + "_m"


def _write_cloud_with_distances(src: Path, dst: Path, per_point: dict[str, np.ndarray]) -> None:
    from mobilemap.io.las_extra import copy_las_with_extra

    copy_las_with_extra(src, dst, per_point)


def assess_project(
    project: str | Path,
    *,
    references: list[str] | None = None,
    methods: tuple[str, ...] | None = None,
    plot: bool = False,
    write_cloud: bool = False,
) -> dict[str, Any]:
    """Assess ``products/cloud.laz`` of a project against its references; write the products.

    Parameters
    ----------
    references : list of str, optional
        ``[reference]`` keys or file paths (default: every ``[reference]`` entry).
    methods : tuple of str, optional
        Default: c2c, c2m, normalised, icp, m3c2 for clouds; plan for plans.
    """
    from mobilemap.project import load_project

    root = Path(project)
    cfg = load_project(root)
    opts = AssessOptions.model_validate(cfg.stage_options("assess"))
    table = {} if cfg.reference is None else cfg.reference.model_dump(exclude_none=True)
    chosen: dict[str, Path] = {}
    for r in references or list(table):
        if r in table:
            chosen[r] = cfg.resolve(table[r], root)
        elif Path(r).exists():
            chosen[Path(r).stem] = Path(r)
        else:
            raise ConfigError(
                f"--reference {r}: neither a [reference] key of {root / 'project.toml'}"
                f" ({', '.join(table) or 'none'}) nor a file"
            )
    if not chosen:
        raise ConfigError(f"{root / 'project.toml'}: no [reference] entry and no --reference given")
    cloud_path = root / "products" / "cloud.laz"
    if not cloud_path.exists():
        raise ConfigError(f"{cloud_path}: no cloud to assess (run `mobilemap run` first)")
    cloud = _read_cloud(cloud_path)
    rl, sg, notes = _project_extras(root, cloud, opts)
    import pyproj

    out_wkt = cloud.crs_wkt or str(pyproj.CRS.from_user_input(cfg.crs.output).to_wkt())
    doc: dict[str, Any] = {"cloud": str(cloud_path), "n_points": len(cloud), "references": {}}
    figures: list[str] = []
    per_point: dict[str, np.ndarray] = {}
    for name, path in chosen.items():
        a = _assess_one(
            name, path, cloud, methods, opts, plan_crs_wkt=out_wkt, range_label=rl, segment=sg
        )
        doc["references"][name] = a.block
        for k, v in a.per_point.items():
            per_point[_extra_name(k, name, len(chosen))] = v
        if plot:
            figures += _write_figures(root / "products" / "assessment", name, cloud, a)
    doc["notes"] = notes
    doc["options"] = opts.model_dump()
    if figures:
        doc["figures"] = figures
    if write_cloud and per_point:
        dst = root / "products" / "assessment" / "cloud-distances.laz"
        dst.parent.mkdir(parents=True, exist_ok=True)
        _write_cloud_with_distances(cloud_path, dst, per_point)
        doc["cloud_with_distances"] = str(dst)
    doc = _clean(doc)
    dst = root / "products" / "assessment.json"
    tmp = dst.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(dst)
    return doc


def assess_files(
    cloud_path: str | Path,
    references: list[str],
    *,
    methods: tuple[str, ...] | None = None,
    core_points: str | Path | None = None,
    m3c2_params: tuple[float, float, float] | None = None,
    out_csv: str | Path | None = None,
    plot_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Two (or more) files without a project: ``cloud_path`` against each reference."""
    cloud_path = Path(cloud_path)
    cloud = _read_cloud(cloud_path)
    opts = AssessOptions.model_validate({})
    if m3c2_params is not None:
        nr, cr, hl = m3c2_params
        opts = opts.model_copy(
            update={
                "m3c2_normal_radius_m": nr,
                "m3c2_cylinder_radius_m": cr,
                "m3c2_half_length_m": hl,
            }
        )
    core = None
    if core_points is not None:
        cp = Path(core_points)
        try:
            fmt = reference_format(cp)
        except MobilemapError:
            fmt = "text"
        core = _read_cloud(cp).xyz_m if fmt in ("las", "e57", "ply") else read_points_text(cp).data
    doc: dict[str, Any] = {"cloud": str(cloud_path), "n_points": len(cloud), "references": {}}
    last: Assessment | None = None
    for r in references:
        path = Path(r)
        if not path.exists():
            raise ConfigError(f"{path}: no such reference file")
        a = _assess_one(
            path.stem, path, cloud, methods, opts, plan_crs_wkt=cloud.crs_wkt, core_m=core
        )
        doc["references"][path.stem] = a.block
        last = a
        if plot_dir is not None:
            doc.setdefault("figures", []).extend(
                _write_figures(Path(plot_dir), path.stem, cloud, a)
            )
    if out_csv is not None and last is not None:
        _write_csv(Path(out_csv), cloud, last)
        doc["out"] = str(out_csv)
    return _clean(doc)


def _write_csv(path: Path, cloud: Cloud, a: Assessment) -> None:
    """``x,y,z,distance_m,sd_m,significant``: M3C2 core points, else the cloud's points."""
    f = a.figures
    if "m3c2" in f:
        r = f["m3c2"]
        xyz, d, sd, sig = r.core_m, r.distance_m, r.sd_m, r.significant
    else:
        key = "c2m_m" if "c2m_m" in a.per_point else next(iter(a.per_point), None)
        if key is None:
            raise ConfigError(f"{path}: no per-point distance to write (methods without one)")
        d = a.per_point[key]
        xyz, sd = cloud.xyz_m, np.full(len(cloud), np.nan)
        sig = np.zeros(len(cloud), bool)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="ascii") as fh:
        fh.write("x,y,z,distance_m,sd_m,significant\n")
        for (x, y, z), di, si, gi in zip(xyz, d, sd, sig, strict=True):
            ds = f"{di:.5f}" if np.isfinite(di) else ""
            ss = f"{si:.5f}" if np.isfinite(si) else ""
            fh.write(f"{x:.4f},{y:.4f},{z:.4f},{ds},{ss},{int(bool(gi))}\n")
    tmp.replace(path)
