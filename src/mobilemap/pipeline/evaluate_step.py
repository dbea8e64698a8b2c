"""Compare every product of a simulated project with its ``truth/`` (``mobilemap evaluate``).

Each product is optional: what exists is evaluated, what is missing is listed under
``missing``. Clouds are joined to the true shots on ``shot_id`` (DESIGN.md section 7).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.truth import (
    read_truth_photos,
    read_truth_shots,
    truth_latency,
    truth_outages,
    truth_trajectory,
)
from mobilemap.pipeline import products as prod
from mobilemap.qa.truth import calibration_errors, cloud_errors, shot_time_errors
from mobilemap.records import ScanShots
from mobilemap.trajectory.evaluate import compare_trajectories

__all__ = ["evaluate_project", "photo_time_errors"]


def photo_time_errors(photos_csv: str | Path, truth_csv: str | Path) -> dict[str, Any]:
    """``products/photos.csv`` against ``truth/photos.csv``, joined on the file name."""
    est = prod.read_photos(Path(photos_csv))
    truth = read_truth_photos(truth_csv)
    idx = [i for i, n in enumerate(est.names) if n in truth]
    e = np.array([est.t_gps_s[i] - truth[est.names[i]] for i in idx])
    sd = np.asarray(est.sd_t_s)[idx]
    ok = np.isfinite(e) & (sd > 0)
    return {
        "n_estimated": len(est.names),
        "n_truth": len(truth),
        "n_joined": len(idx),
        "sources": sorted(set(est.source)),
        "rms_ms": float(np.sqrt(np.mean(e[ok] ** 2)) * 1e3) if ok.any() else None,
        "max_abs_ms": float(np.max(np.abs(e[ok])) * 1e3) if ok.any() else None,
        "normalised_rms": float(np.sqrt(np.mean((e[ok] / sd[ok]) ** 2))) if ok.any() else None,
    }


def evaluate_project(project_dir: str | Path) -> dict[str, Any]:
    """Errors of every product of ``project_dir`` against its ``truth/``.

    Returns
    -------
    dict
        ``calibration``, ``shot_times``, ``photo_times`` (when the project has photos),
        ``trajectories`` (per method: all / inside / outside
        the GNSS outages), ``cloud`` (all and per range band: RMSE, percentiles, mean squared
        Mahalanobis distance, 95 % ellipsoid coverage) and ``missing`` (products not found).

    Raises
    ------
    ConfigError
        When the folder has no ``truth/`` (not a simulated project).
    """
    root = Path(project_dir)
    truth, products = root / "truth", root / "products"
    if not truth.is_dir():
        raise ConfigError(f"{root}: no truth/ folder; evaluate needs a simulated project")
    out: dict[str, Any] = {"project": str(root), "missing": []}

    cal_p, cal_t = products / "calibration.toml", truth / "calibration.toml"
    if cal_p.exists() and cal_t.exists():
        true_cal = read_calibration_toml(cal_t)
        base = truth_latency(truth)
        if base is not None:  # the latency the sync removes is the scanner's base latency
            true_cal = dataclasses.replace(true_cal, scanner_latency_s=base)
        out["calibration"] = calibration_errors(prod.read_calibration(cal_p), true_cal)
    else:
        out["missing"].append("products/calibration.toml")

    shots_t = truth / "shots.csv.gz"
    truth_shots = read_truth_shots(shots_t) if shots_t.exists() else None
    shots_p = products / "shots.npz"
    shots: ScanShots | None = None
    if shots_p.exists() and truth_shots is not None:
        shots = prod.read_shots(shots_p)
        out["shot_times"] = shot_time_errors(
            shots.shot_id,
            shots.t_gps_s,
            shots.sd_t_s,
            truth_shots["shot_id"],
            truth_shots["t_gps_s"],
        )
    else:
        out["missing"].append("products/shots.npz")

    photos_p, photos_t = products / "photos.csv", truth / "photos.csv"
    if photos_p.exists() and photos_t.exists():
        out["photo_times"] = photo_time_errors(photos_p, photos_t)

    traj_t = truth / "trajectory.npz"
    out["trajectories"] = {}
    if traj_t.exists():
        truth_traj = truth_trajectory(traj_t)
        outages = truth_outages(truth)
        for f in sorted(products.glob("trajectory-*.npz")):
            method = f.stem.removeprefix("trajectory-")
            est = prod.read_trajectory(f)
            out["trajectories"][method] = compare_trajectories(est, truth_traj, intervals=outages)
    if not out["trajectories"]:
        out["missing"].append("products/trajectory-<method>.npz")

    cloud_p = products / "cloud.laz"
    if cloud_p.exists() and truth_shots is not None:
        cloud = prod.read_cloud(cloud_p)
        rng = (shots.shot_id, shots.range_m) if shots is not None else None
        out["cloud"] = cloud_errors(
            cloud, truth_shots["shot_id"], truth_shots["xyz_m"], range_by_shot=rng
        )
    else:
        out["missing"].append("products/cloud.laz")
    return out
