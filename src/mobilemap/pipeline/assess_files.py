"""``mobilemap assess CLOUD --reference REF``: any two clouds without a project (wiring only)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError, MobilemapError
from mobilemap.io.reference import read_points_text, reference_format
from mobilemap.pipeline.assess_common import assess_one, clean, read_cloud, write_figures
from mobilemap.project import AssessOptions
from mobilemap.qa.assess import Assessment
from mobilemap.records import Cloud

__all__ = ["assess_files"]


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
    cloud = read_cloud(cloud_path)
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
        core = read_cloud(cp).xyz_m if fmt in ("las", "e57", "ply") else read_points_text(cp).data
    doc: dict[str, Any] = {"cloud": str(cloud_path), "n_points": len(cloud), "references": {}}
    last: Assessment | None = None
    for r in references:
        path = Path(r)
        if not path.exists():
            raise ConfigError(f"{path}: no such reference file")
        a = assess_one(
            path.stem, path, cloud, methods, opts, plan_crs_wkt=cloud.crs_wkt, core_m=core
        )
        doc["references"][path.stem] = a.block
        last = a
        if plot_dir is not None:
            doc.setdefault("figures", []).extend(write_figures(Path(plot_dir), path.stem, cloud, a))
    if out_csv is not None and last is not None:
        _write_csv(Path(out_csv), cloud, last)
        doc["out"] = str(out_csv)
    return clean(doc)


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
