"""EXIF time tags of photos (thesis 11.2): read them from PNG, JPEG and TIFF files, write them.

A photo's EXIF block is a small TIFF structure: a header (byte order ``II`` or ``MM``, the magic
42, the offset of IFD0), IFD0 with ``Make``, ``Model`` and a pointer to the Exif IFD, which holds
``DateTimeOriginal`` (the camera's local civil time of the exposure, whole seconds),
``SubSecTimeOriginal`` (the fraction of that second as decimal digits, truncated: ``"16"`` is
0.16 s) and ``OffsetTimeOriginal`` (the local time's offset from UTC, ``"+01:00"``, EXIF 2.31).
It is found:

- in a PNG file as the ``eXIf`` chunk (PNG extensions 1.5.0: before the first ``IDAT``; read
  wherever it is, its CRC checked);
- in a JPEG file as the ``APP1`` segment starting ``Exif\\0\\0``;
- in a TIFF file (and the TIFF-based raw formats DNG, CR2, NEF), whose IFD0 is the EXIF IFD0.

The tags are a declarative table (:data:`EXIF_TAGS`, :data:`TIFF_TYPES`); IFD entries are decoded
with ``np.frombuffer`` on a 12-byte entry dtype. The TIFF structure is written here too
(:func:`build_exif`) rather than with Pillow's ``Image.Exif``: Pillow is only installed as a
dependency of matplotlib, the reader has to walk the structure anyway to report a damaged tag
with its byte offset (Pillow logs and drops what it cannot decode), and the writer then stays the
exact inverse of the reader, byte for byte. Pillow reads the blocks written here; the tests check
that.

Nothing here knows about clocks: :func:`read_exif_times` returns the tag strings, checked, with
the UTC offset and the number of sub-second digits decoded; turning them into laptop-clock
seconds is :func:`mobilemap.sync.camera.exif2pc_s`.
"""

from __future__ import annotations

import datetime as _dt
import mmap
import re
import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mobilemap.errors import ParseError
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error

__all__ = [
    "EXIF_TAGS",
    "PHOTO_SUFFIXES",
    "TIFF_TYPES",
    "TIME_TAGS",
    "ExifError",
    "ExifTag",
    "ExifTimes",
    "build_exif",
    "exif_container",
    "list_photos",
    "parse_exif",
    "parse_offset_time",
    "png_with_exif",
    "read_exif",
    "read_exif_times",
]

Ifd = Literal["0", "exif"]


class ExifError(ParseError):
    """A photo whose EXIF time cannot be used; ``reason`` is its key in the report's rejections
    (``not_a_photo``, ``no_exif``, ``missing_tag``, ``bad_value``, ``unreadable``)."""

    def __init__(
        self, message: str, *, reason: str, source: str | None = None, offset: int | None = None
    ) -> None:
        super().__init__(message, source=source, offset=offset)
        self.reason = reason


@dataclass(frozen=True)
class ExifTag:
    """One EXIF tag: its number, name, the IFD holding it and its TIFF type (:data:`TIFF_TYPES`)."""

    tag: int
    name: str
    ifd: Ifd
    type: str


#: TIFF field types: name -> (type code, bytes per value).
TIFF_TYPES: dict[str, tuple[int, int]] = {
    "BYTE": (1, 1),
    "ASCII": (2, 1),
    "SHORT": (3, 2),
    "LONG": (4, 4),
    "RATIONAL": (5, 8),
    "SBYTE": (6, 1),
    "UNDEFINED": (7, 1),
    "SSHORT": (8, 2),
    "SLONG": (9, 4),
    "SRATIONAL": (10, 8),
    "FLOAT": (11, 4),
    "DOUBLE": (12, 8),
    "IFD": (13, 4),
}
_TYPE_BY_CODE = {code: (name, size) for name, (code, size) in TIFF_TYPES.items()}

#: The tags this module reads and writes, in tag order within each IFD.
EXIF_TAGS: tuple[ExifTag, ...] = (
    ExifTag(0x010F, "Make", "0", "ASCII"),
    ExifTag(0x0110, "Model", "0", "ASCII"),
    ExifTag(0x0132, "DateTime", "0", "ASCII"),
    ExifTag(0x8769, "ExifIFDPointer", "0", "LONG"),
    ExifTag(0x9000, "ExifVersion", "exif", "UNDEFINED"),
    ExifTag(0x9003, "DateTimeOriginal", "exif", "ASCII"),
    ExifTag(0x9011, "OffsetTimeOriginal", "exif", "ASCII"),
    ExifTag(0x9291, "SubSecTimeOriginal", "exif", "ASCII"),
)
_BY_NAME = {t.name: t for t in EXIF_TAGS}
_BY_KEY = {(t.ifd, t.tag): t for t in EXIF_TAGS}
_EXIF_POINTER = _BY_NAME["ExifIFDPointer"]

#: The tags of a photo's time, in the order they are checked.
TIME_TAGS: tuple[str, ...] = ("DateTimeOriginal", "SubSecTimeOriginal", "OffsetTimeOriginal")

#: File name suffixes :func:`list_photos` takes for photos (lower case).
PHOTO_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".dng", ".cr2", ".nef")

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOI = b"\xff\xd8"
_EXIF_HEADER = b"Exif\x00\x00"
_TIFF_MAGIC = (b"II*\x00", b"MM\x00*")
#: An IFD holds at most this many entries (a corrupt count would read megabytes of garbage).
_MAX_IFD_ENTRIES = 1000


def _entry_dtype(bo: str) -> np.dtype[Any]:
    """The 12-byte IFD entry: tag, type, count, value or offset (left as 4 raw bytes)."""
    return np.dtype(
        [("tag", bo + "u2"), ("type", bo + "u2"), ("count", bo + "u4"), ("value", "V4")]
    )


_ENTRY = {"<": _entry_dtype("<"), ">": _entry_dtype(">")}


# --- writing -----------------------------------------------------------------------------------


def _encode_value(tag: ExifTag, value: str | bytes | int, bo: str) -> tuple[int, bytes]:
    """(count, value bytes) of a tag value in its TIFF type."""
    if tag.type == "ASCII":
        if not isinstance(value, str):
            raise TypeError(f"{tag.name}: expected str, got {type(value).__name__}")
        raw = value.encode("ascii") + b"\x00"
        return len(raw), raw
    if tag.type == "UNDEFINED":
        raw = value.encode("ascii") if isinstance(value, str) else bytes(value)  # type: ignore[arg-type]
        return len(raw), raw
    if tag.type == "LONG":
        return 1, struct.pack(bo + "I", int(value))
    raise TypeError(f"{tag.name}: writing type {tag.type} is not supported")


def _layout_ifd(
    entries: list[tuple[ExifTag, int, bytes]], start: int, bo: str
) -> tuple[bytes, dict[str, int]]:
    """One IFD at byte ``start`` of the TIFF structure, its long values after it (word aligned).

    Returns the bytes and the position of each entry's 4-byte value field (for pointers).
    """
    n = len(entries)
    data_at = start + 2 + 12 * n + 4
    head = bytearray(struct.pack(bo + "H", n))
    data = bytearray()
    where: dict[str, int] = {}
    for tag, count, raw in entries:
        code, _ = TIFF_TYPES[tag.type]
        head += struct.pack(bo + "HHI", tag.tag, code, count)
        where[tag.name] = start + len(head)
        if len(raw) <= 4:
            head += raw.ljust(4, b"\x00")
        else:
            head += struct.pack(bo + "I", data_at + len(data))
            data += raw
            if len(data) % 2:
                data += b"\x00"  # TIFF: values start on a word boundary
    head += struct.pack(bo + "I", 0)  # no next IFD
    return bytes(head + data), where


def build_exif(values: Mapping[str, str | bytes], *, byteorder: Literal["<", ">"] = "<") -> bytes:
    """The TIFF structure of an EXIF block holding ``values`` (tag name -> value).

    Parameters
    ----------
    values : mapping of str to str or bytes
        Tags of :data:`EXIF_TAGS` by name (``"Make"``, ``"DateTimeOriginal"``, ...); ASCII tags
        are given without their terminating NUL. ``ExifVersion`` defaults to ``"0232"`` when an
        Exif IFD is written; ``ExifIFDPointer`` is computed.
    byteorder : {"<", ">"}
        Little-endian (``II``, as Canon writes) or big-endian (``MM``).

    Returns
    -------
    bytes
        Starting with the TIFF header; the payload of a PNG ``eXIf`` chunk, or of a JPEG APP1
        segment after ``Exif\\0\\0``. Same values, same bytes.
    """
    unknown = sorted(k for k in values if k not in _BY_NAME or k == _EXIF_POINTER.name)
    if unknown:
        known = sorted(k for k in _BY_NAME if k != _EXIF_POINTER.name)
        raise KeyError(f"cannot write tags {unknown}; known: {known}")
    vals: dict[str, str | bytes | int] = dict(values)
    has_exif = any(_BY_NAME[k].ifd == "exif" for k in vals)
    if has_exif:
        vals.setdefault("ExifVersion", b"0232")
        vals["ExifIFDPointer"] = 0  # placeholder, patched below
    bo = byteorder
    ifd0 = [t for t in EXIF_TAGS if t.ifd == "0" and t.name in vals]
    ifdx = [t for t in EXIF_TAGS if t.ifd == "exif" and t.name in vals]
    e0 = [(t, *_encode_value(t, vals[t.name], bo)) for t in ifd0]
    ex = [(t, *_encode_value(t, vals[t.name], bo)) for t in ifdx]
    header = (b"II" if bo == "<" else b"MM") + struct.pack(bo + "HI", 42, 8)
    b0, where0 = _layout_ifd(e0, 8, bo)
    out = bytearray(header + b0)
    if has_exif:
        start = len(out)
        bx, _ = _layout_ifd(ex, start, bo)
        out += bx
        p = where0["ExifIFDPointer"]
        out[p : p + 4] = struct.pack(bo + "I", start)
    return bytes(out)


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(tag + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)


def png_with_exif(png: bytes, exif: bytes) -> bytes:
    """``png`` with an ``eXIf`` chunk holding ``exif`` (a TIFF structure) right after ``IHDR``.

    Raises
    ------
    ValueError
        ``png`` is not a PNG starting with IHDR, or already has an eXIf chunk.
    """
    if png[:8] != _PNG_SIGNATURE or png[12:16] != b"IHDR":
        raise ValueError("expected PNG bytes starting with the signature and IHDR")
    if b"eXIf" in png[: png.find(b"IDAT")]:
        raise ValueError("the PNG already has an eXIf chunk")
    (n,) = struct.unpack(">I", png[8:12])
    end = 8 + 12 + n
    return png[:end] + _png_chunk(b"eXIf", exif) + png[end:]


# --- reading the containers --------------------------------------------------------------------


def exif_container(head: bytes) -> str | None:
    """``"png"``, ``"jpeg"``, ``"tiff"`` from a file's first bytes, or None."""
    if head.startswith(_PNG_SIGNATURE):
        return "png"
    if head.startswith(_JPEG_SOI):
        return "jpeg"
    if head[:4] in _TIFF_MAGIC:
        return "tiff"
    return None


def _read_exact(fh: Any, n: int, what: str, source: str, offset: int) -> bytes:
    b = fh.read(n)
    if len(b) != n:
        raise ParseError(
            f"{what} cut short: expected {n} bytes, found {len(b)} (file ends)",
            source=source,
            offset=offset,
        )
    return bytes(b)


def _png_exif(fh: Any, source: str) -> tuple[bytes, int] | None:
    """The eXIf chunk's payload of a PNG and its byte offset (None: no eXIf chunk)."""
    fh.seek(8)
    pos = 8
    found: tuple[bytes, int] | None = None
    while True:
        head = fh.read(8)
        if len(head) == 0:
            raise ParseError("PNG ends without an IEND chunk", source=source, offset=pos)
        if len(head) < 8:
            raise ParseError("PNG chunk header cut short", source=source, offset=pos)
        n, tag = struct.unpack(">I4s", head)
        if n > 0x7FFFFFFF:
            raise ParseError(
                f"PNG chunk {tag!r} length {n} exceeds 2^31-1", source=source, offset=pos
            )
        if tag == b"eXIf":
            data = _read_exact(fh, n, "eXIf chunk", source, pos + 8)
            (crc,) = struct.unpack(">I", _read_exact(fh, 4, "eXIf CRC", source, pos + 8 + n))
            if crc != zlib.crc32(tag + data) & 0xFFFFFFFF:
                raise ParseError(
                    "eXIf chunk CRC does not match its content", source=source, offset=pos
                )
            if found is not None:
                raise ParseError(
                    f"a second eXIf chunk (the first at byte {found[1]}); PNG allows one",
                    source=source,
                    offset=pos,
                )
            # a few writers keep JPEG's "Exif\0\0" prefix in the chunk
            found = (data[6:], pos + 14) if data.startswith(_EXIF_HEADER) else (data, pos + 8)
        else:
            fh.seek(n + 4, 1)
        pos += 12 + n
        if tag == b"IEND":
            return found


def _jpeg_exif(fh: Any, source: str) -> tuple[bytes, int] | None:
    """The TIFF structure of a JPEG's EXIF APP1 segment and its byte offset (None: none)."""
    fh.seek(2)
    pos = 2
    while True:
        m = fh.read(2)
        if len(m) < 2:
            raise ParseError(
                "JPEG ends before its image data (no SOS marker)", source=source, offset=pos
            )
        if m[0] != 0xFF:
            raise ParseError(
                f"expected a JPEG marker 0xFF.., found 0x{m.hex()}", source=source, offset=pos
            )
        marker = m[1]
        if marker == 0xFF:  # fill byte
            fh.seek(-1, 1)
            pos += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            pos += 2
            continue
        if marker in (0xDA, 0xD9):  # start of scan / end of image: the metadata is over
            return None
        (n,) = struct.unpack(">H", _read_exact(fh, 2, "JPEG segment length", source, pos + 2))
        if n < 2:
            raise ParseError(f"JPEG segment length {n} < 2", source=source, offset=pos + 2)
        if marker == 0xE1:
            data = _read_exact(fh, n - 2, "APP1 segment", source, pos + 4)
            if data.startswith(_EXIF_HEADER):
                return data[6:], pos + 10
        else:
            fh.seek(n - 2, 1)
        pos += 2 + n


# --- reading the TIFF structure ----------------------------------------------------------------


def _read_ifd(
    buf: Any, at: int, bo: str, ifd: Ifd, source: str, base: int
) -> dict[str, str | bytes | int]:
    """The known tags of the IFD at byte ``at`` of the TIFF structure ``buf``."""
    size = len(buf)
    if at < 8 or at + 2 > size:
        raise ParseError(
            f"IFD{'0' if ifd == '0' else ' Exif'} offset {at} outside the {size}-byte EXIF block",
            source=source,
            offset=base,
        )
    (n,) = struct.unpack_from(bo + "H", buf, at)
    if n > _MAX_IFD_ENTRIES or at + 2 + 12 * n + 4 > size:
        raise ParseError(
            f"IFD with {n} entries does not fit in the {size}-byte EXIF block",
            source=source,
            offset=base + at,
        )
    # decode a copy: an array viewing a memory-mapped TIFF would keep the map from closing
    ent = np.frombuffer(bytes(buf[at + 2 : at + 2 + 12 * n]), dtype=_ENTRY[bo], count=n)
    out: dict[str, str | bytes | int] = {}
    for i in range(n):  # a handful of entries per photo
        tag = _BY_KEY.get((ifd, int(ent["tag"][i])))
        if tag is None:
            continue
        where = base + at + 2 + 12 * i
        code, count = int(ent["type"][i]), int(ent["count"][i])
        tname, tsize = _TYPE_BY_CODE.get(code, ("?", 0))
        ok_types = ("LONG", "IFD") if tag.type == "LONG" else (tag.type,)
        if tname not in ok_types:
            raise ParseError(
                f"{tag.name}: TIFF type {code} ({tname}), expected {tag.type}",
                source=source,
                offset=where,
            )
        nbytes = tsize * count
        vbytes = bytes(ent["value"][i].tobytes())
        if nbytes <= 4:
            raw = vbytes[:nbytes]
        else:
            (off,) = struct.unpack(bo + "I", vbytes)
            if off + nbytes > size:
                raise ParseError(
                    f"{tag.name}: {nbytes} value bytes at offset {off} run past the end of the"
                    f" {size}-byte EXIF block",
                    source=source,
                    offset=where,
                )
            raw = bytes(buf[off : off + nbytes])
        if tag.type == "ASCII":
            try:
                out[tag.name] = raw.split(b"\x00", 1)[0].decode("ascii")
            except UnicodeDecodeError:
                raise ParseError(
                    f"{tag.name}: value {raw!r} is not ASCII", source=source, offset=where
                ) from None
        elif tag.type == "LONG":
            if count != 1:
                raise ParseError(
                    f"{tag.name}: {count} values, expected 1", source=source, offset=where
                )
            out[tag.name] = int(struct.unpack(bo + "I", raw)[0])
        else:
            out[tag.name] = raw
    return out


def parse_exif(tiff: Any, *, source: str = "<bytes>", base_offset: int = 0) -> dict[str, Any]:
    """The tags of :data:`EXIF_TAGS` found in an EXIF TIFF structure (IFD0 and the Exif IFD).

    Parameters
    ----------
    tiff : bytes-like
        Starting with the TIFF header.
    source : str
        File name for the errors.
    base_offset : int
        Byte offset of ``tiff`` in that file (errors give file offsets).

    Returns
    -------
    dict of tag name -> str (ASCII), bytes (UNDEFINED) or int (LONG). Absent tags are absent.

    Raises
    ------
    ParseError
        Bad header, an IFD or value outside the block, a tag of the wrong type (named).
    """
    if len(tiff) < 8 or bytes(tiff[:4]) not in _TIFF_MAGIC:
        raise ParseError(
            f"EXIF block does not start with a TIFF header (II*\\0 or MM\\0*), found"
            f" {bytes(tiff[:4])!r}",
            source=source,
            offset=base_offset,
        )
    bo = "<" if bytes(tiff[:2]) == b"II" else ">"
    (ifd0,) = struct.unpack_from(bo + "I", tiff, 4)
    tags = _read_ifd(tiff, ifd0, bo, "0", source, base_offset)
    ptr = tags.pop(_EXIF_POINTER.name, None)
    if ptr is not None:
        tags.update(_read_ifd(tiff, int(ptr), bo, "exif", source, base_offset))
    return tags


def read_exif(path: str | Path) -> dict[str, Any]:
    """The EXIF tags of :data:`EXIF_TAGS` of one photo file (PNG, JPEG or TIFF).

    Returns
    -------
    dict of tag name -> value, plus ``"container"`` (``"png"``, ``"jpeg"``, ``"tiff"``).

    Raises
    ------
    ParseError
        Not a PNG, JPEG or TIFF file; a damaged container; no EXIF block ("no EXIF"); a damaged
        EXIF block. The file and the byte offset are named.
    OSError
        The file cannot be opened.
    """
    p = Path(path)
    src = str(p)
    with p.open("rb") as fh:
        head = fh.read(8)
        kind = exif_container(head)
        if kind is None:
            raise ExifError(
                f"not a PNG, JPEG or TIFF file (first bytes {head[:4]!r})",
                reason="not_a_photo",
                source=src,
                offset=0,
            )
        if kind == "tiff":
            if p.stat().st_size < 8:
                raise ParseError("TIFF file shorter than its 8-byte header", source=src, offset=0)
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                tags = parse_exif(mm, source=src, base_offset=0)
            tags["container"] = kind
            return tags
        found = _png_exif(fh, src) if kind == "png" else _jpeg_exif(fh, src)
    if found is None:
        where = "eXIf chunk" if kind == "png" else "APP1 Exif segment"
        raise ExifError(
            f"no EXIF data ({kind.upper()} without an {where})", reason="no_exif", source=src
        )
    tags = parse_exif(found[0], source=src, base_offset=found[1])
    tags["container"] = kind
    return tags


# --- the time tags -----------------------------------------------------------------------------

_OFFSET_RE = re.compile(r"^([+-])(\d{2}):(\d{2})$")


def parse_offset_time(text: str) -> float:
    """UTC offset in seconds of an EXIF ``OffsetTime*`` string (``"+01:00"`` -> 3600.0).

    Raises
    ------
    ValueError
        Not ``+HH:MM`` / ``-HH:MM`` with HH <= 14 and MM < 60.
    """
    m = _OFFSET_RE.match(text.strip())
    if m is None or int(m.group(2)) > 14 or int(m.group(3)) >= 60:
        raise ValueError(f"{text!r} is not '+HH:MM' or '-HH:MM' (UTC offset up to 14 h)")
    sign = 1.0 if m.group(1) == "+" else -1.0
    return sign * (int(m.group(2)) * 3600.0 + int(m.group(3)) * 60.0)


def _blank(text: str) -> bool:
    """EXIF writes an unknown date or time as spaces (and colons)."""
    return text.strip(" :\x00") == ""


def _check_time_tags(
    tags: Mapping[str, Any], source: str, require: Sequence[str]
) -> tuple[str, str | None, str | None]:
    """(DateTimeOriginal, SubSecTimeOriginal or None, OffsetTimeOriginal or None), checked."""
    dto = tags.get("DateTimeOriginal")
    ss = tags.get("SubSecTimeOriginal")
    ot = tags.get("OffsetTimeOriginal")
    vals = {
        "DateTimeOriginal": None if dto is None or _blank(dto) else dto.strip(),
        # EXIF pads the sub-second digits with spaces
        "SubSecTimeOriginal": None if ss is None or _blank(ss) else ss.strip(),
        "OffsetTimeOriginal": None if ot is None or _blank(ot) else ot.strip(),
    }
    for name in TIME_TAGS:
        if name in require and vals[name] is None:
            found = "absent" if tags.get(name) is None else f"blank ({tags[name]!r})"
            raise ExifError(
                f"EXIF tag {name} {found}, expected a value", reason="missing_tag", source=source
            )
    d = vals["DateTimeOriginal"]
    if d is not None:
        try:
            if len(d) != 19:
                raise ValueError(d)
            _dt.datetime.strptime(d, "%Y:%m:%d %H:%M:%S")
        except ValueError:
            raise ExifError(
                f"EXIF tag DateTimeOriginal is {tags['DateTimeOriginal']!r}, expected"
                " 'YYYY:MM:DD HH:MM:SS'",
                reason="bad_value",
                source=source,
            ) from None
    s = vals["SubSecTimeOriginal"]
    if s is not None and not (s.isascii() and s.isdigit() and len(s) <= 9):
        raise ExifError(
            f"EXIF tag SubSecTimeOriginal is {tags['SubSecTimeOriginal']!r}, expected 1 to 9"
            " decimal digits",
            reason="bad_value",
            source=source,
        )
    o = vals["OffsetTimeOriginal"]
    if o is not None:
        try:
            parse_offset_time(o)
        except ValueError:
            raise ExifError(
                f"EXIF tag OffsetTimeOriginal is {tags['OffsetTimeOriginal']!r}, expected"
                " '+HH:MM' or '-HH:MM'",
                reason="bad_value",
                source=source,
            ) from None
    return d or "", s, o


@dataclass(frozen=True, eq=False)
class ExifTimes:
    """The time tags of N photos, in the order the files were given (rejected files left out).

    Attributes
    ----------
    paths : tuple of str, the files.
    container : tuple of str, ``"png"``, ``"jpeg"`` or ``"tiff"`` per file.
    datetime_original : tuple of str, ``"YYYY:MM:DD HH:MM:SS"``, camera local time ("" when
        absent and not required).
    subsec_time_original : tuple of (str or None), the sub-second digits.
    offset_time_original : tuple of (str or None), ``"+HH:MM"``.
    utc_offset_s : ndarray of shape (N,), s, local time minus UTC (NaN when absent).
    subsec_digits : ndarray of shape (N,), int, digits of the sub-second tag (0 when absent): the
        stamp's resolution is ``10**-digits`` s.
    make, model : tuple of (str or None)
    """

    paths: tuple[str, ...]
    container: tuple[str, ...]
    datetime_original: tuple[str, ...]
    subsec_time_original: tuple[str | None, ...]
    offset_time_original: tuple[str | None, ...]
    utc_offset_s: np.ndarray
    subsec_digits: np.ndarray
    make: tuple[str | None, ...]
    model: tuple[str | None, ...]

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def names(self) -> tuple[str, ...]:
        """File names without their folder."""
        return tuple(Path(p).name for p in self.paths)

    @property
    def resolution_s(self) -> np.ndarray:
        """Resolution of each stamp, s: ``10**-digits`` (1 s without sub-second digits)."""
        return np.asarray(10.0 ** (-self.subsec_digits.astype(np.float64)))


def read_exif_times(
    paths: Iterable[str | Path],
    *,
    on_error: OnError = "raise",
    require: Sequence[str] = TIME_TAGS,
    source: str | None = None,
) -> ReadResult[ExifTimes]:
    """Read ``DateTimeOriginal``, ``SubSecTimeOriginal`` and ``OffsetTimeOriginal`` of photos.

    Parameters
    ----------
    paths : iterable of path
        Photo files (PNG with eXIf, JPEG with APP1 Exif, TIFF), kept in the given order.
    on_error : {"raise", "warn", "skip"}
        Policy for a file that cannot be used: not a photo, damaged, no EXIF, a required tag
        absent or blank, a tag whose value does not parse. Under "warn"/"skip" the file is left
        out of the data and listed in ``report.extra["rejected_files"]``.
    require : sequence of str
        Tags of :data:`TIME_TAGS` a file must have (all three by default; a camera older than
        EXIF 2.31 writes no ``OffsetTimeOriginal``, many none of the sub-seconds).
    source : str, optional
        Name of the set for the report (default: the common folder of the files).

    Returns
    -------
    ReadResult of ExifTimes
        ``report.records`` files read, ``rejected_by_reason`` (``not_a_photo``, ``corrupt``,
        ``no_exif``, ``missing_tag``, ``bad_value``, ``unreadable``), ``by_type`` per container,
        ``bytes_read`` the EXIF bytes decoded.

    Raises
    ------
    ParseError
        Under "raise", the first unusable file (the file and the tag or byte offset named).
    ValueError
        ``require`` names a tag outside :data:`TIME_TAGS`.
    """
    policy = check_on_error(on_error)
    bad = [r for r in require if r not in TIME_TAGS]
    if bad:
        raise ValueError(f"require: unknown tags {bad}, expected some of {TIME_TAGS}")
    files = [Path(p) for p in paths]
    if source is None:
        parents = {str(f.parent) for f in files}
        source = parents.pop() if len(parents) == 1 else f"{len(files)} photo files"
    report = ReadReport(source=source, format="exif", on_error=policy)
    rejected: list[str] = []
    cols: dict[str, list[Any]] = {
        k: [] for k in ("paths", "container", "dto", "ss", "ot", "off", "digits", "make", "model")
    }
    for f in files:
        try:
            try:
                tags = read_exif(f)
            except OSError as exc:
                raise ExifError(
                    f"cannot be read ({exc.strerror or exc})", reason="unreadable", source=str(f)
                ) from None
            dto, ss, ot = _check_time_tags(tags, str(f), require)
        except ParseError as exc:
            rejected.append(str(f))
            report.extra["rejected_files"] = rejected
            report.reject(exc.reason if isinstance(exc, ExifError) else "corrupt", exc)
            continue
        report.accept(tags["container"])
        cols["paths"].append(str(f))
        cols["container"].append(tags["container"])
        cols["dto"].append(dto)
        cols["ss"].append(ss)
        cols["ot"].append(ot)
        cols["off"].append(np.nan if ot is None else parse_offset_time(ot))
        cols["digits"].append(0 if ss is None else len(ss))
        cols["make"].append(tags.get("Make"))
        cols["model"].append(tags.get("Model"))
        report.bytes_read += sum(
            len(v) if isinstance(v, str | bytes) else 4 for k, v in tags.items() if k != "container"
        )
    report.extra["rejected_files"] = rejected
    data = ExifTimes(
        paths=tuple(cols["paths"]),
        container=tuple(cols["container"]),
        datetime_original=tuple(cols["dto"]),
        subsec_time_original=tuple(cols["ss"]),
        offset_time_original=tuple(cols["ot"]),
        utc_offset_s=np.asarray(cols["off"], dtype=np.float64),
        subsec_digits=np.asarray(cols["digits"], dtype=np.int64),
        make=tuple(cols["make"]),
        model=tuple(cols["model"]),
    )
    return ReadResult(data, report)


def list_photos(folder: str | Path) -> tuple[list[Path], list[Path]]:
    """Photo files of a folder, sorted by name, and the other files (not photos by their suffix).

    Raises
    ------
    ParseError
        ``folder`` is not a folder.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ParseError("expected a folder of photos, found none", source=str(d))
    entries = sorted(p for p in d.iterdir() if p.is_file())
    photos = [p for p in entries if p.suffix.lower() in PHOTO_SUFFIXES]
    others = [p for p in entries if p.suffix.lower() not in PHOTO_SUFFIXES]
    return photos, others
