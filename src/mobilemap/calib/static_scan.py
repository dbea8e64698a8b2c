"""Table 7.3 (thesis 7.4.1): a static scan georeferenced by the station and by GNSS/AHRS."""

from __future__ import annotations

import numpy as np

from mobilemap import frames
from mobilemap.calib.rigid import RigidFit
from mobilemap.calib.static import Float, StaticGnss
from mobilemap.calib.station_result import StaticScanCheck
from mobilemap.calib.validation import cloud_offset, scanner2nav
from mobilemap.errors import EstimationError
from mobilemap.records import Calibration, GnssFixes, ScanShots

__all__ = ["static_scan_check"]


def static_scan_check(
    source: str,
    shots: ScanShots,
    column_times_gps_s: list[float],
    fit: RigidFit,
    cal: Calibration,
    fixes: GnssFixes,
    gnss: StaticGnss,
    a_ant: Float,
    rpy_station: Float,
    run_spans: list[tuple[float, float]],
    run_rpy: Float,
    run_names: list[str],
    warnings: list[str],
) -> StaticScanCheck:
    """Table 7.3 from a static scan (see :class:`StaticScanCheck`).

    Parameters
    ----------
    source : str
        The scan file's name, for the messages.
    shots : ScanShots
        The scan's shots (scanner frame).
    column_times_gps_s : list of float, s
        GPS time of the columns' headers (whole seconds), to find the AHRS run logged during it.
    fit, cal, fixes, gnss, a_ant, rpy_station, run_spans, run_rpy, run_names
        The station's fit, calibration, static GNSS and AHRS runs.
    warnings : list of str
        Receives what could not be done as asked.

    Raises
    ------
    EstimationError
        Fewer than 3 shots with a return.
    """
    ok = ~np.asarray(shots.is_zero, dtype=bool)
    if int(np.sum(ok)) < 3:
        raise EstimationError(
            f"{source}: {int(np.sum(ok))} shots with a return, at least 3 needed for table 7.3"
        )
    xyz = np.asarray(shots.xyz_s_m, dtype=np.float64)[ok]
    t_cols = list(column_times_gps_s)
    rpy = np.asarray(rpy_station, dtype=np.float64)
    att_src = "the station's attitude"
    r_ant = np.zeros(3)
    if t_cols:
        t0, t1 = min(t_cols), max(t_cols) + 1.0  # header times are whole seconds
        # the run logged during the scan, else the station's attitude (said so)
        hit = [k for k, (a, b) in enumerate(run_spans) if a - 1.0 <= t0 and t1 <= b + 1.0]
        if hit:
            rpy = np.asarray(run_rpy[hit[0]], dtype=np.float64)
            att_src = f"AHRS run {run_names[hit[0]]}"
        elif run_spans:
            warnings.append(
                f"{source}: no static AHRS run covers the scan ({t0:.0f}-{t1:.0f} GPS s); "
                "its GNSS/AHRS cloud uses the station's averaged attitude"
            )
        # static GNSS during the scan, about the station origin
        sel = (fixes.t_gps_s >= t0) & (fixes.t_gps_s <= t1) & np.isfinite(fixes.lat_rad)
        if np.any(sel):
            n, e, d = frames.geodetic2ned(
                fixes.lat_rad[sel],
                fixes.lon_rad[sel],
                fixes.h_m[sel],
                gnss.lat_rad,
                gnss.lon_rad,
                gnss.h_m,
            )
            r_ant = np.array([np.mean(n), np.mean(e), np.mean(d)])
    r_nav = r_ant - frames.rpy2dcm(rpy) @ a_ant
    station = xyz @ fit.rotation.T + fit.translation
    computed = scanner2nav(xyz, r_nav, rpy, cal)
    return StaticScanCheck(
        source=source,
        n_points=int(xyz.shape[0]),
        n_shots=len(shots),
        attitude_source=att_src,
        rpy_rad=rpy,
        nav_position_ned_m=r_nav,
        offset=cloud_offset(station, computed),
        sample_station_ned_m=station[:: max(1, station.shape[0] // 20000)].copy(),
        sample_computed_ned_m=computed[:: max(1, computed.shape[0] // 20000)].copy(),
    )
