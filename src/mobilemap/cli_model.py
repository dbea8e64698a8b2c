"""``mobilemap model PROJECT [--plot]``: planes, contours, vegetation and profiles (thesis 12)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mobilemap.cli_base import _print_json, _print_warning, _project_dir, app


@app.command()
def model(
    project: Annotated[Path, typer.Argument(help="Project folder (products/cloud.laz).")],
    plot: Annotated[bool, typer.Option("--plot", help="Write products/model/planes.png.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Model the cloud: weighted RANSAC planes, their contours, vegetation, profiles."""
    from mobilemap.pipeline.model_step import model_project, summary_line

    _project_dir(project)
    doc = model_project(project, plot=plot)
    for w in doc["warnings"]:
        _print_warning(w)
    if as_json:
        _print_json(doc)
        return
    typer.echo(summary_line(doc))
    for n in doc["notes"]:
        typer.echo(f"note: {n}")
    for p in doc["products"] + doc.get("figures", []):
        typer.echo(f"  {p}")
