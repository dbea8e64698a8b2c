"""Trajectory CSV, the contract of DESIGN.md section 7.

One header line, then one row per epoch, comma separated, columns exactly
:data:`TRAJECTORY_COLUMNS`: GPS time, WGS84 latitude/longitude (deg) and ellipsoidal height,
NED velocity, roll/pitch/yaw (deg, yaw in [-180, 180)), the one-sigma of the NED position and
of the angles, and ``cov_ne_m2``, the north-east position covariance (with ``sd_n_m`` and
``sd_e_m`` it gives the horizontal error ellipse). Unknown values (no velocity, no covariance:
e.g. a truth trajectory) are empty fields.

Digits: time 6 decimals (1 us), latitude/longitude 10 decimals of a degree (~0.01 mm),
height 4 decimals (0.1 mm), velocity 5 decimals, angles 8 decimals of a degree, sigmas 6
significant digits, ``cov_ne_m2`` 6 significant digits. The file holds no other correlation:
reading gives position covariances with only the north-east term off the diagonal (0 when
``cov_ne_m2`` is absent, from a file written before it), diagonal attitude covariances, NaN
everywhere when a sigma is empty.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap.errors import ParseError
from mobilemap.io.atomic import atomic_write_text
from mobilemap.io.csvtable import read_csv_table
from mobilemap.io.report import OnError, ReadResult, check_not_empty
from mobilemap.records import Trajectory

TRAJECTORY_COLUMNS: tuple[str, ...] = (
    "t_gps_s",
    "lat_deg",
    "lon_deg",
    "h_m",
    "vn_mps",
    "ve_mps",
    "vd_mps",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "sd_n_m",
    "sd_e_m",
    "sd_d_m",
    "sd_roll_deg",
    "sd_pitch_deg",
    "sd_yaw_deg",
    "cov_ne_m2",
)
#: columns a reader accepts as absent (files written before they existed)
OPTIONAL_COLUMNS: tuple[str, ...] = ("cov_ne_m2",)
# lat/lon to 1e-12 deg (0.1 um) and h to 1 um, so a truth trajectory keeps 1e-6 m
_FORMATS = (
    "%.6f",
    "%.12f",
    "%.12f",
    "%.6f",
    "%.5f",
    "%.5f",
    "%.5f",
    "%.8f",
    "%.8f",
    "%.8f",
    "%.6g",
    "%.6g",
    "%.6g",
    "%.6g",
    "%.6g",
    "%.6g",
    "%.6g",
)


def _yaw_deg(yaw_rad: np.ndarray) -> np.ndarray:
    deg = np.round(np.rad2deg(yaw_rad), 8)
    deg = np.mod(deg + 180.0, 360.0) - 180.0
    # rounding may land exactly on +180: fold it to -180
    return np.where(np.round(deg, 8) >= 180.0, deg - 360.0, deg)


def _diag_sd(cov: np.ndarray) -> np.ndarray:
    d = np.diagonal(cov, axis1=1, axis2=2)
    with np.errstate(invalid="ignore"):
        return np.sqrt(d)


def write_trajectory_csv(path: str | Path, traj: Trajectory) -> None:
    """Write a trajectory as the trajectory CSV of DESIGN.md section 7."""
    rpy_deg = np.rad2deg(traj.rpy_rad)
    cols = [
        traj.t_gps_s,
        np.rad2deg(traj.lat_rad),
        np.rad2deg(traj.lon_rad),
        traj.h_m,
        *traj.vel_ned_mps.T,
        rpy_deg[:, 0],
        rpy_deg[:, 1],
        _yaw_deg(traj.rpy_rad[:, 2]),
        *_diag_sd(traj.cov_pos_ned_m2).T,
        *np.rad2deg(_diag_sd(traj.cov_rpy_rad2)).T,
        traj.cov_pos_ned_m2[:, 0, 1],
    ]
    table = np.column_stack([np.asarray(c, dtype=np.float64) for c in cols])
    lines = [",".join(TRAJECTORY_COLUMNS)]
    if len(traj):
        # one ``%`` per row (each field as ``fmt % value``, as one ``%`` per value gives it);
        # the rows with a non-finite value then have those fields emptied
        row_fmt = ",".join(_FORMATS)
        body = [row_fmt % row for row in map(tuple, table.tolist())]
        finite = np.isfinite(table)
        for i in np.flatnonzero(~finite.all(axis=1)):
            fields = body[i].split(",")
            body[i] = ",".join(f if ok else "" for f, ok in zip(fields, finite[i], strict=True))
        lines.extend(body)
    atomic_write_text(path, "\n".join(lines) + "\n", encoding="ascii")


def read_trajectory_csv(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[Trajectory]:
    """Read a trajectory CSV (DESIGN.md section 7).

    Raises
    ------
    ParseError
        The header lacks one of :data:`TRAJECTORY_COLUMNS` other than
        :data:`OPTIONAL_COLUMNS` (extra columns are allowed and listed in
        ``report.extra["extra_columns"]``).
    """
    path = Path(path)
    check_not_empty(path.stat().st_size, path, "a trajectory CSV")
    with open(path, encoding="utf-8") as fh:
        first = fh.readline().strip().lstrip("\ufeff")
    names = [c.strip() for c in first.split(",")]
    missing = [c for c in TRAJECTORY_COLUMNS if c not in names and c not in OPTIONAL_COLUMNS]
    if missing:
        raise ParseError(
            f"header {first!r} lacks columns {missing}; expected {','.join(TRAJECTORY_COLUMNS)}",
            source=path,
            line=1,
        )
    res = read_csv_table(
        path,
        {c: c for c in TRAJECTORY_COLUMNS if c in names},
        delimiter=",",
        comment=None,
        header=True,
        on_error=on_error,
    )
    d, report = res.data, res.report
    report.format = "trajectory-csv"
    report.extra["extra_columns"] = [c for c in names if c not in TRAJECTORY_COLUMNS]
    n = len(d["t_gps_s"])

    def cov(keys: tuple[str, str, str], to_si: float) -> np.ndarray:
        sd = np.column_stack([d[k] for k in keys]) * to_si
        out = np.zeros((n, 3, 3))
        idx = np.arange(3)
        out[:, idx, idx] = sd**2
        out[~np.all(np.isfinite(sd), axis=1)] = np.nan
        return out

    deg = np.pi / 180.0
    cov_pos = cov(("sd_n_m", "sd_e_m", "sd_d_m"), 1.0)
    if "cov_ne_m2" in d:
        # an empty cov_ne_m2 beside known sigmas is unknown: the whole matrix becomes NaN
        ne = d["cov_ne_m2"]
        cov_pos[:, 0, 1] = ne
        cov_pos[:, 1, 0] = ne
        cov_pos[~np.isfinite(ne)] = np.nan
    traj = Trajectory(
        t_gps_s=d["t_gps_s"],
        lat_rad=np.deg2rad(d["lat_deg"]),
        lon_rad=np.deg2rad(d["lon_deg"]),
        h_m=d["h_m"],
        vel_ned_mps=np.column_stack([d["vn_mps"], d["ve_mps"], d["vd_mps"]]),
        rpy_rad=np.deg2rad(np.column_stack([d["roll_deg"], d["pitch_deg"], d["yaw_deg"]])),
        cov_pos_ned_m2=cov_pos,
        cov_rpy_rad2=cov(("sd_roll_deg", "sd_pitch_deg", "sd_yaw_deg"), deg),
        method=path.stem.removeprefix("trajectory-") if path.stem.startswith("trajectory-") else "",
    )
    return ReadResult(traj, report)


__all__ = ["OPTIONAL_COLUMNS", "TRAJECTORY_COLUMNS", "read_trajectory_csv", "write_trajectory_csv"]
