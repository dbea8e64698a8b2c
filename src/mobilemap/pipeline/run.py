"""``mobilemap run``: project files -> calibration -> sync -> trajectory -> georeference -> cloud.

Each stage's product is cached by the hash of its inputs and settings
(:mod:`mobilemap.pipeline.cache`), so a second run redoes only what changed. Every run appends
to ``products/run.log`` what each stage did (ran or cached), how long it took and its summary.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.io.calibration_toml import read_calibration_toml, write_calibration_toml
from mobilemap.io.las import write_las
from mobilemap.io.report import OnError
from mobilemap.pipeline.cache import StageCache, stage_key
from mobilemap.project import ProjectConfig, load_project
from mobilemap.records import ScanShots, Trajectory

__all__ = ["METHODS", "RunResult", "StageRun", "run_project"]

Method = Literal["ahrs", "polynomial", "ekf", "ekf-rts"]
METHODS: tuple[str, ...] = ("ahrs", "polynomial", "ekf", "ekf-rts")
ProgressFn = Callable[[str, float], None]
STAGES: tuple[str, ...] = ("calibration", "sync", "trajectory", "georeference")


@dataclass
class StageRun:
    """One stage of a run: whether it ran or was cached, its time and summary."""

    stage: str
    cached: bool
    elapsed_s: float
    summary: str
    outputs: list[Path] = field(default_factory=list)


@dataclass
class RunResult:
    """What :func:`run_project` did, stage by stage."""

    project_dir: Path
    method: str
    stages: list[StageRun] = field(default_factory=list)

    @property
    def cloud_path(self) -> Path:
        return self.project_dir / "products" / "cloud.laz"

    def to_dict(self) -> dict[str, Any]:
        return {
            "project": str(self.project_dir),
            "method": self.method,
            "cloud": str(self.cloud_path),
            "stages": [
                {
                    "stage": s.stage,
                    "cached": s.cached,
                    "elapsed_s": s.elapsed_s,
                    "summary": s.summary,
                    "outputs": [str(p) for p in s.outputs],
                }
                for s in self.stages
            ],
        }


def _raw(cfg: ProjectConfig, root: Path, *names: str) -> list[Path]:
    out = []
    for n in names:
        rel = getattr(cfg.raw, n)
        if rel:
            out.append(cfg.resolve(rel, root))
    return out


def run_project(
    project_dir: str | Path,
    *,
    method: Method | None = None,
    force: bool = False,
    on_error: OnError = "raise",
    shares: bool = False,
    progress: ProgressFn | None = None,
) -> RunResult:
    """Run every stage of a project and write ``products/cloud.laz``.

    Parameters
    ----------
    project_dir : path
        Survey folder with ``project.toml``.
    method : {"ahrs", "polynomial", "ekf", "ekf-rts"}, optional
        Trajectory method; default ``[options.trajectory] method`` of the project, else
        ``"ekf-rts"``.
    force : bool
        Rebuild every stage even when its cached product is fresh.
    on_error : {"raise", "warn", "skip"}
        Reader policy for the raw logs.
    shares : bool
        Also compute each error source's share of every point's uncertainty.
    progress : callable(stage, fraction), optional

    Returns
    -------
    RunResult
    """
    from mobilemap.georef import georeference_cloud
    from mobilemap.pipeline.sync_step import run_sync
    from mobilemap.pipeline.trajectory_step import run_trajectory

    root = Path(project_dir)
    cfg = load_project(root)
    products = root / "products"
    products.mkdir(exist_ok=True)
    cache = StageCache(products)
    traj_opts = cfg.stage_options("trajectory")
    chosen = method or traj_opts.get("method", "ekf-rts")
    if chosen not in METHODS:
        raise ConfigError(f"trajectory method {chosen!r}: expected one of {', '.join(METHODS)}")
    result = RunResult(root, str(chosen))

    def step(stage: str, frac: float) -> None:
        if progress is not None:
            i = STAGES.index(stage)
            progress(stage, (i + min(max(frac, 0.0), 1.0)) / len(STAGES))

    def stage(name: str, key: str, outputs: list[Path], build: Callable[[], str]) -> None:
        step(name, 0.0)
        t0 = time.perf_counter()
        if not force and cache.fresh(name, key):
            run = StageRun(name, True, time.perf_counter() - t0, "cached", outputs)
        else:
            summary = build()
            cache.record(name, key, outputs)
            run = StageRun(name, False, time.perf_counter() - t0, summary, outputs)
        result.stages.append(run)
        _log(products, run)
        step(name, 1.0)

    # 1. calibration: the file the project names, or computed from the targets (7.4)
    cal_out = products / "calibration.toml"
    if cfg.calibration.source == "file":
        if not cfg.calibration.path:
            raise ConfigError("project.toml [calibration] source = 'file' needs a path")
        cal_src = cfg.resolve(cfg.calibration.path, root)
        if not cal_src.exists():
            raise ConfigError(f"project.toml [calibration] path: {cal_src} does not exist")
        key_cal = stage_key("calibration", files=[cal_src])

        def build_cal() -> str:
            cal = read_calibration_toml(cal_src)
            write_calibration_toml(cal_out, cal, comment=f"copied from {cal_src}")
            return f"calibration from {cal_src}"

    else:
        cal_files = _raw(cfg, root, "targets", "rtk") + [
            cfg.resolve(p, root) for p in cfg.raw.ahrs_runs
        ]
        key_cal = stage_key("calibration", files=cal_files)

        def build_cal() -> str:
            from mobilemap.pipeline.calibrate_step import run_calibration

            res = run_calibration(root, write=True)
            return "; ".join(res.summary_lines()[:2])

    stage("calibration", key_cal, [cal_out], build_cal)

    # 2. synchronisation: a GPS time for every shot (7.5)
    shots_out = products / "shots.npz"
    key_sync = stage_key(
        "sync",
        files=_raw(cfg, root, "scanner", "ahrs", "ahrs_arrival"),
        settings={"options": cfg.stage_options("sync"), "on_error": on_error},
        upstream=[key_cal],
    )

    def build_sync() -> str:
        res = run_sync(root, on_error=on_error)
        return "; ".join(res.summary_lines()[:1])

    stage("sync", key_sync, [shots_out], build_sync)

    # 3. trajectory with covariance (8.1, 9.4.1, 13.1)
    traj_npz = products / f"trajectory-{chosen}.npz"
    traj_csv = products / f"trajectory-{chosen}.csv"
    key_traj = stage_key(
        "trajectory",
        files=_raw(cfg, root, "rtk", "hs", "ahrs"),
        settings={"method": chosen, "options": traj_opts},
        upstream=[key_cal],
    )

    def build_traj() -> str:
        traj, _ = run_trajectory(root, method=chosen)
        return f"{chosen}: {len(traj)} epochs"

    stage("trajectory", key_traj, [traj_npz, traj_csv], build_traj)

    # 4. direct georeferencing with per-point covariance (7.6-7.7, 9.3-9.5)
    cloud_out = products / "cloud.laz"
    geo_opts = cfg.stage_options("georeference")
    key_geo = stage_key(
        "georeference",
        settings={"crs": cfg.crs.model_dump(), "options": geo_opts, "shares": shares},
        upstream=[key_cal, key_sync, key_traj],
    )

    scanner_errors = _scanner_errors(geo_opts)

    def build_geo() -> str:
        shots = ScanShots.load(shots_out)
        traj = Trajectory.load(traj_npz)
        cal = read_calibration_toml(cal_out)
        cloud, report = georeference_cloud(
            shots,
            traj,
            cal,
            crs=cfg.crs.output,
            height=cfg.crs.height,
            scanner_errors=scanner_errors,
            shares=shares,
            progress=lambda s, f: step("georeference", 0.9 * f),
        )
        write_las(cloud_out, cloud, crs_wkt=cloud.crs_wkt or None)
        if shares:
            # each source's share of every point's sigma_3d (thesis fig. 9.8, 10.14)
            arrays: dict[str, Any] = {"shot_id": cloud.shot_id, **report.shares}
            np.savez_compressed(shares_out, **arrays)
        return report.summary()

    shares_out = products / "shares.npz"
    stage("georeference", key_geo, [cloud_out, *([shares_out] if shares else [])], build_geo)
    return result


_SCANNER_KEYS = ("range_sd_const_m", "range_sd_per_m", "h_angle_sd_rad", "v_angle_sd_rad")


def _scanner_errors(opts: dict[str, Any]) -> Any:
    """The scanner error model of ``[options.georeference]`` (thesis defaults when absent)."""
    from mobilemap.georef import ScannerErrorModel

    given = {k: float(opts[k]) for k in _SCANNER_KEYS if k in opts}
    unknown = set(opts) - set(_SCANNER_KEYS)
    if unknown:
        raise ConfigError(
            f"project.toml [options.georeference]: unknown keys {sorted(unknown)};"
            f" expected some of {list(_SCANNER_KEYS)}"
        )
    return ScannerErrorModel(**given) if given else None


def _log(products: Path, run: StageRun) -> None:
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    what = "cached" if run.cached else "ran"
    with (products / "run.log").open("a") as fh:
        fh.write(f"{stamp} {run.stage:<13} {what:<6} {run.elapsed_s:8.2f} s  {run.summary}\n")
