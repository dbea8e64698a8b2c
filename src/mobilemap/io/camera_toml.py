"""``raw/camera.toml``: the interior orientation of the camera (thesis 11.3).

Table ``[interior]``: ``width_px``, ``height_px``, ``pixel_mm``, ``focal_mm``, ``x0_mm``,
``y0_mm`` (required), ``k1_per_mm2``, ``k2_per_mm4`` (default 0), ``model``, and the one-sigma
values ``sd_<key>`` of focal, principal point and distortion (default 0: fixed).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from mobilemap.errors import ConfigError
from mobilemap.records import CameraInterior

__all__ = ["read_camera_toml"]

_REQUIRED = ("width_px", "height_px", "pixel_mm", "focal_mm", "x0_mm", "y0_mm")
_PARAMS = ("focal_mm", "x0_mm", "y0_mm", "k1_per_mm2", "k2_per_mm4")


def read_camera_toml(path: str | Path) -> CameraInterior:
    """Read the interior orientation.

    Raises
    ------
    ConfigError
        No such file, invalid TOML, no ``[interior]`` table, a missing, non-numeric or
        non-positive key (the file and the key named).
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such camera file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    t = doc.get("interior")
    if not isinstance(t, dict):
        raise ConfigError(
            f"{p}: no interior orientation: expected a table [interior] with"
            f" {', '.join(_REQUIRED)}; found tables {sorted(doc) or 'none'}"
        )
    missing = [k for k in _REQUIRED if k not in t]
    if missing:
        raise ConfigError(f"{p}: [interior] lacks {', '.join(missing)}")

    def num(key: str, default: float = 0.0) -> float:
        v = t.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{p}: [interior] {key}: expected a number, found {v!r}")
        return float(v)

    w, h = num("width_px"), num("height_px")
    if w != int(w) or h != int(h) or w <= 0 or h <= 0:
        raise ConfigError(f"{p}: [interior] width_px, height_px: expected positive integers")
    for k in ("pixel_mm", "focal_mm"):
        if num(k) <= 0:
            raise ConfigError(f"{p}: [interior] {k}: expected > 0, found {num(k)}")
    sd = tuple(num(f"sd_{k}") for k in _PARAMS)
    if any(s < 0 for s in sd):
        raise ConfigError(f"{p}: [interior] sd_* must be >= 0, found {sd}")
    return CameraInterior(
        model=str(t.get("model", "")),
        width_px=int(w),
        height_px=int(h),
        pixel_mm=num("pixel_mm"),
        focal_mm=num("focal_mm"),
        x0_mm=num("x0_mm"),
        y0_mm=num("y0_mm"),
        k1_per_mm2=num("k1_per_mm2"),
        k2_per_mm4=num("k2_per_mm4"),
        sd=(sd[0], sd[1], sd[2], sd[3], sd[4]),
    )
