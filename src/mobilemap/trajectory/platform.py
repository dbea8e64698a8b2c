"""Platform presets: which constraints a carrier allows, and how level it stands at rest.

A wheeled platform (cart, trailer, car) neither slides sideways nor leaves the road: the
non-holonomic constraint (NHC) holds and its stops are zero-velocity updates (ZUPT). A handheld
unit obeys neither lateral rule; its stops are still stops. ``max_rest_tilt_deg`` bounds the
tilt the accelerometers may show at rest before the mounting is suspected (streets and parking
lots slope by a few degrees; a car tilted 13 deg on its mounting is a wrong mounting).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["PLATFORMS", "PlatformPreset", "platform_preset"]


@dataclass(frozen=True)
class PlatformPreset:
    """Constraints of one platform.

    Attributes
    ----------
    ekf : overrides of :class:`mobilemap.trajectory.ekf_config.EkfConfig`
    max_rest_tilt_deg : largest plausible tilt at rest, deg (None: any)
    """

    ekf: dict[str, Any]
    max_rest_tilt_deg: float | None


PLATFORMS: dict[str, PlatformPreset] = {
    # the simulated thesis platforms: the EkfConfig defaults are theirs
    "cart": PlatformPreset({"nhc": True, "zupt": True}, 10.0),
    "trailer": PlatformPreset({"nhc": True, "zupt": True}, 10.0),
    # a consumer MEMS IMU on a car: it rolls and pitches on its springs and slips sideways in
    # tight turns (a looser NHC), and its engine makes the IMU noise 15-90 times the data
    # sheet's (an accelerometer reading 1.013 g at rest): tuned on the real drive of
    # ../shared/realdata/gnss-imu-drive with the 11 x 15 s outage schedule
    "car": PlatformPreset(
        {
            "nhc": True,
            "zupt": True,
            "nhc_sd_mps": 0.2,
            "gyro_arw_dpsh": 12.0,
            "accel_vrw_mpssqrth": 2.0,
            "init_accel_bias_sd_mg": 15.0,
            "gyro_bias_sd_dps": 0.1,
            "gyro_scale_sd": 0.02,
        },
        8.0,
    ),
    "handheld": PlatformPreset({"nhc": False, "zupt": True}, None),
}


def platform_preset(name: str | None) -> PlatformPreset:
    """The preset of ``name`` (None: no override, any tilt)."""
    if name is None:
        return PlatformPreset({}, None)
    try:
        return PLATFORMS[name]
    except KeyError:
        raise KeyError(f"platform {name!r}: expected one of {', '.join(PLATFORMS)}") from None
