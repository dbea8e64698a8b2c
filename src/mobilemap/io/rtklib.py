"""RTKLIB files: solution ``.pos``, stream time tags ``.tag``, and IMU CSV logs timed by a tag.

Solution (``.pos``)
    Header lines start with ``%``; the last one before the data names the columns, its first
    token being the time system (``GPST``, ``UTC`` or ``JST``). Time is either a calendar date
    ``YYYY/MM/DD HH:MM:SS.sss`` or ``week tow``. Only the ``lat/lon/height`` (decimal degrees)
    position format is read; ECEF, ENU and DMS outputs raise :class:`FormatNotSupported`.

    RTKLIB quality ``Q`` is mapped to :class:`~mobilemap.records.FixQuality` as RTKLIB itself
    does when it writes NMEA GGA (``solution.c``), except SBAS which RTKLIB drops to 0 and we
    keep as a differential solution:

    ====  ======  =================
    Q     RTKLIB  FixQuality
    ====  ======  =================
    0     none    INVALID
    1     fix     RTK_FIXED
    2     float   RTK_FLOAT
    3     sbas    DGPS
    4     dgps    DGPS
    5     single  SINGLE
    6     ppp     PPS (GGA 3, as RTKLIB's own NMEA output)
    7     dr      DEAD_RECKONING
    ====  ======  =================

    RTKLIB's off-diagonal columns (``sdne``, ``sdeu``, ``sdun``, ``sdvne``...) are signed square
    roots of the covariances, ``sign(c) * sqrt(|c|)``; they, ``age`` and ``ratio`` are kept in
    ``report.extra["columns"]``.

Time tag (``.tag``), as written by RTKLIB ``stream.c`` ``openfile_`` / ``writefile``
    A 64-byte header: the text ``TIMETAG RTKLIB <version>`` padded with NULs to 60 bytes, then
    uint32 ``tick_f``, the computer's millisecond tick when the file was opened (the realdata
    README calls it a tick rate; it is not one: it is an uptime in ms). Then the opening time
    as a uint32 count of seconds since 1970-01-01 *in the GPST scale* (RTKLIB's ``gtime_t``
    holds GPST as if it were a Unix time, with no leap seconds) and a float64 fraction of a
    second. Then one record per write to the data file: uint32 ``tick`` (ms since the file was
    opened) and the data file position *after* the write (uint32, or uint64 with the ``::P=8``
    option). All little-endian.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import FormatNotSupported, ParseError, TruncatedRecordError
from mobilemap.io.csvtable import G0_MPS2
from mobilemap.io.report import (
    OnError,
    ReadReport,
    ReadResult,
    check_not_empty,
    check_on_error,
    in_time_order,
)
from mobilemap.records import FixQuality, GnssFixes, ImuSamples

#: Seconds from 1970-01-01 to the GPS epoch 1980-01-06, in a scale without leap seconds.
GPS_EPOCH_UNIX_S = 315964800

#: RTKLIB solution quality -> FixQuality (see the module docstring).
RTKLIB_Q_TO_FIX: dict[int, FixQuality] = {
    0: FixQuality.INVALID,
    1: FixQuality.RTK_FIXED,
    2: FixQuality.RTK_FLOAT,
    3: FixQuality.DGPS,
    4: FixQuality.DGPS,
    5: FixQuality.SINGLE,
    6: FixQuality.PPS,
    7: FixQuality.DEAD_RECKONING,
}

TAG_HEADER_LEN = 60
TAG_HEADER_DTYPE = np.dtype([("text", "S60"), ("tick_f", "<u4"), ("time", "<u4"), ("sec", "<f8")])
TAG_RECORD4_DTYPE = np.dtype([("tick", "<u4"), ("fpos", "<u4")])
TAG_RECORD8_DTYPE = np.dtype([("tick", "<u4"), ("fpos", "<u8")])

_GPS_EPOCH_DT64 = np.datetime64("1980-01-06T00:00:00", "us")
_UNIX_EPOCH_DT64 = np.datetime64("1970-01-01T00:00:00", "us")


def _base_name(col: str) -> str:
    return col.split("(", 1)[0].strip().lower()


def _calendar_to_seconds(dates: list[str], epoch: np.datetime64) -> np.ndarray:
    """Seconds from ``epoch`` of ``YYYY/MM/DD HH:MM:SS.sss`` strings, calendar arithmetic only."""
    iso = np.array([d.replace("/", "-").replace(" ", "T") for d in dates], dtype="datetime64[us]")
    return (iso - epoch).astype(np.int64) * 1e-6


def read_rtklib_pos(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[GnssFixes]:
    """Read an RTKLIB solution file (``.pos``, lat/lon/height format).

    Parameters
    ----------
    path : path
        The ``.pos`` file.
    on_error : {"raise", "warn", "skip"}
        Policy for bad rows (``"malformed"``, ``"non_numeric"``, ``"time_order"``:
        an epoch out of time order, rejected alone, see :func:`~mobilemap.io.report.in_time_order`).

    Returns
    -------
    ReadResult of GnssFixes
        Latitude/longitude in radians, ellipsoidal height, quality mapped with
        :data:`RTKLIB_Q_TO_FIX`, ``sd_d_m = sdu``, ``vel_ned_mps = (vn, ve, -vu)`` and
        ``sd_vel_mps`` the RMS of ``sdvn, sdve, sdvu`` when the file has velocities.
        ``report.extra``: ``time_system``, ``columns`` (every numeric column by RTKLIB name,
        rows as accepted), ``header`` (the ``%`` lines).
    """
    on_error = check_on_error(on_error)
    path = Path(path)
    name = str(path)
    report = ReadReport(source=name, format="rtklib-pos", on_error=on_error)
    raw = path.read_bytes()
    check_not_empty(len(raw), path, "an RTKLIB solution (.pos)")
    report.bytes_read = len(raw)
    header: list[str] = []
    columns: list[str] | None = None
    time_system = "GPST"
    dates: list[str] = []
    weektow: list[tuple[float, float]] = []
    rows: list[list[float]] = []
    line_no: list[int] = []
    time_kind: str | None = None
    for lineno, line in enumerate(raw.decode("ascii", errors="replace").splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("%"):
            header.append(text)
            tokens = text.lstrip("%").split()
            if tokens and tokens[0] in ("GPST", "UTC", "JST"):
                if rows and tokens[1:] != columns:
                    raise ParseError(
                        f"a second column header with other columns after {len(rows)} rows;"
                        " expected one solution per file",
                        source=name,
                        line=lineno,
                    )
                time_system = tokens[0]
                columns = tokens[1:]
                _check_position_format(columns, name, lineno)
            continue
        if columns is None:
            raise FormatNotSupported(
                f"{name}, line {lineno}: data before a '%  GPST|UTC|JST ...' column header;"
                " not an RTKLIB lat/lon/height solution file"
            )
        tokens = text.split()
        if len(tokens) != len(columns) + 2:
            report.reject(
                "malformed",
                ParseError(
                    f"{len(tokens)} fields, expected {len(columns) + 2} (2 time + "
                    f"{len(columns)} columns)",
                    source=name,
                    line=lineno,
                ),
            )
            continue
        kind = "date" if "/" in tokens[0] else "weektow"
        try:
            vals = [float(x) for x in tokens[2:]]
            if kind == "weektow":
                wt = (float(tokens[0]), float(tokens[1]))
            else:
                np.datetime64(tokens[0].replace("/", "-") + "T" + tokens[1], "us")
        except ValueError:
            report.reject(
                "non_numeric",
                ParseError(f"unreadable time or value in {text[:60]!r}", source=name, line=lineno),
            )
            continue
        if time_kind is None:
            time_kind = kind
        elif kind != time_kind:
            report.reject(
                "malformed",
                ParseError(f"time format changes to {kind} mid-file", source=name, line=lineno),
            )
            continue
        if kind == "date":
            dates.append(tokens[0] + " " + tokens[1])
        else:
            weektow.append(wt)
        rows.append(vals)
        line_no.append(lineno)
        report.accept()
    if columns is None:
        raise FormatNotSupported(f"{name}: no RTKLIB column header line ('%  GPST ...') found")
    t = _pos_times(dates, weektow, time_kind, time_system)
    arr = np.array(rows, dtype=np.float64).reshape(len(rows), len(columns))
    col = {_base_name(c): arr[:, j] for j, c in enumerate(columns)}
    keep = in_time_order(t)
    for i in np.flatnonzero(~keep):
        report.reject(
            "time_order",
            ParseError(
                f"epoch {_pos_stamp(dates, weektow, time_kind, int(i))} out of time order (the"
                " epochs around it are kept); expected non-decreasing time",
                source=name,
                line=line_no[i],
            ),
        )
    report.records -= int((~keep).sum())
    col = {k: v[keep] for k, v in col.items()}
    t = t[keep]
    n = len(t)

    def get(key: str) -> Any:
        return col.get(key)

    q = get("q")
    quality: Any = None
    if q is not None:
        qi = q.astype(np.int64)
        quality = np.array([int(RTKLIB_Q_TO_FIX.get(int(v), FixQuality.INVALID)) for v in qi])
    vel: Any = None
    sd_vel: Any = None
    if {"vn", "ve", "vu"} <= col.keys():
        vel = np.column_stack([col["vn"], col["ve"], -col["vu"]])
        if {"sdvn", "sdve", "sdvu"} <= col.keys():
            sd_vel = np.sqrt((col["sdvn"] ** 2 + col["sdve"] ** 2 + col["sdvu"] ** 2) / 3.0)
    ns = get("ns")
    ns_arr: Any = ns if ns is None else ns.astype(np.int64)
    fixes = GnssFixes(
        t_gps_s=t,
        lat_rad=np.deg2rad(col["latitude"]),
        lon_rad=np.deg2rad(col["longitude"]),
        h_m=col["height"],
        quality=quality,
        n_sats=ns_arr,
        sd_n_m=get("sdn"),
        sd_e_m=get("sde"),
        sd_d_m=get("sdu"),
        vel_ned_mps=vel,
        sd_vel_mps=sd_vel,
        source=name,
    )
    report.by_type["solution"] = n
    report.extra.update(time_system=time_system, columns=col, header=header)
    return ReadResult(fixes, report)


def _pos_stamp(
    dates: list[str], weektow: list[tuple[float, float]], kind: str | None, i: int
) -> str:
    if kind == "date":
        return dates[i]
    return f"week {weektow[i][0]:.0f} tow {weektow[i][1]:.3f}"


def _check_position_format(columns: list[str], name: str, lineno: int) -> None:
    first = columns[0] if columns else ""
    if not first.startswith("latitude("):
        raise FormatNotSupported(
            f"{name}, line {lineno}: position columns start with {first!r}; only the RTKLIB"
            " 'lat/lon/height' format in decimal degrees ('latitude(deg)') is supported"
        )
    if first != "latitude(deg)":
        raise FormatNotSupported(
            f"{name}, line {lineno}: latitude given as {first!r}; only decimal degrees"
            " ('latitude(deg)') is supported, set RTKLIB 'out-solformat=llh, out-degform=deg'"
        )
    for need in ("longitude(deg)", "height(m)"):
        if need not in columns:
            raise FormatNotSupported(f"{name}, line {lineno}: column {need!r} missing")


def _pos_times(
    dates: list[str], weektow: list[tuple[float, float]], kind: str | None, system: str
) -> np.ndarray:
    from mobilemap import timebase

    if kind is None:
        return np.zeros(0)
    if kind == "weektow":
        wt = np.array(weektow, dtype=np.float64).reshape(-1, 2)
        gps = np.asarray(timebase.week_tow2gps(wt[:, 0], wt[:, 1]), dtype=np.float64)
        if system == "GPST":
            return gps
        # week/tow of a UTC or JST solution: the same calendar count, in that scale
        unix = gps + GPS_EPOCH_UNIX_S
    elif system == "GPST":
        return _calendar_to_seconds(dates, _GPS_EPOCH_DT64)
    else:
        unix = _calendar_to_seconds(dates, _UNIX_EPOCH_DT64)
    if system == "JST":
        unix = unix - 9 * 3600.0
    return np.asarray(timebase.unix2gps(unix), dtype=np.float64)


@dataclass(frozen=True)
class RtklibTag:
    """The content of an RTKLIB ``.tag`` file.

    Attributes
    ----------
    text : str
        Header text, e.g. ``"TIMETAG RTKLIB demo5"``.
    tick_f_ms : int
        The computer's millisecond tick when the data file was opened (an uptime, used by
        RTKLIB to synchronise several tagged streams on replay).
    t_start_gps_s : float
        GPS time (s since the GPS epoch) at which the data file was opened.
    tick_ms : ndarray of shape (M,), uint32
        Milliseconds since the file was opened, one per write.
    fpos : ndarray of shape (M,), uint64
        Data file size after each write, bytes.
    """

    text: str
    tick_f_ms: int
    t_start_gps_s: float
    tick_ms: np.ndarray
    fpos: np.ndarray

    def times_gps_s(self) -> np.ndarray:
        """GPS time of each write, s."""
        return self.t_start_gps_s + self.tick_ms.astype(np.float64) * 1e-3


def read_rtklib_tag(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[RtklibTag]:
    """Read an RTKLIB time tag file.

    The record size (8 bytes, uint32 file positions; or 12 bytes, uint64) is the one under
    which the file positions never decrease. A trailing partial record is rejected as
    ``"truncated"`` with its byte offset.
    """
    on_error = check_on_error(on_error)
    path = Path(path)
    name = str(path)
    report = ReadReport(source=name, format="rtklib-tag", on_error=on_error)
    buf = path.read_bytes()
    check_not_empty(len(buf), path, "an RTKLIB time tag (.tag)")
    report.bytes_read = len(buf)
    hlen = TAG_HEADER_DTYPE.itemsize
    if len(buf) < hlen or not buf.startswith(b"TIMETAG RTKLIB"):
        raise ParseError(
            f"found {buf[:14]!r} and {len(buf)} bytes, expected a {hlen}-byte header starting"
            " with 'TIMETAG RTKLIB'",
            source=name,
            offset=0,
        )
    h = np.frombuffer(buf, TAG_HEADER_DTYPE, 1, 0)[0]
    body = len(buf) - hlen
    rec_dtype = TAG_RECORD4_DTYPE
    for dt in (TAG_RECORD4_DTYPE, TAG_RECORD8_DTYPE):
        n = body // dt.itemsize
        r = np.frombuffer(buf, dt, n, hlen)
        if n == 0 or np.all(np.diff(r["fpos"].astype(np.int64)) >= 0):
            rec_dtype = dt
            break
    n = body // rec_dtype.itemsize
    rec = np.frombuffer(buf, rec_dtype, n, hlen)
    rest = body - n * rec_dtype.itemsize
    if rest:
        off = hlen + n * rec_dtype.itemsize
        report.bytes_skipped += rest
        report.reject(
            "truncated",
            TruncatedRecordError(
                f"{rest} bytes left, expected a {rec_dtype.itemsize}-byte record",
                source=name,
                offset=off,
            ),
        )
    report.accept("record", n)
    tag = RtklibTag(
        text=h["text"].rstrip(b"\0").decode("ascii", errors="replace"),
        tick_f_ms=int(h["tick_f"]),
        t_start_gps_s=float(int(h["time"]) - GPS_EPOCH_UNIX_S) + float(h["sec"]),
        tick_ms=rec["tick"].copy(),
        fpos=rec["fpos"].astype(np.uint64),
    )
    report.extra["record_size"] = rec_dtype.itemsize
    return ReadResult(tag, report)


def read_imu_csv_rtklib(
    csv_path: str | Path,
    tag_path: str | Path | None = None,
    *,
    time_offset_s: float = 0.0,
    on_error: OnError = "raise",
) -> ReadResult[ImuSamples]:
    """Read an IMU CSV log recorded by RTKLIB (``str2str``/``strsvr``) with its time tag.

    Each line is ``ax, ay, az, gx, gy, gz, tick``: specific force in g, angular rate in deg/s,
    both in the IMU's own axes (the mounting rotation is applied downstream), and the IMU's
    millisecond counter since power-up.

    Time mapping. The tag gives, for each chunk RTKLIB wrote, its arrival time on the logging
    computer and the file size after it. A complete line ending at byte ``e`` arrived with the
    first chunk whose file size is ``>= e``: its arrival time ``t_arr = t_start + tick / 1000``.
    Arrival times jitter by the chunking (about +/-8 ms on the realdata); the IMU counter is
    regular. So ``t_arr`` is fitted by least squares with ``c0 + s * (tick - tick_first)/1000``
    and every sample is timed ``t_gps = t_start + c0 + s * (tick - tick_first)/1000 +
    time_offset_s``: the IMU clock's rate is scaled to the GPS-disciplined computer clock (``s``)
    and the offset is the mean arrival, i.e. it still holds the mean transport delay; give a
    known logging delay as ``time_offset_s`` (e.g. ``-0.125`` for the realdata drive).

    Files whose CRLF line ends were converted to LF after recording (positions in the tag then
    exceed the file size by exactly one byte per line) are detected and their byte positions
    restored. Lines with another field count are ``"malformed"`` (a capture usually starts
    mid-line); an unterminated last line is ``"truncated"``; a counter going backwards is
    ``"time_order"``; lines after the last tag record are ``"untimed"``.

    Returns
    -------
    ReadResult of ImuSamples
        ``report.extra``: ``clock_scale`` (s), ``arrival_offset_s`` (c0), ``fit_residual_std_s``,
        ``fit_residual_max_s``, ``repeated_samples`` (rows identical to the previous one,
        kept), ``line_ending`` (``"crlf"``, ``"lf"`` or ``"lf-from-crlf"``).
    """
    on_error = check_on_error(on_error)
    csv_path = Path(csv_path)
    tag_path = Path(f"{csv_path}.tag") if tag_path is None else Path(tag_path)
    if not tag_path.exists():
        raise FileNotFoundError(f"{csv_path}: time tag file {tag_path} not found")
    name = str(csv_path)
    tag = read_rtklib_tag(tag_path, on_error=on_error).data
    report = ReadReport(source=name, format="rtklib-imu-csv", on_error=on_error)
    buf = csv_path.read_bytes()
    check_not_empty(len(buf), csv_path, "an IMU CSV log")
    report.bytes_read = len(buf)
    nl = np.flatnonzero(np.frombuffer(buf, np.uint8) == 10)
    n_lines = len(nl)
    last_fpos = int(tag.fpos[-1]) if len(tag.fpos) else 0
    if last_fpos == len(buf) or last_fpos < len(buf):
        shift = np.zeros(n_lines + 1, dtype=np.int64)
        ending = "crlf" if b"\r\n" in buf[:4096] else "lf"
    elif b"\r" not in buf and last_fpos == len(buf) + n_lines:
        shift = np.arange(1, n_lines + 2, dtype=np.int64)
        ending = "lf-from-crlf"
    else:
        raise ParseError(
            f"tag file {tag_path} ends at data position {last_fpos}, but the data file has"
            f" {len(buf)} bytes ({n_lines} lines); the files do not belong together",
            source=name,
        )
    starts = np.r_[0, nl[:-1] + 1] if n_lines else np.zeros(0, dtype=np.int64)
    text = buf.decode("ascii", errors="replace")
    parsed = _imu_lines_fast(buf, text, nl, starts, shift)
    if parsed is None:
        parsed = _imu_lines(text, nl, starts, shift, report, name)
    a, end_arr, lines, offsets = parsed
    tail = nl[-1] + 1 if n_lines else 0
    if tail < len(buf) and buf[tail:].strip():
        report.bytes_skipped += len(buf) - int(tail)
        report.reject(
            "truncated",
            TruncatedRecordError(
                f"last line has no line end ({len(buf) - int(tail)} bytes)",
                source=name,
                line=n_lines + 1,
                offset=int(tail),
            ),
        )
    k = np.searchsorted(tag.fpos.astype(np.int64), end_arr, side="left")
    timed = k < len(tag.fpos)
    for j in np.flatnonzero(~timed):
        report.reject(
            "untimed",
            ParseError(
                "line written after the last time tag record", source=name, line=int(lines[j])
            ),
        )
    tick = a[:, 6]
    back = ~in_time_order(tick, strict=True)
    for j in np.flatnonzero(back & timed):
        report.reject(
            "time_order",
            ParseError(
                f"IMU tick {int(tick[j])} ms out of order (the ticks around it are kept)",
                source=name,
                line=int(lines[j]),
                offset=int(offsets[j]),
            ),
        )
    keep = timed & ~back
    a, k = a[keep], k[keep]
    report.accept("imu", len(a))
    if len(a) >= 2:
        x = (a[:, 6] - a[0, 6]) * 1e-3
        t_arr = tag.tick_ms[k].astype(np.float64) * 1e-3
        s, c0 = np.polyfit(x, t_arr, 1)
        res = t_arr - (c0 + s * x)
        t = tag.t_start_gps_s + c0 + s * x + time_offset_s
        report.extra.update(
            clock_scale=float(s),
            arrival_offset_s=float(c0),
            fit_residual_std_s=float(np.std(res)),
            fit_residual_max_s=float(np.max(np.abs(res))),
        )
    else:
        t = tag.t_start_gps_s + tag.tick_ms[k].astype(np.float64) * 1e-3 + time_offset_s
    rep = int(np.all(np.diff(a[:, :6], axis=0) == 0, axis=1).sum()) if len(a) > 1 else 0
    report.extra.update(repeated_samples=rep, line_ending=ending, t_start_gps_s=tag.t_start_gps_s)
    imu = ImuSamples(
        t_gps_s=t,
        accel_mps2=a[:, 0:3] * G0_MPS2,
        gyro_radps=np.deg2rad(a[:, 3:6]),
        source=name,
    )
    return ReadResult(imu, report)


def _imu_lines(
    text: str,
    nl: np.ndarray,
    starts: np.ndarray,
    shift: np.ndarray,
    report: ReadReport,
    name: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The lines of an RTKLIB IMU CSV one by one (blank ones skipped, bad ones rejected).

    Returns the values (L, 7), the tag position each line ends at, its line number (from 1) and
    its byte offset, (L,) each.
    """
    vals: list[list[float]] = []
    ends: list[int] = []
    lines: list[int] = []
    offsets: list[int] = []
    for i in range(len(nl)):
        s, e = int(starts[i]), int(nl[i])
        fields = text[s:e].strip().split(",")
        if fields == [""]:
            continue
        if len(fields) != 7:
            report.bytes_skipped += e + 1 - s
            report.reject(
                "malformed",
                ParseError(f"{len(fields)} fields, expected 7", source=name, line=i + 1, offset=s),
            )
            continue
        try:
            vals.append([float(f) for f in fields])
        except ValueError:
            report.bytes_skipped += e + 1 - s
            report.reject(
                "non_numeric",
                ParseError(
                    f"non-numeric field in {text[s:e]!r}", source=name, line=i + 1, offset=s
                ),
            )
            continue
        ends.append(e + 1 + int(shift[i]))
        lines.append(i + 1)
        offsets.append(s)
    return (
        np.array(vals, dtype=np.float64).reshape(len(vals), 7),
        np.asarray(ends, dtype=np.int64),
        np.asarray(lines, dtype=np.int64),
        np.asarray(offsets, dtype=np.int64),
    )


def _imu_lines_fast(
    buf: bytes, text: str, nl: np.ndarray, starts: np.ndarray, shift: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """:func:`_imu_lines` at once for a file whose every line has 7 numeric fields, or None
    (then the line-by-line reading says which lines are bad).

    The same values: each field is parsed by ``float`` as there, the line ends (``\\r``,
    blanks) included, which ``float`` ignores.
    """
    n_lines = len(nl)
    if n_lines == 0:
        return None
    commas = np.flatnonzero(np.frombuffer(buf, np.uint8, int(nl[-1])) == 44)
    per_line = np.bincount(np.searchsorted(nl, commas), minlength=n_lines)
    if per_line.size != n_lines or np.any(per_line != 6):
        return None
    fields = text[: int(nl[-1])].replace("\n", ",").split(",")
    try:
        vals = np.fromiter(map(float, fields), dtype=np.float64, count=7 * n_lines)
    except ValueError:  # a non-numeric or empty field
        return None
    return (
        vals.reshape(n_lines, 7),
        nl.astype(np.int64) + 1 + shift[:n_lines],
        np.arange(1, n_lines + 1, dtype=np.int64),
        starts.astype(np.int64),
    )


__all__ = [
    "GPS_EPOCH_UNIX_S",
    "RTKLIB_Q_TO_FIX",
    "RtklibTag",
    "read_imu_csv_rtklib",
    "read_rtklib_pos",
    "read_rtklib_tag",
]
