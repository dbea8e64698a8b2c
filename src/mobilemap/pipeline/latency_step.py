"""Pipeline step "latency bench": the bench files of thesis 7.5.4 -> the scanner latency.

:func:`run_latency_bench` reads the three files ``[raw.latency_bench]`` of ``project.toml`` names
(the capture of a static window scan, the AHRS440 log of the AHRS fixed on the scanner head, its
laptop arrival stamps), fits the bench's laptop clock on the AHRS arrivals
(:func:`mobilemap.sync.clock.fit_laptop_clock`), converts the ``.bin`` announcements to GPS time
and estimates the latency from each pair's last shot to its announcement
(:func:`mobilemap.sync.latency.estimate_latency`). The calibrate step writes the result to
``products/calibration.toml`` ``[time] scanner_latency_s, sd_scanner_latency_s``.

Option sources, first found wins:

- shot period: ``[sensors.scanner] shot_rate_hz``; else the median announcement interval over
  the slots of one file (``columns_per_file * (shots_per_column + turn_periods)`` shot periods);
- shots per column and columns per file: the column markers of the first transferred ``.bin``
  files of the capture (checked against ``[sensors.scanner]`` when it is there, a warning if
  they differ); else ``[sensors.scanner]``;
- turn time: ``[options.sync] turn_periods`` shot periods (default 1, 7.5.2);
- AHRS logger delay: the ``logger_delay_s`` argument; ``[options.sync] ahrs_logger_delay_s,
  sd_ahrs_logger_delay_s``; the sync step's default (2 ms, sd 1 ms). Its uncertainty enters the
  clock offset, hence the latency's sd.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap.errors import ConfigError, EstimationError
from mobilemap.io.gx_stream import column_structure
from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.report import OnError, check_on_error
from mobilemap.pipeline.clock_step import fit_ahrs_files
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.latency_result import LatencyBenchResult
from mobilemap.project import ProjectConfig, load_project
from mobilemap.sync.latency import estimate_latency

__all__ = ["LatencyBenchResult", "run_latency_bench"]


def run_latency_bench(
    cfg_or_project_dir: ProjectConfig | ProjectInputs | str | Path,
    root: str | Path | None = None,
    *,
    logger_delay_s: float | None = None,
    sd_logger_delay_s: float | None = None,
    on_error: OnError = "raise",
    plot_path: str | Path | None = None,
) -> LatencyBenchResult:
    """Measure the scanner's announcement latency on the bench of thesis 7.5.4.

    Parameters
    ----------
    cfg_or_project_dir : ProjectConfig or path
        The project (its folder, or its loaded configuration with ``root``).
    root : path, optional
        The project folder when a ProjectConfig is given (default: the current folder).
    logger_delay_s, sd_logger_delay_s : float, optional, s
        Delay of the AHRS arrival stamps after a packet's last byte, and its sd.
    on_error : {"raise", "warn", "skip"}
        Policy of the readers.
    plot_path : path, optional
        Write a figure like thesis fig. 7.10 there (PNG).

    Returns
    -------
    LatencyBenchResult

    Raises
    ------
    ConfigError
        No ``[raw.latency_bench]`` in the project, or no scanner description to be found.
    EstimationError
        Too few arrival stamps, no announcement, too few turns detected or paired.
    ParseError
        Damaged records (under ``on_error="raise"``).
    """
    policy = check_on_error(on_error)
    if isinstance(cfg_or_project_dir, ProjectInputs):
        inputs = cfg_or_project_dir
        cfg, base = inputs.cfg, inputs.root
    elif isinstance(cfg_or_project_dir, ProjectConfig):
        cfg = cfg_or_project_dir
        base = Path(root) if root is not None else Path.cwd()
    else:
        base = Path(cfg_or_project_dir) if root is None else Path(root)
        cfg = load_project(cfg_or_project_dir)
        if Path(cfg_or_project_dir).is_file() and root is None:
            base = Path(cfg_or_project_dir).parent
    if not isinstance(cfg_or_project_dir, ProjectInputs):
        inputs = ProjectInputs(cfg, base, policy)
    bench = cfg.raw.latency_bench
    if bench is None:
        raise ConfigError(
            f"{base / 'project.toml'}: no [raw.latency_bench] (scanner, ahrs, ahrs_arrival: the"
            " latency bench of thesis 7.5.4); expected the three files of the bench"
        )
    warnings: list[str] = []
    sources: dict[str, str] = {}
    opt = inputs.options("sync")

    # --- the bench's laptop clock from the AHRS arrivals -----------------------------------------
    clock_fit, sources["logger_delay"], d = fit_ahrs_files(
        inputs,
        "latency_bench.ahrs",
        "latency_bench.ahrs_arrival",
        logger_delay_s,
        sd_logger_delay_s,
    )

    # --- the announcements and the scan's structure ---------------------------------------------
    cap = inputs.read("latency_bench.scanner", read_scanner_capture, need="packets")
    ann = cap.announcements
    if len(ann) == 0:
        raise EstimationError(
            f"no .bin file announced in {bench.scanner} ({cap.n_packets} packets): nothing to"
            " pair the head's turns with"
        )
    t_ann_pc = np.asarray(ann.t_pc_s, dtype=np.float64)
    ann_gps = np.asarray(clock_fit.model.pc2gps(t_ann_pc), dtype=np.float64)
    sd_clock = float(
        np.asarray(clock_fit.model.sd_at(float(np.mean(t_ann_pc)), include_scatter=False))
    )
    sc = inputs.setting("sensors.scanner")
    found = column_structure(cap, warnings)
    if found is not None:
        n_v, n_cf = found
        sources["columns"] = "capture"
        if sc is not None and (sc.shots_per_column, sc.columns_per_file) != (n_v, n_cf):
            warnings.append(
                f"the bench files hold {n_cf} columns of {n_v} shots; [sensors.scanner] says"
                f" {sc.columns_per_file} of {sc.shots_per_column} (the files are used)"
            )
    elif sc is not None:
        n_v, n_cf = sc.shots_per_column, sc.columns_per_file
        sources["columns"] = "sensors.scanner"
    else:
        raise ConfigError(
            f"{bench.scanner}: no .bin file could be decoded and project.toml has no"
            " [sensors.scanner]: the column structure of the bench scan is unknown"
        )
    turn_periods = float(opt.get("turn_periods", 1.0))
    if sc is not None:
        dt = 1.0 / float(sc.shot_rate_hz)
        sources["shot_period"] = "sensors.scanner"
    else:
        iv = np.diff(np.sort(ann_gps))
        if iv.size < 3:
            raise ConfigError(
                "project.toml has no [sensors.scanner] shot_rate_hz and the bench has too few"
                " announcements to estimate the shot period"
            )
        dt = float(np.median(iv)) / (n_cf * (n_v + turn_periods))
        sources["shot_period"] = "announcement intervals"
    estimate = estimate_latency(
        d.solution.t_gps_s,
        d.imu.accel_mps2[:, 1],
        ann_gps,
        shot_period_s=dt,
        shots_per_column=n_v,
        columns_per_file=n_cf,
        turn_time_s=turn_periods * dt,
        sd_clock_offset_s=sd_clock,
    )
    if estimate.intra_delay_s.size >= 3:
        gap = float(np.mean(estimate.intra_delay_s)) - estimate.latency_s
        sd_gap = float(np.std(estimate.intra_delay_s)) / np.sqrt(estimate.intra_delay_s.size)
        if abs(gap) > 5.0 * max(sd_gap, estimate.sd_random_s, estimate.sd_turn_time_s):
            warnings.append(
                f"turns inside the files give a delay {gap * 1e3:+.3f} ms off the latency: the"
                f" files may not hold {n_cf} columns of {n_v} shots at {dt * 1e6:.3f} us"
            )
    products: dict[str, Path] = {}
    result = LatencyBenchResult(
        project_dir=base,
        estimate=estimate,
        clock_fit=clock_fit,
        shot_period_s=dt,
        turn_time_s=turn_periods * dt,
        shots_per_column=n_v,
        columns_per_file=n_cf,
        sources=sources,
        t_sample_gps_s=np.asarray(d.solution.t_gps_s),
        accel_y_mps2=np.asarray(d.imu.accel_mps2[:, 1]),
        announce_gps_s=ann_gps,
        products=products,
        warnings=warnings,
        reports={
            k.removeprefix("latency_bench."): r
            for k, r in inputs.reports.items()
            if k.startswith("latency_bench.")
        },
    )
    if plot_path is not None:
        from mobilemap.sync.plot import plot_latency_bench

        products["plot"] = plot_latency_bench(
            result.t_sample_gps_s, result.accel_y_mps2, ann_gps, estimate, plot_path
        )
    return result
