"""Recognise a file's format from its first bytes (and, where bytes cannot tell, its name)."""

from __future__ import annotations

import re
from pathlib import Path

from mobilemap.errors import FormatNotSupported

#: Format names, as reported by ``mobilemap inspect``.
FORMATS: tuple[str, ...] = (
    "pcap",
    "pcapng",
    "las",
    "laz",
    "ply",
    "e57",
    "ubx",
    "nmea",
    "ahrs440",
    "gx",
    "sbet",
    "rtklib-pos",
    "rtklib-tag",
    "rtklib-imu-csv",
    "trajectory-csv",
    "calibration-toml",
    "project-toml",
    "container-npz",
    "photo",
)

_PCAP_MAGICS = {b"\xd4\xc3\xb2\xa1", b"\xa1\xb2\xc3\xd4", b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d"}
_NMEA_RE = re.compile(rb"\$[A-Z]{2}[A-Z]{3},")
_HEAD = 65536
SBET_RECORD_SIZE = 17 * 8


def _gx_magic() -> bytes | None:
    try:
        from mobilemap.io import gx
    except ImportError:  # pragma: no cover - gx reader always ships
        return None
    return getattr(gx, "MAGIC", None)


def detect_format(path: str | Path) -> str:
    """Return the format name of ``path`` (one of :data:`FORMATS`).

    Raises
    ------
    FileNotFoundError, PermissionError, IsADirectoryError
        When the file cannot be opened.
    FormatNotSupported
        When neither the content nor the name identifies a supported format.
    """
    path = Path(path)
    with path.open("rb") as fh:
        head = fh.read(_HEAD)
    size = path.stat().st_size
    name = path.name.lower()
    if head[:4] in _PCAP_MAGICS:
        return "pcap"
    if head[:4] == b"\x0a\x0d\x0d\x0a":
        return "pcapng"
    if head[:4] == b"LASF":
        return "laz" if name.endswith(".laz") or _las_compressed(head) else "las"
    if head[:4] == b"ply\n" or head[:5] == b"ply\r\n":
        return "ply"
    if head[:8] == b"ASTM-E57":
        return "e57"
    if head[:8] == b"\x89PNG\r\n\x1a\n" or head[:3] == b"\xff\xd8\xff":
        return "photo"
    if head[:4] in (b"II*\x00", b"MM\x00*") and name.endswith((".tif", ".tiff")):
        return "photo"
    magic = _gx_magic()
    if magic and head.startswith(magic):
        return "gx"
    if head[:7] == b"TIMETAG" or name.endswith(".tag"):
        return "rtklib-tag"
    if head[:2] == b"PK" and name.endswith(".npz"):
        return "container-npz"
    if name.endswith(".toml"):
        text = head.decode("utf-8", "replace")
        if "[boresight]" in text and "omega_deg" in text:
            return "calibration-toml"
        if "gps_week" in text and ("[raw]" in text or "[crs]" in text):
            return "project-toml"
        raise FormatNotSupported(
            f"{path}: a TOML file that is neither a mobilemap calibration ([boresight] with"
            " omega_deg, DESIGN.md section 7) nor a project file"
        )
    text_head = head[:4096]
    if text_head.startswith(b"%") and b"RTKLIB" in text_head[:2000] or name.endswith(".pos"):
        return "rtklib-pos"
    if text_head.startswith(b"t_gps_s,lat_deg"):
        return "trajectory-csv"
    n_ubx = head.count(b"\xb5\x62")
    n_ahrs = len(re.findall(rb"\x55\x55[A-Z][A-Z0-9]", head))
    n_nmea = len(_NMEA_RE.findall(head))
    if n_ahrs >= 2 and n_ahrs >= n_ubx:
        return "ahrs440"
    if n_ubx >= 1 and _has_ubx_frame(head):
        return "ubx"
    if n_nmea >= 1:
        return "nmea"
    if name.endswith(".csv") and _looks_like_rtklib_imu(text_head):
        return "rtklib-imu-csv"
    if name.endswith((".out", ".sbet")) and size % SBET_RECORD_SIZE == 0 and size > 0:
        return "sbet"
    raise FormatNotSupported(
        f"{path}: format not recognised from its content or name (size {size} bytes); "
        f"expected one of: {', '.join(FORMATS)}"
    )


def _las_compressed(head: bytes) -> bool:
    # point data format id at offset 104; bit 7 (or 6) set marks LAZ
    return len(head) > 104 and bool(head[104] & 0xC0)


def _has_ubx_frame(head: bytes) -> bool:
    i = head.find(b"\xb5\x62")
    while 0 <= i and i + 6 <= len(head):
        length = int.from_bytes(head[i + 4 : i + 6], "little")
        end = i + 6 + length + 2
        if end <= len(head):
            ck_a = ck_b = 0
            for b in head[i + 2 : i + 6 + length]:
                ck_a = (ck_a + b) & 0xFF
                ck_b = (ck_b + ck_a) & 0xFF
            if head[end - 2] == ck_a and head[end - 1] == ck_b:
                return True
        i = head.find(b"\xb5\x62", i + 1)
    return False


def _looks_like_rtklib_imu(text: bytes) -> bool:
    lines = [ln for ln in text.splitlines()[:5] if ln.strip()]
    if not lines:
        return False
    # the first line may be cut mid-record: a majority of 7-number lines is enough
    good = 0
    for ln in lines:
        try:
            good += len([float(v) for v in ln.split(b",")]) == 7
        except ValueError:
            pass
    return good >= max(1, (len(lines) + 1) // 2)
