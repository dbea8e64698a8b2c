"""The calibration of a platform on a station of known targets (thesis 7.4).

:func:`calibrate_station` takes the station's observations (targets, static GNSS fixes, static
AHRS runs) and returns the boresight and lever arms with their covariance
(:class:`~mobilemap.calib.station_result.CalibrationResult`); the pipeline's
:func:`mobilemap.pipeline.calibrate_step.run_calibration` reads the files and writes the products.
The method is that of :mod:`mobilemap.pipeline.calibrate_step`'s documentation:

1. the static GNSS antenna position is averaged (:func:`~mobilemap.calib.static.static_gnss_mean`)
   and is the origin of the station's NED frame;
2. the known target coordinates go to that frame through geodetic coordinates (pyproj, then
   :func:`mobilemap.frames.geodetic2ned`: the exact form of
   :func:`mobilemap.calib.boresight.enu2ned` with the meridian convergence, which also removes
   the projection's scale factor and the Earth's curvature; ``grid_check_max_m`` reports it);
3. each static AHRS run's circular mean and sd (after ``ahrs_settle_s``) and their weighted mean
   (table 7.1) with the covariance of :func:`~mobilemap.calib.static.attitude_covariance`;
4. the scanner -> NED rigid fit on the targets weighted by their variance (eq. 7.1-7.7);
5. the boresight ``R_s^b = (R_b^n)^T R_s^n`` and the lever arm (eq. 7.8-7.9), joined to a
   measured scanner lever arm when there is one, and the targets recomputed (eq. 7.10, table 7.2).

Option sources, first found wins: target sd: ``target_sd_m`` argument, ``[options.calibration]
target_sd_m``, the ``sd_s_m`` column, :data:`~mobilemap.calib.static.DEFAULT_TARGET_SD_M`;
known-coordinate sd: ``known_sd_m`` option, ``sd_m`` column, 0; antenna lever arm: argument,
``[options.calibration] antenna_lever_arm_m`` (sd ``sd_antenna_lever_arm_m``, default 1 mm), the
prior calibration file; otherwise the step stops and says so.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from mobilemap import frames
from mobilemap.calib.attitude_average import AttitudeAverage, average_attitude_runs
from mobilemap.calib.boresight import boresight_from_fit, enu2ned
from mobilemap.calib.lever_arm import join_measured_lever_arm
from mobilemap.calib.rigid import fit_rigid_transform
from mobilemap.calib.static import (
    DEFAULT_AHRS_PRIOR_RUNS,
    DEFAULT_AHRS_RUN_SD_DEG,
    DEFAULT_AHRS_SETTLE_S,
    DEFAULT_ANTENNA_SD_M,
    DEFAULT_TARGET_SD_M,
    Float,
    StaticGnss,
    attitude_covariance,
    run_mean_attitude,
    static_gnss_mean,
    triple,
)
from mobilemap.calib.static_scan import static_scan_check
from mobilemap.calib.station_result import CalibrationResult
from mobilemap.calib.validation import target_residuals
from mobilemap.errors import ConfigError, EstimationError
from mobilemap.records import (
    AhrsSolution,
    Calibration,
    FixQuality,
    GnssFixes,
    ScanShots,
    TargetObservations,
)

__all__ = ["calibrate_station", "crs2station_ned"]


def calibrate_station(
    targets: TargetObservations,
    fixes: GnssFixes,
    *,
    crs_output: str,
    height: str,
    runs: list[tuple[str, AhrsSolution]],
    latency: tuple[float, float, str],
    opt: dict[str, Any],
    prior: Calibration | None = None,
    prior_name: str = "",
    static_scan: tuple[str, ScanShots, list[float]] | None = None,
    weighting: Literal["inverse_variance", "inverse_sd"] = "inverse_variance",
    target_sd_m: float | None = None,
    antenna_lever_arm_m: ArrayLike | None = None,
    sd_antenna_lever_arm_m: ArrayLike | float | None = None,
    scanner_lever_arm_m: ArrayLike | None = None,
    sd_scanner_lever_arm_m: ArrayLike | float | None = None,
    nav_attitude_rad: ArrayLike | None = None,
    sd_nav_attitude_rad: ArrayLike | float | None = None,
    ahrs_settle_s: float | None = None,
    reject_outliers: bool = True,
    where: str = "project.toml",
) -> CalibrationResult:
    """Calibrate the platform from a station's observations (see the module docstring).

    Parameters
    ----------
    targets : TargetObservations
        Targets in the scanner frame with their known coordinates in ``crs_output``.
    fixes : GnssFixes
        Static GNSS fixes of the antenna.
    crs_output : str
        CRS of the known coordinates (pyproj).
    height : {"ellipsoidal", "orthometric"}
        Height of the known coordinates (orthometric needs the fixes' geoid undulation).
    runs : list of (str, AhrsSolution)
        The static AHRS runs, by name (ignored when ``nav_attitude_rad`` is given).
    latency : (float, float, str)
        Scanner latency, its sd (s) and where it came from, written to ``[time]``.
    opt : dict
        ``[options.calibration]``.
    prior : Calibration, optional
        The calibration file the project names (antenna lever arm, the other fields), and
        ``prior_name`` its name.
    static_scan : (str, ScanShots, list of float), optional
        A static validation scan (name, shots, column times in GPS s): table 7.3.
    weighting : {"inverse_variance", "inverse_sd"}
        Weights of the static AHRS runs (``inverse_sd`` is table 7.1's).
    target_sd_m : float, optional, m
    antenna_lever_arm_m, sd_antenna_lever_arm_m : array_like of shape (3,), m, optional
    scanner_lever_arm_m, sd_scanner_lever_arm_m : array_like of shape (3,), m, optional
        Scanner lever arm measured in b (tacheometer, 7.7.1), joined to the station's.
    nav_attitude_rad, sd_nav_attitude_rad : array_like of shape (3,), rad, optional
        Body attitude at the station known from elsewhere (replaces the AHRS runs).
    ahrs_settle_s : float, optional, s
        Seconds dropped at the start of each AHRS run.
    reject_outliers : bool
        Robust rejection of AHRS run values.
    where : str
        The project file, for the messages.

    Returns
    -------
    CalibrationResult
        ``project_dir`` and ``products`` are left for the caller to fill.

    Raises
    ------
    ConfigError
        No antenna lever arm, no AHRS run, bad option values.
    EstimationError
        Degenerate geometry, no valid GNSS fix; the message names the file.
    """
    warnings: list[str] = []
    sources: dict[str, str] = {}
    t_path = targets.source
    gnss = static_gnss_mean(fixes)
    if gnss.quality != FixQuality.RTK_FIXED:
        warnings.append(
            f"static GNSS has no RTK fixed epoch; averaged {FixQuality(gnss.quality).name} fixes"
        )
    und = fixes.undulation_m
    und_mean = float(np.nanmean(und)) if np.any(np.isfinite(und)) else None
    lat, lon, h = _crs2geodetic(crs_output, height, targets.xyz_crs_m, und_mean)
    n, e, d = frames.geodetic2ned(lat, lon, h, gnss.lat_rad, gnss.lon_rad, gnss.h_m)
    known_ned = np.column_stack([n, e, d])
    gamma = float(frames.meridian_convergence(crs_output, gnss.lon_rad, gnss.lat_rad))
    # the grid route of enu2ned (convergence only) against the exact one, about the centroid
    c_grid = targets.xyz_crs_m - targets.xyz_crs_m.mean(axis=0)
    approx = enu2ned(c_grid, convergence_rad=gamma)
    grid_check = float(np.max(np.abs(approx - (known_ned - known_ned.mean(axis=0)))))

    # target weights
    if target_sd_m is not None:
        sd_s = np.full(len(targets), float(target_sd_m))
        sources["target_sd"] = "argument"
    elif "target_sd_m" in opt:
        sd_s = np.full(len(targets), float(opt["target_sd_m"]))
        sources["target_sd"] = "options.calibration"
    elif np.all(np.isfinite(targets.sd_s_m)) and len(targets):
        sd_s = targets.sd_s_m
        sources["target_sd"] = "targets file"
    else:
        sd_s = np.full(len(targets), DEFAULT_TARGET_SD_M)
        sources["target_sd"] = "default"
    if "known_sd_m" in opt:
        sd_k = np.full(len(targets), float(opt["known_sd_m"]))
    else:
        sd_k = np.where(np.isfinite(targets.sd_known_m), targets.sd_known_m, 0.0)
    var = sd_s**2 + sd_k**2
    if np.any(~np.isfinite(var)) or np.any(var <= 0):
        raise ConfigError(f"{t_path}: target sd must be positive, found {sd_s!r}")
    try:
        fit = fit_rigid_transform(targets.xyz_s_m, known_ned, weights=1.0 / var)
    except EstimationError as exc:
        raise EstimationError(f"{t_path}: {exc}") from exc
    kind: Literal["apriori", "aposteriori"] = "apriori"
    if not fit.chi2_passed() and fit.sigma0_sq > 1.0:
        kind = "aposteriori"
        warnings.append(
            f"target fit sigma0 {math.sqrt(fit.sigma0_sq):.2f} fails the chi-square test: the "
            "target sd is too small; the a posteriori covariance is used"
        )

    # attitude of the body at the station
    run_rpy = np.zeros((0, 3))
    run_sd = np.zeros((0, 3))
    run_names: list[str] = []
    run_spans: list[tuple[float, float]] = []
    attitude: AttitudeAverage | None = None
    if nav_attitude_rad is not None:
        rpy = triple(nav_attitude_rad, "nav_attitude_rad")
        sda = triple(0.0 if sd_nav_attitude_rad is None else sd_nav_attitude_rad, "sd")
        cov_rpy = np.diag(sda**2)
        sources["attitude"] = "argument"
    else:
        if not runs:
            raise ConfigError(f"{where}: no static AHRS run ([raw] ahrs_runs or ahrs)")
        settle = float(
            ahrs_settle_s
            if ahrs_settle_s is not None
            else opt.get("ahrs_settle_s", DEFAULT_AHRS_SETTLE_S)
        )
        means, sds = [], []
        for name, sol in runs:
            if len(sol):
                run_spans.append((float(sol.t_gps_s[0]), float(sol.t_gps_s[-1])))
            try:
                m_k, s_k, _ = run_mean_attitude(sol.t_gps_s, sol.rpy_rad, settle_s=settle)
            except EstimationError as exc:
                raise EstimationError(f"{sol.source or name}: {exc}") from exc
            means.append(m_k)
            sds.append(s_k)
            run_names.append(name)
        run_rpy, run_sd = np.asarray(means), np.asarray(sds)
        attitude = average_attitude_runs(
            run_rpy, run_sd, weighting=weighting, reject_outliers=reject_outliers
        )
        rpy = attitude.mean_rad
        cov_rpy = attitude_covariance(
            run_rpy,
            attitude,
            prior_run_sd_rad=np.deg2rad(
                triple(opt.get("ahrs_run_sd_deg", DEFAULT_AHRS_RUN_SD_DEG), "ahrs_run_sd_deg")
            ),
            prior_runs=float(opt.get("ahrs_prior_runs", DEFAULT_AHRS_PRIOR_RUNS)),
        )
        if len(runs) == 1:
            warnings.append(
                "a single static AHRS run: its sd is the only attitude uncertainty (thesis 7.4 "
                "re-initialises the AHRS several times)"
            )
        sources["attitude"] = f"{len(runs)} static AHRS runs"
        warnings += [f"AHRS {r.reason}" for r in attitude.rejected]

    # antenna lever arm (measured: the nav centre is observed by neither sensor)
    if antenna_lever_arm_m is not None:
        a_ant = triple(antenna_lever_arm_m, "antenna_lever_arm_m")
        sources["antenna_lever_arm"] = "argument"
        sd_ant_default = opt.get("sd_antenna_lever_arm_m", DEFAULT_ANTENNA_SD_M)
    elif "antenna_lever_arm_m" in opt:
        a_ant = triple(opt["antenna_lever_arm_m"], "[options.calibration] antenna_lever_arm_m")
        sources["antenna_lever_arm"] = "options.calibration"
        sd_ant_default = opt.get("sd_antenna_lever_arm_m", DEFAULT_ANTENNA_SD_M)
    elif prior is not None:
        a_ant = np.asarray(prior.antenna_lever_arm_m, dtype=np.float64)
        sources["antenna_lever_arm"] = prior_name
        sd_ant_default = prior.sd_antenna_lever_arm_m
    else:
        raise ConfigError(
            f"{where}: the GNSS antenna lever arm is unknown. The station gives "
            "only the scanner-antenna vector (the AHRS centre is seen by neither the GNSS nor the "
            "scanner): measure the antenna lever arm (tacheometer, thesis 7.7.1) and set "
            "[options.calibration] antenna_lever_arm_m = [x, y, z] (body frame, m)"
        )
    sd_ant = triple(
        sd_antenna_lever_arm_m if sd_antenna_lever_arm_m is not None else sd_ant_default,
        "sd_antenna_lever_arm_m",
    )
    cov_ant = np.diag(sd_ant**2)

    # boresight and the scanner -> antenna vector, then the lever arm from the nav centre
    try:
        b0 = boresight_from_fit(fit, np.zeros(3), gnss.cov_ned_m2, rpy, cov_rpy, kind=kind)
    except EstimationError as exc:
        raise EstimationError(f"{t_path}: {exc}") from exc
    cov = b0.cov.copy()
    cov_rv = b0.cov_rotvec.copy()
    cov[3:, 3:] += cov_ant
    cov_rv[3:, 3:] += cov_ant
    bres = dataclasses.replace(b0, lever_arm_m=b0.lever_arm_m + a_ant, cov=cov, cov_rotvec=cov_rv)
    join = None
    meas = _measured_lever_arm(opt, scanner_lever_arm_m, sd_scanner_lever_arm_m)
    if meas is not None:
        join = join_measured_lever_arm(bres, meas[0], np.diag(meas[1] ** 2))
        bres = join.result
        sources["lever_arm"] = f"measured ({meas[2]}) joined to the station"
        if not join.passed():
            warnings.append(
                "measured scanner lever arm and the station's differ by "
                + "/".join(f"{v * 1e3:.1f}" for v in join.difference_m)
                + f" mm (chi2 {join.chi2:.1f}, p {join.pvalue:.2g}): check the measurement "
                "(point measured, body axes) and the targets"
            )
    else:
        sources["lever_arm"] = "station (eq. 7.8)"
    lat_s, sd_lat_s, sources["latency"] = latency
    base = dataclasses.replace(
        prior if prior is not None else Calibration(),
        antenna_lever_arm_m=(float(a_ant[0]), float(a_ant[1]), float(a_ant[2])),
        sd_antenna_lever_arm_m=(float(sd_ant[0]), float(sd_ant[1]), float(sd_ant[2])),
        scanner_latency_s=lat_s,
        sd_scanner_latency_s=sd_lat_s,
    )
    cal = bres.to_calibration(base)

    # validation: the targets recomputed by eq. 7.10 from the nav centre
    r_nav = -frames.rpy2dcm(rpy) @ a_ant
    res = target_residuals(
        targets.xyz_s_m, known_ned, r_nav, rpy, cal, target_id=np.arange(len(targets))
    )

    static = None
    if static_scan is not None:
        static = static_scan_check(
            static_scan[0],
            static_scan[1],
            static_scan[2],
            fit,
            cal,
            fixes,
            gnss,
            a_ant,
            rpy,
            run_spans if len(run_spans) == len(run_rpy) else [],
            run_rpy,
            run_names,
            warnings,
        )

    result = CalibrationResult(
        project_dir=Path(),
        calibration=cal,
        boresight=bres,
        fit=fit,
        targets=targets,
        known_ned_m=known_ned,
        gnss=gnss,
        run_rpy_rad=run_rpy,
        run_sd_rad=run_sd,
        run_names=run_names,
        attitude=attitude,
        rpy_nav_rad=np.asarray(rpy, dtype=np.float64),
        cov_rpy_nav=np.asarray(cov_rpy, dtype=np.float64),
        nav_position_ned_m=np.asarray(r_nav, dtype=np.float64),
        residuals=res,
        convergence_rad=gamma,
        grid_check_max_m=grid_check,
        target_sd_m=float(np.sqrt(np.mean(sd_s**2))),
        covariance_kind=kind,
        sources=sources,
        warnings=warnings,
        lever_arm_check=join,
        static_scan=static,
    )
    return result


def _measured_lever_arm(
    opt: dict[str, Any], value: ArrayLike | None, sd: ArrayLike | float | None
) -> tuple[Float, Float, str] | None:
    """The tacheometer-measured scanner lever arm, its sd and where it came from, if any."""
    if value is not None:
        a, src = triple(value, "scanner_lever_arm_m"), "argument"
    elif "scanner_lever_arm_m" in opt:
        a = triple(opt["scanner_lever_arm_m"], "[options.calibration] scanner_lever_arm_m")
        src = "options.calibration"
    else:
        return None
    sd_a = triple(
        sd if sd is not None else opt.get("sd_scanner_lever_arm_m", DEFAULT_ANTENNA_SD_M),
        "sd_scanner_lever_arm_m",
    )
    if np.any(sd_a <= 0):
        raise ConfigError(f"sd_scanner_lever_arm_m must be positive, found {sd_a.tolist()}")
    return a, sd_a, src


def crs2station_ned(
    crs_output: str, height: str, xyz: Float, gnss: StaticGnss, undulation_m: float | None
) -> Float:
    """(N, 3) station-NED coordinates (origin: the mean antenna position ``gnss``) of points
    (N, 3) in the output CRS (the route of step 2 of the module docstring)."""
    lat, lon, h = _crs2geodetic(crs_output, height, xyz, undulation_m)
    n, e, d = frames.geodetic2ned(lat, lon, h, gnss.lat_rad, gnss.lon_rad, gnss.h_m)
    return np.column_stack([n, e, d])


def _crs2geodetic(
    crs_output: str, height: str, xyz: Float, undulation_m: float | None
) -> tuple[Float, Float, Float]:
    import pyproj

    tr = pyproj.Transformer.from_crs(crs_output, "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(xyz[:, 0], xyz[:, 1])
    h = xyz[:, 2].copy()
    if height == "orthometric":
        if undulation_m is None or not math.isfinite(undulation_m):
            raise ConfigError(
                "targets have orthometric heights ([crs] height) but the GNSS log gives no geoid "
                "undulation to make them ellipsoidal"
            )
        h = h + undulation_m
    return (
        np.deg2rad(np.asarray(lat, dtype=np.float64)),
        np.deg2rad(np.asarray(lon, dtype=np.float64)),
        np.asarray(h, dtype=np.float64),
    )
