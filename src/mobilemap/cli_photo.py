"""``mobilemap photo PROJECT``: the photogrammetric aid to navigation (thesis 11)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mobilemap.cli_base import _project_dir, app

__all__ = ["photo"]


@app.command()
def photo(
    project: Annotated[Path, typer.Argument(help="Project folder (after mobilemap run).")],
    method: Annotated[
        str | None, typer.Option(help="Trajectory method (default: the project's, else ekf-rts).")
    ] = None,
    plot: Annotated[
        bool, typer.Option("--plot", help="Write the figures products/photo-*.png.")
    ] = False,
) -> None:
    """Orient the photos (direct, then a strip adjustment with the trajectory as priors), fuse
    them with the trajectory and re-georeference the cloud: products/photo-eo.csv,
    photo-report.md, trajectory-<method>-photo.csv and cloud-photo.laz."""
    from mobilemap.pipeline.photo_adjust_step import run_photo

    _project_dir(project)
    run = run_photo(project, method=method, plot=plot)
    for line in run.summary_lines():
        typer.echo(line)
