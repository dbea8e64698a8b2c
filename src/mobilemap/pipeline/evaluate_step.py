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

__all__ = ["evaluate_project", "read_truth_shots", "truth_outages", "truth_trajectory"]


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


def evaluate_project(project_dir: str | Path) -> dict[str, Any]:
    """Errors of every product of ``project_dir`` against its ``truth/``.

    Returns
    -------
    dict
        ``calibration``, ``shot_times``, ``trajectories`` (per method: all / inside / outside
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
