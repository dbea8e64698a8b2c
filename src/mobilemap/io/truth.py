"""The ``truth/`` files of a simulated project (DESIGN.md section 7), read without the simulator.

- ``truth/shots.csv.gz`` (:func:`read_truth_shots`): ``shot_id, t_gps_s, x, y, z, is_zero``
  (coordinates in the project's output CRS, NaN for zero shots; later columns ignored);
- ``truth/trajectory.npz`` (:func:`read_truth_motion`, :func:`truth_trajectory`): the true
  motion, a saved :class:`mobilemap.records.Motion`;
- ``truth/clocks.toml`` (:func:`read_truth_clocks`, :func:`truth_outages`,
  :func:`truth_latency`): the simulated clocks, links and GNSS outages;
- ``truth/photos.csv`` (:func:`read_truth_photos`): the true exposure GPS time of every photo.
"""

from __future__ import annotations

import csv
import gzip
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError, ParseError
from mobilemap.records import Motion, Trajectory

__all__ = [
    "read_truth_clocks",
    "read_truth_motion",
    "read_truth_photos",
    "read_truth_shots",
    "truth_latency",
    "truth_outages",
    "truth_trajectory",
]

_SHOT_COLUMNS = ["shot_id", "t_gps_s", "x", "y", "z", "is_zero"]


def read_truth_shots(path: str | Path) -> dict[str, np.ndarray]:
    """``truth/shots.csv.gz``: ``shot_id`` (N,), ``t_gps_s`` (N,) s, ``xyz_m`` (N, 3), ``is_zero``.

    Raises
    ------
    ConfigError
        A header that does not start with ``shot_id, t_gps_s, x, y, z, is_zero``.
    ParseError
        Not gzip, or rows that are not numbers.
    """
    path = Path(path)
    try:
        with gzip.open(path, "rt") as fh:
            header = fh.readline().strip().split(",")
            if header[: len(_SHOT_COLUMNS)] != _SHOT_COLUMNS:
                raise ConfigError(f"{path}: header {header}, expected {_SHOT_COLUMNS}")
            data = np.loadtxt(fh, delimiter=",", ndmin=2, usecols=range(len(_SHOT_COLUMNS)))
    except (OSError, EOFError, ValueError) as exc:
        raise ParseError(f"not a truth shot table ({exc})", source=str(path)) from None
    return {
        "shot_id": data[:, 0].astype(np.int64),
        "t_gps_s": data[:, 1],
        "xyz_m": data[:, 2:5],
        "is_zero": data[:, 5].astype(bool),
    }


def read_truth_motion(path: str | Path) -> Motion:
    """``truth/trajectory.npz``: the true motion of the navigation centre."""
    return Motion.load(path)


def truth_trajectory(path: str | Path) -> Trajectory:
    """The true trajectory of a simulated project (``truth/trajectory.npz``), no covariance."""
    return read_truth_motion(path).to_trajectory()


def read_truth_clocks(truth: str | Path) -> dict[str, Any]:
    """``truth/clocks.toml`` of a ``truth/`` folder as a dict (empty when absent)."""
    p = Path(truth) / "clocks.toml"
    if not p.exists():
        return {}
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParseError(f"not valid TOML ({exc})", source=str(p)) from None


def truth_outages(truth: str | Path) -> list[tuple[float, float]]:
    """GNSS outage spans (GPS s) of a simulated project's ``truth/`` folder, if recorded."""
    gnss = read_truth_clocks(truth).get("gnss", {})
    return [(float(a), float(b)) for a, b in gnss.get("outages_gps_s", [])]


def truth_latency(truth: str | Path) -> float | None:
    """The simulated scanner's base latency, s (``[scanner] latency_base_s``), if recorded.

    The announcement latency the sync stage removes is this base (each file's own latency
    scatters about it), not the nominal latency of ``truth/calibration.toml``.
    """
    v = read_truth_clocks(truth).get("scanner", {}).get("latency_base_s")
    return None if v is None else float(v)


def read_truth_photos(path: str | Path) -> dict[str, float]:
    """``truth/photos.csv``: the true exposure GPS time of every photo, by file name."""
    with Path(path).open(encoding="ascii") as fh:
        return {r["file"]: float(r["t_gps_s"]) for r in csv.DictReader(fh)}
