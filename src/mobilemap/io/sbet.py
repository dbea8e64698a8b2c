"""Applanix SBET (Smoothed Best Estimate of Trajectory) files, ``sbet_*.out``.

No header; one record of 17 little-endian float64 per epoch (:data:`SBET_DTYPE`), as Applanix
POSPac documents it: time (GPS seconds of week), latitude, longitude (rad), altitude (m,
ellipsoidal), x/y/z velocity (m/s), roll, pitch, platform heading, wander angle (rad), x/y/z
body acceleration (m/s^2), x/y/z body angular rate (rad/s).

The documentation names the velocity axes only "x, y, z". Checked on the realdata leeward
``sbet.out`` against velocities differenced from its positions (agreement to 1e-2 m/s at
100 m/s): they are in the *wander-azimuth* frame, x north and y **west** rotated by the wander
angle ``alpha`` about the vertical, z **up**. Hence::

    v_n =   vx cos(alpha) - vy sin(alpha)
    v_e = -(vx sin(alpha) + vy cos(alpha))
    v_d = -vz

The platform heading is taken as the true heading (yaw), wrapped to [-pi, pi).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mobilemap.errors import ParseError, TruncatedRecordError, ValidationError
from mobilemap.io.atomic import atomic_write_bytes
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_not_empty,
    check_on_error,
    in_time_order,
)
from mobilemap.records import Trajectory

SBET_FIELDS: tuple[str, ...] = (
    "time",
    "latitude",
    "longitude",
    "altitude",
    "x_velocity",
    "y_velocity",
    "z_velocity",
    "roll",
    "pitch",
    "platform_heading",
    "wander_angle",
    "x_acceleration",
    "y_acceleration",
    "z_acceleration",
    "x_angular_rate",
    "y_angular_rate",
    "z_angular_rate",
)
#: One SBET record.
SBET_DTYPE = np.dtype([(f, "<f8") for f in SBET_FIELDS])


@dataclass(frozen=True)
class SbetData:
    """An SBET file: the trajectory and the 17 raw columns.

    Attributes
    ----------
    trajectory : Trajectory
        Pose in our conventions (NED velocity, yaw in [-pi, pi)); no covariance (an SBET has
        none; POSPac writes it in a separate ``smrmsg`` file).
    raw : ndarray of shape (N,), dtype SBET_DTYPE
        The records as stored, rows as accepted.
    """

    trajectory: Trajectory
    raw: np.ndarray

    @property
    def accel_body_mps2(self) -> np.ndarray:
        """Body acceleration, shape (N, 3), m/s^2."""
        r = self.raw
        return np.column_stack([r["x_acceleration"], r["y_acceleration"], r["z_acceleration"]])

    @property
    def rate_body_radps(self) -> np.ndarray:
        """Body angular rate, shape (N, 3), rad/s."""
        r = self.raw
        return np.column_stack([r["x_angular_rate"], r["y_angular_rate"], r["z_angular_rate"]])


def wander2ned(vx: np.ndarray, vy: np.ndarray, vz: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """SBET wander-frame velocity to NED, shape (N, 3), m/s (see the module docstring)."""
    c, s = np.cos(alpha), np.sin(alpha)
    return np.column_stack([vx * c - vy * s, -(vx * s + vy * c), -vz])


def ned2wander(vel_ned: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """NED velocity to SBET wander-frame (x, y, z), shape (N, 3), m/s."""
    vn, ve, vd = vel_ned[:, 0], vel_ned[:, 1], vel_ned[:, 2]
    c, s = np.cos(alpha), np.sin(alpha)
    return np.column_stack([vn * c - ve * s, -(vn * s + ve * c), -vd])


def read_sbet(
    path: str | Path, *, week: int | None = None, on_error: OnError = "raise"
) -> ReadResult[SbetData]:
    """Read an SBET file.

    Parameters
    ----------
    path : path
    week : int, optional
        Full GPS week of the first epoch. With it ``t_gps_s`` is GPS seconds since the GPS
        epoch (end-of-week wraps unwrapped); without it ``t_gps_s`` holds the file's seconds
        of week unchanged and ``report.extra["time"] == "tow"``.
    on_error : {"raise", "warn", "skip"}
        Policy for a trailing partial record (``"truncated"``) and epochs not after the
        previous one (``"time_order"``, rejected alone).

    Returns
    -------
    ReadResult of SbetData
    """
    from mobilemap import frames, timebase

    on_error = check_on_error(on_error)
    path = Path(path)
    name = str(path)
    report = ReadReport(source=name, format="sbet", on_error=on_error)
    buf = path.read_bytes()
    check_not_empty(len(buf), path, "an SBET file")
    report.bytes_read = len(buf)
    n = len(buf) // SBET_DTYPE.itemsize
    rest = len(buf) - n * SBET_DTYPE.itemsize
    if rest:
        report.bytes_skipped += rest
        report.reject(
            "truncated",
            TruncatedRecordError(
                f"{rest} bytes left, expected a {SBET_DTYPE.itemsize}-byte record",
                source=name,
                offset=n * SBET_DTYPE.itemsize,
            ),
        )
    raw = np.frombuffer(buf, SBET_DTYPE, n).copy()
    tow = raw["time"]
    t = np.asarray(timebase.unwrap_tow(tow), dtype=np.float64) if week is not None else tow
    keep = in_time_order(t, strict=True) | ~np.isfinite(t)
    for i in np.flatnonzero(~keep):
        report.reject(
            "time_order",
            ParseError(
                f"time {t[i]!r} s out of order (the epochs around it are kept)",
                source=name,
                offset=int(i) * SBET_DTYPE.itemsize,
            ),
        )
    raw, t = raw[keep], t[keep]
    if week is not None:
        t = np.asarray(timebase.week_tow2gps(week, t), dtype=np.float64)
    report.accept("epoch", len(raw))
    report.bytes_skipped += int((~keep).sum()) * SBET_DTYPE.itemsize
    report.extra["time"] = "gps" if week is not None else "tow"
    rpy = np.column_stack([raw["roll"], raw["pitch"], frames.wrap_angle(raw["platform_heading"])])
    traj = Trajectory(
        t_gps_s=t,
        lat_rad=raw["latitude"],
        lon_rad=raw["longitude"],
        h_m=raw["altitude"],
        vel_ned_mps=wander2ned(
            raw["x_velocity"], raw["y_velocity"], raw["z_velocity"], raw["wander_angle"]
        ),
        rpy_rad=rpy,
        method="sbet",
    )
    return ReadResult(SbetData(trajectory=traj, raw=raw), report)


def write_sbet(
    path: str | Path,
    data: Trajectory | SbetData,
    *,
    accel_body_mps2: np.ndarray | None = None,
    rate_body_radps: np.ndarray | None = None,
    wander_rad: np.ndarray | None = None,
) -> None:
    """Write an SBET file.

    Parameters
    ----------
    path : path
    data : Trajectory or SbetData
        An :class:`SbetData` is written from its raw records, byte for byte. A
        :class:`Trajectory` is written with time as GPS seconds of week, heading in [0, 2 pi),
        velocity rotated into the wander frame (NaN velocity written as 0).
    accel_body_mps2, rate_body_radps : ndarray of shape (N, 3), optional
        Body acceleration and angular rate (zeros when omitted); Trajectory only.
    wander_rad : ndarray of shape (N,), optional
        Wander angle (zero when omitted, the frame is then north/west/up); Trajectory only.
    """
    from mobilemap import timebase

    if isinstance(data, SbetData):
        if any(x is not None for x in (accel_body_mps2, rate_body_radps, wander_rad)):
            raise ValidationError("write_sbet: extra arrays only apply to a Trajectory")
        rec = np.ascontiguousarray(data.raw, dtype=SBET_DTYPE)
    else:
        traj = data
        n = len(traj)
        alpha = np.zeros(n) if wander_rad is None else np.asarray(wander_rad, np.float64)
        acc = np.zeros((n, 3)) if accel_body_mps2 is None else np.asarray(accel_body_mps2)
        rate = np.zeros((n, 3)) if rate_body_radps is None else np.asarray(rate_body_radps)
        for nm, arr, shape in (
            ("wander_rad", alpha, (n,)),
            ("accel_body_mps2", acc, (n, 3)),
            ("rate_body_radps", rate, (n, 3)),
        ):
            if arr.shape != shape:
                raise ValidationError(f"write_sbet: {nm} has shape {arr.shape}, expected {shape}")
        vel = ned2wander(np.nan_to_num(traj.vel_ned_mps, nan=0.0), alpha)
        if len(traj) and float(np.max(traj.t_gps_s)) < 604800.0:
            tow = traj.t_gps_s  # already seconds of week (an SBET read without its week)
        else:
            tow = np.asarray(timebase.gps2week_tow(traj.t_gps_s)[1], dtype=np.float64)
        rec = np.zeros(n, SBET_DTYPE)
        rec["time"] = tow
        rec["latitude"], rec["longitude"], rec["altitude"] = traj.lat_rad, traj.lon_rad, traj.h_m
        rec["x_velocity"], rec["y_velocity"], rec["z_velocity"] = vel.T
        rec["roll"], rec["pitch"] = traj.rpy_rad[:, 0], traj.rpy_rad[:, 1]
        rec["platform_heading"] = np.mod(traj.rpy_rad[:, 2], 2.0 * np.pi)
        rec["wander_angle"] = alpha
        rec["x_acceleration"], rec["y_acceleration"], rec["z_acceleration"] = acc.T
        rec["x_angular_rate"], rec["y_angular_rate"], rec["z_angular_rate"] = rate.T
    atomic_write_bytes(path, rec.tobytes())


__all__ = [
    "SBET_DTYPE",
    "SBET_FIELDS",
    "SbetData",
    "ned2wander",
    "read_sbet",
    "wander2ned",
    "write_sbet",
]
