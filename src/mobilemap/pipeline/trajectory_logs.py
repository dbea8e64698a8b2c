"""The trajectory step's logs read by their declared format: GNSS (NMEA, UBX, RTKLIB, CSV), IMU
(RTKLIB CSV + tag, CSV). Wiring only: each format is an io reader."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mobilemap.errors import ConfigError
from mobilemap.io.report import OnError
from mobilemap.records import GnssFixes, ImuSamples

if TYPE_CHECKING:
    from mobilemap.project import GnssSensor, ImuSensor

__all__ = ["gnss_format", "read_gnss", "read_imu_log"]


def read_gnss(
    path: Path, sensor: GnssSensor | None, fmt: str, week: int, on_error: OnError = "warn"
) -> GnssFixes:
    """A GNSS log in format ``fmt`` ("nmea", "ubx", "rtklib", "csv")."""
    if not path.exists():
        raise ConfigError(f"{path}: GNSS log not found")
    if fmt == "rtklib":
        from mobilemap.io.rtklib import read_rtklib_pos

        return read_rtklib_pos(path, on_error=on_error).data
    if fmt == "ubx":
        from mobilemap.io.ubx import read_ubx

        return read_ubx(path, week=week, on_error=on_error).data
    if fmt == "csv":
        from mobilemap.io.csvtable import read_gnss_csv

        if sensor is None or not sensor.columns:
            raise ConfigError(f"{path}: format 'csv' needs [sensors.<gnss>] columns")
        return read_gnss_csv(
            path,
            dict(sensor.columns),
            time=sensor.time,
            week=week,
            units=sensor.units,
            on_error=on_error,
        ).data
    from mobilemap.io.nmea import read_nmea

    return read_nmea(path, on_error=on_error).data


def gnss_format(path: Path, sensor: GnssSensor | None, default: str) -> str:
    if sensor is not None and "format" in sensor.model_fields_set:
        return sensor.format
    suffix = path.suffix.lower()
    return {".ubx": "ubx", ".pos": "rtklib", ".nmea": "nmea"}.get(suffix, default)


def read_imu_log(
    path: Path,
    tag: Path | None,
    sensor: ImuSensor,
    fmt: str,
    offset_s: float,
    week: int | None,
    on_error: OnError = "warn",
) -> ImuSamples:
    """The samples of ``[raw] imu`` in the IMU's own axes (``fmt`` "rtklib-csv" or "csv")."""
    if not path.exists():
        raise ConfigError(f"{path}: IMU log of [raw] imu not found")
    if fmt == "rtklib-csv":
        from mobilemap.io.rtklib import read_imu_csv_rtklib

        if tag is not None and not tag.exists():
            raise ConfigError(f"{tag}: RTKLIB time tag of [raw] imu_tag not found")
        if tag is None and not Path(f"{path}.tag").exists():
            raise ConfigError(
                f"{path}: [sensors.imu] format 'rtklib-csv' needs its time tag: [raw] imu_tag,"
                f" or {path.name}.tag beside it; neither found"
            )
        return read_imu_csv_rtklib(path, tag, time_offset_s=offset_s, on_error=on_error).data
    from mobilemap.io.csvtable import read_imu_csv

    if not sensor.columns:
        raise ConfigError(f"{path}: [sensors.imu] format 'csv' needs columns = {{...}}")
    return read_imu_csv(
        path,
        dict(sensor.columns),
        time=sensor.time,
        week=week,
        units=sensor.units,
        time_offset_s=offset_s,
        on_error=on_error,
    ).data
