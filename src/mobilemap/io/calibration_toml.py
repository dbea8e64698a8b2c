"""Calibration TOML, the contract of DESIGN.md section 7.

Sections and keys (angles in degrees, lengths in metres, ``sd_*`` one-sigma)::

    [boresight]          omega_deg, phi_deg, kappa_deg, sd_omega_deg, sd_phi_deg, sd_kappa_deg
    [lever_arm]          x_m, y_m, z_m, sd_x_m, sd_y_m, sd_z_m   (scanner centre, body frame)
    [antenna_lever_arm]  x_m, y_m, z_m, sd_x_m, sd_y_m, sd_z_m   (GNSS antenna, body frame)
    [time]               scanner_latency_s, sd_scanner_latency_s
    [camera_boresight]   as [boresight]   (optional)
    [camera_lever_arm]   as [lever_arm]   (optional)

Read with :mod:`tomllib`, written with ``tomli_w``. Degrees are written with ``repr`` precision
so a write/read round trip returns the same radians to within one rounding of the conversion.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from mobilemap.errors import ConfigError
from mobilemap.io.atomic import atomic_write_text
from mobilemap.records import Calibration

ANGLE_KEYS = ("omega_deg", "phi_deg", "kappa_deg")
ANGLE_SD_KEYS = ("sd_omega_deg", "sd_phi_deg", "sd_kappa_deg")
ARM_KEYS = ("x_m", "y_m", "z_m")
ARM_SD_KEYS = ("sd_x_m", "sd_y_m", "sd_z_m")
TIME_KEYS = ("scanner_latency_s", "sd_scanner_latency_s")


def _angles(v: tuple[float, float, float], keys: tuple[str, ...]) -> dict[str, float]:
    return {k: math.degrees(x) for k, x in zip(keys, v, strict=True)}


def _lengths(v: tuple[float, float, float], keys: tuple[str, ...]) -> dict[str, float]:
    return {k: float(x) for k, x in zip(keys, v, strict=True)}


def write_calibration_toml(
    path: str | Path, cal: Calibration, *, comment: str | None = None
) -> None:
    """Write a calibration (see the module docstring for the layout).

    Parameters
    ----------
    comment : str, optional
        Written as ``#`` lines at the top (e.g. how the calibration was obtained).
    """
    doc: dict[str, Any] = {
        "boresight": {
            **_angles(cal.boresight_rad, ANGLE_KEYS),
            **_angles(cal.sd_boresight_rad, ANGLE_SD_KEYS),
        },
        "lever_arm": {
            **_lengths(cal.lever_arm_m, ARM_KEYS),
            **_lengths(cal.sd_lever_arm_m, ARM_SD_KEYS),
        },
        "antenna_lever_arm": {
            **_lengths(cal.antenna_lever_arm_m, ARM_KEYS),
            **_lengths(cal.sd_antenna_lever_arm_m, ARM_SD_KEYS),
        },
        "time": {
            "scanner_latency_s": float(cal.scanner_latency_s),
            "sd_scanner_latency_s": float(cal.sd_scanner_latency_s),
        },
    }
    if cal.camera_boresight_rad is not None:
        sd = cal.sd_camera_boresight_rad or (0.0, 0.0, 0.0)
        doc["camera_boresight"] = {
            **_angles(cal.camera_boresight_rad, ANGLE_KEYS),
            **_angles(sd, ANGLE_SD_KEYS),
        }
    if cal.camera_lever_arm_m is not None:
        sd = cal.sd_camera_lever_arm_m or (0.0, 0.0, 0.0)
        doc["camera_lever_arm"] = {
            **_lengths(cal.camera_lever_arm_m, ARM_KEYS),
            **_lengths(sd, ARM_SD_KEYS),
        }
    head = ""
    if comment:
        head = "".join(f"# {line}\n" for line in comment.splitlines()) + "\n"
    atomic_write_text(path, head + tomli_w.dumps(doc))


def _get(doc: dict[str, Any], path: Path, section: str, key: str) -> float:
    sec = doc.get(section)
    if not isinstance(sec, dict):
        raise ConfigError(f"{path}: section [{section}] missing")
    if key not in sec:
        raise ConfigError(f"{path}: [{section}] lacks key {key!r}")
    v = sec[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"{path}: [{section}] {key} = {v!r}, expected a number")
    return float(v)


def _triple(
    doc: dict[str, Any], path: Path, section: str, keys: tuple[str, ...], deg: bool
) -> tuple[float, float, float]:
    vals = [_get(doc, path, section, k) for k in keys]
    if deg:
        vals = [math.radians(v) for v in vals]
    return (vals[0], vals[1], vals[2])


def read_calibration_toml(path: str | Path) -> Calibration:
    """Read a calibration TOML.

    Raises
    ------
    ConfigError
        Unreadable TOML, or a missing section or key (named with the file), a negative
        latency, or a value that the Calibration rejects (negative sigma, non-finite).
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    kw: dict[str, Any] = {
        "boresight_rad": _triple(doc, path, "boresight", ANGLE_KEYS, True),
        "sd_boresight_rad": _triple(doc, path, "boresight", ANGLE_SD_KEYS, True),
        "lever_arm_m": _triple(doc, path, "lever_arm", ARM_KEYS, False),
        "sd_lever_arm_m": _triple(doc, path, "lever_arm", ARM_SD_KEYS, False),
        "antenna_lever_arm_m": _triple(doc, path, "antenna_lever_arm", ARM_KEYS, False),
        "sd_antenna_lever_arm_m": _triple(doc, path, "antenna_lever_arm", ARM_SD_KEYS, False),
        "scanner_latency_s": _get(doc, path, "time", "scanner_latency_s"),
        "sd_scanner_latency_s": _get(doc, path, "time", "sd_scanner_latency_s"),
    }
    if "camera_boresight" in doc:
        kw["camera_boresight_rad"] = _triple(doc, path, "camera_boresight", ANGLE_KEYS, True)
        kw["sd_camera_boresight_rad"] = _triple(doc, path, "camera_boresight", ANGLE_SD_KEYS, True)
    if "camera_lever_arm" in doc:
        kw["camera_lever_arm_m"] = _triple(doc, path, "camera_lever_arm", ARM_KEYS, False)
        kw["sd_camera_lever_arm_m"] = _triple(doc, path, "camera_lever_arm", ARM_SD_KEYS, False)
    if kw["scanner_latency_s"] < 0:
        # the announcement follows the pair's last shot (thesis 7.5.2)
        raise ConfigError(
            f"{path}: [time] scanner_latency_s = {kw['scanner_latency_s']!r}: expected a"
            " latency >= 0 s (the announcement follows the shots)"
        )
    try:
        return Calibration(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


__all__ = ["read_calibration_toml", "write_calibration_toml"]
