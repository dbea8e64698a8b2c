"""``mobilemap view``: the viewer's page and data of a project, written or served.

:func:`export_viewer` writes the page (``index.html``), its assets (``static/``, three.js vendored
with its licence) and the data (``data/``, :mod:`mobilemap.report.viewer_data`) into a folder.
:func:`prepare_site` does it into ``products/viewer/`` unless that export is still fresh (same
cloud file size and time, same settings), for :func:`mobilemap.report.server.serve`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mobilemap.errors import MissingInputError
from mobilemap.report.project_data import ProjectData, quality_at
from mobilemap.report.viewer_data import (
    DEFAULT_MAX_POINTS,
    read_viewer_points,
    write_static,
    write_viewer_data,
)

__all__ = ["export_viewer", "prepare_site"]

_STAMP = "source.json"


def _cloud(root: Path) -> Path:
    laz = root / "products" / "cloud.laz"
    if not laz.is_file():
        raise MissingInputError(f"{laz}: no such product; run mobilemap run first", source=str(laz))
    return laz


def _stamp(laz: Path, max_points: int) -> dict[str, Any]:
    st = laz.stat()
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "max_points": max_points, "v": 1}


def export_viewer(
    project_dir: str | Path, site: str | Path, *, max_points: int = DEFAULT_MAX_POINTS
) -> dict[str, Any]:
    """Write the viewer of ``project_dir``'s cloud into ``site``; return ``data/cloud.json``.

    Raises
    ------
    MissingInputError
        No ``products/cloud.laz``.
    """
    root = Path(project_dir)
    laz = _cloud(root)
    site = Path(site)
    data = ProjectData(root)
    points = read_viewer_points(laz, max_points=max_points)
    traj_doc = None
    method = data.main_method
    if method is not None:
        traj = data.trajectory(method)
        if traj is not None and len(traj):
            xyz = data.to_output(traj)
            if xyz is not None:
                from matplotlib.colors import to_hex

                from mobilemap.trajectory.plot import QUALITY_CLASSES

                step = max(1, len(traj) // 20000)
                traj_doc = {
                    "method": method,
                    "xyz_m": xyz[::step],
                    "quality": quality_at(traj.t_gps_s[::step], data.gnss),
                    "classes": [[lab, to_hex(c)] for lab, c in QUALITY_CLASSES],
                }
    cfg = data._try("project.toml", lambda: data.cfg)
    title = f"{(cfg.name if cfg is not None else '') or root.name}: cloud.laz"
    points.extra["warnings"] = list(data.problems)
    doc = write_viewer_data(
        points, site / "data", trajectory=traj_doc, truth_shots=data.truth_shots, title=title
    )
    write_static(site, title)
    (site / "data" / _STAMP).write_text(json.dumps(_stamp(laz, max_points)))
    return doc


def prepare_site(project_dir: str | Path, *, max_points: int = DEFAULT_MAX_POINTS) -> Path:
    """``products/viewer/``, exported again when the cloud or the settings changed."""
    root = Path(project_dir)
    laz = _cloud(root)
    site = root / "products" / "viewer"
    stamp = site / "data" / _STAMP
    try:
        fresh = json.loads(stamp.read_text()) == _stamp(laz, max_points)
    except (OSError, ValueError):
        fresh = False
    if not fresh or not (site / "index.html").is_file():
        export_viewer(root, site, max_points=max_points)
    else:
        write_static(site, json.loads((site / "data" / "cloud.json").read_text())["title"])
    return site
