"""``mobilemap assess``: files in, :mod:`mobilemap.qa` calls, products out (wiring only).

Project mode reads ``products/cloud.laz``, the references of ``[reference]`` (or those named),
``products/shots.npz`` (ranges, for the range bands) and the trajectory (straight / curved
segments), and writes ``products/assessment.json`` and, with ``plot``, ``products/assessment/``.
File mode compares any two clouds and writes only what is asked (``out_csv``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.pipeline.assess_common import (
    assess_one,
    clean,
    extra_name,
    project_extras,
    read_cloud,
    write_cloud_with_distances,
    write_figures,
)
from mobilemap.project import AssessOptions
from mobilemap.qa.assess import METHODS

__all__ = ["assess_project", "parse_methods"]


def parse_methods(methods: list[str] | None) -> tuple[str, ...] | None:
    """Methods from ``--methods`` (repeated and/or comma separated); None for the defaults."""
    if not methods:
        return None
    out = [m.strip().lower() for s in methods for m in s.split(",") if m.strip()]
    bad = [m for m in out if m not in METHODS]
    if bad:
        raise ConfigError(f"--methods {', '.join(bad)}: unknown (known: {', '.join(METHODS)})")
    return tuple(out)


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
    cloud = read_cloud(cloud_path)
    rl, sg, notes = project_extras(root, cloud, opts)
    import pyproj

    out_wkt = cloud.crs_wkt or str(pyproj.CRS.from_user_input(cfg.crs.output).to_wkt())
    doc: dict[str, Any] = {"cloud": str(cloud_path), "n_points": len(cloud), "references": {}}
    figures: list[str] = []
    per_point: dict[str, np.ndarray] = {}
    for name, path in chosen.items():
        a = assess_one(
            name, path, cloud, methods, opts, plan_crs_wkt=out_wkt, range_label=rl, segment=sg
        )
        doc["references"][name] = a.block
        for k, v in a.per_point.items():
            per_point[extra_name(k, name, len(chosen))] = v
        if plot:
            figures += write_figures(root / "products" / "assessment", name, cloud, a)
    doc["notes"] = notes
    doc["options"] = opts.model_dump()
    if figures:
        doc["figures"] = figures
    if write_cloud and per_point:
        dst = root / "products" / "assessment" / "cloud-distances.laz"
        dst.parent.mkdir(parents=True, exist_ok=True)
        write_cloud_with_distances(cloud_path, dst, per_point)
        doc["cloud_with_distances"] = str(dst)
    doc = clean(doc)
    dst = root / "products" / "assessment.json"
    tmp = dst.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(dst)
    return doc
