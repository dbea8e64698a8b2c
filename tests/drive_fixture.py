"""The real car drive (../shared/realdata/gnss-imu-drive) as filter inputs, and its outage score.

Does what ``../shared/checks/08-trajectory.py make`` does, in memory: the RTKLIB solution with
the epochs of the data authors' outage schedule removed (11 windows of 15 s, one every 45 s, the
first 40 s after the first GNSS epoch; a window is ``[s, s + 15)``), the IMU rotated to the
vehicle body with the mounting of the check, and the antenna lever arm. The score mirrors that
script's ``score``: per window the largest horizontal distance of the antenna (moved from the IMU
with the trajectory's attitude) to the ORIGINAL RTK-fixed epochs inside it, RMS and max over the
windows, and the share of those epochs inside the 95 % horizontal ellipse.

Used by the drive tests and by ``benchmarks/drive_outages.py``-style experiments; not part of the
package (it reads files).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mobilemap import frames
from mobilemap.io.rtklib import read_imu_csv_rtklib, read_rtklib_pos
from mobilemap.records import FixQuality, GnssFixes, ImuSamples, Trajectory

try:  # tests/ on sys.path (pytest rootdir conftest) or run from tests/
    from realdata import REAL
except ImportError:  # pragma: no cover - imported from elsewhere
    from tests.realdata import REAL  # type: ignore[no-redef]

DRIVE = REAL / "gnss-imu-drive"
MOUNTING_RPY_DEG = (-179.36394952, 6.76028246, -174.61243248)
LEVER_ARM_B_M = (0.0, -0.05, 0.0)
SCHEDULE = (11, 15.0, 45.0, 40.0)  # n, length, every, first (s)
# the reader stamps the IMU 0.138 s after the tag opens; the data authors add -0.125 s in their
# base, and the IMU yaw rate still lags the GNSS course rate by 0.12-0.14 s (issue 11): in total
# about -0.255 s (the best drive scores: -0.13 alone leaves 0.54 m of smoothed drift)
IMU_TIME_OFFSET_S = -0.255
CHI2_2D_95 = 5.991464547107979


@dataclass(frozen=True)
class Drive:
    """Inputs of the filter for the drive: all fixes, the fixes kept, the IMU in body axes."""

    gnss_all: GnssFixes
    gnss: GnssFixes
    imu: ImuSamples
    windows_s: list[tuple[float, float]]


def outage_windows(t0_s: float, schedule: tuple[int, float, float, float] = SCHEDULE) -> list:
    """Windows ``[s, s + length)`` in GPS seconds (rounded to ms like the check)."""
    n, length, every, first = schedule
    t0_ms = int(round(t0_s * 1000))
    out = []
    for k in range(int(n)):
        s = t0_ms + int(round(1000 * (first + k * every)))
        out.append((s / 1000.0, (s + int(round(1000 * length))) / 1000.0))
    return out


def _in_windows(t: np.ndarray, win: list) -> np.ndarray:
    m = np.zeros(t.shape, bool)
    for s, e in win:
        ms = np.round(t * 1000)
        m |= (ms >= round(s * 1000)) & (ms < round(e * 1000))
    return m


def imu_to_body(imu: ImuSamples, rpy_deg: tuple[float, float, float]) -> ImuSamples:
    """``v_body = R v_imu`` with ``R = Rz Ry Rx`` (frames), like ``pipeline.trajectory_step``."""
    r = frames.rpy2dcm(np.deg2rad(np.asarray(rpy_deg, float)))
    return dataclasses.replace(
        imu,
        gyro_radps=imu.gyro_radps @ r.T,
        accel_mps2=imu.accel_mps2 @ r.T,
        mag_gauss=imu.mag_gauss @ r.T,
    )


@lru_cache(maxsize=4)
def load_drive(
    time_offset_s: float = IMU_TIME_OFFSET_S,
    schedule: tuple[int, float, float, float] | None = SCHEDULE,
) -> Drive:
    """The drive with the outage schedule removed (``schedule=None``: nothing removed)."""
    g_all = read_rtklib_pos(DRIVE / "gnss_1934_sf.pos").data
    win = outage_windows(float(g_all.t_gps_s[0]), schedule) if schedule else []
    g = g_all.select(~_in_windows(g_all.t_gps_s, win))
    imu = read_imu_csv_rtklib(DRIVE / "imu_1934.csv", time_offset_s=time_offset_s).data
    return Drive(g_all, g, imu_to_body(imu, MOUNTING_RPY_DEG), win)


def _antenna_ne(traj: Trajectory, t_s: np.ndarray, lat: np.ndarray, lon: np.ndarray):
    """Antenna minus reference, north/east (m), and sd_n, sd_e, cov_ne at ``t_s``."""
    d = frames.rpy2dcm(traj.rpy_rad) @ np.asarray(LEVER_ARM_B_M, float)
    m, n = frames.radii_of_curvature(traj.lat_rad)
    lat_a = traj.lat_rad + d[:, 0] / (m + traj.h_m)
    lon_a = traj.lon_rad + d[:, 1] / ((n + traj.h_m) * np.cos(traj.lat_rad))
    t = traj.t_gps_s
    la, lo, h = np.interp(t_s, t, lat_a), np.interp(t_s, t, lon_a), np.interp(t_s, t, traj.h_m)
    mr, nr = frames.radii_of_curvature(lat)
    dn = (la - lat) * (mr + h)
    de = (lo - lon) * (nr + h) * np.cos(lat)
    c = traj.cov_pos_ned_m2
    return (
        dn,
        de,
        np.interp(t_s, t, c[:, 0, 0]),
        np.interp(t_s, t, c[:, 1, 1]),
        np.interp(t_s, t, c[:, 0, 1]),
    )


def score_drive(traj: Trajectory, drive: Drive, *, full_cov: bool = False) -> dict:
    """Scores of 08-trajectory.py on a trajectory (diagonal ellipse unless ``full_cov``)."""
    g = drive.gnss_all
    fixed = g.quality == int(FixQuality.RTK_FIXED)
    t = g.t_gps_s
    span = (traj.t_gps_s[0], traj.t_gps_s[-1])
    per, d2_all = [], []
    for s, e in drive.windows_s:
        sel = fixed & _in_windows(t, [(s, e)])
        if not sel.any():
            continue
        dn, de, vn, ve, cne = _antenna_ne(traj, t[sel], g.lat_rad[sel], g.lon_rad[sel])
        hd = np.hypot(dn, de)
        cov = (t[sel] >= span[0]) & (t[sel] <= span[1])
        hd[~cov] = np.inf
        per.append(float(hd.max()))
        if not full_cov:
            cne = np.zeros_like(cne)
        d2 = (ve * dn**2 - 2 * cne * dn * de + vn * de**2) / (vn * ve - cne**2)
        d2[~cov] = np.inf
        d2_all.append(d2)
    mx = np.array(per)
    d2 = np.concatenate(d2_all)
    sel = fixed & ~_in_windows(t, drive.windows_s) & (t >= span[0]) & (t <= span[1])
    dn, de, *_ = _antenna_ne(traj, t[sel], g.lat_rad[sel], g.lon_rad[sel])
    return {
        "per_window_max_m": [round(p, 3) for p in per],
        "rms_m": float(np.sqrt(np.mean(mx**2))),
        "max_m": float(mx.max()),
        "coverage95": float(np.mean(d2 <= CHI2_2D_95)),
        "mean_d2_per_dof": float(np.mean(d2) / 2),
        "outside_rms_m": float(np.sqrt(np.mean(dn**2 + de**2))),
    }
