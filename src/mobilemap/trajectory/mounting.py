"""IMU mounting: samples from the IMU's own axes to the body frame, and the attitude at rest.

The mounting is given as roll, pitch, yaw of the IMU axes in the body frame, in the convention
of :mod:`mobilemap.frames`: ``R_imu^b = Rz(yaw) Ry(pitch) Rx(roll)`` and ``v^b = R_imu^b v^imu``.
A mounting published as ``v^b = C v^imu`` with ``C = Euler_to_CTM(angles)`` (Groves, i.e.
``C = R(angles)^T``) converts with :func:`transposed_mounting_deg`.

:func:`level_at_rest` gives the roll and pitch of the body that the accelerometers show while
the platform stands still: a wheeled platform stands nearly level, so tens of degrees there
mean a wrong mounting rather than a steep street.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.records import ImuSamples

__all__ = ["RestAttitude", "imu2body", "level_at_rest", "transposed_mounting_deg"]


def _angles(rpy_deg: Any) -> np.ndarray:
    a = np.asarray(rpy_deg, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValidationError(f"IMU mounting: expected 3 finite angles (deg), found {rpy_deg!r}")
    return a


def imu2body(imu: ImuSamples, rpy_deg: Any) -> ImuSamples:
    """Rotate an IMU's rates, specific forces and field from its own axes to the body frame.

    Parameters
    ----------
    imu : ImuSamples
        Samples in the IMU's axes.
    rpy_deg : (3,) deg
        Roll, pitch, yaw of the IMU axes in the body frame: ``R_imu^b = Rz(yaw) Ry(pitch)
        Rx(roll)`` and ``v^b = R_imu^b v^imu``. An IMU mounted upside down with its x forward
        is ``[180, 0, 0]`` (its z up becomes the body's z down); an IMU whose x points to the
        body's right is ``[0, 0, 90]``.

    Returns
    -------
    ImuSamples
        The same epochs, body axes.

    Raises
    ------
    ValidationError
        Not three finite numbers.
    """
    r = frames.rpy2dcm(np.deg2rad(_angles(rpy_deg)))
    return dataclasses.replace(
        imu,
        gyro_radps=imu.gyro_radps @ r.T,
        accel_mps2=imu.accel_mps2 @ r.T,
        mag_gauss=imu.mag_gauss @ r.T,
    )


def transposed_mounting_deg(angles_deg: Any) -> np.ndarray:
    """The mounting of ``C = R(angles)^T`` in the convention of :func:`imu2body`, deg.

    For a mounting published as ``v^b = C v^imu`` with ``C = Rx(roll)^T Ry(pitch)^T Rz(yaw)^T``
    (Groves' ``Euler_to_CTM``). Example: the realdata drive's (180, -6.79, 185.35) gives
    (-179.364, 6.760, -174.612).
    """
    c = frames.rpy2dcm(np.deg2rad(_angles(angles_deg))).T
    return np.rad2deg(frames.dcm2rpy(c))


@dataclass(frozen=True)
class RestAttitude:
    """Roll and pitch of the body from the mean specific force of a still window.

    Attributes
    ----------
    roll_rad, pitch_rad : levelled attitude, rad
    tilt_rad : angle between the body z axis and the down direction, rad
    t_start_s, t_end_s : the window used, GPS s
    accel_norm_mps2 : norm of the mean specific force (about g when the window is still)
    """

    roll_rad: float
    pitch_rad: float
    tilt_rad: float
    t_start_s: float
    t_end_s: float
    accel_norm_mps2: float


def level_at_rest(
    imu: ImuSamples, *, window_s: float = 2.0, max_gyro_sd_radps: float | None = None
) -> RestAttitude | None:
    """The levelled attitude of the quietest window of the first minute (body-frame samples).

    The window of ``window_s`` with the smallest gyro sample sd among the first 60 s is taken
    as the platform at rest (a running engine vibrates, so no absolute threshold is assumed
    unless ``max_gyro_sd_radps`` is given). At rest the specific force is ``-g`` along the
    down direction: ``roll = atan2(-f_y, -f_z)``, ``pitch = atan2(f_x, hypot(f_y, f_z))``.

    Returns
    -------
    RestAttitude, or None when there are fewer than two windows' worth of samples or none is
    quiet enough.
    """
    t = imu.t_gps_s
    if len(t) < 4 or not t[-1] - t[0] > window_s:
        return None
    dt = float(np.median(np.diff(t)))
    n = max(int(round(window_s / dt)), 2)
    first = min(int(np.searchsorted(t, t[0] + 60.0)), len(t))
    starts = np.arange(0, max(first - n, 0) + 1, max(n // 2, 1))
    if starts.size == 0:
        return None
    sd = np.array([np.linalg.norm(imu.gyro_radps[s : s + n].std(axis=0)) for s in starts])
    k = int(np.argmin(sd))
    if max_gyro_sd_radps is not None and sd[k] > max_gyro_sd_radps:
        return None
    s = int(starts[k])
    f = imu.accel_mps2[s : s + n].mean(axis=0)
    roll = float(np.arctan2(-f[1], -f[2]))
    pitch = float(np.arctan2(f[0], np.hypot(f[1], f[2])))
    norm = float(np.linalg.norm(f))
    tilt = float(np.arccos(np.clip(-f[2] / norm, -1.0, 1.0))) if norm > 0 else float("nan")
    return RestAttitude(roll, pitch, tilt, float(t[s]), float(t[min(s + n, len(t)) - 1]), norm)
