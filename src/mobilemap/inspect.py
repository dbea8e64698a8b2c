"""Summaries of raw and exchange files: format, records, rejections, time span, rate, gaps.

This is the engine of ``mobilemap inspect``; it only calls the readers of :mod:`mobilemap.io`.
"""

from __future__ import annotations

from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.io.detect import detect_format
from mobilemap.io.report import OnError, ReadReport
from mobilemap.records import FixQuality

#: A gap is an interval longer than this many times the median sampling interval.
GAP_FACTOR = 3.0


@dataclass
class FileSummary:
    """What ``mobilemap inspect`` prints for one file (times in the file's own time scale)."""

    path: str
    format: str
    report: ReadReport
    times: np.ndarray | None = None
    time_scale: str = "gps"
    fix_types: dict[str, int] = field(default_factory=dict)
    details: dict[str, Any] = field(default_factory=dict)
    #: Whether the times are the epochs of a sampled series (rate and gaps make sense).
    series: bool = True

    @property
    def t_start(self) -> float | None:
        t = self._finite_times()
        return float(t[0]) if t.size else None

    @property
    def t_end(self) -> float | None:
        t = self._finite_times()
        return float(t[-1]) if t.size else None

    def _finite_times(self) -> np.ndarray:
        if self.times is None:
            return np.zeros(0)
        t = np.asarray(self.times, dtype=float)
        return np.sort(t[np.isfinite(t)])

    @property
    def rate_hz(self) -> float | None:
        t = self._finite_times()
        if t.size < 2 or not self.series:
            return None
        dt = np.diff(np.unique(t))
        return float(1.0 / np.median(dt)) if dt.size else None

    def gaps(self) -> list[tuple[float, float]]:
        """Intervals between consecutive epochs longer than GAP_FACTOR median intervals."""
        t = np.unique(self._finite_times())
        if t.size < 3 or not self.series:
            return []
        dt = np.diff(t)
        limit = GAP_FACTOR * float(np.median(dt))
        idx = np.flatnonzero(dt > limit)
        return [(float(t[i]), float(t[i + 1])) for i in idx]

    def to_dict(self) -> dict[str, Any]:
        gaps = self.gaps()
        return {
            "path": self.path,
            "format": self.format,
            "records": self.report.records,
            "rejected": self.report.rejected,
            "rejected_by_reason": dict(self.report.rejected_by_reason),
            "bytes_skipped": self.report.bytes_skipped,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "time_scale": self.time_scale,
            "rate_hz": self.rate_hz,
            "gaps": len(gaps),
            "longest_gap_s": max((b - a for a, b in gaps), default=0.0),
            "fix_types": self.fix_types,
            "by_type": dict(self.report.by_type),
            # frames and sentences of a known type that this reader does not use
            "ignored_by_type": dict(self.report.extra.get("ignored_by_type") or {}),
            **self.details,
        }


def _quality_counts(q: np.ndarray) -> dict[str, int]:
    values, counts = np.unique(np.asarray(q, dtype=int), return_counts=True)
    out = {}
    for v, c in zip(values, counts, strict=True):
        try:
            name = FixQuality(int(v)).name.lower()
        except ValueError:
            name = f"quality_{int(v)}"
        out[name] = int(c)
    return out


def _time_scale(report: ReadReport) -> str:
    return str(report.extra.get("time_scale", "gps"))


def _gnss(reader: Callable[..., Any], **kw: Any) -> Callable[[Path, OnError], FileSummary]:
    def run(path: Path, on_error: OnError) -> FileSummary:
        res = reader(path, on_error=on_error, **kw)
        fixes = res.data
        return FileSummary(
            str(path),
            res.report.format,
            res.report,
            times=fixes.t_gps_s,
            time_scale=_time_scale(res.report),
            fix_types=_quality_counts(fixes.quality),
        )

    return run


def _inspect_nmea(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.nmea import read_nmea

    return _gnss(read_nmea)(path, on_error)


def _inspect_ubx(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.gnss_log import read_gnss_log

    return _gnss(read_gnss_log, week=_WEEK.get())(path, on_error)


def _inspect_rtklib_pos(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.rtklib import read_rtklib_pos

    return _gnss(read_rtklib_pos)(path, on_error)


def _inspect_ahrs440(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.ahrs440 import read_ahrs440

    res = read_ahrs440(path, on_error=on_error, week=_WEEK.get())
    return FileSummary(
        str(path),
        "ahrs440",
        res.report,
        times=res.data.solution.t_gps_s,
        time_scale=_time_scale(res.report),
    )


def _inspect_gx(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.gx import read_gx

    res = read_gx(path, on_error=on_error)
    shots = res.data.shots
    return FileSummary(
        str(path),
        "gx",
        res.report,
        details={
            "columns": len(res.data.columns),
            "zero_shots": int(np.count_nonzero(shots.range_m == 0)),
        },
    )


def _inspect_pcap(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.pcap import read_scanner_capture

    res = read_scanner_capture(path, on_error=on_error)
    cap = res.data
    t = np.asarray(cap.announcements["t_pc_s"], dtype=float) if len(cap.announcements) else None
    return FileSummary(
        str(path),
        res.report.format,
        res.report,
        times=t,
        time_scale="computer_clock",
        details={
            "announcements": len(cap.announcements),
            "files": len(cap.files),
            "incomplete_files": sum(1 for f in cap.files if not f.complete),
        },
    )


def _inspect_sbet(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.sbet import read_sbet

    week = _WEEK.get()
    res = read_sbet(path, on_error=on_error, week=week)
    return FileSummary(
        str(path),
        "sbet",
        res.report,
        times=res.data.trajectory.t_gps_s,
        time_scale="gps_tow" if week is None else "gps",
    )


def _inspect_las(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.las import read_las

    res = read_las(path, on_error=on_error)
    cloud = res.data
    details: dict[str, Any] = {"crs": bool(cloud.crs_wkt)}
    if len(cloud):
        details["bounds_min"] = [float(v) for v in cloud.xyz_m.min(axis=0)]
        details["bounds_max"] = [float(v) for v in cloud.xyz_m.max(axis=0)]
    return FileSummary(
        str(path),
        res.report.format,
        res.report,
        times=cloud.t_gps_s,
        time_scale=_time_scale(res.report),
        details=details,
        series=False,
    )


def _inspect_ply(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.ply import read_ply

    res = read_ply(path, on_error=on_error)
    return FileSummary(str(path), "ply", res.report)


def _inspect_trajectory_csv(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.trajectory_csv import read_trajectory_csv

    res = read_trajectory_csv(path, on_error=on_error)
    return FileSummary(str(path), "trajectory-csv", res.report, times=res.data.t_gps_s)


def _inspect_rtklib_tag(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.rtklib import read_rtklib_tag

    res = read_rtklib_tag(path, on_error=on_error)
    return FileSummary(
        str(path), "rtklib-tag", res.report, times=res.data.times_gps_s(), series=False
    )


def _inspect_calibration(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.calibration_toml import read_calibration_toml

    cal = read_calibration_toml(path)
    report = ReadReport(source=str(path), format="calibration-toml", on_error=on_error)
    report.accept("calibration")
    return FileSummary(
        str(path),
        "calibration-toml",
        report,
        details={
            "boresight_deg": [float(np.degrees(a)) for a in cal.boresight_rad],
            "lever_arm_m": list(cal.lever_arm_m),
        },
    )


def _inspect_rtklib_imu(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.rtklib import read_imu_csv_rtklib

    tag = path.with_name(path.name + ".tag")
    res = read_imu_csv_rtklib(path, tag if tag.exists() else None, on_error=on_error)
    return FileSummary(
        str(path),
        "rtklib-imu-csv",
        res.report,
        times=res.data.t_gps_s,
        time_scale=_time_scale(res.report),
    )


#: GPS week for formats that only carry the time of week (set by inspect_file).
_WEEK: ContextVar[int | None] = ContextVar("week", default=None)


def _inspect_container(path: Path, on_error: OnError) -> FileSummary:
    """A container saved by ``ArrayContainer.save`` (products/shots.npz, trajectory-*.npz)."""
    import json

    from mobilemap import records
    from mobilemap.errors import DamagedProductError, FormatNotSupported
    from mobilemap.records import Motion

    try:
        with np.load(path, allow_pickle=False) as z:
            if "__header__" not in z.files:
                raise FormatNotSupported(f"{path}: an .npz that is not a mobilemap container")
            header = json.loads(str(z["__header__"]))
            name = header.get("container", "") if isinstance(header, dict) else ""
    except (FileNotFoundError, PermissionError, IsADirectoryError, FormatNotSupported):
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib, numpy and json all raise here
        raise DamagedProductError(path, f"{type(exc).__name__}: {exc}") from exc
    classes: tuple[type[records.ArrayContainer], ...] = (
        records.ScanShots,
        records.Trajectory,
        records.Cloud,
        records.GnssFixes,
        records.ImuSamples,
        records.AhrsSolution,
        Motion,
    )
    kinds = {c.__name__: c for c in classes}
    if name not in kinds:
        raise FormatNotSupported(f"{path}: container {name!r} has no inspector")
    data: Any = kinds[name].load(path)
    report = ReadReport(source=str(path), format=f"npz:{name}", on_error=on_error)
    report.accept(name, len(data))
    times = getattr(data, "t_gps_s", None)
    details: dict[str, Any] = {"container": name}
    if name == "ScanShots":
        details["zero_shots"] = int(np.count_nonzero(data.range_m == 0))
    return FileSummary(
        str(path), f"npz:{name}", report, times=times, details=details, series=name != "ScanShots"
    )


def _inspect_project(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.project import load_project

    cfg = load_project(path)
    raw = {k: v for k, v in cfg.raw.model_dump().items() if isinstance(v, str)}
    missing = [v for v in raw.values() if not cfg.resolve(v, path.parent).exists()]
    report = ReadReport(source=str(path), format="project-toml", on_error=on_error)
    report.accept("project")
    return FileSummary(
        str(path),
        "project-toml",
        report,
        details={
            "name": cfg.name,
            "gps_week": cfg.gps_week,
            "crs": cfg.crs.output,
            "raw_files": len(raw),
            "raw_missing": missing,
        },
    )


def _inspect_photo(path: Path, on_error: OnError) -> FileSummary:
    from mobilemap.io.exif import read_exif_times
    from mobilemap.sync.camera import exif2pc_s

    # only the date is required to summarise; what a pipeline needs is said in the details
    res = read_exif_times([path], on_error=on_error, require=("DateTimeOriginal",))
    ex = res.data
    details: dict[str, Any] = {}
    times = None
    if len(ex):
        sub = ex.subsec_time_original[0] or ""
        off = float(ex.utc_offset_s[0])
        details = {
            "container": ex.container[0],
            "make": ex.make[0],
            "model": ex.model[0],
            "datetime_original": ex.datetime_original[0],
            "subsec_time_original": ex.subsec_time_original[0],
            "offset_time_original": ex.offset_time_original[0],
            "stamp_resolution_s": float(ex.resolution_s[0]),
        }
        if ex.datetime_original[0] and np.isfinite(off):
            times = exif2pc_s([ex.datetime_original[0]], [sub], utc_offset_s=off)
    return FileSummary(
        str(path),
        "photo",
        res.report,
        times=times,
        time_scale="camera_clock_unix",
        details=details,
        series=False,
    )


_INSPECTORS: dict[str, Callable[[Path, OnError], FileSummary]] = {
    "photo": _inspect_photo,
    "nmea": _inspect_nmea,
    "ubx": _inspect_ubx,
    "rtklib-pos": _inspect_rtklib_pos,
    "rtklib-tag": _inspect_rtklib_tag,
    "rtklib-imu-csv": _inspect_rtklib_imu,
    "ahrs440": _inspect_ahrs440,
    "gx": _inspect_gx,
    "pcap": _inspect_pcap,
    "pcapng": _inspect_pcap,
    "sbet": _inspect_sbet,
    "las": _inspect_las,
    "laz": _inspect_las,
    "ply": _inspect_ply,
    "trajectory-csv": _inspect_trajectory_csv,
    "calibration-toml": _inspect_calibration,
    "project-toml": _inspect_project,
    "container-npz": _inspect_container,
}


def inspect_file(
    path: str | Path,
    *,
    on_error: OnError = "skip",
    fmt: str | None = None,
    week: int | None = None,
) -> FileSummary:
    """Read ``path`` with the reader of its format and summarise it.

    Parameters
    ----------
    path : str or Path
        The file.
    on_error : {"skip", "warn", "raise"}
        Reader policy; ``"skip"`` (default) counts bad records instead of stopping.
    fmt : str, optional
        Force a format instead of detecting it.
    week : int, optional
        GPS week for formats that carry only the time of week (UBX without NAV-PVT, AHRS440,
        SBET); without it their times stay seconds of week.

    Raises
    ------
    FormatNotSupported
        When the format is not recognised or has no reader.
    OSError
        When the file cannot be read.
    """
    from mobilemap.errors import FormatNotSupported

    path = Path(path)
    fmt = fmt or detect_format(path)
    try:
        inspector = _INSPECTORS[fmt]
    except KeyError:
        raise FormatNotSupported(f"{path}: no inspector for format {fmt!r}") from None
    token = _WEEK.set(week)
    try:
        return inspector(path, on_error)
    finally:
        _WEEK.reset(token)
