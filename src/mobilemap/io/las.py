"""LAS / LAZ point clouds, read and written with laspy (+ lazrs for LAZ).

Written files follow the cloud contract of DESIGN.md section 7: LAS 1.4, point format 6 (or
above), CRS as WKT, ``gps_time`` as *adjusted standard GPS time* (GPS seconds - 1e9, global
encoding bit set), ``intensity``, ``classification``, and the extra bytes of
:data:`CLOUD_EXTRA_BYTES`: ``sigma_x, sigma_y, sigma_z`` (m, square roots of the covariance
diagonal), ``cov_xy, cov_xz, cov_yz`` (m^2), ``sigma_3d`` (m), all float32, ``shot_id`` and
``column_id`` (uint32), ``zero_neighbour`` (uint8).

Coordinates are stored as int32 with a scale and offset per axis. The default scale is 0.0001 m
(0.1 mm, well below any mobile-mapping uncertainty); the offset is the centre of the data
rounded to 1 m. When the data span more than the int32 range at that scale (+/- 214 km from the
offset) the scale grows by powers of ten until it fits.

Reading, ``gps_time`` becomes GPS seconds: plus 1e9 when the global encoding says adjusted
standard time, or when values exceed a week (files that forget the bit); otherwise it is GPS
seconds of week, kept as is unless ``week`` is given. ``report.extra["gps_time"]`` says which.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import struct
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import laspy
import lazrs
import numpy as np

from mobilemap.crs_text import crs_from_text
from mobilemap.errors import EmptyFileError, FormatNotSupported, ParseError, ValidationError
from mobilemap.io.atomic import commit, discard, temporary_for
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.records import Cloud

#: Extra bytes of a mobilemap cloud: name -> numpy type.
CLOUD_EXTRA_BYTES: dict[str, str] = {
    "shot_id": "u4",
    "column_id": "u4",
    "sigma_x": "f4",
    "sigma_y": "f4",
    "sigma_z": "f4",
    "cov_xy": "f4",
    "cov_xz": "f4",
    "cov_yz": "f4",
    "sigma_3d": "f4",
    "zero_neighbour": "u1",
}
DEFAULT_SCALE_M = 1e-4
ADJUSTED_GPS_OFFSET_S = 1e9
_SECONDS_PER_WEEK = 604800.0
_INT32_MAX = 2**31 - 1


def _crs_from_geokeys(header: laspy.LasHeader) -> Any:
    """CRS of GeoTIFF keys that laspy cannot resolve: user-defined UTM on WGS84 (1.2 files)."""
    import pyproj

    keys: dict[int, int] = {}
    citation = ""
    semi_major = inv_f = None
    for v in header.vlrs:
        if hasattr(v, "geo_keys"):
            keys = {int(k.id): int(k.value_offset) for k in v.geo_keys}
        elif hasattr(v, "doubles") and len(v.doubles) >= 2:
            semi_major, inv_f = float(v.doubles[0].value), float(v.doubles[1].value)
        elif hasattr(v, "strings") and v.strings:
            citation = str(v.strings[0]).split("|")[0]
    wgs84 = semi_major == 6378137.0 and inv_f is not None and abs(inv_f - 298.257223563) < 1e-6
    proj = keys.get(3074)  # ProjectionGeoKey: 16001-16060 UTM north, 16101-16160 south
    if proj is not None and (wgs84 or keys.get(2048) == 4326):
        if 16001 <= proj <= 16060:
            return pyproj.CRS.from_epsg(32600 + proj - 16000)
        if 16101 <= proj <= 16160:
            return pyproj.CRS.from_epsg(32700 + proj - 16100)
    if citation:
        try:  # a name is looked up exactly: a damaged citation must not start a fuzzy search
            return crs_from_text(citation)
        except pyproj.exceptions.CRSError:
            return None
    return None


def _header_crs_wkt(header: laspy.LasHeader, report: ReadReport) -> str:
    try:
        crs = header.parse_crs()
        source = "header"
    except Exception as exc:  # laspy raises several types on odd keys
        report.extra["crs_error"] = str(exc)
        crs = None
    if crs is None:
        crs = _crs_from_geokeys(header)
        source = "geokeys"
    report.extra["crs_source"] = source if crs is not None else "none"
    return "" if crs is None else str(crs.to_wkt())


def _gps_time_kind(header: laspy.LasHeader, gps: np.ndarray) -> str:
    if header.global_encoding.gps_time_type == laspy.header.GpsTimeType.STANDARD:
        return "adjusted_standard"
    finite = gps[np.isfinite(gps)]
    if finite.size and float(np.max(finite)) >= _SECONDS_PER_WEEK:
        return "adjusted_standard_inferred"
    return "week_seconds"


def _to_gps(gps: np.ndarray, kind: str, week: int | None) -> np.ndarray:
    if kind.startswith("adjusted_standard"):
        return gps + ADJUSTED_GPS_OFFSET_S
    return gps if week is None else gps + week * _SECONDS_PER_WEEK


def _points2cloud(
    pts: Any, names: set[str], crs_wkt: str, gps_kind: str | None, week: int | None
) -> Cloud:
    n = len(pts)
    xyz = np.column_stack([np.asarray(pts.x), np.asarray(pts.y), np.asarray(pts.z)])
    t: Any = None
    if "gps_time" in names and gps_kind is not None:
        t = _to_gps(np.asarray(pts.gps_time, dtype=np.float64), gps_kind, week)
    cov6: Any = None
    if {"sigma_x", "sigma_y", "sigma_z"} <= names:
        sx, sy, sz = (
            np.asarray(pts[k], dtype=np.float64) for k in ("sigma_x", "sigma_y", "sigma_z")
        )
        off = [
            np.asarray(pts[k], dtype=np.float64) if k in names else np.full(n, np.nan)
            for k in ("cov_xy", "cov_xz", "cov_yz")
        ]
        cov6 = np.column_stack([sx**2, sy**2, sz**2, *off])

    def opt(k: str) -> Any:
        return np.asarray(pts[k]) if k in names else None

    return Cloud(
        xyz_m=xyz,
        t_gps_s=t,
        shot_id=opt("shot_id"),
        column_id=opt("column_id"),
        intensity=opt("intensity"),
        cov6_m2=cov6,
        sigma_3d_m=opt("sigma_3d"),
        zero_neighbour=opt("zero_neighbour"),
        classification=opt("classification"),
        crs_wkt=crs_wkt,
    )


#: LAS public header fields read before laspy: (header size u2, offset to points u4, VLR count u4).
_HEADER_FIELDS = struct.Struct("<HII")
_VLR_HEADER_BYTES = 54
_EVLR_HEADER_BYTES = 60


def _check_header(path: Path) -> None:
    """Refuse a header whose sizes cannot fit the file (laspy would read millions of VLRs)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        what = "no 'LASF' signature" if head[:4] != b"LASF" else f"only {len(head)} bytes"
        raise ParseError(
            f"not a LAS/LAZ file: {what}, expected a 227-byte or longer header starting 'LASF'",
            source=path,
            offset=0,
        )
    hsize, start, n_vlr = _HEADER_FIELDS.unpack_from(head, 94)
    need = hsize + _VLR_HEADER_BYTES * n_vlr
    if hsize < 227 or start < need or start > size:
        raise ParseError(
            f"truncated or damaged LAS header: header size {hsize}, {n_vlr} VLRs (at least"
            f" {need} bytes) and point data at byte {start} of a {size}-byte file",
            source=path,
            offset=94,
        )
    if head[25] >= 4 and hsize >= 375 and len(head) >= 247:  # LAS 1.4: extended VLRs
        evlr_start, n_evlr = struct.unpack_from("<QI", head, 235)
        if n_evlr and evlr_start + _EVLR_HEADER_BYTES * n_evlr > size:
            raise ParseError(
                f"truncated or damaged LAS header: {n_evlr} extended VLRs from byte {evlr_start}"
                f" do not fit a {size}-byte file",
                source=path,
                offset=235,
            )


def _open_reader(path: Path) -> Any:
    if path.stat().st_size == 0:
        raise EmptyFileError("empty file (0 bytes), expected a LAS/LAZ file", source=path)
    _check_header(path)
    try:
        return laspy.open(path)
    except OSError as exc:
        if isinstance(exc, FileNotFoundError | PermissionError | IsADirectoryError):
            raise
        raise ParseError(f"not a readable LAS/LAZ file ({exc})", source=path, offset=0) from exc
    except Exception as exc:  # noqa: BLE001 - laspy and lazrs raise many types on bad headers
        raise ParseError(
            f"not a readable LAS/LAZ file ({type(exc).__name__}: {exc})", source=path, offset=0
        ) from exc


def iter_las_chunks(
    path: str | Path, chunk_size: int, *, week: int | None = None
) -> Iterator[Cloud]:
    """Yield the points of a LAS/LAZ file as Clouds of at most ``chunk_size`` points."""
    if chunk_size <= 0:
        raise ValueError(f"chunk_size must be positive, got {chunk_size}")
    path = Path(path)
    report = ReadReport(source=str(path), format="las")
    with _open_reader(path) as reader:
        header = reader.header
        names = set(header.point_format.dimension_names)
        wkt = _header_crs_wkt(header, report)
        if header.are_points_compressed:
            _check_laz_chunk_table(path, header)
        kind: str | None = None
        for pts in reader.chunk_iterator(chunk_size):
            if kind is None and "gps_time" in names:
                kind = _gps_time_kind(header, np.asarray(pts.gps_time))
            yield _points2cloud(pts, names, wkt, kind, week)


def read_las(
    path: str | Path,
    *,
    chunk_size: int | None = None,
    week: int | None = None,
    on_error: OnError = "raise",
) -> ReadResult[Cloud]:
    """Read a LAS or LAZ file.

    Parameters
    ----------
    path : path
    chunk_size : int, optional
        Decode this many points at a time (bounded memory for the decoding of big LAZ files).
    week : int, optional
        Full GPS week for files whose ``gps_time`` is seconds of week.
    on_error : {"raise", "warn", "skip"}
        Policy for a point count in the header that the file does not hold (``"truncated"``).

    Returns
    -------
    ReadResult of Cloud
        ``report.extra``: ``version``, ``point_format``, ``gps_time`` (how it was interpreted),
        ``crs_source``, ``extra_dimensions`` (every extra byte dimension name of the file).
    """
    on_error = check_on_error(on_error)
    path = Path(path)
    report = ReadReport(source=str(path), format="las", on_error=on_error)
    with _open_reader(path) as reader:
        header = reader.header
        names = set(header.point_format.dimension_names)
        wkt = _header_crs_wkt(header, report)
        expected = int(header.point_count)
        limit = expected
        if header.are_points_compressed:
            _check_laz_chunk_table(path, header)
        else:  # the points an uncompressed file can hold, whatever its header announces
            limit = min(expected, _points_that_fit(path, header))
        # bounded chunks: a damaged point count never asks for terabytes at once
        step = chunk_size or min(max(limit, 1), _MAX_CHUNK)
        parts: list[Cloud] = []
        kind: str | None = None
        got = 0
        try:
            while got < limit:
                pts = reader.read_points(min(step, limit - got))
                if len(pts) == 0:
                    break
                if kind is None and "gps_time" in names:
                    kind = _gps_time_kind(header, np.asarray(pts.gps_time))
                parts.append(_points2cloud(pts, names, wkt, kind, week))
                got += len(pts)
        except BaseException as exc:  # noqa: BLE001 - laspy, lazrs and numpy all raise here
            # lazrs turns a Rust panic into pyo3's PanicException, a BaseException
            if not isinstance(exc, Exception) and type(exc).__name__ != "PanicException":
                raise
            report.reject(
                "truncated",
                ParseError(
                    f"truncated or damaged: read {got} of the {expected} points its header"
                    f" announces ({type(exc).__name__}: {exc})",
                    source=path,
                ),
            )
        if got < expected and not report.rejected:
            report.reject(
                "truncated",
                ParseError(
                    f"truncated: read {got} of the {expected} points its header announces",
                    source=path,
                ),
            )
        _check_unfinished(path, header, expected, report)
    cloud = Cloud.concatenate(parts) if parts else Cloud.empty(crs_wkt=wkt)
    report.accept("point", len(cloud))
    report.bytes_read = path.stat().st_size
    report.extra.update(
        version=str(header.version),
        point_format=int(header.point_format.id),
        gps_time=kind or "none",
        extra_dimensions=list(header.point_format.extra_dimension_names),
    )
    return ReadResult(cloud, report)


#: Points decoded at a time when the caller gives no chunk size.
_MAX_CHUNK = 2_000_000


def _check_laz_chunk_table(path: Path, header: Any) -> None:
    """Refuse a LAZ whose chunk table is not one (lazrs would allocate what it claims, and a
    failed allocation in Rust aborts the process instead of raising)."""
    size = path.stat().st_size
    _check_laz_chunk_size(path, header)
    start = int(header.offset_to_point_data)
    with open(path, "rb") as fh:
        fh.seek(start)
        head = fh.read(8)
        if len(head) < 8:
            raise ParseError(
                f"truncated: LAZ point data announced at byte {start} of a {size}-byte file",
                source=path,
                offset=start,
            )
        table = int.from_bytes(head, "little", signed=True)
        if table == -1:  # written at the end by a streaming writer
            fh.seek(max(size - 8, 0))
            table = int.from_bytes(fh.read(8), "little", signed=True)
        if not start + 8 <= table <= size - 8:
            return  # no table in the file (cut short): lazrs reads the chunks in sequence
        fh.seek(table)
        version, n_chunks = struct.unpack("<II", fh.read(8))
    # every chunk holds at least one point and one byte
    most = max(min(int(header.point_count), table - start - 8), 1)
    if version != 0 or n_chunks > most:
        raise ParseError(
            f"damaged LAZ chunk table: version {version}, {n_chunks} chunks for"
            f" {header.point_count} points in {table - start - 8} bytes (expected version 0,"
            " at most one chunk a point and a byte)",
            source=path,
            offset=table,
        )
    _check_laz_chunk_bytes(path, header, start, table)
    _check_laz_layers(path, header, start + 8, table, n_chunks)


def _check_laz_chunk_bytes(path: Path, header: Any, start: int, table: int) -> None:
    """The chunks' compressed sizes in the table must add up to the bytes before it (the
    parallel decoder allocates each chunk's claimed size before reading it)."""
    try:
        vlr = lazrs.LazVlr(_laszip_vlr(header))
        with open(path, "rb") as fh:
            fh.seek(start)
            entries = lazrs.read_chunk_table(fh, vlr)
    except BaseException as exc:  # noqa: BLE001 - a Rust panic is pyo3's PanicException
        if not isinstance(exc, Exception) and type(exc).__name__ != "PanicException":
            raise
        raise ParseError(
            f"damaged LAZ chunk table ({type(exc).__name__}: {exc})", source=path, offset=table
        ) from exc
    claimed = sum(int(n_bytes) for _, n_bytes in entries)
    if claimed > table - start - 8:
        raise ParseError(
            f"damaged LAZ chunk table: its {len(entries)} chunks claim {claimed} bytes, the"
            f" file holds {table - start - 8} bytes of chunks",
            source=path,
            offset=table,
        )


#: Bytes a chunk of decoded points may take beyond the file's own points (lazrs allocates a chunk).
_MAX_LAZ_CHUNK_BYTES = 64 * 2**20
_VARIABLE_CHUNKS = 0xFFFFFFFF


def _laszip_vlr(header: Any) -> bytes:
    vlr = next((v for v in header.vlrs if getattr(v, "user_id", "") == "laszip encoded"), None)
    return bytes(getattr(vlr, "record_data", b"") or b"")


def _laszip_items(data: bytes) -> list[tuple[int, int, int]]:
    """(type, size, version) of each item the laszip VLR holds whole (count u2 at byte 32)."""
    if len(data) < 34:
        return []
    n_items = struct.unpack_from("<H", data, 32)[0]
    return [struct.unpack_from("<HHH", data, 34 + 6 * k) for k in range(n_items)
            if 34 + 6 * k + 6 <= len(data)]  # fmt: skip


def _check_laz_chunk_size(path: Path, header: Any) -> None:
    """The laszip VLR's chunk size (u4 at byte 12) must be one a writer uses: lazrs allocates a
    whole chunk of decoded points (a flipped bit: gigabytes, or an abort), and divides by it;
    and its items must describe the header's point record."""
    data = _laszip_vlr(header)
    if len(data) < 16:
        return
    raw = max(int(header.point_format.size), 1)
    if len(data) >= 34:  # the items' sizes add up to a point record (lazrs allocates by them)
        for typ, size, _ in _laszip_items(data):
            if _ITEM_BYTES.get(typ, size) != size:  # lazrs reads its own size: a shifted stream
                raise ParseError(
                    f"damaged LAZ header: laszip item type {typ} of {size} bytes (expected"
                    f" {_ITEM_BYTES[typ]})",
                    source=path,
                )
        described = sum(size for _, size, _ in _laszip_items(data))
        if described != raw:  # no item at all: lazrs divides by zero (a Rust panic)
            raise ParseError(
                f"damaged LAZ header: its laszip items describe {described}-byte points, the"
                f" header {raw}-byte points",
                source=path,
            )
    chunk = struct.unpack_from("<I", data, 12)[0]
    if chunk == _VARIABLE_CHUNKS:
        return
    if chunk == 0 or (
        chunk > max(int(header.point_count), 1) and chunk * raw > _MAX_LAZ_CHUNK_BYTES
    ):
        raise ParseError(
            f"damaged LAZ header: chunk size {chunk} points for {header.point_count} points"
            f" (expected 1 to {max(int(header.point_count), _MAX_LAZ_CHUNK_BYTES // raw)}, or"
            " variable)",
            source=path,
        )


#: Bytes of the fixed-size laszip items: POINT10, GPSTIME11, RGB12, WAVEPACKET13, POINT14,
#: RGB14, RGBNIR14, WAVEPACKET14 (BYTE and BYTE14 have the extra bytes' size).
_ITEM_BYTES = {6: 20, 7: 8, 8: 6, 9: 29, 10: 30, 11: 6, 12: 8, 13: 29}

#: Layers of the LAZ 1.4 (item version 3) items: POINT14, RGB14, RGBNIR14, WAVEPACKET14.
_LAYERS = {10: 9, 11: 1, 12: 2, 13: 1}


def _check_laz_layers(path: Path, header: Any, first: int, table: int, n_chunks: int) -> None:
    """Each layered chunk's layer sizes must fit before the chunk table (lazrs allocates and
    reads what they say: a flipped bit there costs seconds and gigabytes)."""
    items = _laszip_items(_laszip_vlr(header))
    if not items or any(ver < 3 for _, _, ver in items):
        return  # not layered: lazrs streams it
    n_layers = sum(size if typ == 14 else _LAYERS.get(typ, 0) for typ, size, _ in items)
    raw = int(header.point_format.size)
    pos = first
    with open(path, "rb") as fh:
        for k in range(max(n_chunks, 1)):
            fh.seek(pos + raw)
            head = fh.read(4 + 4 * n_layers)
            if len(head) < 4 + 4 * n_layers:
                return  # cut short: lazrs reports the truncation
            sizes = struct.unpack_from(f"<{n_layers}I", head, 4)
            end = pos + raw + len(head) + sum(sizes)
            if end > table:
                raise ParseError(
                    f"damaged LAZ chunk {k}: its layers claim {sum(sizes)} bytes, the chunk"
                    f" table starts {table - pos} bytes after the chunk",
                    source=path,
                    offset=pos,
                )
            pos = end


def _points_that_fit(path: Path, header: Any) -> int:
    """Whole point records between the start of point data and the end of an uncompressed file
    (or its first extended VLR)."""
    end = path.stat().st_size
    evlr = int(getattr(header, "start_of_first_evlr", 0) or 0)
    if int(getattr(header, "number_of_evlrs", 0) or 0) and 0 < evlr < end:
        end = evlr
    size = max(int(header.point_format.size), 1)
    return max(end - int(header.offset_to_point_data), 0) // size


def _check_unfinished(path: Path, header: Any, expected: int, report: ReadReport) -> None:
    """A header that announces no point in front of point bytes: a write that never finished.

    laspy writes the point count into the header when it closes the file, so a file cut
    during its write holds points behind a header that says 0.
    """
    if expected:
        return
    size = path.stat().st_size
    start = int(header.offset_to_point_data)
    # a closed empty LAZ file holds its 8-byte chunk table offset and a small chunk table
    slack = 64 if header.point_format.id >= 0 and path.suffix.lower() == ".laz" else 0
    if size > start + slack + int(header.point_format.size):
        report.reject(
            "truncated",
            ParseError(
                f"unfinished write: the header announces 0 points but {size - start} bytes"
                " of point data follow it",
                source=path,
            ),
        )


def _choose_scale_offset(xyz: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    if len(xyz) == 0:
        return np.full(3, scale), np.zeros(3)
    lo, hi = np.nanmin(xyz, axis=0), np.nanmax(xyz, axis=0)
    offsets = np.round((lo + hi) / 2.0)
    scales = np.full(3, scale)
    for i in range(3):
        half = max(abs(hi[i] - offsets[i]), abs(lo[i] - offsets[i]))
        while half / scales[i] > _INT32_MAX * 0.999:
            scales[i] *= 10.0
    return scales, offsets


def scales_offsets_for(lo: Any, hi: Any, scale: float = DEFAULT_SCALE_M) -> tuple[Any, Any]:
    """Scales and offsets (3,) of a cloud that lies in the box ``[lo, hi]`` (the rule of the
    module docstring), for a :class:`LasChunkWriter` whose first chunk is not the whole cloud."""
    return _choose_scale_offset(np.vstack([np.asarray(lo, float), np.asarray(hi, float)]), scale)


class LasChunkWriter:
    """Write a cloud to LAS/LAZ chunk by chunk (clouds that do not fit in memory).

    Parameters
    ----------
    path : path
        ``.laz`` writes compressed (unless ``laz`` says otherwise).
    crs_wkt : str
        Output CRS as WKT (empty: none written).
    scales, offsets : array_like of shape (3,), optional
        Coordinate quantisation; when omitted, chosen from the first chunk (see the module
        docstring). Give them when later chunks lie far from the first one.
    point_format : int
        6 or above.
    laz : bool, optional
        Compress; default from the suffix.
    creation_date : datetime.date, optional
        Header creation date; default today (laspy's).

    Examples
    --------
    >>> with LasChunkWriter("cloud.laz", crs_wkt=wkt) as w:  # doctest: +SKIP
    ...     for part in parts:
    ...         w.write(part)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        crs_wkt: str = "",
        scales: Any = None,
        offsets: Any = None,
        point_format: int = 6,
        laz: bool | None = None,
        default_scale_m: float = DEFAULT_SCALE_M,
        creation_date: _dt.date | None = None,
    ) -> None:
        if point_format < 6:
            raise FormatNotSupported(
                f"point format {point_format}: mobilemap writes LAS 1.4 point formats 6-10"
            )
        self.path = Path(path)
        self.crs_wkt = crs_wkt
        self.laz = self.path.suffix.lower() == ".laz" if laz is None else laz
        self.point_format = point_format
        self.default_scale_m = default_scale_m
        self.scales = None if scales is None else np.asarray(scales, np.float64)
        self.offsets = None if offsets is None else np.asarray(offsets, np.float64)
        self.creation_date = creation_date
        self._writer: Any = None
        self._header: laspy.LasHeader | None = None
        self._tmp: Path | None = None
        self.points_written = 0

    def _open(self, first: Cloud) -> None:
        import pyproj

        scales, offsets = _choose_scale_offset(first.xyz_m, self.default_scale_m)
        header = laspy.LasHeader(point_format=self.point_format, version="1.4")
        header.add_extra_dims(
            [laspy.ExtraBytesParams(name=k, type=np.dtype(t)) for k, t in CLOUD_EXTRA_BYTES.items()]
        )
        header.scales = scales if self.scales is None else self.scales
        header.offsets = offsets if self.offsets is None else self.offsets
        header.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD
        if self.creation_date is not None:  # reproducible files (laspy stamps today otherwise)
            header.creation_date = self.creation_date
        if self.crs_wkt:
            header.add_crs(pyproj.CRS.from_wkt(self.crs_wkt), keep_compatibility=False)
        self._header = header
        # written under a temporary name, renamed by close(): never a half-written product
        self._tmp = temporary_for(self.path)
        self._writer = laspy.open(self._tmp, mode="w", header=header, do_compress=self.laz)

    def write(self, cloud: Cloud) -> None:
        """Append the points of ``cloud``."""
        if self._writer is None:
            self._open(cloud)
        assert self._header is not None
        h = self._header
        n = len(cloud)
        q = np.round((cloud.xyz_m - h.offsets) / h.scales)
        if n and (not np.all(np.isfinite(q)) or np.abs(q).max() > _INT32_MAX):
            raise ValidationError(
                f"{self.path}: coordinates out of the int32 range for scales {h.scales} and"
                f" offsets {h.offsets}; give scales/offsets that cover the whole cloud"
            )
        rec = laspy.ScaleAwarePointRecord.zeros(n, header=h)
        rec.X, rec.Y, rec.Z = (
            q[:, 0].astype(np.int32),
            q[:, 1].astype(np.int32),
            q[:, 2].astype(np.int32),
        )
        rec.gps_time = cloud.t_gps_s - ADJUSTED_GPS_OFFSET_S
        rec.intensity = cloud.intensity
        rec.classification = cloud.classification
        cov = cloud.cov6_m2
        with np.errstate(invalid="ignore"):
            sig = np.sqrt(cov[:, :3])
        rec["sigma_x"], rec["sigma_y"], rec["sigma_z"] = (
            sig[:, i].astype(np.float32) for i in range(3)
        )
        rec["cov_xy"], rec["cov_xz"], rec["cov_yz"] = (
            cov[:, i].astype(np.float32) for i in range(3, 6)
        )
        rec["sigma_3d"] = cloud.sigma_3d_m.astype(np.float32)
        rec["shot_id"] = cloud.shot_id
        rec["column_id"] = cloud.column_id
        rec["zero_neighbour"] = cloud.zero_neighbour
        self._writer.write_points(rec)
        self.points_written += n

    def close(self) -> None:
        """Finish the file and move it onto ``path`` (the previous file stays until then)."""
        if self._writer is None:
            self._open(Cloud.empty(crs_wkt=self.crs_wkt))
        self._writer.close()
        assert self._tmp is not None
        commit(self._tmp, self.path)
        self._tmp = None

    def abort(self) -> None:
        """Drop what was written; ``path`` keeps its previous content."""
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
        if self._tmp is not None:
            discard(self._tmp)
            self._tmp = None

    def __enter__(self) -> LasChunkWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_las(
    path: str | Path,
    cloud: Cloud,
    *,
    crs_wkt: str | None = None,
    laz: bool | None = None,
    point_format: int = 6,
    scales: Any = None,
    offsets: Any = None,
    creation_date: _dt.date | None = None,
) -> None:
    """Write a cloud as LAS 1.4 / LAZ (see the module docstring for the layout).

    Parameters
    ----------
    crs_wkt : str, optional
        Output CRS; default ``cloud.crs_wkt``.
    laz : bool, optional
        Compress; default from the suffix (``.laz``).
    point_format : int
        6 (default) or above.
    scales, offsets : array_like of shape (3,), optional
        Default: 0.0001 m and the data centre rounded to 1 m.
    creation_date : datetime.date, optional
        Header creation date; default today.
    """
    with LasChunkWriter(
        path,
        crs_wkt=cloud.crs_wkt if crs_wkt is None else crs_wkt,
        scales=scales,
        offsets=offsets,
        point_format=point_format,
        laz=laz,
        creation_date=creation_date,
    ) as w:
        w.write(cloud)


__all__ = [
    "CLOUD_EXTRA_BYTES",
    "LasChunkWriter",
    "iter_las_chunks",
    "read_las",
    "scales_offsets_for",
    "write_las",
]
