"""The survey report (``mobilemap report``) and the cloud viewer (``mobilemap view``).

- :func:`write_report`: ``products/report/index.html``, one self-contained page (figures inline as
  base64 PNG, styles inline, no script, nothing fetched) whose sections follow the products that
  exist: project and sensors, calibration, synchronisation, trajectory, cloud, assessment,
  photogrammetry, modelling, and the accounting of the run with every warning;
- :mod:`mobilemap.report.viewer`: the WebGL viewer's page and data (octree, decimated on load),
  written to a folder or served by :mod:`mobilemap.report.server` on 127.0.0.1.
"""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["ReportResult", "write_report"]


@dataclass
class ReportResult:
    """What :func:`write_report` wrote: the page, its sections' titles, the problems met."""

    path: Path
    sections: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def write_report(
    project_dir: str | Path, *, inventory: bool = True, reread: bool = True
) -> ReportResult:
    """Write ``products/report/index.html`` for the project; open nothing.

    Parameters
    ----------
    project_dir : path
        The project folder (``project.toml``; its ``products/`` after ``mobilemap run``).
    inventory : bool
        Read every raw log again for the inventory of the project section.
    reread : bool
        Recompute the synchronisation in memory for its residual figure.

    Returns
    -------
    ReportResult
    """
    import matplotlib

    matplotlib.use("Agg")
    from mobilemap.report.context import ReportContext
    from mobilemap.report.html import page
    from mobilemap.report.sections import SECTIONS

    cx = ReportContext(project_dir, reread=reread, inventory=inventory)
    built = []
    for make in SECTIONS:
        try:
            sec = make(cx)
        except Exception as exc:  # noqa: BLE001 - one section's failure must not cost the report
            cx.data.problems.append(f"section {make.__name__}: {type(exc).__name__}: {exc}")
            continue
        if sec is not None:
            built.append(sec)
    # the accounting lists the problems met while building the others: build it again last
    from mobilemap.report.sections import accounting_section

    built = [s for s in built if s.id != "accounting"]
    acc = accounting_section(cx)
    if acc is not None:
        built.append(acc)
    cfg = cx.cfg
    name = (cfg.name if cfg is not None else "") or cx.root.name
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    from mobilemap import __version__

    html = page(
        f"Survey report: {name}",
        f"{cx.root.resolve()} - written {stamp} by mobilemap {__version__}",
        built,
    )
    out = cx.products / "report" / "index.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".index.partial-{os.getpid()}.html")
    tmp.write_text(html, encoding="utf-8")
    os.replace(tmp, out)
    return ReportResult(out, [s.title for s in built], list(cx.data.problems))
