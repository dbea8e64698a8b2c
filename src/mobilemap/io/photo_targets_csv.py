"""``raw/photo_targets.csv``: targets measured in the calibration station's photos (thesis 11.3).

Columns ``photo, target_id, x_m, y_m, z_m, col_px, row_px``: the photo's file name, the target,
its known coordinates in the project's output CRS (heights as ``[crs] height``) and its image
position (pixels, ``col`` left to right, ``row`` top to bottom, centres at integers).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mobilemap.errors import ConfigError, ParseError

__all__ = ["PhotoTargets", "read_photo_targets"]

_COLUMNS = ("photo", "target_id", "x_m", "y_m", "z_m", "col_px", "row_px")


@dataclass(frozen=True, eq=False)
class PhotoTargets:
    """Rows of the file: photo (N,) str, target_id (N,) str, xyz_crs_m (N, 3), px (N, 2)."""

    photo: np.ndarray
    target_id: np.ndarray
    xyz_crs_m: np.ndarray
    px: np.ndarray
    source: str = ""

    def photos(self) -> list[str]:
        """The photo names, in the order of the file."""
        return list(dict.fromkeys(self.photo.tolist()))


def read_photo_targets(path: str | Path) -> PhotoTargets:
    """Read the file.

    Raises
    ------
    ConfigError
        No such file.
    ParseError
        A missing column, a non-numeric or non-finite value (file and line named), no row.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such photo targets file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParseError(f"cannot be read ({exc})", source=p) from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise ParseError(f"empty; expected the header {','.join(_COLUMNS)}", source=p)
    head = [h.strip() for h in rows[0]]
    missing = [c for c in _COLUMNS if c not in head]
    if missing:
        raise ParseError(f"line 1: header lacks {', '.join(missing)} (found {head})", source=p)
    ix = [head.index(c) for c in _COLUMNS]
    photo, tid, num = [], [], []
    for k, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        if len(row) < len(head):
            raise ParseError(f"line {k}: {len(row)} fields, expected {len(head)}", source=p)
        try:
            v = [float(row[i]) for i in ix[2:]]
        except ValueError:
            raise ParseError(f"line {k}: non-numeric coordinate in {row}", source=p) from None
        if not all(math.isfinite(x) for x in v):
            raise ParseError(f"line {k}: non-finite coordinate in {row}", source=p)
        photo.append(row[ix[0]].strip())
        tid.append(row[ix[1]].strip())
        num.append(v)
    if not num:
        raise ParseError("no target row after the header", source=p)
    a = np.asarray(num, dtype=np.float64)
    return PhotoTargets(np.array(photo), np.array(tid), a[:, :3], a[:, 3:], str(p))
