"""The trajectory step's inputs: GNSS and IMU logs read, the IMU rotated to the body and re-timed,
the antenna lever arm found, the GNSS velocity lag and the rest attitude estimated, with the
warnings of each (the estimators are those of :mod:`mobilemap.trajectory`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mobilemap.errors import ConfigError, EstimationError
from mobilemap.io.report import OnError
from mobilemap.pipeline.trajectory_logs import gnss_format, read_gnss, read_imu_log
from mobilemap.records import AhrsSolution, GnssFixes, ImuSamples

if TYPE_CHECKING:
    from mobilemap.project import ProjectConfig
    from mobilemap.trajectory.mounting import RestAttitude
    from mobilemap.trajectory.time_align import TimeOffsetEstimate, VelocityLagEstimate

__all__ = ["NEED_AHRS", "TrajectoryInputs", "read_trajectory_inputs"]

#: methods that work on the AHRS's own attitude solution
NEED_AHRS = ("ahrs", "polynomial")


@dataclass
class TrajectoryInputs:
    gnss: GnssFixes
    gnss_source: str
    hs: GnssFixes | None
    imu: ImuSamples
    imu_source: str
    ahrs: AhrsSolution | None
    ahrs_path: Path
    lever: tuple[float, float, float]
    lever_source: str
    offset_s: float
    estimate: TimeOffsetEstimate | None
    rest: RestAttitude | None
    warnings: list[str]
    velocity_lag_s: float
    velocity_lag: VelocityLagEstimate | None


def _lever_arm(root: Path, cfg: ProjectConfig | None) -> tuple[tuple[float, float, float], str]:
    """Antenna lever arm: [sensors.rtk] lever_arm_m, else the calibration file, else zero."""
    from mobilemap.io.calibration_toml import read_calibration_toml

    if cfg is not None and cfg.sensors.rtk is not None and cfg.sensors.rtk.lever_arm_m:
        return cfg.sensors.rtk.lever_arm_m, "[sensors.rtk] lever_arm_m"
    candidates = [root / "products" / "calibration.toml"]
    if cfg is not None and cfg.calibration.path:
        candidates.append(cfg.resolve(cfg.calibration.path, root))
    for p in candidates:
        if p.exists():
            return tuple(read_calibration_toml(p).antenna_lever_arm_m), f"calibration file {p}"  # type: ignore[return-value]
    return (0.0, 0.0, 0.0), "nowhere (zero: no [sensors.rtk] lever_arm_m, no calibration file)"


def read_trajectory_inputs(
    root: Path,
    cfg: ProjectConfig | None,
    method: str,
    tilt_max: float | None,
    velocity_lag_s: float | str,
    on_error: OnError = "warn",
) -> TrajectoryInputs:
    from mobilemap.project import ImuSensor
    from mobilemap.trajectory.mounting import imu2body, level_at_rest
    from mobilemap.trajectory.time_align import (
        apply_time_offset,
        estimate_imu_time_offset,
        estimate_velocity_lag,
    )

    warnings: list[str] = []
    week = cfg.gps_week if cfg is not None else None
    raw = cfg.raw if cfg is not None else None
    sensors = cfg.sensors if cfg is not None else None
    rtk_path = root / ((raw.rtk if raw else None) or "raw/rtk.nmea")
    hs_path = root / ((raw.hs if raw else None) or "raw/hs.ubx")
    ahrs_path = root / ((raw.ahrs if raw else None) or "raw/ahrs.bin")
    if not rtk_path.exists():
        raise ConfigError(f"{rtk_path}: RTK GNSS log of [raw] rtk not found")
    rtk_sensor = sensors.rtk if sensors else None
    rtk_fmt = gnss_format(rtk_path, rtk_sensor, "nmea")
    gnss = read_gnss(rtk_path, rtk_sensor, rtk_fmt, week or 0, on_error)
    gnss_source = f"{rtk_path.name} ({rtk_fmt}, {len(gnss)} fixes)"
    lag_est = None
    if velocity_lag_s == "auto":
        lag_s = 0.0
        has_vel = gnss.vel_ned_mps is not None and np.isfinite(gnss.vel_ned_mps[:, :2]).any()
        if has_vel:
            try:
                lag_est = estimate_velocity_lag(gnss)
            except EstimationError as exc:
                warnings.append(f"GNSS velocity lag not estimated ({exc}): taken as 0")
            else:
                lag_s = lag_est.lag_s if lag_est.significant() else 0.0
    else:
        lag_s = float(velocity_lag_s)
    hs = None
    if hs_path.exists():
        hs_sensor = sensors.hs if sensors else None
        hs_fmt = gnss_format(hs_path, hs_sensor, "ubx")
        hs = read_gnss(hs_path, hs_sensor, hs_fmt, week or 0, on_error)

    imu_sensor = (sensors.imu if sensors else None) or ImuSensor()
    imu_rel = raw.imu if raw else None
    fmt = imu_sensor.format or ("rtklib-csv" if imu_rel else "ahrs440")
    given = 0.0 if imu_sensor.time_offset_s == "auto" else float(imu_sensor.time_offset_s)
    ahrs: AhrsSolution | None = None
    same_clock = False  # the AHRS solution comes with the inertial samples: re-time both
    if fmt == "ahrs440":
        src = root / imu_rel if imu_rel else ahrs_path
        if not src.exists():
            key = "[raw] imu" if imu_rel else "[raw] ahrs"
            raise ConfigError(f"{src}: AHRS440 log of {key} not found (the inertial data)")
        from mobilemap.io.ahrs440 import read_ahrs440

        data = read_ahrs440(src, week=week, on_error=on_error).data
        imu, ahrs = data.imu, data.solution
        if given:
            # one clock for the A1 rates and the AHRS's solution: shift both
            imu = dataclasses.replace(imu, t_gps_s=imu.t_gps_s + given)
            ahrs = dataclasses.replace(ahrs, t_gps_s=ahrs.t_gps_s + given)
        same_clock = src == ahrs_path
        if not same_clock:
            ahrs = None
        imu_source = f"{src.name} (ahrs440 A1 rates, {len(imu)} samples)"
    else:
        if not imu_rel:
            raise ConfigError(f"[sensors.imu] format {fmt!r} needs the IMU log [raw] imu")
        tag = root / raw.imu_tag if raw and raw.imu_tag else None
        imu = read_imu_log(root / imu_rel, tag, imu_sensor, fmt, given, week, on_error)
        imu_source = f"{Path(imu_rel).name} ({fmt}, {len(imu)} samples)"
    if ahrs is None and ahrs_path.exists():
        from mobilemap.io.ahrs440 import read_ahrs440

        ahrs = read_ahrs440(ahrs_path, week=week, on_error=on_error).data.solution
    if method in NEED_AHRS and ahrs is None:
        raise ConfigError(
            f"{ahrs_path}: method {method!r} needs the AHRS's attitude solution ([raw] ahrs, an"
            " AHRS440 log), not found; methods 'ekf' and 'ekf-rts' work from [raw] imu alone"
        )
    if any(imu_sensor.mounting_rpy_deg):
        imu = imu2body(imu, imu_sensor.mounting_rpy_deg)

    lever, lever_source = _lever_arm(root, cfg)
    if lever_source.startswith("nowhere"):
        warnings.append(f"antenna lever arm taken as zero: {lever_source}")
    estimate = None
    offset = given
    if imu_sensor.time_offset_s == "auto":
        try:
            estimate = estimate_imu_time_offset(imu, gnss, lever_arm_b_m=lever)
        except EstimationError as exc:
            raise EstimationError(f'[sensors.imu] time_offset_s = "auto": {exc}') from None
        imu = apply_time_offset(imu, estimate)
        if ahrs is not None and same_clock:
            ahrs = dataclasses.replace(ahrs, t_gps_s=estimate.correct(ahrs.t_gps_s))
        offset = estimate.offset_s
        if estimate.correlation < 0.5:
            warnings.append(
                f"IMU time offset: the IMU and GNSS turns match poorly (correlation"
                f" {estimate.correlation:.2f}): check [sensors.imu] mounting_rpy_deg"
            )

    rest = level_at_rest(imu)
    if rest is not None and tilt_max is not None and np.degrees(rest.tilt_rad) > tilt_max:
        warnings.append(
            f"the levelled attitude at rest (roll {np.degrees(rest.roll_rad):+.1f} deg, pitch"
            f" {np.degrees(rest.pitch_rad):+.1f} deg, tilt {np.degrees(rest.tilt_rad):.1f} deg)"
            f" is implausible for the platform (at most {tilt_max:g} deg): check [sensors.imu]"
            " mounting_rpy_deg"
        )
    return TrajectoryInputs(
        gnss,
        gnss_source,
        hs,
        imu,
        imu_source,
        ahrs,
        ahrs_path,
        lever,
        lever_source,
        offset,
        estimate,
        rest,
        warnings,
        lag_s,
        lag_est,
    )
