"""Stage cache: a product is rebuilt only when the hash of its inputs and settings changes.

The manifest ``products/cache.json`` maps each stage to the key it was built with, the
dependencies that key was derived from (every file, option, setting, argument and upstream
product :class:`~mobilemap.pipeline.inputs.ProjectInputs` handed the stage while it ran, with
their values) and the files it wrote. Before a stage runs, its recorded dependencies are valued
again (:func:`deps_key`): any changed file or setting changes the key. A stage is fresh when
its key is unchanged and every file it wrote still exists with the
size recorded. Keys hash file contents (SHA-256, streamed), so touching a file does not invalidate
a stage but editing one does.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MANIFEST = "cache.json"
_CHUNK = 1 << 20


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's content (hex)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while block := fh.read(_CHUNK):
            h.update(block)
    return h.hexdigest()


def path_digest(p: Path) -> str:
    """SHA-256 of a file, of a folder's files (names and contents), or ``<absent>``."""
    if p.is_dir():
        h = hashlib.sha256()
        for f in sorted(q for q in p.rglob("*") if q.is_file()):
            h.update(f.relative_to(p).as_posix().encode())
            h.update(path_digest(f).encode())
        return "dir:" + h.hexdigest()
    return file_digest(p) if p.is_file() else "<absent>"


def stage_key(
    stage: str,
    *,
    files: Iterable[str | Path] = (),
    settings: Mapping[str, Any] | None = None,
    upstream: Iterable[str] = (),
) -> str:
    """The key of a stage: its name, its input files' contents, its settings, upstream keys.

    Missing input files hash as absent, so creating one later invalidates the stage.
    """
    h = hashlib.sha256(stage.encode())
    for f in sorted(str(p) for p in files):
        p = Path(f)
        h.update(p.name.encode())
        h.update(file_digest(p).encode() if p.exists() else b"<absent>")
    h.update(json.dumps(settings or {}, sort_keys=True, default=str).encode())
    for u in upstream:
        h.update(u.encode())
    return h.hexdigest()


def deps_key(stage: str, deps: Mapping[str, str]) -> str:
    """The key of a stage from its dependencies' values (``{"file:rtk": digest, ...}``)."""
    return stage_key(stage, settings={"deps": dict(sorted(deps.items()))})


@dataclass
class StageCache:
    """Read and update the manifest of a project's ``products/`` folder."""

    products: Path

    def _load(self) -> dict[str, Any]:
        p = self.products / MANIFEST
        if not p.exists():
            return {}
        try:
            doc = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            return {}  # a damaged manifest only costs a rebuild
        return doc if isinstance(doc, dict) else {}

    def fresh(self, stage: str, key: str) -> bool:
        entry = self._load().get(stage)
        if not entry or entry.get("key") != key:
            return False
        for name, size in entry.get("outputs", {}).items():
            p = self.products.parent.resolve() / name
            if not p.exists() or p.stat().st_size != size:
                return False
        return True

    def deps_of(self, stage: str) -> dict[str, str] | None:
        """The dependencies a stage was last built with (None: never recorded)."""
        entry = self._load().get(stage)
        deps = entry.get("deps") if entry else None
        return dict(deps) if isinstance(deps, dict) else None

    def record(
        self,
        stage: str,
        key: str,
        outputs: Iterable[str | Path],
        deps: Mapping[str, str] | None = None,
        report: Mapping[str, Any] | None = None,
    ) -> None:
        doc = self._load()
        root = self.products.parent.resolve()
        outs = {}
        for o in outputs:
            p = Path(o).resolve()  # relative paths are taken from the working directory
            rel = p.relative_to(root)
            outs[rel.as_posix()] = p.stat().st_size
        doc[stage] = {"key": key, "outputs": outs}
        if deps is not None:
            doc[stage]["deps"] = dict(deps)
        if report is not None:
            doc[stage]["report"] = dict(report)
        self.products.mkdir(parents=True, exist_ok=True)
        tmp = self.products / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True))
        tmp.replace(self.products / MANIFEST)

    def report_of(self, stage: str) -> dict[str, Any]:
        """What the stage reported when it was built (its warnings and accounting)."""
        entry = self._load().get(stage) or {}
        rep = entry.get("report")
        return dict(rep) if isinstance(rep, dict) else {}

    def key_of(self, stage: str) -> str | None:
        entry = self._load().get(stage)
        return None if not entry else str(entry.get("key"))
