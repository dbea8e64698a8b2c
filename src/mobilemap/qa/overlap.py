"""A reference brought to the assessed cloud's CRS and cropped to their common extent."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap.errors import ConfigError, EstimationError

__all__ = ["Overlap", "crop_to_overlap", "same_crs", "to_crs"]


def same_crs(a_wkt: str, b_wkt: str) -> bool:
    """Both CRS describe the same system (pyproj's equality, ignoring names)."""
    import pyproj

    return bool(
        pyproj.CRS.from_wkt(a_wkt).equals(pyproj.CRS.from_wkt(b_wkt), ignore_axis_order=True)
    )


def to_crs(xyz_m: np.ndarray, src_wkt: str, dst_wkt: str, *, what: str = "reference") -> np.ndarray:
    """Coordinates (N, 2 or 3) transformed from ``src_wkt`` to ``dst_wkt`` (x east, y north).

    Raises
    ------
    ConfigError
        Either CRS missing (``what`` names the data in the message).
    """
    import pyproj

    if not src_wkt:
        raise ConfigError(f"{what} has no CRS (the assessed cloud has one): cannot compare them")
    if not dst_wkt:
        raise ConfigError(f"the assessed cloud has no CRS but {what} has one: cannot compare them")
    p = np.asarray(xyz_m, float)
    if same_crs(src_wkt, dst_wkt):
        return p
    tr = pyproj.Transformer.from_crs(
        pyproj.CRS.from_wkt(src_wkt), pyproj.CRS.from_wkt(dst_wkt), always_xy=True
    )
    if p.shape[1] == 2:
        x, y = tr.transform(p[:, 0], p[:, 1])
        return np.column_stack([x, y])
    x, y, z = tr.transform(p[:, 0], p[:, 1], p[:, 2])
    return np.column_stack([x, y, z])


@dataclass(frozen=True)
class Overlap:
    """Masks of the points of each cloud inside the other's box widened by ``margin_m``."""

    cloud: np.ndarray
    reference: np.ndarray
    margin_m: float

    def counts(self) -> dict[str, int]:
        return {
            "cloud_inside": int(self.cloud.sum()),
            "cloud_outside": int((~self.cloud).sum()),
            "reference_inside": int(self.reference.sum()),
            "reference_outside": int((~self.reference).sum()),
        }


def crop_to_overlap(
    xyz_m: np.ndarray, ref_xyz_m: np.ndarray, *, margin_m: float = 1.0, horizontal: bool = False
) -> Overlap:
    """Points of each cloud within the other's bounding box plus ``margin_m``.

    ``horizontal`` compares x, y only (a 2D plan). Raises EstimationError when the two share
    nothing (the caller adds the file's name).
    """
    k = 2 if horizontal else 3
    p = np.asarray(xyz_m, float)[:, :k]
    q = np.asarray(ref_xyz_m, float)[:, :k]
    lo_p, hi_p = p.min(axis=0) - margin_m, p.max(axis=0) + margin_m
    lo_q, hi_q = q.min(axis=0) - margin_m, q.max(axis=0) + margin_m
    in_p = np.all((p >= lo_q) & (p <= hi_q), axis=1)
    in_q = np.all((q >= lo_p) & (q <= hi_p), axis=1)
    if not in_p.any() or not in_q.any():
        gap = np.maximum(np.maximum(lo_q - hi_p, lo_p - hi_q), 0.0)
        raise EstimationError(
            f"no overlap with the assessed cloud (boxes {float(np.linalg.norm(gap)):.1f} m apart"
            f" beyond a margin of {margin_m:g} m)"
        )
    return Overlap(in_p, in_q, float(margin_m))
