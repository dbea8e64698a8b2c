"""``mobilemap check PROJECT``: validate a project without running it, and say what each stage
will use.

The project file is validated (:func:`mobilemap.project.load_project`: unknown keys, types,
ranges), every path it names is resolved inside the project folder (:class:`ProjectInputs`), and
every named file is recognised and read with its reader (:func:`mobilemap.inspect.inspect_file`,
policy "skip": records and rejections counted, nothing stops). Then each stage is listed with the
inputs it reads, the settings it will use, and what it lacks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mobilemap.errors import FormatNotSupported, MobilemapError
from mobilemap.pipeline.inputs import ProjectInputs, key_label

__all__ = ["FileCheck", "ProjectCheck", "StageCheck", "check_project"]


@dataclass(frozen=True)
class FileCheck:
    """One file the project names: found, recognised, read."""

    key: str
    path: str
    exists: bool
    format: str | None = None
    records: int | None = None
    rejected: int | None = None
    problem: str | None = None


@dataclass
class StageCheck:
    """What a stage will read and use, and what it lacks."""

    stage: str
    inputs: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)
    #: False when the project names none of the stage's inputs (a car with no scanner has no
    #: sync nor georeference stage): listed, never an error
    used: bool = True

    @property
    def ready(self) -> bool:
        return not self.missing


@dataclass
class ProjectCheck:
    """The result of :func:`check_project`."""

    project: Path
    files: list[FileCheck]
    stages: list[StageCheck]

    @property
    def ok(self) -> bool:
        return all(f.exists and f.problem is None for f in self.files) and all(
            s.ready for s in self.stages if s.used
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "project": str(self.project),
            "ok": self.ok,
            "files": [vars(f) for f in self.files],
            "stages": [
                {
                    "stage": s.stage,
                    "used": s.used,
                    "ready": s.ready,
                    "inputs": s.inputs,
                    "settings": s.settings,
                    "missing": s.missing,
                }
                for s in self.stages
            ],
        }


def _file(inputs: ProjectInputs, key: str) -> FileCheck:
    from mobilemap.inspect import inspect_file

    p = inputs.paths[key]
    rel = p.relative_to(inputs.root.resolve()) if p.is_relative_to(inputs.root.resolve()) else p
    label = key_label(key)
    if not p.exists():
        return FileCheck(label, str(rel), False, problem="no such file")
    if p.is_dir():
        n = sum(1 for _ in p.iterdir())
        return FileCheck(label, str(rel), True, "folder", n, 0)
    if p.stat().st_size == 0:
        return FileCheck(label, str(rel), True, problem="empty file (0 bytes)")
    try:
        s = inspect_file(p, on_error="skip", week=inputs.cfg.gps_week)
    except FormatNotSupported:
        # a format inspect does not read (arrival stamps, targets, camera): its stage reads it
        return FileCheck(label, str(rel), True)
    except (MobilemapError, OSError) as exc:
        return FileCheck(label, str(rel), True, problem=" ".join(str(exc).split()))
    return FileCheck(label, str(rel), True, s.format, s.report.records, s.report.rejected)


def _need(st: StageCheck, inputs: ProjectInputs, *alternatives: str) -> None:
    """The stage needs one of ``alternatives`` (each a key or keys joined by ``+``)."""
    for alt in alternatives:
        keys = alt.split("+")
        if all(inputs.has(k) for k in keys):
            st.inputs += [key_label(k) for k in keys if key_label(k) not in st.inputs]
            return
    st.missing.append(
        " or ".join(" and ".join(key_label(k) for k in a.split("+")) for a in alternatives)
    )


def _use(st: StageCheck, inputs: ProjectInputs, *keys: str) -> None:
    st.inputs += [key_label(k) for k in keys if inputs.has(k) and key_label(k) not in st.inputs]


def check_project(folder: str | Path, *, allow_outside_paths: bool = False) -> ProjectCheck:
    """Validate ``folder`` and list what each stage will use (see the module docstring).

    Raises
    ------
    ConfigError
        An invalid project file or a path outside the folder (as ``mobilemap run`` would).
    """
    inputs = ProjectInputs.load(folder, "skip", allow_outside_paths=allow_outside_paths)
    cfg = inputs.cfg
    files = [_file(inputs, k) for k in inputs.paths]

    cal = StageCheck("calibration", settings=cfg.stage_options("calibration"))
    cal.used = cfg.calibration.source == "targets" or inputs.has("calibration.path")
    if cfg.calibration.source == "file":
        _need(cal, inputs, "calibration.path")
    else:
        _need(cal, inputs, "targets")
        _need(cal, inputs, "rtk")
        if cfg.raw.ahrs_runs:
            _use(cal, inputs, *(f"ahrs_runs.{i}" for i in range(len(cfg.raw.ahrs_runs))))
        else:
            _need(cal, inputs, "ahrs")
        _use(cal, inputs, "static_scan")
    if cfg.raw.latency_bench is not None:
        _use(cal, inputs, *(f"latency_bench.{n}" for n in ("scanner", "ahrs", "ahrs_arrival")))

    sync = StageCheck("sync", settings=cfg.stage_options("sync"), used=inputs.has("scanner"))
    _need(sync, inputs, "scanner")
    _need(sync, inputs, "ahrs+ahrs_arrival", "rtk+rtk_arrival")
    _use(sync, inputs, "rtk", "rtk_arrival", "photos", "photo_times", "camera")

    traj = StageCheck("trajectory", settings=cfg.stage_options("trajectory"))
    _need(traj, inputs, "rtk")
    _need(traj, inputs, "imu", "ahrs")
    _use(traj, inputs, "hs", "imu_tag")
    if cfg.trajectory_options().method in ("ahrs", "polynomial") and not inputs.has("ahrs"):
        traj.missing.append(f"[raw] ahrs (method {cfg.trajectory_options().method!r})")

    geo = StageCheck("georeference", settings=cfg.stage_options("georeference"), used=sync.used)
    geo.inputs = ["products of calibration, sync and trajectory"]
    geo.missing = [f"stage {s.stage}" for s in (cal, sync, traj) if not (s.used and s.ready)]

    stages = [cal, sync, traj, geo]
    refs = [k for k in inputs.paths if k.startswith("reference.")]
    if refs:
        assess = StageCheck("assess", settings=cfg.stage_options("assess"))
        _use(assess, inputs, *refs)
        stages.append(assess)
    return ProjectCheck(inputs.root, files, stages)
