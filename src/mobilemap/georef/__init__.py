"""Direct georeferencing with per-point uncertainty: the product of mobilemap (thesis 7.6-7.7,
8.2, 9.4).

:func:`georeference_cloud` is the one call of the pipeline: time-stamped shots + trajectory +
calibration -> :class:`~mobilemap.records.Cloud` in the output frame, with every point's
covariance, ``sigma_3d`` (eq. 9.21), column id and zero-neighbour flag, and a
:class:`GeorefReport`. The parts:

- :mod:`.interpolate` pose at the shot times (Hermite or linear position, slerp attitude),
- :mod:`.direct` eq. 7.14 in a compiled loop, chunked,
- :mod:`.uncertainty` first-order propagation through the full Jacobian, each source's share,
- :mod:`.kernel` the compiled, parallel pass of both, to ECEF or through
- :mod:`.frame_table` the output frame fitted per track segment (no per-point pyproj call),
- :mod:`.neighbours` zero-point neighbours, profiles, horizontal resolution (eq. 8.18),
- :mod:`.output` projected / geographic / ECEF / local ENU, convergence-rotated covariances,
- :mod:`.chunks` the same cloud by time chunks that carry their trajectory segment (bounded
  memory, other processes or machines: ``mobilemap run --workers``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mobilemap.errors import ValidationError
from mobilemap.georef import passes
from mobilemap.georef.direct import (
    DirectResult,
    ProgressFn,
    georeference,
    georeference_rows,
    select_shots,
)
from mobilemap.georef.frame_table import FrameTable, frame_table
from mobilemap.georef.interpolate import Pose, PositionMethod, pose_at, traj_table
from mobilemap.georef.neighbours import Resolution, horizontal_resolution, zero_neighbours
from mobilemap.georef.output import OutputFrame, ecef2output, resolve_output
from mobilemap.georef.uncertainty import (
    SHARE_NAMES,
    ScannerErrorModel,
    propagate_rows,
    scan_errors,
    sigma_3d,
)
from mobilemap.records import Calibration, Cloud, ScanShots, Trajectory

__all__ = [
    "SHARE_NAMES",
    "DirectResult",
    "FrameTable",
    "GeorefReport",
    "OutputFrame",
    "Pose",
    "Resolution",
    "ScannerErrorModel",
    "ecef2output",
    "frame_table",
    "georeference",
    "georeference_cloud",
    "horizontal_resolution",
    "pose_at",
    "propagate_rows",
    "resolve_output",
    "sigma_3d",
    "zero_neighbours",
]


@dataclass(frozen=True, eq=False)
class GeorefReport:
    """What :func:`georeference_cloud` did.

    Attributes
    ----------
    n_shots, n_zero, n_points : shots given, zero shots among them, points written.
    n_untimed, n_outside : shots with a return not georeferenced (no time / outside the
        trajectory span), listed by ``skipped_shot_id``.
    n_zero_neighbour : points next to a zero shot in their profile.
    n_sd_t_fallback : points whose ``sd_t_s`` was NaN, given ``cal.sd_scanner_latency_s``.
    n_columns : profiles among the points.
    resolution : eq. 8.18.
    method : position interpolation used.
    frame : the output frame.
    elapsed_s : seconds per stage ("georeference", "uncertainty", "output", "total"); in the fused
        pass "georeference" is the whole compiled pass (coordinates, covariances, output frame)
        and "output" the fit of the frame table.
    shares : {name: (P,) m} each source's share when asked for, else empty.
    skipped_shot_id : (K,) shot ids with a return that are not in the cloud.
    """

    n_shots: int
    n_zero: int
    n_points: int
    n_untimed: int
    n_outside: int
    n_zero_neighbour: int
    n_sd_t_fallback: int
    n_columns: int
    resolution: Resolution
    method: str
    frame: OutputFrame
    elapsed_s: dict[str, float] = field(default_factory=dict)
    shares: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    skipped_shot_id: NDArray[np.uint64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.uint64)
    )

    def summary(self) -> str:
        r = self.resolution
        return (
            f"{self.n_points} points from {self.n_shots} shots ({self.n_zero} zero, "
            f"{self.n_untimed} untimed, {self.n_outside} outside the trajectory); "
            f"{self.n_zero_neighbour} zero-point neighbours; {self.n_columns} profiles; "
            f"horizontal resolution {r.r_h_m:.3f} m ({r.mean_speed_mps:.2f} m/s, "
            f"{r.profiles_per_s:.2f} profiles/s); {self.elapsed_s.get('total', 0.0):.2f} s"
        )


def georeference_cloud(
    shots: ScanShots,
    traj: Trajectory,
    cal: Calibration,
    *,
    crs: str | OutputFrame,
    height: Literal["ellipsoidal", "orthometric"] = "ellipsoidal",
    scanner_errors: ScannerErrorModel | None = None,
    shares: bool = False,
    method: PositionMethod = "hermite",
    missing_cov: Literal["nan", "zero"] = "nan",
    chunk_size: int = 1_000_000,
    progress: ProgressFn | None = None,
) -> tuple[Cloud, GeorefReport]:
    """Georeference the shots and propagate their uncertainty into the output frame.

    Parameters
    ----------
    shots : ScanShots
        Time-stamped (``t_gps_s`` final: the latency is already removed by the
        synchronisation stage), ``sd_t_s`` the time sigma (NaN: ``cal.sd_scanner_latency_s``).
    traj : Trajectory
        Navigation-centre pose with covariances.
    cal : Calibration
        Boresight, lever arm and their sigmas.
    crs : str or OutputFrame
        As in ``project.toml`` (``"EPSG:2154"`` = Lambert-93 with ellipsoidal heights,
        ``"EPSG:4978"``/``"ecef"``), or an :class:`OutputFrame` (e.g. ``OutputFrame.enu(...)``).
    height : {"ellipsoidal", "orthometric"}
        For a CRS string; orthometric needs a compound CRS and its geoid grid.
    scanner_errors : ScannerErrorModel, optional
        Default: the thesis' GX values.
    shares : bool
        Also compute each source's share (:data:`SHARE_NAMES`), in ``report.shares``.
    method : {"hermite", "linear"}
        Position interpolation.
    missing_cov : {"nan", "zero"}
        Unknown trajectory covariance gives NaN covariances, or counts as zero.
    chunk_size : int
        Points per block: bounds the temporary memory.
    progress : callable(stage: str, fraction: float), optional

    Returns
    -------
    cloud : Cloud
        One point per shot with a return inside the trajectory span, in shot order.
    report : GeorefReport

    Raises
    ------
    ConfigError
        Output frame problems (unknown CRS, orthometric height without geoid).
    ValidationError
        Bad inputs (chunk size, shapes).
    """
    if chunk_size < 1:
        raise ValidationError(f"chunk_size: expected a positive integer, got {chunk_size}")
    t_all = time.perf_counter()
    frame = resolve_output(crs, height)
    index, counts = select_shots(shots, traj)
    table = traj_table(traj, method)
    zn_all = zero_neighbours(shots.shot_id, shots.column_id, shots.is_zero)
    n = index.size
    xyz = np.empty((n, 3))
    cov6 = np.empty((n, 6))
    share_arr = np.empty((n, len(SHARE_NAMES))) if shares else None
    sd_t = shots.sd_t_s[index]
    fallback = ~np.isfinite(sd_t)
    sd_t = np.where(fallback, cal.sd_scanner_latency_s, sd_t)
    el = {"georeference": 0.0, "uncertainty": 0.0, "output": 0.0}
    se = scanner_errors if scanner_errors is not None else ScannerErrorModel()
    t0 = time.perf_counter()
    ftab = frame_table(table, frame)
    el["output"] += time.perf_counter() - t0
    # one fused pass to the output frame (ECEF needs no table; orthometric heights or a frame
    # the polynomials do not fit take the exact per-point path)
    fused = ftab is not None or frame.kind == "ecef"
    for a in range(0, n, chunk_size):
        sel = index[a : a + chunk_size]
        sl = slice(a, a + sel.size)
        t = shots.t_gps_s[sel]
        t0 = time.perf_counter()
        if fused:
            xyz[sl], cov6[sl], sh = passes.run(
                table,
                t,
                cal=cal,
                xyz_s_m=shots.xyz_s_m[sel],
                range_m=shots.range_m[sel],
                h_angle_rad=shots.h_angle_rad[sel],
                v_angle_rad=shots.v_angle_rad[sel],
                sd_t_s=sd_t[sl],
                scan_err=scan_errors(se),
                ftab=ftab,
                want_cov=True,
                want_share=shares,
                nan_as_zero=missing_cov == "zero",
            )
            if share_arr is not None:
                share_arr[sl] = sh
            el["georeference"] += time.perf_counter() - t0
        else:
            pe = georeference_rows(table, t, shots.xyz_s_m[sel], cal)
            t1 = time.perf_counter()
            ce, shp = propagate_rows(
                table,
                t,
                shots.range_m[sel],
                shots.h_angle_rad[sel],
                shots.v_angle_rad[sel],
                sd_t[sl],
                cal,
                se,
                shares=shares,
                missing_cov=missing_cov,
            )
            t2 = time.perf_counter()
            xyz[sl], co = ecef2output(pe, ce, frame)
            assert co is not None
            cov6[sl] = co
            if share_arr is not None and shp is not None:
                share_arr[sl] = shp
            el["georeference"] += t1 - t0
            el["uncertainty"] += t2 - t1
            el["output"] += time.perf_counter() - t2
        if progress is not None:
            progress("georeference", min(1.0, (a + sel.size) / max(n, 1)))
    zn = zn_all[index]
    cloud = Cloud(
        xyz_m=xyz,
        t_gps_s=shots.t_gps_s[index],
        shot_id=shots.shot_id[index],
        column_id=shots.column_id[index],
        intensity=shots.intensity[index].astype(np.uint16),
        cov6_m2=cov6,
        sigma_3d_m=sigma_3d(cov6),
        zero_neighbour=zn.astype(np.uint8),
        crs_wkt=frame.wkt(),
    )
    skipped = np.setdiff1d(np.flatnonzero(~shots.is_zero), index, assume_unique=True)
    el["total"] = time.perf_counter() - t_all
    report = GeorefReport(
        n_shots=counts["n_shots"],
        n_zero=counts["n_zero"],
        n_points=int(n),
        n_untimed=counts["n_untimed"],
        n_outside=counts["n_outside"],
        n_zero_neighbour=int(zn.sum()),
        n_sd_t_fallback=int(fallback.sum()),
        n_columns=int(np.unique(cloud.column_id).size),
        resolution=horizontal_resolution(shots, traj),
        method=method,
        frame=frame,
        elapsed_s=el,
        shares=(
            {name: share_arr[:, k] for k, name in enumerate(SHARE_NAMES)}
            if share_arr is not None
            else {}
        ),
        skipped_shot_id=shots.shot_id[skipped],
    )
    return cloud, report
