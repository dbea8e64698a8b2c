"""A copy of a LAS/LAZ cloud with extra per-point float32 dimensions (assessment distances)."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np

from mobilemap.errors import ValidationError

__all__ = ["copy_las_with_extra", "write_las_segments"]


def copy_las_with_extra(src: str | Path, dst: str | Path, extra: dict[str, np.ndarray]) -> int:
    """Write ``src`` to ``dst`` with every array of ``extra`` (name -> (N,) values, NaN where
    unknown) as a float32 extra-bytes dimension; returns the point count. An existing dimension
    of that name is overwritten."""
    las = laspy.read(src)
    n = len(las.points)
    for name, v in extra.items():
        v = np.asarray(v)
        if v.shape != (n,):
            raise ValidationError(f"{dst}: {name} has shape {v.shape}, expected ({n},)")
        if name not in las.point_format.dimension_names:
            las.add_extra_dim(laspy.ExtraBytesParams(name=name, type=np.float32))
        las[name] = v.astype(np.float32)
    las.write(dst)
    return n


def write_las_segments(
    src: str | Path, dst: str | Path, segment_id: np.ndarray, classification: np.ndarray
) -> int:
    """Write ``src`` to ``dst`` with a ``segment_id`` extra byte (uint32, 0 for no plane) and the
    LAS ``classification`` given (N,) each; returns the point count."""
    from mobilemap.io.atomic import commit, temporary_for

    las = laspy.read(src)
    n = len(las.points)
    for name, v in (("segment_id", segment_id), ("classification", classification)):
        if np.asarray(v).shape != (n,):
            raise ValidationError(f"{dst}: {name} has shape {np.asarray(v).shape}, expected ({n},)")
    if "segment_id" not in las.point_format.dimension_names:
        las.add_extra_dim(laspy.ExtraBytesParams(name="segment_id", type=np.uint32))
    las["segment_id"] = np.asarray(segment_id, np.uint32)
    las.classification = np.asarray(classification, np.uint8)
    tmp = temporary_for(Path(dst))
    las.write(tmp, do_compress=Path(dst).suffix.lower() == ".laz")
    commit(tmp, Path(dst))
    return n
