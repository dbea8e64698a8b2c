"""Compare every product of a simulated project with its ``truth/`` (``mobilemap evaluate``).

Each product is optional: what exists is evaluated, what is missing is listed under
``missing``. Clouds are joined to the true shots on ``shot_id`` (DESIGN.md section 7).
"""

from __future__ import annotations

import gzip
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.las import read_las
from mobilemap.qa.truth import calibration_errors, cloud_errors, shot_time_errors
from mobilemap.records import ScanShots, Trajectory
from mobilemap.sim.motion import Motion
from mobilemap.trajectory.evaluate import compare_trajectories

__all__ = [
    "evaluate_project",
    "photo_time_errors",
    "read_truth_photos",
    "read_truth_shots",
    "truth_outages",
    "truth_trajectory",
]


def read_truth_shots(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``truth/shots.csv.gz``: shot_id, t_gps_s, x, y, z (NaN for zero shots), is_zero."""
    path = Path(path)
    with gzip.open(path, "rt") as fh:
        header = fh.readline().strip().split(",")
        want = ["shot_id", "t_gps_s", "x", "y", "z", "is_zero"]
        if header != want:
            raise ConfigError(f"{path}: header {header}, expected {want}")
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    return {
        "shot_id": data[:, 0].astype(np.int64),
        "t_gps_s": data[:, 1],
        "xyz_m": data[:, 2:5],
        "is_zero": data[:, 5].astype(bool),
    }


def truth_trajectory(path: str | Path) -> Trajectory:
    """The true trajectory of a simulated project (``truth/trajectory.npz``)."""
    return Motion.load(path).to_trajectory()


def truth_outages(truth: str | Path) -> list[tuple[float, float]]:
    """GNSS outage spans (GPS s) of a simulated project's ``truth/`` folder, if recorded."""
    clocks = Path(truth) / "clocks.toml"
    if not clocks.exists():
        return []
    gnss = tomllib.loads(clocks.read_text()).get("gnss", {})
    return [(float(a), float(b)) for a, b in gnss.get("outages_gps_s", [])]


def read_truth_photos(path: str | Path) -> dict[str, float]:
    """``truth/photos.csv``: the true exposure GPS time of every photo, by file name."""
    import csv

    with Path(path).open(encoding="ascii") as fh:
        return {r["file"]: float(r["t_gps_s"]) for r in csv.DictReader(fh)}


def photo_time_errors(photos_csv: str | Path, truth_csv: str | Path) -> dict[str, Any]:
    """``products/photos.csv`` against ``truth/photos.csv``, joined on the file name."""
    from mobilemap.pipeline.photo_step import read_photos_csv

    est = read_photos_csv(photos_csv)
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
        out["calibration"] = calibration_errors(
            read_calibration_toml(cal_p), read_calibration_toml(cal_t)
        )
    else:
        out["missing"].append("products/calibration.toml")

    shots_t = truth / "shots.csv.gz"
    truth_shots = read_truth_shots(shots_t) if shots_t.exists() else None
    shots_p = products / "shots.npz"
    shots: ScanShots | None = None
    if shots_p.exists() and truth_shots is not None:
        shots = ScanShots.load(shots_p)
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
            est = Trajectory.load(f)
            out["trajectories"][method] = compare_trajectories(est, truth_traj, intervals=outages)
    if not out["trajectories"]:
        out["missing"].append("products/trajectory-<method>.npz")

    cloud_p = products / "cloud.laz"
    if cloud_p.exists() and truth_shots is not None:
        cloud = read_las(cloud_p).data
        rng = (shots.shot_id, shots.range_m) if shots is not None else None
        out["cloud"] = cloud_errors(
            cloud, truth_shots["shot_id"], truth_shots["xyz_m"], range_by_shot=rng
        )
    else:
        out["missing"].append("products/cloud.laz")
    return out
