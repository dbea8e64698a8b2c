"""ASTM E57 scans, read and written with pye57 (optional extra ``mobilemap[e57]``).

Each scan becomes one Cloud. With ``apply_pose=True`` (default) points are in the file's
common frame (the scan pose, rotation quaternion + translation, applied); with ``False`` in the
scanner's own frame. Spherical scans are converted to Cartesian coordinates.

Intensity: E57 stores floats with per-scan limits. Limits within [0, 1] (normalised, as
:func:`write_e57` writes them) are scaled by 65535; otherwise values are rounded. Either way
they are clipped to the uint16 range of ``Cloud.intensity``. Points the file flags invalid
(``cartesianInvalidState``) are counted in ``report.extra["invalid_points"]``.

:func:`write_e57` stores coordinates and intensity only (E57 has no field for per-point
covariance, time or ids); use LAS/LAZ for complete clouds.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from mobilemap.errors import FormatNotSupported, ParseError
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.records import Cloud

_INSTALL_HINT = "reading E57 needs pye57: pip install 'mobilemap[e57]' (or pip install pye57)"


def _pye57() -> Any:
    try:
        import pye57
    except ImportError as exc:
        raise FormatNotSupported(_INSTALL_HINT) from exc
    return pye57


def _quat2dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), the E57 pose convention."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _intensity_max(header: Any, values: np.ndarray) -> float:
    try:
        return float(header["intensityLimits"]["intensityMaximum"].value())
    except Exception:  # limits are optional in E57
        return float(values.max()) if values.size else 0.0


def read_e57(
    path: str | Path, *, apply_pose: bool = True, on_error: OnError = "raise"
) -> ReadResult[list[Cloud]]:
    """Read every scan of an E57 file.

    Returns
    -------
    ReadResult of list of Cloud
        One Cloud per scan. ``report.extra``: ``poses`` (per scan: ``rotation`` quaternion
        w, x, y, z and ``translation``, m), ``names``, ``invalid_points``.
    """
    pye57 = _pye57()
    on_error = check_on_error(on_error)
    path = Path(path)
    report = ReadReport(source=str(path), format="e57", on_error=on_error)
    try:
        e57 = pye57.E57(str(path))
    except Exception as exc:  # libE57 raises its own exception types
        raise ParseError(f"not a readable E57 file ({exc})", source=path) from exc
    clouds: list[Cloud] = []
    poses: list[dict[str, list[float]]] = []
    names: list[str] = []
    invalid = 0
    try:
        for i in range(e57.scan_count):
            header = e57.get_header(i)
            data = e57.read_scan(i, intensity=True, transform=True, ignore_missing_fields=True)
            xyz = np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]])
            rot = np.asarray(header.rotation, dtype=np.float64)
            tr = np.asarray(header.translation, dtype=np.float64)
            if not apply_pose and header.has_pose():
                xyz = (xyz - tr) @ _quat2dcm(rot)  # R^T (p - t), row vectors
            intensity: Any = None
            if "intensity" in data:
                val = np.asarray(data["intensity"], dtype=np.float64)
                imax = _intensity_max(header.node, val)
                scaled = val * 65535.0 if imax <= 1.0 else val
                intensity = np.clip(np.round(scaled), 0, 65535)
            invalid += int(header.point_count) - len(xyz)
            clouds.append(Cloud(xyz_m=xyz, intensity=intensity))
            poses.append({"rotation": rot.tolist(), "translation": tr.tolist()})
            names.append(str(header["name"].value()))
            report.accept("point", len(xyz))
    finally:
        e57.close()
    report.bytes_read = path.stat().st_size
    report.extra.update(poses=poses, names=names, invalid_points=invalid, scans=len(clouds))
    return ReadResult(clouds, report)


def write_e57(
    path: str | Path,
    clouds: Cloud | Sequence[Cloud],
    *,
    rotations: Sequence[Any] | None = None,
    translations: Sequence[Any] | None = None,
) -> None:
    """Write clouds as the scans of an E57 file (coordinates and normalised intensity).

    Parameters
    ----------
    clouds : Cloud or sequence of Cloud
        Points in each scan's own frame.
    rotations : sequence of array_like (4,), optional
        Pose quaternion (w, x, y, z) of each scan; identity by default.
    translations : sequence of array_like (3,), optional
        Pose translation of each scan, m; zero by default.
    """
    pye57 = _pye57()
    items = [clouds] if isinstance(clouds, Cloud) else list(clouds)
    e57 = pye57.E57(str(path), mode="w")
    try:
        for i, c in enumerate(items):
            data = {
                "cartesianX": np.ascontiguousarray(c.xyz_m[:, 0]),
                "cartesianY": np.ascontiguousarray(c.xyz_m[:, 1]),
                "cartesianZ": np.ascontiguousarray(c.xyz_m[:, 2]),
                "intensity": (c.intensity / 65535.0).astype(np.float32),
            }
            rot = np.array([1.0, 0, 0, 0]) if rotations is None else np.asarray(rotations[i], float)
            tr = np.zeros(3) if translations is None else np.asarray(translations[i], float)
            # bounding box in the common frame (pye57 reads it from the header we pass)
            glob = c.xyz_m @ _quat2dcm(rot).T + tr
            lo, hi = glob.min(axis=0), glob.max(axis=0)
            hdr = SimpleNamespace(
                intensityMinimum=0.0,
                intensityMaximum=1.0,
                name=f"Scan {i}",
                rotation=rot,
                translation=tr,
                xMinimum=lo[0],
                yMinimum=lo[1],
                zMinimum=lo[2],
                xMaximum=hi[0],
                yMaximum=hi[1],
                zMaximum=hi[2],
            )
            e57.write_scan_raw(data, scan_header=hdr, rotation=rot, translation=tr)
    finally:
        e57.close()


__all__ = ["read_e57", "write_e57"]
