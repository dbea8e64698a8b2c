"""``mobilemap report`` and ``mobilemap view``: the survey report and the cloud in a browser."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from mobilemap.cli_base import EXIT_USAGE, _fail, _print_warning, _project_dir, app


@app.command()
def report(
    project: Annotated[Path, typer.Argument(help="Project folder (after mobilemap run).")],
    inventory: Annotated[
        bool,
        typer.Option(help="Read every raw log again for the inventory (records, rates, gaps)."),
    ] = True,
    reread: Annotated[
        bool,
        typer.Option(help="Recompute the synchronisation in memory for its residual figure."),
    ] = True,
) -> None:
    """Write products/report/index.html: one self-contained page, nothing opened."""
    from mobilemap.report import write_report

    _project_dir(project)
    res = write_report(project, inventory=inventory, reread=reread)
    for w in res.problems:
        _print_warning(f"report: {w}")
    typer.echo(f"sections: {', '.join(res.sections)}")
    typer.echo(f"report: {res.path}")


@app.command()
def view(
    project: Annotated[Path, typer.Argument(help="Project folder with products/cloud.laz.")],
    port: Annotated[int, typer.Option(help="TCP port on 127.0.0.1 (0: any free one).")] = 8765,
    static: Annotated[
        Path | None,
        typer.Option("--static", help="Write the page and its data to this folder, serve nothing."),
    ] = None,
    max_points: Annotated[
        int, typer.Option(help="Points kept; bigger clouds are decimated on load.")
    ] = 3_000_000,
) -> None:
    """Show the cloud in a WebGL page served on 127.0.0.1 only (Ctrl-C stops it)."""
    from mobilemap.report.server import serve
    from mobilemap.report.viewer import export_viewer, prepare_site

    _project_dir(project)
    if not 0 <= port <= 65535:
        _fail(f"--port {port}: expected 0-65535", EXIT_USAGE)
    if max_points < 1:
        _fail(f"--max-points {max_points}: expected >= 1", EXIT_USAGE)
    if static is not None:
        if static.exists() and not static.is_dir():
            _fail(f"{static}: exists and is not a folder", EXIT_USAGE)
        doc = export_viewer(project, static, max_points=max_points)
        typer.echo(
            f"viewer: {doc['n_points']} of {doc['n_file']} points in {len(doc['nodes'])} octree"
            f" nodes -> {static / 'index.html'} (serve the folder over http: the page loads"
            " data/ with fetch)"
        )
        return
    site = prepare_site(project, max_points=max_points)

    def ready(url: str) -> None:
        typer.echo(f"serving {site} and {project / 'products'} on {url} (Ctrl-C stops)")
        sys.stdout.flush()

    try:
        serve(site, project / "products", port=port, ready=ready)
    except OSError as exc:
        _fail(f"cannot listen on 127.0.0.1:{port} ({exc.strerror or exc})", EXIT_USAGE)
    except KeyboardInterrupt:
        pass
    typer.echo("stopped")
