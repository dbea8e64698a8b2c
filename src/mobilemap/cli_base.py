"""What every ``mobilemap`` command module shares: the typer app, exit codes, one-line messages.

:mod:`mobilemap.cli` and the command modules of their own (``cli_model``, ``cli_photo``,
``cli_report``) import it, so that no command module imports :mod:`mobilemap.cli` (no cycle).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import typer

__all__ = [
    "EXIT_ERROR",
    "EXIT_USAGE",
    "app",
]

app = typer.Typer(
    name="mobilemap",
    help="Post-processing for mobile laser mapping with low-cost sensors.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_USAGE = 2
EXIT_ERROR = 1


def _fail(message: str, code: int) -> None:
    _print_error(message)
    raise typer.Exit(code)


def _project_dir(project: Path) -> Path:
    if not project.exists():
        _fail(f"{project}: no such project folder", EXIT_USAGE)
    if not project.is_dir():
        _fail(f"{project}: is not a folder, expected a project folder", EXIT_USAGE)
    if not (project / "project.toml").exists():
        _fail(f"{project}: no project.toml in this folder", EXIT_USAGE)
    return project


def _print_json(doc: Any) -> None:
    """The one JSON document of a ``--json`` command, on standard output (DESIGN.md 7)."""
    sys.stdout.write(json.dumps(doc, indent=2, default=float) + "\n")


def _print_error(message: str) -> None:
    sys.stderr.write(f"mobilemap: error: {' '.join(message.split())}\n")


def _print_warning(message: str) -> None:
    sys.stderr.write(f"mobilemap: warning: {' '.join(message.split())}\n")
