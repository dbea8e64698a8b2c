"""Every product of ``products/``, read and written through :mod:`mobilemap.io` and the
containers' own ``save``/``load``.

Each write goes to a temporary file in ``products/`` that is renamed over the product, so a run
killed at any moment leaves the previous product or none, never half of one. A product that does
not read back (truncated, damaged) is a :class:`~mobilemap.errors.DamagedProductError` that
names it and says what to do. Reads made through
:class:`~mobilemap.pipeline.inputs.ProjectInputs` are tracked as inputs of the current stage.

Names (DESIGN.md section 7): ``calibration.toml``, ``calibration-report.md``, ``shots.npz`` (a
saved :class:`~mobilemap.records.ScanShots`), ``sync.json`` (the shot timing and the clock
model of the sync stage), ``photos.csv``, ``trajectory-<method>.npz`` / ``.csv``, ``cloud.laz``,
``shares.npz``.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from mobilemap.errors import DamagedProductError, MissingInputError, MobilemapError
from mobilemap.io.calibration_toml import read_calibration_toml, write_calibration_toml
from mobilemap.io.las import read_las, write_las
from mobilemap.io.photos_csv import read_photos_csv, write_photos_csv
from mobilemap.io.trajectory_csv import write_trajectory_csv
from mobilemap.pipeline.shots_file import ShotsFile, ShotsWriter
from mobilemap.records import Calibration, Cloud, PhotoTimes, ScanShots, Trajectory

__all__ = [
    "CALIBRATION",
    "CLOUD",
    "PHOTOS",
    "SHOTS",
    "SYNC",
    "atomic",
    "ShotsFile",
    "ShotsWriter",
    "open_shots",
    "read_calibration",
    "read_cloud",
    "read_photos",
    "read_shots",
    "read_trajectory",
    "trajectory_names",
    "write_calibration",
    "write_cloud",
    "write_json",
    "write_photos",
    "write_shots",
    "write_text",
    "write_trajectory",
]

CALIBRATION = "calibration.toml"
SHOTS = "shots.npz"
SYNC = "sync.json"
PHOTOS = "photos.csv"
CLOUD = "cloud.laz"
T = TypeVar("T")


def trajectory_names(method: str) -> tuple[str, str]:
    """The ``.npz`` and ``.csv`` product names of a trajectory method."""
    return f"trajectory-{method}.npz", f"trajectory-{method}.csv"


@contextlib.contextmanager
def atomic(path: str | Path) -> Iterator[Path]:
    """A temporary path next to ``path`` (same suffix) renamed over it when the block ends."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.stem}.partial-{os.getpid()}{p.suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)


def _read(path: Path, what: str, read: Callable[[Path], T]) -> T:
    name = f"products/{path.name}"
    if not path.is_file():
        raise MissingInputError(
            f"{name}: no such product; run the {what} stage first (mobilemap run)",
            source=str(path),
        )
    remedy = "rerun mobilemap run (or mobilemap run --force)"
    try:
        return read(path)
    except DamagedProductError as exc:
        raise DamagedProductError(name, exc.detail, remedy) from None
    except (MobilemapError, OSError, ValueError, EOFError, KeyError) as exc:
        raise DamagedProductError(name, f"{type(exc).__name__}: {exc}", remedy) from None
    except Exception as exc:  # noqa: BLE001 - a third-party reader's own error on a bad file
        raise DamagedProductError(name, type(exc).__name__, remedy) from None


def write_calibration(path: Path, cal: Calibration, comment: str) -> Path:
    with atomic(path) as tmp:
        write_calibration_toml(tmp, cal, comment=comment)
    return path


def read_calibration(path: Path) -> Calibration:
    return _read(path, "calibration", read_calibration_toml)


def write_shots(path: Path, shots: ScanShots) -> Path:
    with atomic(path) as tmp:
        shots.save(tmp, compress=False)  # zlib took a third of the run
    return path


def read_shots(path: Path) -> ScanShots:
    return _read(path, "sync", ScanShots.load)


def write_photos(path: Path, photos: PhotoTimes) -> Path:
    with atomic(path) as tmp:
        write_photos_csv(tmp, photos)
    return path


def open_shots(path: Path) -> ShotsFile:
    """``products/shots.npz`` for reading by blocks (:class:`ShotsFile`; close it)."""
    return _read(path, "sync", ShotsFile)


def read_photos(path: Path) -> PhotoTimes:
    return _read(path, "sync", lambda p: read_photos_csv(p).data)


def write_trajectory(products: Path, traj: Trajectory, method: str) -> tuple[Path, Path]:
    npz, csv = (products / n for n in trajectory_names(method))
    with atomic(csv) as tmp:
        write_trajectory_csv(tmp, traj)
    with atomic(npz) as tmp:
        traj.save(tmp, compress=False)
    return npz, csv


def read_trajectory(path: Path) -> Trajectory:
    return _read(path, "trajectory", Trajectory.load)


def write_cloud(path: Path, cloud: Cloud) -> Path:
    with atomic(path) as tmp:
        write_las(tmp, cloud, crs_wkt=cloud.crs_wkt or None)
    return path


def read_cloud(path: Path) -> Cloud:
    cloud = _read(path, "georeference", lambda p: read_las(p).data)
    return cloud


def write_json(path: Path, doc: Any) -> Path:
    with atomic(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True, default=float) + "\n")
    return path


def write_text(path: Path, text: str) -> Path:
    with atomic(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def write_arrays(path: Path, arrays: dict[str, Any]) -> Path:
    """An ``.npz`` of named arrays (``shares.npz``)."""

    with atomic(path) as tmp:
        np.savez_compressed(tmp, **arrays)
    return path
