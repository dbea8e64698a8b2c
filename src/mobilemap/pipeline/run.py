"""``mobilemap run``: project files -> calibration -> sync -> trajectory -> georeference -> cloud.

Each stage's product is cached (:mod:`mobilemap.pipeline.cache`) under a key derived from what
:class:`~mobilemap.pipeline.inputs.ProjectInputs` handed the stage (files, options, settings,
upstream products), so a second run redoes only what changed. Every run appends to
``products/run.log`` what each stage did (ran or cached), its time, summary, warnings and
accounting (:mod:`mobilemap.pipeline.runlog`); the failed cross-checks (clock INCONSISTENT,
calibration chi-square) are warnings, or errors with ``strict``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, Literal

from mobilemap.errors import ConfigError, EstimationError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.report import OnError
from mobilemap.pipeline import products
from mobilemap.pipeline.background import Background, trajectory_built
from mobilemap.pipeline.cache import StageCache, deps_key
from mobilemap.pipeline.cluster import check_runner
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.runlog import RunResult, StageRun, append_log, report_accounting

__all__ = ["METHODS", "RunResult", "StageRun", "run_project"]

Method = Literal["ahrs", "polynomial", "ekf", "ekf-rts"]
METHODS: tuple[str, ...] = ("ahrs", "polynomial", "ekf", "ekf-rts")
ProgressFn = Callable[[str, float], None]
STAGES: tuple[str, ...] = ("calibration", "sync", "trajectory", "georeference")
#: What the trajectory never reads: its key covers every other [raw] file and [sensors] table, so
#: one added for it (an IMU log, a sensor) is tracked without a list kept in step with it.
_NOT_TRAJECTORY_RAW = frozenset(
    {"scanner", "photos", "photo_times", "camera", "targets", "static_scan"}
    | {"ahrs_arrival", "rtk_arrival", "ahrs_runs", "latency_bench"}
)
_NOT_TRAJECTORY_SENSORS = frozenset({"scanner", "camera"})
Built = tuple[str, list[str], list[str], dict[str, Any]]  # summary, warnings, checks, accounting


def run_project(
    project_dir: str | Path,
    *,
    method: Method | None = None,
    force: bool = False,
    on_error: OnError = "raise",
    shares: bool = False,
    progress: ProgressFn | None = None,
    strict: bool = False,
    allow_outside_paths: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
) -> RunResult:
    """Run every stage of a project and write ``products/cloud.laz``.

    Parameters
    ----------
    project_dir : path
        Survey folder with ``project.toml``.
    method : {"ahrs", "polynomial", "ekf", "ekf-rts"}, optional
        Trajectory method; default ``[options.trajectory] method``, else ``"ekf-rts"``.
    force : bool
        Rebuild every stage even when its cached product is fresh.
    on_error : {"raise", "warn", "skip"}
        The readers' policy for bad records of the raw logs (every one counted in run.log).
    shares : bool
        Also compute each error source's share of every point's uncertainty.
    progress : callable(stage, fraction), optional
    strict : bool
        A failed cross-check stops the run (EstimationError) instead of being a warning.
    allow_outside_paths : bool
        Accept ``project.toml`` paths that resolve outside the project folder.
    workers, scheduler : optional
        Georeference on a local dask.distributed cluster of ``workers`` processes, or on the
        cluster of the scheduler at ``scheduler`` (the same cloud as in this process).

    Returns
    -------
    RunResult
    """
    root = Path(project_dir)
    check_runner(workers, scheduler)  # before any stage, cached or not
    inputs = ProjectInputs.load(root, on_error, allow_outside_paths=allow_outside_paths)
    traj_opts = inputs.cfg.stage_options("trajectory")
    chosen = method or traj_opts.get("method", "ekf-rts")
    if chosen not in METHODS:
        raise ConfigError(f"trajectory method {chosen!r}: expected one of {', '.join(METHODS)}")
    inputs.args.update(method=chosen, shares=shares, on_error=on_error)
    out = root / "products"
    out.mkdir(exist_ok=True)
    cache = StageCache(out)
    result = RunResult(root, str(chosen))

    def step(name: str, frac: float) -> None:
        if progress is not None:
            progress(name, (STAGES.index(name) + min(max(frac, 0.0), 1.0)) / len(STAGES))

    def fresh(name: str) -> bool:
        recorded = None if force else cache.deps_of(name)
        now = None if recorded is None else {d: _value(inputs, d) for d in recorded}
        return now is not None and cache.fresh(name, deps_key(name, now))

    def stage(name: str, outputs: list[Path], build: Callable[[], Built], fixed=()) -> None:
        step(name, 0.0)
        t0 = time.perf_counter()
        if fresh(name):
            rep = cache.report_of(name)
            run = StageRun(name, True, time.perf_counter() - t0, "cached", outputs)
            run.warnings, run.accounting = rep.get("warnings", []), rep.get("accounting", {})
            run.failed_checks = rep.get("failed_checks", [])
        else:
            with inputs.tracking() as deps:
                summary, warns, checks, acc = build()
                for d in fixed:
                    deps.setdefault(d, _value(inputs, d))
            rep = {"warnings": warns, "failed_checks": checks, "accounting": acc}
            cache.record(name, deps_key(name, deps), outputs, deps, rep)
            run = StageRun(name, False, time.perf_counter() - t0, summary, outputs)
            run.warnings, run.failed_checks, run.accounting = warns, checks, acc
        result.stages.append(run)
        append_log(out, run)
        if strict and run.failed_checks:
            raise EstimationError("; ".join(run.failed_checks) + " (--strict)")
        step(name, 1.0)

    def build_cal() -> Built:
        cal_src = inputs.setting("calibration")
        if cal_src.source == "file":
            if not cal_src.path:
                raise ConfigError("project.toml [calibration] source = 'file' needs a path")
            src = inputs.path("calibration.path")
            cal = read_calibration_toml(src)
            products.write_calibration(out / products.CALIBRATION, cal, f"copied from {src}")
            return f"calibration from {inputs.rel(src)}", [], [], {}
        from mobilemap.pipeline.calibrate_step import run_calibration

        res = run_calibration(root, write=True, inputs=inputs)
        return "; ".join(res.summary_lines()[:2]), res.warnings, res.failed_checks, {}

    stage("calibration", [out / products.CALIBRATION], build_cal)

    def build_sync() -> Built:
        from mobilemap.pipeline.sync_step import run_sync

        res = run_sync(root, inputs=inputs, keep_shots=False)  # by parts: bounded memory
        acc = {**res.accounting(), **report_accounting(inputs.reports, inputs.rel)}
        return res.summary_lines()[0], res.warnings, res.failed_checks, acc

    sync_out = [out / products.SHOTS, out / products.SYNC]
    if inputs.cfg.raw.photos or inputs.cfg.raw.photo_times:
        sync_out.append(out / products.PHOTOS)
    # the trajectory reads nothing of the sync stage: built meanwhile in a child process
    bg = None if fresh("trajectory") else Background(trajectory_built, root, chosen, on_error)
    try:
        stage("sync", sync_out, build_sync)
    except BaseException:
        if bg is not None:
            bg.close()
        raise

    traj_npz, traj_csv = (out / n for n in products.trajectory_names(chosen))

    def build_traj() -> Built:
        serial = partial(trajectory_built, root, chosen, on_error)
        return bg.result(serial) if bg is not None else serial()  # type: ignore[no-any-return]

    stage("trajectory", [traj_npz, traj_csv], build_traj, _trajectory_deps(inputs))

    cloud_out, shares_out = out / products.CLOUD, out / "shares.npz"
    geo_parts: dict[str, float] = {}

    def build_geo() -> Built:
        from mobilemap.pipeline.georef_step import scanner_errors, write_georeferenced

        # the method is a dependency: the trajectory of another method is another file
        traj_name = products.trajectory_names(inputs.arg("method"))[0]
        traj = products.read_trajectory(inputs.product(traj_name))
        cal = products.read_calibration(inputs.product(products.CALIBRATION))
        crs = inputs.setting("crs")
        shots = products.open_shots(inputs.product(products.SHOTS))  # read by blocks
        try:  # chunk by chunk to the LAZ file, here or on a dask cluster (the same file)
            report = write_georeferenced(
                shots, traj, cal, cloud_out, crs=crs.output, height=crs.height,
                scanner_errors=scanner_errors(inputs.options("georeference")),
                shares_path=shares_out if inputs.arg("shares", False) else None,
                workers=workers, scheduler=scheduler,
                progress=lambda s, f: step("georeference", 0.9 * f),
            )  # fmt: skip
        finally:
            shots.close()
        geo_parts.update(report.elapsed_s)
        acc = {
            "shots": report.n_shots,
            "shots_zero": report.n_zero,
            "shots_untimed": report.n_untimed,
            "shots_outside_trajectory": report.n_outside,
            "points_written": report.n_points,
        }
        return report.summary(), [], [], acc

    outs = [cloud_out, *([shares_out] if shares else [])]
    stage("georeference", outs, build_geo)
    result.stages[-1].parts_s = geo_parts
    if inputs.cfg.stage_options("run")["photo"]:  # [options.run] photo = true (thesis 11)
        from mobilemap.pipeline.photo_adjust_step import photo_stage

        result.stages.append(photo_stage(root, str(chosen)))
        append_log(out, result.stages[-1])
    if inputs.cfg.stage_options("run")["model"]:  # [options.run] model = true (thesis 12)
        from mobilemap.pipeline.model_step import model_stage

        result.stages.append(model_stage(root))
        append_log(out, result.stages[-1])
    result.reports = {k: r.to_dict() for k, r in inputs.reports.items()}
    return result


def _trajectory_deps(inputs: ProjectInputs) -> tuple[str, ...]:
    """What the trajectory step may read: it loads the project itself, its reads are untracked.

    Every ``[raw]`` entry (files by content, formats by value) and ``[sensors]`` table but those of
    the scanner, the photos, the calibration station and the clock's arrival stamps, the
    settings, ``[options.trajectory]``, the calibration (product and file) and the method.
    """
    raw = [
        f"file:{n}" if not n.endswith("_format") else f"setting:raw.{n}"
        for n in type(inputs.cfg.raw).model_fields
        if n not in _NOT_TRAJECTORY_RAW
    ]
    sensors = [
        f"setting:sensors.{n}"
        for n in type(inputs.cfg.sensors).model_fields
        if n not in _NOT_TRAJECTORY_SENSORS
    ]
    return (
        *raw, *sensors, "setting:gps_week", "setting:leap_seconds", "options:trajectory",
        "file:calibration.path", "product:calibration.toml", "arg:method",
    )  # fmt: skip


def _value(inputs: ProjectInputs, dep: str) -> str:
    try:
        return inputs.dep_value(dep)
    except (AttributeError, ValueError, ConfigError):
        return "<unknown>"  # a dependency that no longer exists: never equal to a recorded value
