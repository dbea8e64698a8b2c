"""Building footprints from DXF (ezdxf): closed POLYLINE and LWPOLYLINE entities.

DXF has no coordinate system: the caller states it (``crs_wkt``); without one the plan cannot be
compared with a georeferenced cloud. Open polylines and other entities are counted as rejected.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ParseError
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.records import Footprints

__all__ = ["read_dxf_plan"]


def read_dxf_plan(
    path: str | Path, *, crs_wkt: str = "", layer: str | None = None, on_error: OnError = "skip"
) -> ReadResult[Footprints]:
    """Read closed polylines (optionally of one ``layer``) as footprint rings.

    Raises
    ------
    ParseError
        Not a DXF file ezdxf can read.
    """
    import ezdxf

    on_error = check_on_error(on_error)
    path = Path(path)
    report = ReadReport(source=str(path), format="dxf", on_error=on_error)
    try:
        doc = ezdxf.readfile(str(path))
    except (OSError, ezdxf.DXFError) as exc:
        raise ParseError(f"not a readable DXF file ({exc})", source=path) from exc
    rings: list[np.ndarray] = []
    ids: list[str] = []
    for e in doc.modelspace():
        ent: Any = e
        kind = e.dxftype()
        if layer is not None and e.dxf.get("layer") != layer:
            continue
        if kind == "LWPOLYLINE":
            pts = np.array([(x, y) for x, y, *_ in ent.get_points("xy")], dtype=np.float64)
            closed = bool(ent.closed)
        elif kind == "POLYLINE":
            pts = np.array(
                [(v.dxf.location.x, v.dxf.location.y) for v in ent.vertices], dtype=np.float64
            )
            closed = bool(ent.is_closed)
        else:
            report.rejected_by_reason[f"entity {kind}"] += 1
            continue
        if not closed or pts.shape[0] < 3:
            report.reject(
                "open polyline",
                ParseError(
                    f"{kind} {e.dxf.handle}: not a closed ring of >= 3 vertices", source=path
                ),
            )
            continue
        if np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        rings.append(pts)
        ids.append(str(e.dxf.handle))
        report.accept(kind)
    report.bytes_read = path.stat().st_size
    report.extra["rings"] = len(rings)
    return ReadResult(Footprints(rings=rings, ids=ids, crs_wkt=crs_wkt), report)
