"""Generic delimited text tables with a column map, and GNSS / IMU readers built on them.

A *column map* names, for every array the caller wants (the *target*), the column of the file
that holds it: a header name (``"Lat"``) or a 0-based column index (``3``). Units are declared
per target (``units={"lat": "deg", "gx": "deg/s", "ax": "g"}``) and converted to SI on reading,
so that everything past the reader is in metres, seconds and radians (DESIGN.md section 2).

Empty fields read as NaN. A row with too few fields is rejected as ``"malformed"``, one whose
field does not parse as a number as ``"non_numeric"``, both with their 1-based line number.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np

from mobilemap.errors import ConfigError, ParseError
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_not_empty,
    check_on_error,
    in_time_order,
    source_name,
)
from mobilemap.records import GnssFixes, ImuSamples

#: Standard gravity (m/s^2), used for accelerations given in g.
G0_MPS2 = 9.80665

#: Factor from a declared unit to SI (m, s, rad, m/s, m/s^2, rad/s, gauss).
UNIT_TO_SI: dict[str, float] = {
    "": 1.0,
    "si": 1.0,
    "m": 1.0,
    "mm": 1e-3,
    "cm": 1e-2,
    "km": 1e3,
    "s": 1.0,
    "ms": 1e-3,
    "us": 1e-6,
    "ns": 1e-9,
    "rad": 1.0,
    "deg": math.pi / 180.0,
    "m/s": 1.0,
    "km/h": 1.0 / 3.6,
    "kn": 1852.0 / 3600.0,
    "m/s^2": 1.0,
    "g": G0_MPS2,
    "mg": G0_MPS2 * 1e-3,
    "ug": G0_MPS2 * 1e-6,
    "rad/s": 1.0,
    "deg/s": math.pi / 180.0,
    "deg/h": math.pi / 180.0 / 3600.0,
    "gauss": 1.0,
    "mgauss": 1e-3,
    "t": 1e4,
    "ut": 1e-2,
    "nt": 1e-5,
    "degc": 1.0,
}

TimeScale = Literal["gps", "week_tow", "tow", "unix"]
_DELIMITERS = (",", ";", "\t", "|")


def unit_factor(unit: str) -> float:
    """Factor that converts a value in ``unit`` to SI (see :data:`UNIT_TO_SI`)."""
    key = unit.strip().lower().replace("²", "^2").replace("µ", "u")
    key = {"degrees": "deg", "radians": "rad", "m/s2": "m/s^2", "dps": "deg/s"}.get(key, key)
    if key not in UNIT_TO_SI:
        raise ConfigError(f"unknown unit {unit!r}; expected one of {sorted(UNIT_TO_SI)}")
    return UNIT_TO_SI[key]


def _open_text(source: str | Path | IO[str] | IO[bytes]) -> tuple[Iterable[str], Any]:
    if isinstance(source, str | Path):
        check_not_empty(Path(source).stat().st_size, source, "a CSV table")
        fh = open(source, encoding="utf-8", errors="replace", newline="")
        return fh, fh
    data = source.read()
    if isinstance(data, bytes):
        data = data.decode("utf-8", errors="replace")
    return io.StringIO(data, newline=""), None


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return line.split()
    return [f.strip() for f in line.split(delimiter)]


def sniff_delimiter(line: str) -> str | None:
    """The delimiter of a data line: the first of ``, ; tab |`` present, else whitespace (None)."""
    for d in _DELIMITERS:
        if d in line:
            return d
    return None


def _is_numeric_row(fields: list[str]) -> bool:
    try:
        for f in fields:
            if f:
                float(f)
    except ValueError:
        return False
    return True


def read_csv_table(
    source: str | Path | IO[str] | IO[bytes],
    column_map: Mapping[str, str | int],
    *,
    delimiter: str | None | Literal["sniff"] = "sniff",
    comment: str | None = "#",
    header: bool | None = None,
    units: Mapping[str, str] | None = None,
    on_error: OnError = "raise",
) -> ReadResult[dict[str, np.ndarray]]:
    """Read named float columns from a delimited text table.

    Parameters
    ----------
    source : path or text/binary file object
        The table.
    column_map : mapping of target name to column name (str) or 0-based index (int)
        Which column holds each wanted array.
    delimiter : str, None or "sniff"
        Field separator; ``None`` splits on runs of whitespace; ``"sniff"`` (default) picks
        from the first data line (``, ; tab |``, else whitespace).
    comment : str or None
        Lines starting with it (after leading blanks) are skipped, as are blank lines.
    header : bool or None
        Whether the first non-comment line names the columns. ``None`` (default): yes when a
        column is mapped by name, or when that line is not numeric.
    units : mapping of target name to unit, optional
        Unit of each target in the file (``"deg"``, ``"g"``, ``"deg/s"``, ``"mm"``, ...); values
        are converted to SI. Targets not listed are read as they are.
    on_error : {"raise", "warn", "skip"}
        Policy for bad rows (reasons ``"malformed"``, ``"non_numeric"``).

    Returns
    -------
    ReadResult of dict
        ``data[target]`` is a float64 array of shape (N,) in SI units; ``data["line"]`` the
        1-based line number of each accepted row (int64). ``report.extra["columns"]`` holds
        the header names when there was a header.
    """
    on_error = check_on_error(on_error)
    name = source_name(source)
    report = ReadReport(source=name, format="csv", on_error=on_error)
    if not column_map:
        raise ConfigError(f"{name}: empty column map")
    factors = {k: unit_factor(u) for k, u in (units or {}).items()}
    unknown = set(factors) - set(column_map)
    if unknown:
        raise ConfigError(f"{name}: units given for unmapped targets {sorted(unknown)}")
    by_name = any(isinstance(v, str) for v in column_map.values())
    lines, fh = _open_text(source)
    targets = list(column_map)
    rows: list[list[float]] = []
    line_no: list[int] = []
    idx: list[int] | None = None
    delim: str | None = None if delimiter == "sniff" else delimiter
    sniffed = delimiter != "sniff"
    nbytes = 0
    try:
        for lineno, raw in enumerate(lines, start=1):
            nbytes += len(raw.encode("utf-8", errors="replace"))
            text = raw.strip().lstrip("\ufeff")
            if not text or (comment and text.startswith(comment)):
                continue
            if not sniffed:
                delim = sniff_delimiter(text)
                sniffed = True
            fields = _split(text, delim)
            if idx is None:
                has_header = header
                if has_header is None:
                    has_header = by_name or not _is_numeric_row(fields)
                if has_header:
                    report.extra["columns"] = fields
                    idx = _resolve_columns(column_map, fields, name, lineno)
                    continue
                if by_name:
                    raise ConfigError(f"{name}: columns mapped by name but header=False")
                idx = [int(v) for v in column_map.values()]  # type: ignore[arg-type]
            need = max(idx) + 1
            if len(fields) < need:
                report.reject(
                    "malformed",
                    ParseError(
                        f"{len(fields)} fields, expected at least {need}", source=name, line=lineno
                    ),
                )
                continue
            try:
                vals = [float(fields[i]) if fields[i] else math.nan for i in idx]
            except ValueError:
                bad = next(fields[i] for i in idx if fields[i] and not _is_numeric_row([fields[i]]))
                report.reject(
                    "non_numeric",
                    ParseError(f"field {bad!r} is not a number", source=name, line=lineno),
                )
                continue
            rows.append(vals)
            line_no.append(lineno)
            report.accept()
    finally:
        if fh is not None:
            fh.close()
    report.bytes_read = nbytes
    arr = np.array(rows, dtype=np.float64).reshape(len(rows), len(targets))
    data = {t: arr[:, j] * factors.get(t, 1.0) for j, t in enumerate(targets)}
    data["line"] = np.asarray(line_no, dtype=np.int64)
    return ReadResult(data, report)


def _resolve_columns(
    column_map: Mapping[str, str | int], fields: list[str], name: str, lineno: int
) -> list[int]:
    lookup = {f.strip(): i for i, f in enumerate(fields)}
    lookup_ci = {f.strip().lower(): i for i, f in enumerate(fields)}
    out = []
    for target, col in column_map.items():
        if isinstance(col, int):
            out.append(col)
        elif col in lookup:
            out.append(lookup[col])
        elif col.lower() in lookup_ci:
            out.append(lookup_ci[col.lower()])
        else:
            raise ConfigError(
                f"{name}, line {lineno}: column {col!r} (for {target!r}) not in header {fields}"
            )
    return out


def _times_to_gps(
    data: dict[str, np.ndarray], time: TimeScale, week: int | None, name: str
) -> np.ndarray:
    from mobilemap import timebase

    if time == "gps":
        return data["t"]
    if time == "unix":
        return np.asarray(timebase.unix2gps(data["t"]), dtype=np.float64)
    if time == "week_tow":
        return np.asarray(timebase.week_tow2gps(data["week"], data["tow"]), dtype=np.float64)
    if time == "tow":
        if week is None:
            raise ConfigError(f"{name}: time='tow' needs the GPS week (week=...)")
        tow = np.asarray(timebase.unwrap_tow(data["tow"]), dtype=np.float64)
        return np.asarray(timebase.week_tow2gps(week, tow), dtype=np.float64)
    raise ConfigError(f"{name}: unknown time scale {time!r}; expected gps, week_tow, tow or unix")


def _time_targets(time: TimeScale) -> tuple[str, ...]:
    return {"week_tow": ("week", "tow"), "tow": ("tow",)}.get(time, ("t",))


def _check_required(column_map: Mapping[str, Any], need: Iterable[str], name: str) -> None:
    missing = [k for k in need if k not in column_map]
    if missing:
        raise ConfigError(f"{name}: column map lacks {missing}")


def _drop_out_of_order(
    t: np.ndarray, lines: np.ndarray, report: ReadReport, name: str
) -> np.ndarray:
    """Mask of rows kept: non-finite times, and rows out of time order, rejected alone."""
    keep = np.isfinite(t)
    for i in np.flatnonzero(~keep):
        report.reject(
            "non_numeric",
            ParseError("time is empty or not finite", source=name, line=int(lines[i])),
        )
    back = keep & ~in_time_order(t)
    for i in np.flatnonzero(back):
        report.reject(
            "time_order",
            ParseError(
                f"time {t[i]!r} s out of order (the rows around it are kept)",
                source=name,
                line=int(lines[i]),
            ),
        )
    keep &= ~back
    report.records -= int((~keep).sum())
    return keep


def read_gnss_csv(
    source: str | Path | IO[str] | IO[bytes],
    column_map: Mapping[str, str | int],
    *,
    time: TimeScale = "gps",
    week: int | None = None,
    units: Mapping[str, str] | None = None,
    quality_map: Mapping[int, int] | None = None,
    delimiter: str | None | Literal["sniff"] = "sniff",
    comment: str | None = "#",
    on_error: OnError = "raise",
) -> ReadResult[GnssFixes]:
    """Read GNSS fixes from a delimited table.

    Parameters
    ----------
    column_map : mapping
        Targets: the time (``"t"`` for ``time="gps"`` or ``"unix"``, ``"week"`` and ``"tow"`` for
        ``"week_tow"``, ``"tow"`` for ``"tow"``), ``"lat"``, ``"lon"``, ``"h"`` (ellipsoidal), and
        optionally ``"quality"``, ``"n_sats"``, ``"hdop"``, ``"sd_n"``, ``"sd_e"``, ``"sd_d"``,
        ``"vn"``, ``"ve"``, ``"vd"``, ``"sd_vel"``, ``"undulation"``.
    time : {"gps", "week_tow", "tow", "unix"}
        Time scale of the file: GPS seconds since 1980-01-06, GPS week + seconds of week,
        seconds of week only (``week`` given; rollovers of the week are unwrapped), or Unix
        (UTC) seconds, converted with the leap seconds of :mod:`mobilemap.timebase`.
    units : mapping, optional
        Units in the file; ``lat`` and ``lon`` default to ``"deg"``.
    quality_map : mapping of int to int, optional
        From the file's quality code to :class:`~mobilemap.records.FixQuality` (identity if
        omitted: the NMEA GGA scale).

    Returns
    -------
    ReadResult of GnssFixes
    """
    name = source_name(source)
    _check_required(column_map, (*_time_targets(time), "lat", "lon", "h"), name)
    u = {"lat": "deg", "lon": "deg"}
    u.update(units or {})
    res = read_csv_table(
        source,
        column_map,
        delimiter=delimiter,
        comment=comment,
        units=u,
        on_error=on_error,
    )
    d, report = res.data, res.report
    report.format = "gnss-csv"
    t = _times_to_gps(d, time, week, name)
    keep = _drop_out_of_order(t, d["line"], report, name)

    def opt(key: str) -> Any:
        return d[key][keep] if key in d else None

    quality: Any = None
    if "quality" in d:
        q = np.nan_to_num(d["quality"][keep], nan=0.0).astype(np.int64)
        if quality_map is not None:
            q = np.array([int(quality_map.get(int(v), 0)) for v in q], dtype=np.int64)
        quality = q
    vel: Any = None
    if any(k in d for k in ("vn", "ve", "vd")):
        n = int(keep.sum())
        vel = np.column_stack(
            [d[k][keep] if k in d else np.full(n, np.nan) for k in ("vn", "ve", "vd")]
        )
    n_sats = opt("n_sats")
    n_sats_arr: Any = n_sats if n_sats is None else np.nan_to_num(n_sats, nan=0.0)
    fixes = GnssFixes(
        t_gps_s=t[keep],
        lat_rad=d["lat"][keep],
        lon_rad=d["lon"][keep],
        h_m=d["h"][keep],
        quality=quality,
        n_sats=n_sats_arr,
        hdop=opt("hdop"),
        sd_n_m=opt("sd_n"),
        sd_e_m=opt("sd_e"),
        sd_d_m=opt("sd_d"),
        vel_ned_mps=vel,
        sd_vel_mps=opt("sd_vel"),
        undulation_m=opt("undulation"),
        source=name,
    )
    return ReadResult(fixes, report)


def read_imu_csv(
    source: str | Path | IO[str] | IO[bytes],
    column_map: Mapping[str, str | int],
    *,
    time: TimeScale = "gps",
    week: int | None = None,
    units: Mapping[str, str] | None = None,
    time_offset_s: float = 0.0,
    delimiter: str | None | Literal["sniff"] = "sniff",
    comment: str | None = "#",
    on_error: OnError = "raise",
) -> ReadResult[ImuSamples]:
    """Read IMU samples from a delimited table.

    Parameters
    ----------
    column_map : mapping
        Targets: the time (as in :func:`read_gnss_csv`), ``"ax", "ay", "az"`` (specific force),
        ``"gx", "gy", "gz"`` (angular rate), optionally ``"mx", "my", "mz"`` (magnetic field)
        and ``"temp"``. Axes must already be the body frame (x fwd, y right, z down).
    units : mapping, optional
        Units in the file, e.g. ``{"ax": "g", "gx": "deg/s"}``; SI (m/s^2, rad/s, gauss) when
        omitted.
    time_offset_s : float
        Added to every time (a known logging delay, for instance).

    Returns
    -------
    ReadResult of ImuSamples
    """
    name = source_name(source)
    axes = ("ax", "ay", "az", "gx", "gy", "gz")
    _check_required(column_map, (*_time_targets(time), *axes), name)
    res = read_csv_table(
        source, column_map, delimiter=delimiter, comment=comment, units=units, on_error=on_error
    )
    d, report = res.data, res.report
    report.format = "imu-csv"
    t = _times_to_gps(d, time, week, name) + time_offset_s
    keep = _drop_out_of_order(t, d["line"], report, name)
    finite = np.all(np.isfinite(np.column_stack([d[k] for k in axes])), axis=1)
    for i in np.flatnonzero(keep & ~finite):
        keep[i] = False
        report.records -= 1
        report.reject(
            "non_numeric",
            ParseError("empty accelerometer or gyro field", source=name, line=int(d["line"][i])),
        )
    mag: Any = None
    if any(k in d for k in ("mx", "my", "mz")):
        n = int(keep.sum())
        mag = np.column_stack(
            [d[k][keep] if k in d else np.full(n, np.nan) for k in ("mx", "my", "mz")]
        )
    opt_temp: Any = d["temp"][keep] if "temp" in d else None
    imu = ImuSamples(
        t_gps_s=t[keep],
        accel_mps2=np.column_stack([d[k][keep] for k in ("ax", "ay", "az")]),
        gyro_radps=np.column_stack([d[k][keep] for k in ("gx", "gy", "gz")]),
        mag_gauss=mag,
        temp_c=opt_temp,
        source=name,
    )
    return ReadResult(imu, report)
