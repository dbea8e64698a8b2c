"""Start a project from real logs: ``mobilemap init FOLDER --from LOGS``.

Every file of ``LOGS`` is recognised and read with the reader of its format
(:func:`mobilemap.inspect.inspect_file`), given a role (``[raw]`` key) from its format and
content, and linked (or copied) into ``FOLDER/raw/``; ``project.toml`` is written with the
``[raw]`` table, one ``[sensors.*]`` table per sensor with the format and the rate measured on
the data, ``gps_week`` and ``leap_seconds`` from the data's own times, and commented
placeholders for what only the surveyor knows (mountings, lever arms, calibration). The output
CRS is the UTM zone of the data's mean position, to be replaced by the survey's CRS.

Role rules, in order:

- GNSS logs (NMEA, UBX, RTKLIB ``.pos``): the one with the largest share of RTK fixed/float
  epochs is ``rtk``; a second one, preferably UBX, is ``hs`` (the high-sensitivity receiver);
- AHRS440 packets are ``ahrs``; an RTKLIB IMU CSV is ``imu`` and the ``.tag`` of the same name
  its ``imu_tag``;
- a pcap/pcapng capture or a GX file is ``scanner``;
- a folder of photos is ``photos``; ``*arrival*.csv`` files are the arrival logs
  (``ahrs_arrival``, ``rtk_arrival``), ``targets.csv`` the calibration targets.

A file that fits no role, a second file for a taken role, or one that cannot be read is listed
in :attr:`InitResult.unassigned` with the reason, never dropped silently.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from mobilemap.errors import ConfigError, MobilemapError

__all__ = ["DetectedLog", "InitResult", "init_project"]

_GNSS_FORMATS = {"nmea": "nmea", "ubx": "ubx", "rtklib-pos": "rtklib"}
_SCANNER_FORMATS = {"pcap": "pcap", "pcapng": "pcapng", "gx": "gx"}
#: a GPS time above this is absolute (seconds since 1980), below it a time of week
_ABSOLUTE_GPS_S = 10 * 604800.0


@dataclass(frozen=True)
class DetectedLog:
    """One recognised log: where it came from, its format and role, and what was read."""

    source: Path
    path: str  # relative to the project folder
    format: str
    role: str
    records: int
    rejected: int
    rate_hz: float | None
    t_start: float | None
    t_end: float | None


@dataclass
class InitResult:
    """What ``init_project`` found and wrote."""

    project_toml: Path
    logs: list[DetectedLog] = field(default_factory=list)
    unassigned: list[tuple[Path, str]] = field(default_factory=list)
    gps_week: int = 0
    leap_seconds: int = 18
    crs: str = ""


@dataclass
class _Seen:
    source: Path
    format: str
    records: int
    rejected: int
    rate_hz: float | None
    t_start: float | None
    t_end: float | None
    rtk_share: float = 0.0
    lat_lon_deg: tuple[float, float] | None = None


def _summarise(path: Path) -> _Seen:
    from mobilemap.inspect import inspect_file

    s = inspect_file(path, on_error="skip")
    rtk = sum(v for k, v in s.fix_types.items() if k in ("rtk_fixed", "rtk_float"))
    total = sum(s.fix_types.values())
    return _Seen(
        source=path,
        format=s.format,
        records=s.report.records,
        rejected=s.report.rejected,
        rate_hz=s.rate_hz,
        t_start=s.t_start,
        t_end=s.t_end,
        rtk_share=rtk / total if total else 0.0,
    )


def _mean_lat_lon_deg(path: Path, fmt: str) -> tuple[float, float] | None:
    """Median position of a GNSS log (deg), for the suggested UTM zone."""
    import numpy as np

    if fmt == "nmea":
        from mobilemap.io.nmea import read_nmea

        fixes = read_nmea(path, on_error="skip").data
    elif fmt == "ubx":
        from mobilemap.io.ubx import read_ubx

        fixes = read_ubx(path, on_error="skip").data
    else:
        from mobilemap.io.rtklib import read_rtklib_pos

        fixes = read_rtklib_pos(path, on_error="skip").data
    ok = np.isfinite(fixes.lat_rad) & np.isfinite(fixes.lon_rad)
    if not ok.any():
        return None
    return (
        float(np.degrees(np.median(fixes.lat_rad[ok]))),
        float(np.degrees(np.median(fixes.lon_rad[ok]))),
    )


def _utm_crs(lat_deg: float, lon_deg: float) -> str:
    zone = int(math.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return f"EPSG:{32600 + zone if lat_deg >= 0 else 32700 + zone}"


def _place(src: Path, raw: Path) -> Path:
    """Hard-link ``src`` into ``raw/`` (copy across file systems); never overwrite."""
    dst = raw / src.name
    if dst.exists():
        if dst.resolve() == src.resolve() or os.path.samefile(dst, src):
            return dst
        raise ConfigError(f"{dst}: already exists and is not {src}; remove it or init elsewhere")
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst


def _assign(seen: list[_Seen]) -> tuple[dict[str, _Seen], list[tuple[Path, str]]]:
    roles: dict[str, _Seen] = {}
    left: list[tuple[Path, str]] = []
    gnss = [s for s in seen if s.format in _GNSS_FORMATS and s.records > 0]
    gnss.sort(key=lambda s: (-s.rtk_share, s.format == "ubx", -(s.rate_hz or 0.0)))
    if gnss:
        roles["rtk"] = gnss[0]
        rest = sorted(gnss[1:], key=lambda s: s.format != "ubx")
        if rest:
            roles["hs"] = rest[0]
        for s in rest[1:]:
            left.append((s.source, f"a third GNSS log ({s.format}): rtk and hs are taken"))
    tags = {s.source.name: s for s in seen if s.format == "rtklib-tag"}
    for s in seen:
        if s.format in _GNSS_FORMATS:
            if s.records == 0:
                left.append((s.source, f"{s.format} log with no valid record"))
            continue
        role = None
        if s.format == "ahrs440":
            role = "ahrs"
        elif s.format == "rtklib-imu-csv":
            role = "imu"
        elif s.format in _SCANNER_FORMATS:
            role = "scanner"
        elif s.format == "calibration-toml":
            role = "calibration"
        elif s.format == "camera-toml":
            role = "camera"
        elif s.format == "rtklib-tag":
            continue  # claimed below by the log it times, or reported
        if role is None:
            left.append((s.source, f"format {s.format}: no [raw] role for it"))
        elif role in roles:
            left.append((s.source, f"a second {role} log: [raw] {role} is {roles[role].source}"))
        else:
            roles[role] = s
            if role == "imu" and s.source.name + ".tag" in tags:
                roles["imu_tag"] = tags.pop(s.source.name + ".tag")
    for s in tags.values():
        if not any(r.source.name + ".tag" == s.source.name for r in roles.values()):
            left.append((s.source, "RTKLIB time tag of no IMU log here"))
    return roles, left


def _toml_str(v: str) -> str:
    return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _render(
    name: str,
    week: int,
    leap: int,
    crs: str,
    raw: dict[str, str],
    roles: dict[str, _Seen],
    calibration: str | None,
) -> str:
    out = [
        "# Written by mobilemap init from the logs' own content. Check every value; the",
        "# commented keys are what only the surveyor knows (mountings, lever arms, calibration).",
        "version = 1",
        f"name = {_toml_str(name)}",
        f"gps_week = {week}  # GPS week of the first absolute time in the logs",
        f"leap_seconds = {leap}  # GPS - UTC at that time",
        "",
        "[crs]",
        f"output = {_toml_str(crs)}  # UTM zone of the data: replace with the survey's CRS",
        'height = "ellipsoidal"',
        "",
        "[raw]",
    ]
    out += [f"{k} = {_toml_str(v)}" for k, v in raw.items()]
    for key in ("rtk", "hs"):
        if key in roles:
            s = roles[key]
            out += ["", f"[sensors.{key}]", f"format = {_toml_str(_GNSS_FORMATS[s.format])}"]
            if s.rate_hz:
                out.append(f"rate_hz = {float(f'{s.rate_hz:.6g}')!r}  # measured on the log")
            out += [
                "# antenna phase centre relative to the IMU, body axes (x forward, y right,",
                "# z down), m: measure it",
                "# lever_arm_m = [0.0, 0.0, 0.0]",
            ]
    if "ahrs" in roles:
        s = roles["ahrs"]
        out += ["", "[sensors.ahrs]", 'format = "ahrs440"']
        if s.rate_hz:
            out.append(f"rate_hz = {float(f'{s.rate_hz:.6g}')!r}  # measured on the log")
    if "imu" in roles:
        s = roles["imu"]
        out += [
            "",
            "[sensors.imu]",
            'format = "rtklib-csv"',
            "# IMU axes to body, R = Rz(yaw) Ry(pitch) Rx(roll), v_body = R v_imu, deg: measure it",
            "# mounting_rpy_deg = [0.0, 0.0, 0.0]",
            'time_offset_s = "auto"  # IMU-to-GNSS offset estimated from the data',
        ]
        if s.rate_hz:
            out.append(f"# measured rate: {s.rate_hz:.6g} Hz")
    if "scanner" in roles:
        s = roles["scanner"]
        out += ["", "[sensors.scanner]", f"format = {_toml_str(_SCANNER_FORMATS[s.format])}"]
    if "ahrs_arrival" in raw:
        out += [
            "",
            "[options.sync]",
            "# laptop logger delay between a packet's arrival and its stamp, s: measure it",
            "# ahrs_logger_delay_s = 0.002",
            "# sd_ahrs_logger_delay_s = 0.0005",
        ]
    if calibration is not None:
        out += ["", "[calibration]", 'source = "file"', f"path = {_toml_str(calibration)}", ""]
    else:
        out += [
            "",
            "# [calibration]",
            '# source = "file"   # or "targets" (computed from raw/targets.csv)',
            '# path = "calibration.toml"',
            "",
        ]
    return "\n".join(out)


def init_project(
    folder: str | Path,
    *,
    from_dir: str | Path | None = None,
    week: int | None = None,
    name: str | None = None,
) -> InitResult:
    """Write ``folder/project.toml`` for the logs of ``from_dir`` (default ``folder/raw``).

    Parameters
    ----------
    folder : the project folder (created when missing; an existing project.toml is refused)
    from_dir : folder of logs; its files are linked (or copied) into ``folder/raw``
    week : GPS week, when no log carries an absolute GPS time
    name : project name (default: the folder's name)

    Returns
    -------
    InitResult

    Raises
    ------
    ConfigError
        An existing project.toml, no log recognised, no absolute time without ``week``.
    """
    from mobilemap import timebase
    from mobilemap.io.detect import detect_format

    root = Path(folder)
    toml = root / "project.toml"
    if toml.exists():
        raise ConfigError(f"{toml}: already exists; mobilemap init never overwrites a project")
    src = Path(from_dir) if from_dir is not None else root / "raw"
    if not src.is_dir():
        raise ConfigError(f"{src}: no such folder of logs")
    seen: list[_Seen] = []
    left: list[tuple[Path, str]] = []
    folders: list[Path] = []
    for p in sorted(src.iterdir()):
        if p.is_dir():
            folders.append(p)
            continue
        low = p.name.lower()
        try:
            fmt = detect_format(p)
        except (MobilemapError, OSError) as exc:
            if low.endswith(".csv") and ("arrival" in low or low == "targets.csv"):
                seen.append(_Seen(p, "csv", 0, 0, None, None, None))
            elif low.endswith(".toml") and "[interior]" in p.read_text(errors="replace"):
                seen.append(_Seen(p, "camera-toml", 0, 0, None, None, None))
            else:
                left.append((p, f"not recognised: {' '.join(str(exc).split())}"))
            continue
        try:
            seen.append(
                _summarise(p) if fmt != "rtklib-tag" else _Seen(p, fmt, 0, 0, None, None, None)
            )
        except (MobilemapError, OSError) as exc:
            left.append((p, f"{fmt}, unreadable: {' '.join(str(exc).split())}"))
    roles, more = _assign([s for s in seen if s.format != "csv"])
    left += more
    for s in seen:
        if s.format != "csv":
            continue
        low = s.source.name.lower()
        key = (
            "targets"
            if low == "targets.csv"
            else ("rtk_arrival" if "rtk" in low else "ahrs_arrival")
        )
        if key in roles:
            left.append((s.source, f"a second {key} file"))
        else:
            roles[key] = s
    photo_dirs = [d for d in folders if any(_is_photo(f) for f in d.iterdir())]
    if not roles and not photo_dirs:
        raise ConfigError(f"{src}: no log of a known format (see mobilemap inspect)")
    for d in folders:
        if d not in photo_dirs[:1]:
            left.append(
                (d, "a folder with no photos" if d not in photo_dirs else "a second photo folder")
            )

    t_abs = [s.t_start for s in roles.values() if s.t_start and s.t_start > _ABSOLUTE_GPS_S]
    if t_abs:
        t0 = min(t_abs)
        gps_week = int(t0 // 604800.0)
        leap = int(timebase.leap_seconds_at(t0))
    elif week is not None:
        gps_week, leap = int(week), int(timebase.leap_seconds_at(week * 604800.0))
    else:
        raise ConfigError(
            f"{src}: no log carries an absolute GPS time (NMEA with RMC/ZDA dates, UBX NAV-PVT,"
            " RTKLIB .pos or .tag); give the GPS week (--week N)"
        )
    if week is not None and week != gps_week:
        raise ConfigError(f"--week {week} contradicts the logs' GPS week {gps_week}")

    crs = "EPSG:4979"
    if "rtk" in roles:
        ll = _mean_lat_lon_deg(roles["rtk"].source, roles["rtk"].format)
        if ll is not None:
            crs = _utm_crs(*ll)

    raw_dir = root / "raw"
    raw_dir.mkdir(parents=True, exist_ok=True)
    raw: dict[str, str] = {}
    logs: list[DetectedLog] = []
    order = (
        *("rtk", "hs", "ahrs", "ahrs_arrival", "rtk_arrival", "imu", "imu_tag", "scanner"),
        *("targets", "camera", "calibration"),
    )
    for key in order:
        if key not in roles:
            continue
        s = roles[key]
        dst = _place(s.source, raw_dir) if src.resolve() != raw_dir.resolve() else s.source
        rel = dst.relative_to(root).as_posix()
        if key != "calibration":
            raw[key] = rel
        logs.append(
            DetectedLog(
                s.source, rel, s.format, key, s.records, s.rejected, s.rate_hz, s.t_start, s.t_end
            )
        )
    if photo_dirs:
        d = photo_dirs[0]
        dst = raw_dir / d.name
        if d.resolve() != dst.resolve():
            if dst.exists():
                raise ConfigError(f"{dst}: already exists; remove it or init elsewhere")
            shutil.copytree(d, dst, copy_function=_link_or_copy)
        raw["photos"] = dst.relative_to(root).as_posix()
        if (dst / "times.csv").is_file():
            raw["photo_times"] = (dst / "times.csv").relative_to(root).as_posix()
    calib = next((g.path for g in logs if g.role == "calibration"), None)
    text = _render(name or root.resolve().name, gps_week, leap, crs, raw, roles, calib)
    toml.write_text(text, encoding="utf-8")
    return InitResult(toml, logs, left, gps_week, leap, crs)


def _is_photo(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in (".png", ".jpg", ".jpeg", ".tif", ".tiff")


def _link_or_copy(src: str, dst: str) -> str:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst
