"""Pipeline step "trajectory": project folder -> products/trajectory-<method>.csv and .npz.

Reads ``project.toml`` (when present; otherwise the default layout ``raw/rtk.nmea``,
``raw/hs.ubx``, ``raw/ahrs.bin``), the calibration file for the antenna lever arm, runs one of
the trajectory methods and writes the trajectory CSV (DESIGN.md section 7) and its ``.npz``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.records import GnssFixes, ImuSamples, Trajectory

__all__ = ["METHODS", "imu2body", "read_trajectory_imu", "run_trajectory"]

Method = Literal["ahrs", "polynomial", "ekf", "ekf-rts"]
METHODS: tuple[str, ...] = ("ahrs", "polynomial", "ekf", "ekf-rts")


def _read_gnss(path: Path, fmt: str, week: int) -> GnssFixes:
    if fmt == "ubx" or path.suffix.lower() == ".ubx":
        from mobilemap.io.ubx import read_ubx

        return read_ubx(path, week=week, on_error="warn").data
    from mobilemap.io.nmea import read_nmea

    return read_nmea(path, on_error="warn").data


def read_trajectory_imu(
    root: Path,
    imu_rel: str | None,
    imu_tag_rel: str | None,
    imu_format: str,
    opts: dict[str, Any],
    week: int | None,
) -> ImuSamples | None:
    """The IMU log of ``[raw] imu`` (None when not given): the A1 rates are used otherwise.

    ``imu_format`` "rtklib-csv": :func:`mobilemap.io.rtklib.read_imu_csv_rtklib` with the tag
    ``imu_tag`` and ``opts["imu_time_offset_s"]``; "csv": :func:`mobilemap.io.csvtable.read_imu_csv`
    with the column map ``opts["imu_columns"]`` (required), ``opts["imu_units"]`` and
    ``opts["imu_time_offset_s"]``; ``opts["imu_to_body_rpy_deg"]`` rotates the samples from the
    IMU's axes to the body frame (:func:`imu2body`). Those keys are removed from ``opts``.

    Raises
    ------
    ConfigError
        Missing file, unknown format, or "csv" without ``imu_columns``.
    """
    columns = opts.pop("imu_columns", None)
    units = opts.pop("imu_units", None)
    offset = float(opts.pop("imu_time_offset_s", 0.0))
    mounting = opts.pop("imu_to_body_rpy_deg", None)
    if imu_rel is None:
        return None
    imu = _read_imu_log(root, imu_rel, imu_tag_rel, imu_format, columns, units, offset, week)
    return imu if mounting is None else imu2body(imu, mounting)


def imu2body(imu: ImuSamples, rpy_deg: Any) -> ImuSamples:
    """Rotate an IMU's rates, specific forces and field from its own axes to the body frame.

    ``rpy_deg`` (roll, pitch, yaw of the IMU axes in the body frame, deg) gives
    ``R_imu^b = Rz(yaw) Ry(pitch) Rx(roll)`` (the convention of ``R_b^n``) and ``v^b = R_imu^b
    v^imu``: e.g. an IMU mounted upside down with its x forward is ``[180, 0, 0]``, which turns a
    z-up IMU (ENU-style axes) into the body's z down. It is ``[options.trajectory]
    imu_to_body_rpy_deg``.

    Raises
    ------
    ConfigError
        Not three finite numbers.
    """
    from mobilemap import frames

    a = np.asarray(rpy_deg, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConfigError(
            f"[options.trajectory] imu_to_body_rpy_deg: expected 3 finite angles, found {rpy_deg!r}"
        )
    r = frames.rpy2dcm(np.deg2rad(a))
    return dataclasses.replace(
        imu,
        gyro_radps=imu.gyro_radps @ r.T,
        accel_mps2=imu.accel_mps2 @ r.T,
        mag_gauss=imu.mag_gauss @ r.T,
    )


def _read_imu_log(
    root: Path,
    imu_rel: str,
    imu_tag_rel: str | None,
    imu_format: str,
    columns: Any,
    units: Any,
    offset: float,
    week: int | None,
) -> ImuSamples:
    path = root / imu_rel
    if not path.exists():
        raise ConfigError(f"{path}: IMU log of [raw] imu not found")
    if imu_format == "rtklib-csv":
        from mobilemap.io.rtklib import read_imu_csv_rtklib

        tag = root / imu_tag_rel if imu_tag_rel else None
        if tag is not None and not tag.exists():
            raise ConfigError(f"{tag}: RTKLIB time tag of [raw] imu_tag not found")
        return read_imu_csv_rtklib(path, tag, time_offset_s=offset, on_error="warn").data
    if imu_format == "csv":
        from mobilemap.io.csvtable import read_imu_csv

        if not columns:
            raise ConfigError(
                f"{path}: [raw] imu_format = 'csv' needs [options.trajectory] imu_columns "
                "(e.g. {t = 'time', ax = 'ax', ...}), found none"
            )
        return read_imu_csv(
            path, dict(columns), week=week, units=units, time_offset_s=offset, on_error="warn"
        ).data
    raise ConfigError(f"[raw] imu_format {imu_format!r}, expected 'rtklib-csv' or 'csv'")


def run_trajectory(
    project_dir: str | Path,
    *,
    method: Method = "ekf-rts",
    options: dict[str, Any] | None = None,
    plot: bool = False,
) -> tuple[Trajectory, Path]:
    """Compute the trajectory of a project and write ``products/trajectory-<method>.csv/.npz``.

    Parameters
    ----------
    project_dir : path of the survey folder
    method : "ahrs", "polynomial", "ekf" or "ekf-rts"
    options : overrides of :class:`mobilemap.trajectory.ekf.EkfConfig` fields (ekf methods),
        merged over the project's ``[options.trajectory]`` table. Key ``attitude_cov``
        ("auto", "model", "embedded"; method "ahrs"): source of the attitude covariance
        (:func:`mobilemap.trajectory.ahrs.ahrs_trajectory`; "auto" simulates the AHRS's
        embedded filter from the A1 rates and ``raw/hs.ubx`` when both are present).
    plot : bool
        Also write ``products/trajectory-<method>.png``
        (:func:`mobilemap.trajectory.plot.plot_trajectory_comparison`) with the RTK fixes and,
        in a simulated project, the truth and its GNSS outages.

    Returns
    -------
    (Trajectory, path of the CSV written)

    Raises
    ------
    ConfigError
        Unknown method or a missing raw file.
    """
    from mobilemap.io.ahrs440 import read_ahrs440
    from mobilemap.io.calibration_toml import read_calibration_toml
    from mobilemap.io.trajectory_csv import write_trajectory_csv
    from mobilemap.trajectory.ahrs import ahrs_trajectory
    from mobilemap.trajectory.ekf import EkfConfig, ekf_trajectory
    from mobilemap.trajectory.polynomial import polynomial_trajectory

    if method not in METHODS:
        raise ConfigError(f"trajectory method {method!r}, expected one of {', '.join(METHODS)}")
    root = Path(project_dir)
    rtk_rel, hs_rel, ahrs_rel = "raw/rtk.nmea", "raw/hs.ubx", "raw/ahrs.bin"
    rtk_fmt, week, opts = "nmea", None, {}
    imu_rel: str | None = None
    imu_tag_rel: str | None = None
    imu_fmt = "rtklib-csv"
    calib_path: Path | None = root / "products" / "calibration.toml"
    if (root / "project.toml").exists():
        from mobilemap.project import load_project

        cfg = load_project(root / "project.toml")
        rtk_rel = cfg.raw.rtk or rtk_rel
        hs_rel = cfg.raw.hs or hs_rel
        ahrs_rel = cfg.raw.ahrs or ahrs_rel
        imu_rel, imu_tag_rel = cfg.raw.imu, cfg.raw.imu_tag
        imu_fmt = cfg.raw.imu_format or imu_fmt
        if cfg.sensors.rtk is not None:
            rtk_fmt = cfg.sensors.rtk.format
        week = cfg.gps_week
        opts = dict(cfg.stage_options("trajectory"))
        if cfg.calibration.path and not (calib_path and calib_path.exists()):
            calib_path = cfg.resolve(cfg.calibration.path, root)
    opts.update(options or {})
    rtk_path = root / rtk_rel
    if not rtk_path.exists():
        raise ConfigError(f"{rtk_path}: RTK GNSS log not found, expected by method {method}")
    ahrs_path = root / ahrs_rel
    if not ahrs_path.exists():
        raise ConfigError(f"{ahrs_path}: AHRS log not found, expected by method {method}")
    gnss = _read_gnss(rtk_path, rtk_fmt, week or 0)
    ahrs_data = read_ahrs440(ahrs_path, week=week, on_error="warn").data
    lever: tuple[float, float, float] = (0.0, 0.0, 0.0)
    if calib_path is not None and calib_path.exists():
        lever = read_calibration_toml(calib_path).antenna_lever_arm_m
    aiding = None
    hs_fixes = None
    hs_path = root / hs_rel
    if hs_path.exists():
        hs_fixes = _read_gnss(hs_path, "ubx", week or 0)
        aiding = hs_fixes.t_gps_s
    # an IMU log of [raw] imu replaces the A1 rates (ekf methods, embedded-filter covariance)
    imu = read_trajectory_imu(root, imu_rel, imu_tag_rel, imu_fmt, opts, week)
    if imu is None:
        imu = ahrs_data.imu
    # "ahrs" only: source of the attitude covariance ("auto", "model", "embedded")
    attitude_cov = opts.pop("attitude_cov", "auto")
    if method == "ahrs":
        traj = ahrs_trajectory(
            gnss,
            ahrs_data.solution,
            antenna_lever_arm_b_m=lever,
            aiding_t_gps_s=aiding,
            imu=imu,
            hs=hs_fixes,
            attitude_cov=attitude_cov,
        )
    elif method == "polynomial":
        from mobilemap.project import polynomial_options
        from mobilemap.trajectory.polynomial import PolynomialSettings

        poly = polynomial_options(opts.pop("polynomial", {})).model_dump()
        traj = polynomial_trajectory(
            gnss,
            ahrs_data.solution,
            antenna_lever_arm_b_m=lever,
            hs=hs_fixes,
            settings=PolynomialSettings(**poly),
            imu=imu,
        )
    else:
        ekf_cfg = EkfConfig(antenna_lever_arm_b_m=lever, **opts)
        traj = ekf_trajectory(
            gnss,
            imu,
            ahrs=ahrs_data.solution,
            hs=hs_fixes,
            config=ekf_cfg,
            smooth=(method == "ekf-rts"),
        )
    out = root / "products"
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"trajectory-{method}.csv"
    write_trajectory_csv(csv_path, traj)
    traj.save(out / f"trajectory-{method}.npz")
    if plot:
        _plot_trajectory(root, method, traj, gnss, out / f"trajectory-{method}.png")
    return traj, csv_path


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
