"""The ``mobilemap`` command line: subcommands that only call the Python API.

Errors end with one readable line on stderr and a non-zero exit code, never a traceback:
2 for a file that is missing or unreadable or a bad argument, 1 for any other mobilemap error.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mobilemap import __version__, cli_model, cli_photo, cli_report  # noqa: F401 (their commands register)
from mobilemap.cli_base import (
    EXIT_ERROR,
    EXIT_USAGE,
    _fail,
    _print_error,
    _print_json,
    _print_warning,
    _project_dir,
    app,
)
from mobilemap.errors import MissingInputError, MobilemapError


def _unreadable(path: Path) -> str | None:
    """Why ``path`` cannot be read, or None."""
    if not path.exists():
        return f"{path}: no such file"
    if path.is_dir():
        return f"{path}: is a directory, expected a file"
    try:
        with path.open("rb"):
            pass
    except OSError as exc:
        return f"{path}: cannot be read ({exc.strerror})"
    return None


def _check_readable(path: Path) -> None:
    """Stop with exit 2 and one line when ``path`` cannot be read."""
    why = _unreadable(path)
    if why is not None:
        _fail(why, EXIT_USAGE)


def _fmt_time(t: float | None, scale: str = "") -> str:
    if t is None or not math.isfinite(t):
        return "-"
    if scale == "gps" and t > 1e8:  # full GPS seconds: show the UTC date a person reads
        from mobilemap.timebase import gps2datetime

        return gps2datetime(t).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    return f"{t:.3f}"


@app.command()
def inspect(
    files: Annotated[list[Path], typer.Argument(help="Files to inspect.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    strict: Annotated[
        bool, typer.Option("--strict", help="Stop at the first bad record (on_error=raise).")
    ] = False,
    week: Annotated[
        int | None,
        typer.Option(help="GPS week for files that only carry the time of week (UBX, AHRS440)."),
    ] = None,
) -> None:
    """Detect each file's format, read it and summarise records, rejections, times and gaps."""
    from mobilemap.inspect import inspect_file

    summaries = []
    failures: list[dict[str, str]] = []
    code = 0
    for f in files:
        # one file missing or bad must not hide the others: report it and go on
        problem = _unreadable(f)
        if problem is not None:
            _print_error(problem)
            failures.append({"path": str(f), "error": problem})
            code = EXIT_USAGE
            continue
        try:
            summaries.append(inspect_file(f, on_error="raise" if strict else "skip", week=week))
        except MobilemapError as exc:
            _print_error(str(exc))
            failures.append({"path": str(f), "error": " ".join(str(exc).split())})
            code = code or EXIT_ERROR
        except OSError as exc:
            msg = f"{f}: cannot be read ({exc.strerror or exc})"
            _print_error(msg)
            failures.append({"path": str(f), "error": msg})
            code = EXIT_USAGE
    if as_json:
        doc: dict[str, Any] = {"files": [s.to_dict() for s in summaries], "errors": failures}
        _print_json(doc)
    elif summaries:
        _print_table(summaries)
    if code:
        raise typer.Exit(code)


def _print_table(summaries: list[Any]) -> None:
    table = Table(title="mobilemap inspect")
    cols = ("file", "format", "records", "rejected", "ignored", "time span", "rate", "gaps")
    for col in (*cols, "fix types"):
        table.add_column(col)
    for s in summaries:
        d = s.to_dict()
        rej = ", ".join(f"{k} {v}" for k, v in sorted(d["rejected_by_reason"].items()))
        scale = d["time_scale"]
        span = f"{_fmt_time(d['t_start'], scale)} .. {_fmt_time(d['t_end'], scale)}"
        if d["t_start"] is None:
            span = "-"
        elif scale != "gps" or d["t_start"] < 1e8:
            span += f" ({scale})"
        rate = "-" if d["rate_hz"] is None else f"{d['rate_hz']:.2f} Hz"
        gaps = "-" if not d["gaps"] else f"{d['gaps']} (max {d['longest_gap_s']:.1f} s)"
        fixes = ", ".join(f"{k} {v}" for k, v in d["fix_types"].items()) or "-"
        table.add_row(
            Path(d["path"]).name,
            d["format"],
            str(d["records"]),
            f"{d['rejected']}" + (f" ({rej})" if rej else ""),
            str(sum(d["ignored_by_type"].values())),
            span,
            rate,
            gaps,
            fixes,
        )
    # a pipe gets the whole table, not one squeezed to 80 columns
    Console(width=None if sys.stdout.isatty() else 200).print(table)


class _Progress:
    """A rich progress bar fed by the API's ``progress(stage, fraction)`` callbacks."""

    def __init__(self, title: str, enabled: bool = True) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._enabled = enabled
        self._bar = Progress(
            TextColumn(f"{title} [bold]{{task.fields[stage]}}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=False,
        )
        self._task = self._bar.add_task(title, total=1.0, stage="")

    def __enter__(self) -> _Progress:
        if self._enabled:
            self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._enabled:
            self._bar.stop()

    def __call__(self, stage: str, fraction: float) -> None:
        self._bar.update(self._task, completed=min(max(fraction, 0.0), 1.0), stage=stage)


@app.command()
def simulate(
    out: Annotated[Path, typer.Argument(help="Project folder to write.")],
    scenario: Annotated[
        str, typer.Option(help="boulevard | trailer | calibration (thesis case studies, 7.4).")
    ] = "boulevard",
    seed: Annotated[int, typer.Option(help="Seed of every random draw.")] = 0,
    duration: Annotated[
        float | None, typer.Option(help="Duration in seconds, static periods included.")
    ] = None,
    plot: Annotated[bool, typer.Option("--plot", help="Also write truth/overview.png.")] = False,
    camera: Annotated[bool, typer.Option(help="Simulate the camera's photos.")] = True,
    reference: Annotated[
        bool, typer.Option(help="Simulate reference data (static TLS, airborne lidar, plan).")
    ] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Simulate a whole survey with ground truth and write its project folder."""
    from mobilemap.sim.project import simulate_project

    if out.exists() and not out.is_dir():
        _fail(f"{out}: exists and is not a folder", EXIT_USAGE)
    with _Progress("simulate", enabled=not as_json) as progress:
        summary = simulate_project(
            out,
            scenario=scenario,
            seed=seed,
            duration_s=duration,
            plot=plot,
            progress=progress,
            camera=camera,
            reference=reference,
        )
    if as_json:
        _print_json(summary.to_dict())
        return
    c = summary.counts
    typer.echo(
        f"simulated {summary.scenario} survey, seed {summary.seed}, {summary.duration_s:.0f} s"
        f" -> {summary.out_dir}"
    )
    typer.echo("  " + ", ".join(f"{k} {v}" for k, v in c.items()))
    for role, path in summary.files.items():
        typer.echo(f"  {role:<18} {path}")


_ON_ERROR_HELP = "raise (stop at the first bad record), warn, or skip (count and go on)."
AllowOutside = Annotated[
    bool,
    typer.Option(
        "--allow-outside-paths", help="Read project.toml paths outside the project folder."
    ),
]


@app.command()
def calibrate(
    project: Annotated[Path, typer.Argument(help="Project folder of a calibration set-up (7.4).")],
    weighting: Annotated[
        str,
        typer.Option(help="AHRS run weights: inverse_variance, or inverse_sd as table 7.1."),
    ] = "inverse_variance",
    target_sd: Annotated[
        float | None, typer.Option("--target-sd-m", help="Target noise, m (default: the file's).")
    ] = None,
    antenna_lever_arm: Annotated[
        tuple[float, float, float] | None,
        typer.Option(help="GNSS antenna lever arm in the body frame, m (x y z)."),
    ] = None,
    scanner_lever_arm: Annotated[
        tuple[float, float, float] | None,
        typer.Option(
            help="Scanner lever arm measured in the body frame (tacheometer), m (x y z): joined"
            " to the station's and checked against it."
        ),
    ] = None,
    plot: Annotated[
        bool, typer.Option("--plot", help="Also write calibration.png (and latency_bench.png).")
    ] = False,
    write: Annotated[bool, typer.Option(help="Write products/calibration.toml.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    on_error: Annotated[str, typer.Option("--on-error", help=_ON_ERROR_HELP)] = "raise",
    allow_outside_paths: AllowOutside = False,
) -> None:
    """Boresight and lever arm with their uncertainty; write products/calibration.toml."""
    from mobilemap.io.report import check_on_error
    from mobilemap.pipeline.calibrate_step import run_calibration

    if weighting not in ("inverse_variance", "inverse_sd"):
        _fail(f"--weighting {weighting!r}: expected inverse_variance or inverse_sd", EXIT_USAGE)
    _project_dir(project)
    try:
        policy = check_on_error(on_error)
    except ValueError as exc:
        _fail(str(exc), EXIT_USAGE)
    result = run_calibration(
        project,
        weighting=weighting,  # type: ignore[arg-type]
        target_sd_m=target_sd,
        antenna_lever_arm_m=None if antenna_lever_arm is None else list(antenna_lever_arm),
        scanner_lever_arm_m=None if scanner_lever_arm is None else list(scanner_lever_arm),
        plot=plot,
        write=write,
        on_error=policy,
        allow_outside_paths=allow_outside_paths,
    )
    if as_json:
        _print_json(result.to_dict())
        return
    typer.echo("\n".join(result.summary_lines()))


@app.command()
def sync(
    project: Annotated[Path, typer.Argument(help="Project folder.")],
    latency: Annotated[
        float | None,
        typer.Option(help="Scanner transfer latency, s (default: the calibration's, 7.5.2)."),
    ] = None,
    clock_source: Annotated[
        str | None,
        typer.Option(
            help="Laptop clock fitted on: auto, ahrs (AHRS packet arrivals) or zda (NMEA ZDA"
            " arrivals); default [options.sync] clock_source or auto."
        ),
    ] = None,
    on_error: Annotated[str, typer.Option("--on-error", help=_ON_ERROR_HELP)] = "raise",
    plot: Annotated[bool, typer.Option("--plot", help="Also write products/sync.png.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    allow_outside_paths: AllowOutside = False,
) -> None:
    """Give every laser shot and photo a GPS time: products/shots.npz, photos.csv (7.5, 11.2)."""
    from mobilemap.io.report import check_on_error
    from mobilemap.pipeline.sync_step import run_sync

    _project_dir(project)
    try:
        policy = check_on_error(on_error)
    except ValueError as exc:
        _fail(str(exc), EXIT_USAGE)
    if clock_source is not None and clock_source not in ("auto", "ahrs", "zda"):
        _fail(f"--clock-source {clock_source!r}: expected auto, ahrs or zda", EXIT_USAGE)
    result = run_sync(
        project,
        latency_s=latency,
        on_error=policy,
        plot=plot,
        clock_source=clock_source,
        allow_outside_paths=allow_outside_paths,
    )
    if as_json:
        _print_json(result.to_dict())
        return
    typer.echo("\n".join(result.summary_lines()))


@app.command()
def trajectory(
    project: Annotated[Path, typer.Argument(help="Project folder.")],
    method: Annotated[
        str | None,
        typer.Option(
            help="ahrs | polynomial | ekf | ekf-rts (thesis 8.1, 9.4.1, 13.1); default"
            " [options.trajectory] method, else ekf-rts."
        ),
    ] = None,
    plot: Annotated[
        bool, typer.Option("--plot", help="Also write products/trajectory-<method>.png.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    allow_outside_paths: AllowOutside = False,
) -> None:
    """Compute the trajectory with its covariance; write products/trajectory-<method>.csv."""
    from mobilemap.pipeline.inputs import ProjectInputs
    from mobilemap.pipeline.trajectory_step import METHODS, compute_trajectory

    if method is not None and method not in METHODS:
        _fail(f"--method {method!r}: expected one of {', '.join(METHODS)}", EXIT_USAGE)
    _project_dir(project)
    label = method or "trajectory"
    # the step loads the project itself: its paths are confined here, before it reads them
    ProjectInputs.load(project, allow_outside_paths=allow_outside_paths)
    with _Progress("trajectory", enabled=not as_json) as progress:
        progress(label, 0.0)
        run = compute_trajectory(project, method=method, plot=plot)  # type: ignore[arg-type]
        progress(label, 1.0)
    doc = run.to_dict()
    truth = project / "truth" / "trajectory.npz"
    if truth.exists():
        doc["errors"] = _trajectory_errors(run.trajectory, truth)
    if as_json:
        _print_json(doc)
        return
    for w in run.warnings:
        sys.stderr.write(f"mobilemap: warning: {' '.join(w.split())}\n")
    typer.echo(f"trajectory {run.method}: {doc['epochs']} epochs -> {run.csv_path}")
    for line in run.summary_lines()[1:]:
        if not line.startswith("warning: "):
            typer.echo(f"  {line}")
    if "errors" in doc:
        _print_error_table(doc["errors"], title=f"{run.method} against truth")


def _trajectory_errors(traj: Any, truth_npz: Path) -> dict[str, dict[str, float]]:
    """RMS errors against a simulated project's truth, inside and outside its GNSS outages."""
    from mobilemap.io.truth import truth_outages, truth_trajectory
    from mobilemap.trajectory.evaluate import compare_trajectories

    truth = truth_trajectory(truth_npz)
    return compare_trajectories(traj, truth, intervals=truth_outages(truth_npz.parent))


def _print_error_table(errors: dict[str, dict[str, float]], title: str) -> None:
    keys = [k for k in next(iter(errors.values()), {}) if k != "n"]
    table = Table(title=title)
    table.add_column("epochs")
    table.add_column("n")
    for k in keys:
        table.add_column(k)
    for part, stats in errors.items():
        cells = [f"{stats.get(k, float('nan')):.4g}" for k in keys]
        table.add_row(part, str(int(stats.get("n", 0))), *cells)
    Console(width=None if sys.stdout.isatty() else 200).print(table)


@app.command()
def run(
    project: Annotated[Path, typer.Argument(help="Project folder.")],
    method: Annotated[
        str | None,
        typer.Option(help="Trajectory method (default: the project's, else ekf-rts)."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Rebuild every stage.")] = False,
    on_error: Annotated[str, typer.Option("--on-error", help=_ON_ERROR_HELP)] = "raise",
    shares: Annotated[
        bool, typer.Option("--shares", help="Also compute each error source's share.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    strict: Annotated[
        bool,
        typer.Option("--strict", help="A failed cross-check (clock, chi-square) is an error."),
    ] = False,
    allow_outside_paths: AllowOutside = False,
    workers: Annotated[
        int | None, typer.Option(help="Georeference on a local dask cluster of N processes.")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="Georeference on the dask cluster of this scheduler.")
    ] = None,
) -> None:
    """Run calibration, sync, trajectory and georeferencing; write products/cloud.laz.

    Every stage's warnings and the records read and rejected per file go to products/run.log;
    the warnings also go to stderr, with one line counting what --on-error skip left out.
    """
    from mobilemap.io.report import check_on_error
    from mobilemap.pipeline.run import METHODS, run_project

    _project_dir(project)
    if method is not None and method not in METHODS:
        _fail(f"--method {method!r}: expected one of {', '.join(METHODS)}", EXIT_USAGE)
    try:
        policy = check_on_error(on_error)
    except ValueError as exc:
        _fail(str(exc), EXIT_USAGE)
    with _Progress("run", enabled=not as_json) as progress:
        result = run_project(
            project,
            method=method,  # type: ignore[arg-type]
            force=force,
            on_error=policy,
            shares=shares,
            progress=progress,
            strict=strict,
            allow_outside_paths=allow_outside_paths,
            workers=workers,
            scheduler=scheduler,
        )
    for w in result.failed_checks:
        _print_warning(w)
    if policy == "skip":
        rej = result.rejected()
        n = sum(rej.values())
        what = ", ".join(f"{k} {v}" for k, v in rej.items()) or "none"
        _print_warning(
            f"--on-error skip: {n} records rejected and skipped ({what}); counted in"
            f" {project / 'products' / 'run.log'}"
        )
    elif result.warnings:
        _print_warning(
            f"{len(result.warnings)} warnings (first: {result.warnings[0]});"
            f" see {project / 'products' / 'run.log'}"
        )
    if as_json:
        _print_json(result.to_dict())
        return
    for st in result.stages:
        what = "cached" if st.cached else f"{st.elapsed_s:6.1f} s"
        typer.echo(f"{st.stage:<13} {what:>8}  {st.summary}")
    typer.echo(f"cloud: {result.cloud_path}")


@app.command()
def evaluate(
    project: Annotated[Path, typer.Argument(help="Simulated project folder (with truth/).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Compare every product of a simulated project with its truth."""
    from mobilemap.pipeline.evaluate_step import evaluate_project

    _project_dir(project)
    doc = evaluate_project(project)
    if as_json:
        _print_json(doc)
        return
    _print_evaluation(doc)


def _print_evaluation(doc: dict[str, Any]) -> None:
    cal = doc.get("calibration")
    if cal:
        typer.echo(
            f"calibration: boresight rms {cal['boresight']['rms_deg']:.4f} deg, lever arm rms"
            f" {cal['lever_arm']['rms_mm']:.2f} mm"
        )
    st = doc.get("shot_times")
    if st:
        typer.echo(
            f"shot times: {st['n_joined']}/{st['n_truth']} shots joined"
            f" ({'bijection' if st['bijection'] else 'NOT a bijection'}), rms {st['rms_ms']:.3f}"
            f" ms, max {st['max_abs_ms']:.3f} ms, error/sd rms {st['normalised_rms']:.2f}"
        )
    ph = doc.get("photo_times")
    if ph and ph["rms_ms"] is not None:
        typer.echo(
            f"photo times: {ph['n_joined']}/{ph['n_truth']} photos ({', '.join(ph['sources'])}),"
            f" rms {ph['rms_ms']:.3f} ms, max {ph['max_abs_ms']:.3f} ms, error/sd rms"
            f" {ph['normalised_rms']:.2f}"
        )
    for method, errs in doc.get("trajectories", {}).items():
        _print_error_table(errs, title=f"trajectory {method} against truth")
    cl = doc.get("cloud")
    if cl:
        table = Table(title="cloud against truth (joined on shot_id)")
        cols = ("n", "rmse_3d_m", "p50_3d_m", "p95_3d_m", "mean_mahalanobis2", "coverage_95")
        table.add_column("range")
        for c in cols:
            table.add_column(c)
        rows = [("all", cl["all"]), *cl.get("bands", {}).items()]
        for label, b in rows:
            cells = [
                "-" if b.get(c) is None else (f"{b[c]:.4g}" if c != "n" else str(b[c]))
                for c in cols
            ]
            table.add_row(label, *cells)
        Console(width=None if sys.stdout.isatty() else 200).print(table)
        typer.echo(
            "(an honest uncertainty gives, over many surveys, mean_mahalanobis2 near 3 and"
            " coverage_95 near 0.95; the points of one survey share one realisation of the"
            " trajectory's slowly varying errors, so one survey's values scatter about these)"
        )
    if doc.get("missing"):
        typer.echo("not evaluated (missing): " + ", ".join(doc["missing"]))


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Folder for the simulated project.")] = Path("demo"),
    seed: Annotated[int, typer.Option(help="Seed of the simulation.")] = 0,
    duration: Annotated[float, typer.Option(help="Survey duration, s.")] = 240.0,
) -> None:
    """Simulate the boulevard survey, run the pipeline, evaluate it against the truth, report."""
    from mobilemap.pipeline.evaluate_step import evaluate_project
    from mobilemap.pipeline.run import run_project
    from mobilemap.sim.project import simulate_project

    with _Progress("demo: simulate") as progress:
        simulate_project(out, "boulevard", seed=seed, duration_s=duration, progress=progress)
    with _Progress("demo: run") as progress:
        result = run_project(out, progress=progress)
    for st in result.stages:
        typer.echo(f"{st.stage:<13} {st.elapsed_s:6.1f} s  {st.summary}")
    doc = evaluate_project(out)
    summary = out / "products" / "evaluation.json"
    summary.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    _print_evaluation(doc)
    typer.echo(f"cloud:   {result.cloud_path}")
    typer.echo(f"summary: {summary}")
    from mobilemap.report import write_report

    typer.echo(f"report:  {write_report(out).path}")


@app.command()
def init(
    folder: Annotated[Path, typer.Argument(help="Project folder to create.")],
    from_logs: Annotated[
        Path | None,
        typer.Option("--from", help="Folder of logs to link into FOLDER/raw (default FOLDER/raw)."),
    ] = None,
    week: Annotated[
        int | None, typer.Option(help="GPS week, when no log carries an absolute GPS time.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Start a project from real logs: detect each log, write project.toml with what they say."""
    from mobilemap.project_init import init_project

    res = init_project(folder, from_dir=from_logs, week=week)
    if as_json:
        _print_json(
            {
                "project": str(res.project_toml),
                "gps_week": res.gps_week,
                "leap_seconds": res.leap_seconds,
                "crs": res.crs,
                "logs": [
                    {
                        "role": g.role,
                        "path": g.path,
                        "source": str(g.source),
                        "format": g.format,
                        "records": g.records,
                        "rejected": g.rejected,
                        "rate_hz": g.rate_hz,
                    }
                    for g in res.logs
                ],
                "unassigned": [{"path": str(p), "reason": r} for p, r in res.unassigned],
            }
        )
        return
    table = Table(title=f"mobilemap init {folder}")
    for col in ("\\[raw] key", "file", "format", "records", "rejected", "rate"):
        table.add_column(col)
    for g in res.logs:
        rate = f"{g.rate_hz:.3g} Hz" if g.rate_hz else ""
        table.add_row(g.role, g.path, g.format, str(g.records), str(g.rejected), rate)
    Console().print(table)
    for p, reason in res.unassigned:
        typer.echo(f"not used: {p}: {reason}")
    typer.echo(
        f"wrote {res.project_toml} (GPS week {res.gps_week}, GPS-UTC {res.leap_seconds} s, "
        f"CRS {res.crs}); set the commented mountings and lever arms before running"
    )


@app.command()
def assess(
    target: Annotated[
        Path, typer.Argument(help="Project folder, or a cloud file (LAS/LAZ, E57, PLY).")
    ],
    reference: Annotated[
        list[str] | None,
        typer.Option(
            "--reference", help="[reference] key or file (repeatable); a file for a cloud target."
        ),
    ] = None,
    methods: Annotated[
        list[str] | None,
        typer.Option(
            help="c2c, c2m, m3c2, icp, planes, plan, normalised (repeatable or comma list)."
        ),
    ] = None,
    core_points: Annotated[
        Path | None, typer.Option(help="M3C2 core points: LAS or an x,y,z text file.")
    ] = None,
    m3c2: Annotated[
        tuple[float, float, float] | None,
        typer.Option(metavar="NORMAL_RADIUS CYLINDER_RADIUS HALF_LENGTH", help="M3C2 settings, m."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="CSV of x,y,z,distance_m,sd_m,significant (cloud target).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    plot: Annotated[bool, typer.Option("--plot", help="Write the figures.")] = False,
    write_cloud: Annotated[
        bool,
        typer.Option(
            "--write-cloud", help="Also write the cloud with c2c_m, c2m_m ... as extra bytes."
        ),
    ] = False,
) -> None:
    """Compare a cloud with reference data (TLS, ALS, plan): distances, ICP, normalised."""
    from mobilemap.pipeline.assess_files import assess_files
    from mobilemap.pipeline.assess_step import assess_project, parse_methods

    meths = parse_methods(methods)
    if target.is_dir():
        _project_dir(target)
        doc = assess_project(
            target, references=reference, methods=meths, plot=plot, write_cloud=write_cloud
        )
    else:
        _check_readable(target)
        if not reference:
            _fail(f"{target}: a cloud file needs --reference FILE", EXIT_USAGE)
        for r in reference or []:
            _check_readable(Path(r))
        doc = assess_files(
            target,
            list(reference or []),
            methods=meths,
            core_points=core_points,
            m3c2_params=m3c2,
            out_csv=out,
            plot_dir=(out.parent if out else Path(".")) / "assessment" if plot else None,
        )
    if as_json:
        _print_json(doc)
        return
    _print_assessment(doc)


def _print_assessment(doc: dict[str, Any]) -> None:
    def f(v: Any, scale: float = 100.0, nd: int = 2) -> str:
        return "-" if v is None else f"{v * scale:.{nd}f}"

    console = Console(width=None if sys.stdout.isatty() else 200)
    for name, blocks in doc.get("references", {}).items():
        nb = blocks.get("normalised")
        if nb and nb.get("mean_square") is not None:
            verdict = (
                "calibrated"
                if 0.7 <= nb["mean_square"] <= 1.5
                else ("over-cautious" if nb["mean_square"] < 0.7 else "over-confident")
            )
            console.print(
                f"[bold]{name}: distance / stated sigma along {nb.get('along', '?')}: mean square"
                f" {nb['mean_square']:.2f} (1 if honest), {100 * nb['coverage_95']:.1f} % inside"
                f" the 95 % interval, n {nb['n']}: {verdict}[/bold]"
            )
        table = Table(title=f"{name} (distances in cm)")
        for c in ("method", "n", "mean", "median", "rms", "p95", "max", "mean h", "mean v"):
            table.add_column(c)
        for m in ("c2c", "c2m", "m3c2", "plan"):
            b = blocks.get(m)
            if b:
                table.add_row(
                    m,
                    str(b.get("n")),
                    *(f(b.get(k)) for k in ("mean_m", "median_m", "rms_m", "p95_m", "max_m")),
                    f(b.get("mean_h_m")),
                    f(b.get("mean_v_m")),
                )
        if table.row_count:
            console.print(table)
        icp = blocks.get("icp")
        if icp:
            rot = ", ".join(f"{v:+.4f}" for v in icp["rotation_deg"])
            tr = ", ".join(f"{v * 100:+.2f}" for v in icp["translation_m"])
            sdt = ", ".join(f"{v * 100:.2f}" for v in icp.get("sd_translation_m", []))
            typer.echo(
                f"{name} ICP (cloud onto reference): rotation [{rot}] deg, translation [{tr}] cm"
                f" (sd [{sdt}] cm), {icp['n_pairs']} pairs, rms {icp['rms_m'] * 100:.2f} cm"
            )
            w = icp.get("weakest_translation")
            if w:
                typer.echo(
                    f"  weakest translation direction {[round(x, 3) for x in w['direction']]}:"
                    f" sd {w['sd_m'] * 100:.2f} cm ({w['ratio']:.0f} x the best constrained)"
                )
        if blocks.get("planes"):
            _print_planes(console, name, blocks["planes"])
        if blocks.get("skipped"):
            typer.echo(f"{name}: skipped: {blocks['skipped']}")


def _print_planes(console: Console, name: str, pb: dict[str, Any], rows: int = 15) -> None:
    """Tables 10.1-10.3: matched planes (largest first) and the lines of matched pairs."""
    t = Table(
        title=f"{name} planes: {pb['n_matched']} matched of {pb['n_assessed']} (cloud) and"
        f" {pb['n_reference']} (reference)"
    )
    for c in ("n cloud", "n ref", "tilt deg", "sd cloud cm", "sd ref cm", "angle deg", "offset cm"):
        t.add_column(c)
    for pr in sorted(pb["pairs"], key=lambda x: -x["assessed"]["n"])[:rows]:
        a, r = pr["assessed"], pr["reference"]
        t.add_row(
            str(a["n"]),
            str(r["n"]),
            f"{r['tilt_deg']:.1f}",
            f"{100 * a['sd_m']:.2f}",
            f"{100 * r['sd_m']:.2f}",
            f"{pr['angle_deg']:.3f}",
            f"{100 * pr['offset_m']:+.2f}",
        )
    if t.row_count:
        console.print(t)
    lines = pb.get("lines", {}).get("items", [])
    if lines:
        t = Table(title=f"{name} lines (intersections of matched planes): {len(lines)}")
        for c in ("planes", "length m", "angle deg", "distance cm", "h cm", "v cm"):
            t.add_column(c)
        for ln in sorted(lines, key=lambda x: -x["length_m"])[:rows]:
            t.add_row(
                f"{ln['pairs'][0]}-{ln['pairs'][1]}",
                f"{ln['length_m']:.1f}",
                f"{ln['angle_deg']:.3f}",
                f"{100 * ln['distance_m']:.2f}",
                f"{100 * ln['offset_h_m']:.2f}",
                f"{100 * ln['offset_v_m']:+.2f}",
            )
        console.print(t)


@app.command()
def check(
    project: Annotated[Path, typer.Argument(help="Project folder.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    allow_outside_paths: AllowOutside = False,
) -> None:
    """Validate a project without running it: settings, paths, every file read, what each stage
    will use and what it lacks. Exit 1 when anything is missing or unreadable."""
    from mobilemap.pipeline.check_step import check_project

    _project_dir(project)
    res = check_project(project, allow_outside_paths=allow_outside_paths)
    if as_json:
        _print_json(res.to_dict())
    else:
        table = Table(title=f"mobilemap check {project}: files")
        for col in ("key", "file", "format", "records", "rejected", "problem"):
            table.add_column(col)
        for f in res.files:
            problem = f.problem or ("" if f.exists else "no such file")
            table.add_row(
                f.key.replace("[", "\\["),
                f.path,
                f.format or "",
                "" if f.records is None else str(f.records),
                "" if f.rejected is None else str(f.rejected),
                problem,
            )
        Console().print(table)
        for st in res.stages:
            state = "ready" if st.ready else "NOT READY, lacks " + "; ".join(st.missing)
            if not st.used:
                state = "not used (the project names none of its inputs)"
            typer.echo(f"{st.stage:<13} {state}")
            typer.echo(f"{'':<13} reads {', '.join(st.inputs) or 'nothing'}")
            if st.settings:
                shown = ", ".join(f"{k} = {v!r}" for k, v in st.settings.items() if v != {})
                typer.echo(f"{'':<13} settings {shown}")
    if not res.ok:
        raise typer.Exit(EXIT_ERROR)


@app.command()
def version() -> None:
    """Print the version."""
    typer.echo(__version__)


def main() -> None:
    """Entry point: run the app, turning any escaped error into one line and an exit code."""
    try:
        app()  # standalone: usage errors print one line and exit 2
    except MissingInputError as exc:  # a file the project names is missing: like a bad path
        _print_error(str(exc))
        sys.exit(EXIT_USAGE)
    except MobilemapError as exc:
        _print_error(str(exc))
        sys.exit(EXIT_ERROR)
    except OSError as exc:
        _print_error(str(exc))
        sys.exit(EXIT_USAGE)
    except Exception as exc:  # noqa: BLE001 - the CLI contract: never a traceback
        _print_error(f"internal error: {type(exc).__name__}: {exc} (please report it)")
        sys.exit(EXIT_ERROR)


if __name__ == "__main__":
    main()
