"""The static validation scan of thesis 7.4.1 (table 7.3), simulated.

At the calibration station, after the targets, the scanner scans an object while the AHRS and the
GNSS keep logging. The scanner software gives the scan in its own frame (origin and bearing zero);
the same shots are then georeferenced twice: with the station (target fit) and with GNSS/AHRS and
the calibration (eq. 7.10); the rigid offset between the two is table 7.3.

The scan is a window of the facades on the station's right (where the targets are), columns at a
coarser horizontal step than in mobile mode (a static scan must sweep the window itself), no
pauses. It runs inside one of the static AHRS runs, so the pipeline can find the AHRS log that
covers it from the column times in the GX headers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from mobilemap.records import Calibration, Motion
from mobilemap.sim.scanner import simulate_scanner
from mobilemap.sim.scenario import Scenario
from mobilemap.sim.scene import Scene

__all__ = ["STATIC_SCAN_H_STEP_DEG", "simulate_static_scan"]

#: Horizontal step between columns of the static window scan, deg.
STATIC_SCAN_H_STEP_DEG = 0.25


def simulate_static_scan(
    path: str | Path,
    scenario: Scenario,
    motion: Motion,
    scene: Scene,
    calibration: Calibration,
    rng: np.random.Generator,
    *,
    t_start_gps_s: float,
    duration_s: float = 20.0,
) -> dict[str, int | float]:
    """Scan a window from the static station and write it as one GX file.

    Parameters
    ----------
    path : path
        The GX file to write (``raw/static_scan.bin``).
    scenario, motion, scene, calibration
        The station's scenario, (static) motion, scene and true calibration.
    rng : numpy Generator
    t_start_gps_s : float
        Start of the scan, GPS s (inside the AHRS run that logs during the scan).
    duration_s : float
        Length of the scan, s.

    Returns
    -------
    dict
        ``shots``, ``returns`` (non-zero shots), ``columns``, ``t_start_gps_s``, ``t_end_gps_s``.
    """
    from mobilemap.io.gx import write_gx
    from mobilemap.timebase import gps2datetime

    cfg = dataclasses.replace(
        scenario.scanner,
        h_step_deg=STATIC_SCAN_H_STEP_DEG,
        h_start_deg=80.0,  # the targets' side (+90 deg, to the right of the body)
        pauses_per_hour=0.0,
    )
    sc = dataclasses.replace(scenario, scanner=cfg)
    t_end = t_start_gps_s + duration_s
    scan = simulate_scanner(
        sc, motion, scene, calibration, rng, t_start_gps_s=t_start_gps_s, t_end_gps_s=t_end
    )
    rec = scan.recorded
    if rec is None:
        raise ValueError("the simulated scan kept no recorded shots")
    col_start = scan.t_gps_s[:: scan.shots_per_column]
    dts = [gps2datetime(float(t)).replace(microsecond=0, tzinfo=None) for t in col_start]
    write_gx(Path(path), rec, file_index=0, scan_datetime=dts, text="static validation scan")
    return {
        "shots": len(rec),
        "returns": int(np.sum(~rec.is_zero)),
        "columns": int(col_start.size),
        "t_start_gps_s": float(scan.t_gps_s[0]),
        "t_end_gps_s": float(scan.t_gps_s[-1]),
    }
