"""A copy of a LAS/LAZ cloud with extra per-point float32 dimensions (assessment distances)."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np

from mobilemap.errors import ValidationError

__all__ = ["copy_las_with_extra"]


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
