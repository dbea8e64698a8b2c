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

import dataclasses
import datetime as _dt
import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from mobilemap.errors import ConfigError, EstimationError
from mobilemap.records import AhrsSolution, GnssFixes, ImuSamples, Trajectory

if TYPE_CHECKING:
    from mobilemap.project import GnssSensor, ImuSensor, ProjectConfig
    from mobilemap.trajectory.mounting import RestAttitude
    from mobilemap.trajectory.time_align import TimeOffsetEstimate, VelocityLagEstimate

__all__ = ["METHODS", "TrajectoryRun", "compute_trajectory", "read_imu_log", "run_trajectory"]

Method = Literal["ahrs", "polynomial", "ekf", "ekf-rts"]
METHODS: tuple[str, ...] = ("ahrs", "polynomial", "ekf", "ekf-rts")
# methods that work on the AHRS's own attitude solution
_NEED_AHRS = ("ahrs", "polynomial")


@dataclass
class TrajectoryRun:
    """What the step read, estimated and wrote.

    Attributes
    ----------
    trajectory : Trajectory
    csv_path : the trajectory CSV written
    method : the method run
    gnss_source, imu_source : the files and formats read
    lever_arm_m, lever_arm_source : antenna lever arm used (body, m) and where it came from
    time_offset_s : offset added to the IMU times, s (estimated when ``time_offset`` is set)
    time_offset : the estimate of ``time_offset_s = "auto"``, else None
    rest : levelled attitude at rest (None when no quiet window was found)
    warnings : what looked wrong but did not stop the step
    """

    trajectory: Trajectory
    csv_path: Path
    method: str
    gnss_source: str
    imu_source: str
    lever_arm_m: tuple[float, float, float]
    lever_arm_source: str
    time_offset_s: float
    time_offset: TimeOffsetEstimate | None
    rest: RestAttitude | None
    warnings: list[str] = field(default_factory=list)
    velocity_lag_s: float = 0.0
    velocity_lag: VelocityLagEstimate | None = None

    def summary_lines(self) -> list[str]:
        """Human-readable lines: epochs, inputs, time offset, rest attitude, warnings."""
        lines = [
            f"{self.method}: {len(self.trajectory)} epochs -> {self.csv_path}",
            f"GNSS: {self.gnss_source}; IMU: {self.imu_source}",
            "lever arm (antenna from IMU, body) "
            + ", ".join(f"{x:.3f}" for x in self.lever_arm_m)
            + f" m from {self.lever_arm_source}",
        ]
        if self.time_offset is not None:
            lines.append(self.time_offset.summary())
        else:
            lines.append(f"IMU time offset {self.time_offset_s * 1e3:+.1f} ms (given)")
        if self.velocity_lag is not None:
            used = "used" if self.velocity_lag_s else "not significant, not used"
            lines.append(f"{self.velocity_lag.summary()}: {used}")
        elif self.velocity_lag_s:
            lines.append(f"GNSS velocity lag {self.velocity_lag_s * 1e3:.1f} ms (given)")
        if self.rest is not None:
            lines.append(
                f"attitude at rest: roll {np.degrees(self.rest.roll_rad):+.2f} deg, pitch"
                f" {np.degrees(self.rest.pitch_rad):+.2f} deg"
            )
        lines.extend(f"warning: {w}" for w in self.warnings)
        return lines

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready report."""
        est = self.time_offset
        doc: dict[str, Any] = {
            "method": self.method,
            "epochs": len(self.trajectory),
            "t_start": float(self.trajectory.t_gps_s[0]) if len(self.trajectory) else None,
            "t_end": float(self.trajectory.t_gps_s[-1]) if len(self.trajectory) else None,
            "csv": str(self.csv_path),
            "gnss": self.gnss_source,
            "imu": self.imu_source,
            "lever_arm_m": list(self.lever_arm_m),
            "lever_arm_source": self.lever_arm_source,
            "time_offset_s": self.time_offset_s,
            "time_offset_estimated": est is not None,
            "velocity_lag_s": self.velocity_lag_s,
            "velocity_lag_sd_s": None if self.velocity_lag is None else self.velocity_lag.sd_s,
            "warnings": list(self.warnings),
        }
        if est is not None:
            doc.update(
                time_offset_sd_s=est.sd_s,
                time_drift=est.drift,
                time_drift_sd=None if not np.isfinite(est.sd_drift) else est.sd_drift,
                time_drift_applied=est.drift_applied,
                time_offset_intervals=est.n_intervals,
                time_offset_correlation=est.correlation,
            )
        if self.rest is not None:
            doc["rest_roll_deg"] = float(np.degrees(self.rest.roll_rad))
            doc["rest_pitch_deg"] = float(np.degrees(self.rest.pitch_rad))
        return doc


def _read_gnss(path: Path, sensor: GnssSensor | None, fmt: str, week: int) -> GnssFixes:
    """A GNSS log in format ``fmt`` ("nmea", "ubx", "rtklib", "csv")."""
    if not path.exists():
        raise ConfigError(f"{path}: GNSS log not found")
    if fmt == "rtklib":
        from mobilemap.io.rtklib import read_rtklib_pos

        return read_rtklib_pos(path, on_error="warn").data
    if fmt == "ubx":
        from mobilemap.io.ubx import read_ubx

        return read_ubx(path, week=week, on_error="warn").data
    if fmt == "csv":
        from mobilemap.io.csvtable import read_gnss_csv

        if sensor is None or not sensor.columns:
            raise ConfigError(f"{path}: format 'csv' needs [sensors.<gnss>] columns")
        return read_gnss_csv(
            path,
            dict(sensor.columns),
            time=sensor.time,
            week=week,
            units=sensor.units,
            on_error="warn",
        ).data
    from mobilemap.io.nmea import read_nmea

    return read_nmea(path, on_error="warn").data


def _gnss_format(path: Path, sensor: GnssSensor | None, default: str) -> str:
    if sensor is not None and "format" in sensor.model_fields_set:
        return sensor.format
    suffix = path.suffix.lower()
    return {".ubx": "ubx", ".pos": "rtklib", ".nmea": "nmea"}.get(suffix, default)


def read_imu_log(
    path: Path, tag: Path | None, sensor: ImuSensor, fmt: str, offset_s: float, week: int | None
) -> ImuSamples:
    """The samples of ``[raw] imu`` in the IMU's own axes (``fmt`` "rtklib-csv" or "csv")."""
    if not path.exists():
        raise ConfigError(f"{path}: IMU log of [raw] imu not found")
    if fmt == "rtklib-csv":
        from mobilemap.io.rtklib import read_imu_csv_rtklib

        if tag is not None and not tag.exists():
            raise ConfigError(f"{tag}: RTKLIB time tag of [raw] imu_tag not found")
        if tag is None and not Path(f"{path}.tag").exists():
            raise ConfigError(
                f"{path}: [sensors.imu] format 'rtklib-csv' needs its time tag: [raw] imu_tag,"
                f" or {path.name}.tag beside it; neither found"
            )
        return read_imu_csv_rtklib(path, tag, time_offset_s=offset_s, on_error="warn").data
    from mobilemap.io.csvtable import read_imu_csv

    if not sensor.columns:
        raise ConfigError(f"{path}: [sensors.imu] format 'csv' needs columns = {{...}}")
    return read_imu_csv(
        path,
        dict(sensor.columns),
        time=sensor.time,
        week=week,
        units=sensor.units,
        time_offset_s=offset_s,
        on_error="warn",
    ).data


@dataclass
class _Inputs:
    gnss: GnssFixes
    gnss_source: str
    hs: GnssFixes | None
    imu: ImuSamples
    imu_source: str
    ahrs: AhrsSolution | None
    ahrs_path: Path
    lever: tuple[float, float, float]
    lever_source: str
    offset_s: float
    estimate: TimeOffsetEstimate | None
    rest: RestAttitude | None
    warnings: list[str]
    velocity_lag_s: float
    velocity_lag: VelocityLagEstimate | None


def _lever_arm(root: Path, cfg: ProjectConfig | None) -> tuple[tuple[float, float, float], str]:
    """Antenna lever arm: [sensors.rtk] lever_arm_m, else the calibration file, else zero."""
    from mobilemap.io.calibration_toml import read_calibration_toml

    if cfg is not None and cfg.sensors.rtk is not None and cfg.sensors.rtk.lever_arm_m:
        return cfg.sensors.rtk.lever_arm_m, "[sensors.rtk] lever_arm_m"
    candidates = [root / "products" / "calibration.toml"]
    if cfg is not None and cfg.calibration.path:
        candidates.append(cfg.resolve(cfg.calibration.path, root))
    for p in candidates:
        if p.exists():
            return tuple(read_calibration_toml(p).antenna_lever_arm_m), f"calibration file {p}"  # type: ignore[return-value]
    return (0.0, 0.0, 0.0), "nowhere (zero: no [sensors.rtk] lever_arm_m, no calibration file)"


def _read_inputs(
    root: Path,
    cfg: ProjectConfig | None,
    method: str,
    tilt_max: float | None,
    velocity_lag_s: float | str,
) -> _Inputs:
    from mobilemap.io.ahrs440 import read_ahrs440
    from mobilemap.project import ImuSensor
    from mobilemap.trajectory.mounting import imu2body, level_at_rest
    from mobilemap.trajectory.time_align import (
        apply_time_offset,
        estimate_imu_time_offset,
        estimate_velocity_lag,
    )

    warnings: list[str] = []
    week = cfg.gps_week if cfg is not None else None
    raw = cfg.raw if cfg is not None else None
    sensors = cfg.sensors if cfg is not None else None
    rtk_path = root / ((raw.rtk if raw else None) or "raw/rtk.nmea")
    hs_path = root / ((raw.hs if raw else None) or "raw/hs.ubx")
    ahrs_path = root / ((raw.ahrs if raw else None) or "raw/ahrs.bin")
    if not rtk_path.exists():
        raise ConfigError(f"{rtk_path}: RTK GNSS log of [raw] rtk not found")
    rtk_sensor = sensors.rtk if sensors else None
    rtk_fmt = _gnss_format(rtk_path, rtk_sensor, "nmea")
    gnss = _read_gnss(rtk_path, rtk_sensor, rtk_fmt, week or 0)
    gnss_source = f"{rtk_path.name} ({rtk_fmt}, {len(gnss)} fixes)"
    lag_est = None
    if velocity_lag_s == "auto":
        lag_s = 0.0
        has_vel = gnss.vel_ned_mps is not None and np.isfinite(gnss.vel_ned_mps[:, :2]).any()
        if has_vel:
            try:
                lag_est = estimate_velocity_lag(gnss)
            except EstimationError as exc:
                warnings.append(f"GNSS velocity lag not estimated ({exc}): taken as 0")
            else:
                lag_s = lag_est.lag_s if lag_est.significant() else 0.0
    else:
        lag_s = float(velocity_lag_s)
    hs = None
    if hs_path.exists():
        hs_sensor = sensors.hs if sensors else None
        hs = _read_gnss(hs_path, hs_sensor, _gnss_format(hs_path, hs_sensor, "ubx"), week or 0)

    imu_sensor = (sensors.imu if sensors else None) or ImuSensor()
    imu_rel = raw.imu if raw else None
    fmt = imu_sensor.format or ("rtklib-csv" if imu_rel else "ahrs440")
    given = 0.0 if imu_sensor.time_offset_s == "auto" else float(imu_sensor.time_offset_s)
    ahrs: AhrsSolution | None = None
    same_clock = False  # the AHRS solution comes with the inertial samples: re-time both
    if fmt == "ahrs440":
        src = root / imu_rel if imu_rel else ahrs_path
        if not src.exists():
            key = "[raw] imu" if imu_rel else "[raw] ahrs"
            raise ConfigError(f"{src}: AHRS440 log of {key} not found (the inertial data)")
        data = read_ahrs440(src, week=week, on_error="warn").data
        imu, ahrs = data.imu, data.solution
        if given:
            # one clock for the A1 rates and the AHRS's solution: shift both
            imu = dataclasses.replace(imu, t_gps_s=imu.t_gps_s + given)
            ahrs = dataclasses.replace(ahrs, t_gps_s=ahrs.t_gps_s + given)
        same_clock = src == ahrs_path
        if not same_clock:
            ahrs = None
        imu_source = f"{src.name} (ahrs440 A1 rates, {len(imu)} samples)"
    else:
        if not imu_rel:
            raise ConfigError(f"[sensors.imu] format {fmt!r} needs the IMU log [raw] imu")
        tag = root / raw.imu_tag if raw and raw.imu_tag else None
        imu = read_imu_log(root / imu_rel, tag, imu_sensor, fmt, given, week)
        imu_source = f"{Path(imu_rel).name} ({fmt}, {len(imu)} samples)"
    if ahrs is None and ahrs_path.exists():
        ahrs = read_ahrs440(ahrs_path, week=week, on_error="warn").data.solution
    if method in _NEED_AHRS and ahrs is None:
        raise ConfigError(
            f"{ahrs_path}: method {method!r} needs the AHRS's attitude solution ([raw] ahrs, an"
            " AHRS440 log), not found; methods 'ekf' and 'ekf-rts' work from [raw] imu alone"
        )
    if any(imu_sensor.mounting_rpy_deg):
        imu = imu2body(imu, imu_sensor.mounting_rpy_deg)

    lever, lever_source = _lever_arm(root, cfg)
    if lever_source.startswith("nowhere"):
        warnings.append(f"antenna lever arm taken as zero: {lever_source}")
    estimate = None
    offset = given
    if imu_sensor.time_offset_s == "auto":
        try:
            estimate = estimate_imu_time_offset(imu, gnss, lever_arm_b_m=lever)
        except EstimationError as exc:
            raise EstimationError(f'[sensors.imu] time_offset_s = "auto": {exc}') from None
        imu = apply_time_offset(imu, estimate)
        if ahrs is not None and same_clock:
            ahrs = dataclasses.replace(ahrs, t_gps_s=estimate.correct(ahrs.t_gps_s))
        offset = estimate.offset_s
        if estimate.correlation < 0.5:
            warnings.append(
                f"IMU time offset: the IMU and GNSS turns match poorly (correlation"
                f" {estimate.correlation:.2f}): check [sensors.imu] mounting_rpy_deg"
            )

    rest = level_at_rest(imu)
    if rest is not None and tilt_max is not None and np.degrees(rest.tilt_rad) > tilt_max:
        warnings.append(
            f"the levelled attitude at rest (roll {np.degrees(rest.roll_rad):+.1f} deg, pitch"
            f" {np.degrees(rest.pitch_rad):+.1f} deg, tilt {np.degrees(rest.tilt_rad):.1f} deg)"
            f" is implausible for the platform (at most {tilt_max:g} deg): check [sensors.imu]"
            " mounting_rpy_deg"
        )
    return _Inputs(
        gnss,
        gnss_source,
        hs,
        imu,
        imu_source,
        ahrs,
        ahrs_path,
        lever,
        lever_source,
        offset,
        estimate,
        rest,
        warnings,
        lag_s,
        lag_est,
    )


def _polynomial_kwargs(settings: dict[str, Any]) -> dict[str, Any]:
    """[options.trajectory.polynomial] checked against the method's keyword arguments."""
    from mobilemap.trajectory.polynomial import polynomial_trajectory

    params = inspect.signature(polynomial_trajectory).parameters
    allowed = [
        k
        for k, p in params.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
        and k not in ("antenna_lever_arm_b_m", "hs", "model")
    ]
    unknown = [k for k in settings if k not in allowed]
    if unknown:
        raise ConfigError(
            f"project.toml: [options.trajectory.polynomial]: unknown keys {unknown}; expected"
            f" some of {allowed}"
        )
    return dict(settings)


def compute_trajectory(
    project_dir: str | Path,
    *,
    method: Method | None = None,
    options: dict[str, Any] | None = None,
    plot: bool = False,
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
    from mobilemap.io.trajectory_csv import write_trajectory_csv
    from mobilemap.project import load_project, trajectory_options
    from mobilemap.trajectory.ahrs import ahrs_trajectory
    from mobilemap.trajectory.ekf import EkfConfig, ekf_trajectory
    from mobilemap.trajectory.platform import platform_preset
    from mobilemap.trajectory.polynomial import polynomial_trajectory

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
    inp = _read_inputs(root, cfg, chosen, tilt_max, topts.velocity_lag_s)
    if chosen == "ahrs":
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
        assert inp.ahrs is not None
        traj = polynomial_trajectory(
            inp.gnss,
            inp.ahrs,
            antenna_lever_arm_b_m=inp.lever,
            **_polynomial_kwargs(topts.polynomial),
        )
    else:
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
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    with (out / "run.log").open("a") as fh:
        for line in run.summary_lines()[1:]:
            fh.write(f"{stamp} {'trajectory':<13} {'note':<6} {'':>10}  {line}\n")
    return run


def run_trajectory(
    project_dir: str | Path,
    *,
    method: Method = "ekf-rts",
    options: dict[str, Any] | None = None,
    plot: bool = False,
) -> tuple[Trajectory, Path]:
    """:func:`compute_trajectory`, returning only (Trajectory, path of the CSV written)."""
    run = compute_trajectory(project_dir, method=method, options=options, plot=plot)
    return run.trajectory, run.csv_path


def _plot_trajectory(
    root: Path, method: str, traj: Trajectory, gnss: GnssFixes, path_png: Path
) -> Path:
    """The comparison figure of one method, against ``truth/`` when the project has one."""
    from mobilemap.pipeline.evaluate_step import truth_outages, truth_trajectory
    from mobilemap.trajectory.plot import plot_trajectory_comparison

    truth_npz = root / "truth" / "trajectory.npz"
    truth = truth_trajectory(truth_npz) if truth_npz.exists() else None
    outages = truth_outages(root / "truth")
    return plot_trajectory_comparison(
        {method: traj}, truth, outages=outages, gnss=gnss, path_png=path_png
    )
