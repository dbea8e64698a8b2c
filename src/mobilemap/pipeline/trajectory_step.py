"""Pipeline step "trajectory": project folder -> products/trajectory-<method>.csv, .npz, .json.

Reads ``project.toml`` (when present; otherwise the default layout ``raw/rtk.nmea``,
``raw/hs.ubx``, ``raw/ahrs.bin``): the RTK log of ``[raw] rtk`` in the format of
``[sensors.rtk] format``, the inertial samples of ``[raw] imu`` as ``[sensors.imu]`` says (else
the AHRS440 A1 rates of ``[raw] ahrs``), rotated to the body by ``mounting_rpy_deg`` and
re-timed by ``time_offset_s`` (a number, or "auto": estimated from the data), the antenna lever
arm (``[sensors.rtk] lever_arm_m``, else the calibration file, else zero), and the settings of
``[options.trajectory]``. Runs one method, writes the trajectory CSV (DESIGN.md section 7), its
``.npz``, a JSON report of what was read and estimated, and appends that to ``run.log``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from mobilemap.errors import ConfigError
from mobilemap.io.report import OnError
from mobilemap.pipeline.trajectory_inputs import read_trajectory_inputs
from mobilemap.pipeline.trajectory_report import TrajectoryRun
from mobilemap.records import GnssFixes, Trajectory

__all__ = ["METHODS", "TrajectoryRun", "compute_trajectory", "run_trajectory"]

Method = Literal["ahrs", "polynomial", "ekf", "ekf-rts"]
METHODS: tuple[str, ...] = ("ahrs", "polynomial", "ekf", "ekf-rts")


def compute_trajectory(
    project_dir: str | Path,
    *,
    method: Method | None = None,
    options: dict[str, Any] | None = None,
    plot: bool = False,
    on_error: OnError = "warn",
) -> TrajectoryRun:
    """Compute the trajectory of a project; write ``products/trajectory-<method>.*``.

    Parameters
    ----------
    project_dir : path of the survey folder
    method : "ahrs", "polynomial", "ekf" or "ekf-rts"; default ``[options.trajectory] method``,
        else "ekf-rts"
    options : keys of ``[options.trajectory]`` (:class:`mobilemap.project.TrajectoryOptions`)
        merged over the project's table, validated the same way.
    plot : bool
        Also write ``products/trajectory-<method>.png``
        (:func:`mobilemap.trajectory.plot.plot_trajectory_comparison`) with the RTK fixes and,
        in a simulated project, the truth and its GNSS outages.

    Returns
    -------
    TrajectoryRun

    Raises
    ------
    ConfigError
        Unknown method or key, a missing raw file, a method that needs a missing AHRS log.
    EstimationError
        ``time_offset_s = "auto"`` on data that cannot date the IMU.
    """
    # each method's modules imported in its branch: a run pays for its own only
    from mobilemap.io.trajectory_csv import write_trajectory_csv
    from mobilemap.project import load_project, trajectory_options
    from mobilemap.trajectory.platform import platform_preset

    root = Path(project_dir)
    cfg = load_project(root / "project.toml") if (root / "project.toml").exists() else None
    table = dict(cfg.stage_options("trajectory")) if cfg is not None else {}
    table.update(options or {})
    topts = trajectory_options(table, source="project.toml" if not options else "options")
    chosen = method or topts.method or "ekf-rts"
    if chosen not in METHODS:
        raise ConfigError(f"trajectory method {chosen!r}, expected one of {', '.join(METHODS)}")
    preset = platform_preset(topts.platform)
    tilt_max = topts.max_rest_tilt_deg or preset.max_rest_tilt_deg
    inp = read_trajectory_inputs(root, cfg, chosen, tilt_max, topts.velocity_lag_s, on_error)
    if chosen == "ahrs":
        from mobilemap.trajectory.ahrs import ahrs_trajectory

        assert inp.ahrs is not None
        traj = ahrs_trajectory(
            inp.gnss,
            inp.ahrs,
            antenna_lever_arm_b_m=inp.lever,
            aiding_t_gps_s=None if inp.hs is None else inp.hs.t_gps_s,
            imu=inp.imu,
            hs=inp.hs,
            attitude_cov=topts.attitude_cov,
        )
    elif chosen == "polynomial":
        from mobilemap.trajectory.polynomial import PolynomialSettings, polynomial_trajectory

        assert inp.ahrs is not None
        traj = polynomial_trajectory(
            inp.gnss,
            inp.ahrs,
            antenna_lever_arm_b_m=inp.lever,
            hs=inp.hs,
            settings=PolynomialSettings(**topts.polynomial.model_dump()),
            imu=inp.imu,
        )
    else:
        from mobilemap.trajectory.ekf import EkfConfig, ekf_trajectory

        imu_sensor = cfg.sensors.imu if cfg is not None else None
        noise = imu_sensor.noise() if imu_sensor is not None else {}
        kw = {
            **preset.ekf,
            **noise,
            **topts.ekf_overrides(),
            "antenna_lever_arm_b_m": inp.lever,
            "velocity_lag_s": inp.velocity_lag_s,
        }
        traj = ekf_trajectory(
            inp.gnss,
            inp.imu,
            ahrs=inp.ahrs,
            hs=inp.hs,
            config=EkfConfig(**kw),
            smooth=(chosen == "ekf-rts"),
        )
    out = root / "products"
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"trajectory-{chosen}.csv"
    write_trajectory_csv(csv_path, traj)
    traj.save(out / f"trajectory-{chosen}.npz")
    if plot:
        _plot_trajectory(root, chosen, traj, inp.gnss, out / f"trajectory-{chosen}.png")
    run = TrajectoryRun(
        trajectory=traj,
        csv_path=csv_path,
        method=chosen,
        gnss_source=inp.gnss_source,
        imu_source=inp.imu_source,
        lever_arm_m=inp.lever,
        lever_arm_source=inp.lever_source,
        time_offset_s=inp.offset_s,
        time_offset=inp.estimate,
        rest=inp.rest,
        warnings=inp.warnings,
        velocity_lag_s=inp.velocity_lag_s,
        velocity_lag=inp.velocity_lag,
    )
    (out / f"trajectory-{chosen}.json").write_text(json.dumps(run.to_dict(), indent=1) + "\n")
    return run


def run_trajectory(
    project_dir: str | Path,
    *,
    method: Method = "ekf-rts",
    options: dict[str, Any] | None = None,
    plot: bool = False,
    on_error: OnError = "warn",
) -> tuple[Trajectory, Path]:
    """:func:`compute_trajectory`, returning only (Trajectory, path of the CSV written)."""
    run = compute_trajectory(
        project_dir, method=method, options=options, plot=plot, on_error=on_error
    )
    return run.trajectory, run.csv_path


def _plot_trajectory(
    root: Path, method: str, traj: Trajectory, gnss: GnssFixes, path_png: Path
) -> Path:
    """The comparison figure of one method, against ``truth/`` when the project has one."""
    from mobilemap.io.truth import truth_outages, truth_trajectory
    from mobilemap.trajectory.plot import plot_trajectory_comparison

    truth_npz = root / "truth" / "trajectory.npz"
    truth = truth_trajectory(truth_npz) if truth_npz.exists() else None
    outages = truth_outages(root / "truth")
    return plot_trajectory_comparison(
        {method: traj}, truth, outages=outages, gnss=gnss, path_png=path_png
    )
