"""``mobilemap model``: products/cloud.laz in, :mod:`mobilemap.model` calls, products out.

Reads ``products/cloud.laz`` (and, for the stations of the profiles, the newest
``products/trajectory-*.npz``); writes ``products/planes.csv``, ``planes.geojson``,
``contours.geojson``, ``contours.dxf``, ``profiles.csv``, ``cloud-model.laz`` (the cloud with a
``segment_id`` extra byte and the LAS classes; cloud.laz, the georeferencing's product, is left as
it is) and ``model.json`` (counts, resolution, notes); with ``plot``, ``products/model/planes.png``.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError, ValidationError
from mobilemap.pipeline.model_settings import settings_from_options
from mobilemap.project import ModelOptions

__all__ = ["model_project", "model_stage", "settings_from_options", "summary_line"]


def _track_stations(products: Path) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """Epoch times and cumulative distance of the newest trajectory product (speed integrated)."""
    from mobilemap.records import Trajectory

    trajs = sorted(products.glob("trajectory-*.npz"), key=lambda p: p.stat().st_mtime)
    if not trajs:
        return None, None, "no products/trajectory-*.npz: profile stations from the column ranks"
    tr = Trajectory.load(trajs[-1])
    if tr.vel_ned_mps is None or not np.any(np.isfinite(tr.vel_ned_mps)):
        return None, None, f"{trajs[-1].name} has no velocity: stations from the column ranks"
    sp = np.nan_to_num(np.linalg.norm(tr.vel_ned_mps, axis=1))
    st = np.r_[0.0, np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(tr.t_gps_s))]
    return tr.t_gps_s, st, ""


def _viewpoints(
    products: Path, t_gps_s: np.ndarray | None, crs: str, height: str
) -> tuple[np.ndarray | None, str]:
    """(N, 3) scanner position (the newest trajectory's, lever arm left out) at each shot time in
    the output CRS, or None and why."""
    from mobilemap import frames
    from mobilemap.georef.output import ecef2output, resolve_output
    from mobilemap.records import Trajectory

    if t_gps_s is None:
        return None, "no shot times: occluded planes joined only where their pieces touch"
    trajs = sorted(products.glob("trajectory-*.npz"), key=lambda p: p.stat().st_mtime)
    if not trajs:
        return None, "no products/trajectory-*.npz: occluded planes joined only where they touch"
    tr = Trajectory.load(trajs[-1])
    ok = np.isfinite(tr.lat_rad) & np.isfinite(tr.lon_rad) & np.isfinite(tr.h_m)
    if ok.sum() < 2:
        return None, f"{trajs[-1].name}: fewer than 2 positions: no viewpoints"
    x, y, z = frames.geodetic2ecef(tr.lat_rad[ok], tr.lon_rad[ok], tr.h_m[ok])
    frame = resolve_output(crs, height)  # type: ignore[arg-type]
    xyz, _ = ecef2output(np.column_stack([x, y, z]), None, frame)
    tt = tr.t_gps_s[ok]
    view = np.column_stack([np.interp(t_gps_s, tt, xyz[:, k]) for k in range(3)])
    return view, ""


def model_project(project: str | Path, *, plot: bool = False) -> dict[str, Any]:
    """Model ``products/cloud.laz`` of a project and write the products (module docstring).

    Returns
    -------
    dict
        The summary written to ``products/model.json`` (``warnings``: what the caller should say).
    """
    from mobilemap.io.las import read_las
    from mobilemap.io.las_extra import write_las_segments
    from mobilemap.io.model_products import (
        write_contours_dxf,
        write_contours_geojson,
        write_planes_csv,
        write_planes_geojson,
        write_profiles_csv,
    )
    from mobilemap.model.profiles import fixed_interval_profiles
    from mobilemap.model.street import model_cloud
    from mobilemap.project import load_project

    root = Path(project)
    cfg = load_project(root)
    opts = ModelOptions.model_validate(cfg.stage_options("model"))
    products = root / "products"
    cloud_path = products / "cloud.laz"
    if not cloud_path.exists():
        raise ConfigError(f"{cloud_path}: no cloud to model (run `mobilemap run` first)")
    res = read_las(cloud_path)
    cloud = res.data
    if len(cloud) == 0:
        raise ValidationError(f"{cloud_path}: the cloud is empty (no point): nothing to model")
    dims = set(res.report.extra.get("extra_dimensions", []))
    cov = cloud.cov6_m2 if {"sigma_x", "sigma_y", "sigma_z"} <= dims else None
    if cov is not None and not {"cov_xy", "cov_xz", "cov_yz"} <= dims:
        cov = cov.copy()
        cov[:, 3:] = 0.0  # sigmas without correlations: a diagonal covariance
    t: np.ndarray | None = cloud.t_gps_s
    if t is not None and (not np.all(np.isfinite(t)) or float(np.ptp(t)) == 0.0):
        t = None
    said: list[str] = []
    if cov is None:
        said.append(
            f"{cloud_path}: no covariance extra bytes (sigma_x, sigma_y, sigma_z): planes fitted"
            " unweighted, their sds from the residuals only"
        )
    view, note = _viewpoints(products, t, cfg.crs.output, cfg.crs.height)
    if note:
        said.append(note)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # said above, once, naming the file
        model = model_cloud(
            cloud.xyz_m,
            cov6_m2=cov,
            t_gps_s=t,
            column_id=cloud.column_id if "column_id" in dims else None,
            zero_neighbour=cloud.zero_neighbour if "zero_neighbour" in dims else None,
            viewpoint_m=view,
            settings=settings_from_options(opts, cfg.stage_options("georeference")),
        )
    notes = [n for n in model.notes if "covariance" not in n]
    crs_name = cfg.crs.output
    write_planes_csv(products / "planes.csv", model.planes)
    write_planes_geojson(products / "planes.geojson", model.planes, crs_name)
    write_contours_geojson(products / "contours.geojson", model.planes, crs_name)
    write_contours_dxf(products / "contours.dxf", model.planes)
    write_las_segments(
        cloud_path, products / "cloud-model.laz", model.segment_id, model.classification
    )
    tt, st, note = _track_stations(products)
    if note and opts.profile_interval_m > 0:
        said.append(note)
    profs = fixed_interval_profiles(
        cloud.column_id if "column_id" in dims else np.zeros(len(cloud), np.int64),
        t,
        opts.profile_interval_m,
        shot_id=cloud.shot_id if "shot_id" in dims else None,
        track_t_s=tt,
        track_station_m=st,
        resolution_m=model.resolution.horizontal_m
        if math.isfinite(model.resolution.horizontal_m)
        else 0.2,
    )
    rows = []
    for pr in profs:
        c = cloud.xyz_m[pr.index].mean(axis=0)
        rows.append(
            {"profile_id": pr.profile_id, "column_id": pr.column_id,
             "station_m": f"{pr.station_m:.3f}", "t_gps_s": f"{pr.t_gps_s:.6f}",
             "n_points": int(pr.index.size), "x_m": f"{c[0]:.4f}", "y_m": f"{c[1]:.4f}",
             "z_m": f"{c[2]:.4f}"}
        )  # fmt: skip
    write_profiles_csv(products / "profiles.csv", rows)
    cls, cnt = np.unique(model.classification, return_counts=True)
    summary: dict[str, Any] = {
        "cloud": str(cloud_path),
        "n_points": len(cloud),
        "n_planes": len(model.planes),
        "points_in_planes": int((model.segment_id > 0).sum()),
        "weighted": model.weighted,
        "rounds": model.rounds,
        "resolution_m": {
            "horizontal": model.resolution.horizontal_m,
            "vertical": model.resolution.vertical_m,
        },
        "classes": {str(int(c)): int(k) for c, k in zip(cls, cnt, strict=True)},
        "n_profiles": len(profs),
        "products": [
            str(products / n)
            for n in (
                "planes.csv",
                "planes.geojson",
                "contours.geojson",
                "contours.dxf",
                "cloud-model.laz",
                "profiles.csv",
            )
        ],  # fmt: skip
        "warnings": said,
        "notes": notes,
        "options": opts.model_dump(),
    }
    if plot:
        from mobilemap.model.plot import plot_planes

        summary["figures"] = [plot_planes(products / "model", cloud.xyz_m, model)]
    tmp = products / "model.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, default=float) + "\n", encoding="utf-8")
    tmp.replace(products / "model.json")
    return summary


def summary_line(doc: dict[str, Any]) -> str:
    """One line of a :func:`model_project` summary (the CLI's and the run log's)."""
    cls = doc["classes"]
    veg = sum(cls.get(k, 0) for k in ("3", "4", "5"))
    return (
        f"{doc['n_planes']} planes ({doc['points_in_planes']} of {doc['n_points']} points,"
        f" {'weighted' if doc['weighted'] else 'unweighted'}); ground {cls.get('2', 0)},"
        f" building {cls.get('6', 0)}, vegetation {veg}, unclassified {cls.get('1', 0)} points;"
        f" {doc['n_profiles']} profiles"
    )


def model_stage(root: str | Path) -> Any:
    """The model step as a stage of ``mobilemap run`` (``[options.run] model = true``)."""
    from mobilemap.pipeline.runlog import StageRun

    t0 = time.perf_counter()
    doc = model_project(root)
    run = StageRun(
        "model",
        False,
        time.perf_counter() - t0,
        summary_line(doc),
        [Path(p) for p in doc["products"]],
    )
    run.warnings = list(doc["warnings"])
    run.accounting = {"planes": doc["n_planes"], "points_in_planes": doc["points_in_planes"]}
    return run
