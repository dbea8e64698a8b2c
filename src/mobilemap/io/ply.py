"""PLY point clouds (ASCII or binary), read and written with plyfile.

Reading takes the ``vertex`` element: ``x, y, z`` and every other scalar property. Properties
with a mobilemap meaning fill the Cloud (:data:`PLY_TO_CLOUD`); all scalar properties, known or
not, are kept in ``report.extra["properties"]`` by name. The CRS travels as a header comment
``comment crs_wkt <WKT on one line>``.

Writing stores float64 coordinates and every Cloud array under the names of
:data:`CLOUD_PROPERTIES`, so a write/read round trip is exact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement, PlyParseError

from mobilemap.errors import ParseError
from mobilemap.io.atomic import atomic_path
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_not_empty, check_on_error
from mobilemap.records import Cloud

#: Property name(s) in a PLY file -> Cloud array.
PLY_TO_CLOUD: dict[str, str] = {
    "t_gps_s": "t_gps_s",
    "gps_time": "t_gps_s",
    "intensity": "intensity",
    "scalar_intensity": "intensity",
    "shot_id": "shot_id",
    "column_id": "column_id",
    "sigma_3d": "sigma_3d_m",
    "zero_neighbour": "zero_neighbour",
    "classification": "classification",
}
#: Covariance properties written for ``Cloud.cov6_m2`` (m^2).
COV_PROPERTIES = ("cov_xx", "cov_yy", "cov_zz", "cov_xy", "cov_xz", "cov_yz")
#: Properties written, with their PLY types.
CLOUD_PROPERTIES: tuple[tuple[str, str], ...] = (
    ("x", "f8"),
    ("y", "f8"),
    ("z", "f8"),
    ("t_gps_s", "f8"),
    ("intensity", "u2"),
    ("shot_id", "u4"),
    ("column_id", "u4"),
    *((c, "f8") for c in COV_PROPERTIES),
    ("sigma_3d", "f8"),
    ("zero_neighbour", "u1"),
    ("classification", "u1"),
)
_WKT_COMMENT = "crs_wkt "


def read_ply(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[Cloud]:
    """Read the vertices of a PLY file as a Cloud.

    Raises
    ------
    ParseError
        Not a PLY file, or no ``vertex`` element with ``x, y, z`` (these are not records that
        can be skipped: the file is unusable).
    """
    on_error = check_on_error(on_error)
    path = Path(path)
    report = ReadReport(source=str(path), format="ply", on_error=on_error)
    check_not_empty(path.stat().st_size, path, "a PLY file")
    try:
        ply = PlyData.read(str(path))
    except (FileNotFoundError, PermissionError, IsADirectoryError):
        raise
    except (PlyParseError, ValueError, OSError, OverflowError, MemoryError) as exc:
        # plyfile trusts the header's element counts and property types
        raise ParseError(
            f"not a readable PLY file ({type(exc).__name__}: {exc})", source=path
        ) from exc
    if "vertex" not in ply:
        raise ParseError(
            f"elements {[e.name for e in ply.elements]}, expected a 'vertex' element", source=path
        )
    v = ply["vertex"].data
    names = list(v.dtype.names or ())
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise ParseError(f"vertex properties {names} lack {missing}", source=path)
    props = {
        n: np.asarray(v[n]) for n in names if v.dtype[n].shape == () and v.dtype[n].kind != "O"
    }
    kw: dict[str, np.ndarray] = {}
    for name, arr in props.items():
        target = PLY_TO_CLOUD.get(name)
        if target is not None and target not in kw:
            kw[target] = arr
    if all(c in props for c in COV_PROPERTIES):
        kw["cov6_m2"] = np.column_stack([props[c] for c in COV_PROPERTIES])
    wkt = ""
    for c in ply.comments:
        if c.startswith(_WKT_COMMENT):
            wkt = _unescape(c[len(_WKT_COMMENT) :])
    xyz = np.column_stack([props["x"], props["y"], props["z"]]).astype(np.float64)
    cloud = Cloud(xyz_m=xyz, crs_wkt=wkt, **kw)
    report.accept("vertex", len(cloud))
    report.bytes_read = path.stat().st_size
    report.extra.update(properties=props, binary=ply.text is False, comments=list(ply.comments))
    return ReadResult(cloud, report)


def _unescape(text: str) -> str:
    """The WKT of a comment written by :func:`write_ply` (``\\uXXXX`` escapes undone)."""
    if "\\" not in text:
        return text
    try:
        return text.encode("ascii", "backslashreplace").decode("unicode_escape")
    except UnicodeDecodeError:
        return text  # not one of ours: as it stands


def write_ply(path: str | Path, cloud: Cloud, *, binary: bool = True) -> None:
    """Write a Cloud as PLY (binary little-endian by default) with all its arrays."""
    n = len(cloud)
    rec = np.empty(n, dtype=[(name, t) for name, t in CLOUD_PROPERTIES])
    rec["x"], rec["y"], rec["z"] = cloud.xyz_m.T
    rec["t_gps_s"] = cloud.t_gps_s
    rec["intensity"] = cloud.intensity
    rec["shot_id"] = cloud.shot_id
    rec["column_id"] = cloud.column_id
    for i, c in enumerate(COV_PROPERTIES):
        rec[c] = cloud.cov6_m2[:, i]
    rec["sigma_3d"] = cloud.sigma_3d_m
    rec["zero_neighbour"] = cloud.zero_neighbour
    rec["classification"] = cloud.classification
    comments = ["written by mobilemap"]
    if cloud.crs_wkt:
        # PLY comments are ASCII: other characters of the WKT (a degree sign) as \uXXXX
        wkt = " ".join(cloud.crs_wkt.split()).replace("\\", "\\\\")
        comments.append(_WKT_COMMENT + wkt.encode("ascii", "backslashreplace").decode("ascii"))
    el = PlyElement.describe(rec, "vertex")
    with atomic_path(path) as tmp:
        PlyData([el], text=not binary, byte_order="<", comments=comments).write(str(tmp))


__all__ = ["CLOUD_PROPERTIES", "PLY_TO_CLOUD", "read_ply", "write_ply"]
