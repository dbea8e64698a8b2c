"""Everything a run takes from the project folder: :class:`ProjectInputs`.

:meth:`ProjectInputs.load` reads ``project.toml`` once and resolves every path it names once,
inside the project folder (symlinks resolved) unless ``allow_outside_paths``. The steps ask it for
files, options and settings; it calls each reader once, with the run's one ``on_error`` policy,
keeps every read report, and records what each stage was handed (:meth:`tracking`), so that the
stage cache's key is derived from what the stage really used (:mod:`mobilemap.pipeline.cache`).
A missing file is named with its ``project.toml`` key (:class:`MissingInputError`, exit 2); a
required input that reads as empty is blamed on itself, not on what joins it.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mobilemap.errors import ConfigError, MissingInputError, ParseError
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.pipeline.cache import path_digest
from mobilemap.project import ProjectConfig, load_project

__all__ = ["ProjectInputs", "key_label"]


def key_label(key: str) -> str:
    """``project.toml`` spelling of an input key: ``[raw] rtk``, ``[raw] ahrs_runs[1]``..."""
    table, _, name = key.rpartition(".")
    if table == "":
        return f"[raw] {name}"
    if table == "ahrs_runs":
        return f"[raw] ahrs_runs[{name}]"
    if table == "latency_bench":
        return f"[raw.latency_bench] {name}"
    return f"[{table}] {name}"


class ProjectInputs:
    """The project's configuration, its resolved paths and the readers' results and reports.

    Parameters
    ----------
    cfg : ProjectConfig
    root : path
        The project folder.
    on_error : {"raise", "warn", "skip"}
        The one reader policy of the run.
    allow_outside_paths : bool
        Accept paths that resolve outside the project folder.
    args : dict, optional
        Run arguments that change products (trajectory method...), tracked like settings.

    Raises
    ------
    ConfigError
        A path outside the project folder (its key and path named).
    """

    def __init__(
        self,
        cfg: ProjectConfig,
        root: str | Path,
        on_error: OnError = "raise",
        *,
        allow_outside_paths: bool = False,
        args: dict[str, Any] | None = None,
    ) -> None:
        self.cfg = cfg
        self.root = Path(root)
        self.on_error: OnError = check_on_error(on_error)
        self.args: dict[str, Any] = dict(args or {})
        self.reports: dict[str, ReadReport] = {}
        self.paths: dict[str, Path] = {}
        self._memo: dict[tuple[str, str], Any] = {}
        self._digests: dict[tuple[str, int, int], str] = {}
        self._deps: dict[str, str] | None = None
        for key, rel in self._named_paths():
            self.paths[key] = cfg.resolve(
                rel, self.root, key=key_label(key), confine=not allow_outside_paths
            )

    @classmethod
    def load(
        cls,
        folder: str | Path,
        on_error: OnError = "raise",
        *,
        allow_outside_paths: bool = False,
        args: dict[str, Any] | None = None,
    ) -> ProjectInputs:
        """Read ``folder/project.toml`` and resolve its paths (see the class)."""
        root = Path(folder)
        return cls(
            load_project(root),
            root,
            on_error,
            allow_outside_paths=allow_outside_paths,
            args=args,
        )

    def _named_paths(self) -> Iterator[tuple[str, str]]:
        raw = self.cfg.raw
        for name, v in raw:
            if isinstance(v, str) and name != "imu_format":
                yield name, v
        for i, v in enumerate(raw.ahrs_runs):
            yield f"ahrs_runs.{i}", v
        if raw.latency_bench is not None:
            for name, v in raw.latency_bench:
                yield f"latency_bench.{name}", v
        if self.cfg.calibration.path:
            yield "calibration.path", self.cfg.calibration.path
        if self.cfg.reference is not None:
            for name, v in self.cfg.reference:
                if isinstance(v, str):
                    yield f"reference.{name}", v

    @contextlib.contextmanager
    def tracking(self) -> Iterator[dict[str, str]]:
        """Record every dependency handed out inside the block: ``{dep: value}``."""
        outer, self._deps = self._deps, {}
        try:
            yield self._deps
        finally:
            self._deps = outer

    def _use(self, dep: str) -> None:
        if self._deps is not None and dep not in self._deps:
            self._deps[dep] = self.dep_value(dep)

    def dep_value(self, dep: str) -> str:
        """The current value of a dependency (a file's digest, a setting's JSON)."""
        kind, _, name = dep.partition(":")
        if kind == "file":
            return path_digest(self.paths[name]) if name in self.paths else "<unset>"
        if kind == "product":
            p = self.root / "products" / name
            st = p.stat() if p.is_file() else None
            if st is None:
                return "<absent>"
            k = (str(p), st.st_size, st.st_mtime_ns)
            if k not in self._digests:
                self._digests[k] = path_digest(p)
            return self._digests[k]
        if kind == "options":
            v: Any = self.cfg.stage_options(name)
        elif kind == "setting":
            v = self.cfg
            for part in name.split("."):
                v = getattr(v, part)
            v = v.model_dump() if hasattr(v, "model_dump") else v
        elif kind == "arg":
            v = self.args.get(name)
        else:
            raise ValueError(f"unknown dependency {dep!r}")
        return json.dumps(v, sort_keys=True, default=str)

    def has(self, key: str) -> bool:
        """Whether ``project.toml`` names the input ``key`` (tracked: adding it later counts)."""
        self._use(f"file:{key}")
        return key in self.paths

    def path(self, key: str) -> Path:
        """The resolved path of the input ``key``.

        Raises ConfigError when ``project.toml`` does not name it, MissingInputError when the
        file it names does not exist.
        """
        self._use(f"file:{key}")
        if key not in self.paths:
            raise ConfigError(f"{self.root / 'project.toml'}: {key_label(key)} is not set")
        p = self.paths[key]
        if not p.exists():
            raise MissingInputError(
                f"{self.rel(p)} (named by {key_label(key)} in project.toml): no such file",
                source=str(p),
            )
        return p

    def rel(self, p: Path) -> str:
        """A path relative to the project folder when inside it."""
        if not Path(p).is_absolute():
            return Path(p).as_posix()  # already relative (to the project folder)
        try:
            return Path(p).resolve().relative_to(self.root.resolve()).as_posix()
        except ValueError:
            return str(p)

    def options(self, stage: str) -> dict[str, Any]:
        """The ``[options.<stage>]`` table (tracked)."""
        self._use(f"options:{stage}")
        return dict(self.cfg.stage_options(stage))

    def setting(self, name: str) -> Any:
        """A setting of ``project.toml`` by dotted name (``"gps_week"``, ``"sensors.ahrs"``)."""
        self._use(f"setting:{name}")
        v: Any = self.cfg
        for part in name.split("."):
            v = getattr(v, part)
        return v

    def arg(self, name: str, default: Any = None) -> Any:  # tracked
        self._use(f"arg:{name}")
        return self.args.get(name, default)

    def product(self, name: str) -> Path:
        """``products/<name>`` as an input of the current stage (tracked by its digest)."""
        self._use(f"product:{name}")
        return self.root / "products" / name

    def read(
        self,
        key: str,
        reader: Callable[..., ReadResult[Any]],
        *,
        need: str | None = None,
        **kw: Any,
    ) -> Any:
        """``reader(path, on_error=policy, **kw)`` of the input ``key``, once; its data.

        ``need`` names what the input must hold at least one of: a file read as empty is then an
        error that names it and its key. The report is kept under ``key``.
        """
        p = self.path(key)
        memo = (key, getattr(reader, "__name__", repr(reader)))
        if memo not in self._memo:
            res = reader(p, on_error=self.on_error, **kw)
            self.reports[key] = res.report
            self._memo[memo] = res.data
            if need is not None and res.report.records == 0:
                rep, size = res.report, (p.stat().st_size if p.is_file() else 0)
                rej = f", {rep.rejected} rejected {dict(rep.rejected_by_reason)}"
                raise ParseError(
                    f"no {need} read from {size} bytes{rej if rep.rejected else ''} (named by"
                    f" {key_label(key)}); expected at least one",
                    source=self.rel(p),
                )
        return self._memo[memo]

    def forget(self, key: str) -> None:
        """Drop the data :meth:`read` kept of ``key`` (not its report): the decoded capture."""
        for memo in [m for m in self._memo if m[0] == key]:
            del self._memo[memo]

    def keep(self, key: str, report: ReadReport) -> None:
        """Keep the report of a read made by a step (a folder of photos)."""
        self.reports[key] = report
