"""Georeferencing and uncertainty throughput on >= 5 M synthetic shots.

Prints ``<name> <value> <unit>`` lines: georef_throughput (eq. 7.14, Mpts/s), uncertainty_throughput
(full-Jacobian covariance, Mpts/s) and georef_peak_mem (peak traced numpy memory of
:func:`mobilemap.georef.georeference_cloud` over its inputs, MB; it includes the output cloud,
which grows with the points: ~120 bytes a point, the rest is bounded by the chunk).
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from mobilemap import frames
from mobilemap.georef import georeference_cloud
from mobilemap.georef.direct import georeference_rows
from mobilemap.georef.interpolate import traj_table
from mobilemap.georef.uncertainty import ScannerErrorModel, propagate_rows
from mobilemap.records import Calibration, ScanShots, Trajectory

N_POINTS = 5_000_000


def _inputs(n: int) -> tuple[ScanShots, Trajectory, Calibration]:
    rng = np.random.default_rng(0)
    dur = n / 5000.0  # the GX shoots ~5 kHz
    tt = 1.4e9 + np.arange(0.0, dur + 1.0, 0.05)
    m = tt.size
    tau = tt - tt[0]
    yaw = frames.wrap_angle(0.02 * tau)
    lat, lon, h = frames.ned2geodetic(
        1.5 * tau * np.cos(yaw), 1.5 * tau * np.sin(yaw), 0.0 * tau, 0.85, 0.13, 150.0
    )
    traj = Trajectory(
        t_gps_s=tt,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        vel_ned_mps=np.stack([1.5 * np.cos(yaw), 1.5 * np.sin(yaw), np.zeros(m)], axis=-1),
        rpy_rad=np.stack([0.02 * np.sin(tau), 0.01 * np.cos(tau), yaw], axis=-1),
        cov_pos_ned_m2=np.broadcast_to(np.diag([4e-4, 4e-4, 1e-3]), (m, 3, 3)).copy(),
        cov_rpy_rad2=np.broadcast_to(np.diag([3e-5, 3e-5, 3e-4]), (m, 3, 3)).copy(),
    )
    t = np.sort(rng.uniform(tt[0] + 0.5, tt[-1] - 0.5, n))
    r = rng.uniform(2.0, 60.0, n)
    ha = rng.uniform(-np.pi, np.pi, n)
    va = rng.uniform(-0.35, 0.66, n)
    zero = rng.random(n) < 0.1
    r[zero] = 0.0
    shots = ScanShots(
        shot_id=np.arange(n),
        column_id=(np.arange(n) // 500).astype(np.uint32),
        xyz_s_m=frames.spherical2scanner(r, ha, va),
        h_angle_rad=ha,
        v_angle_rad=va,
        range_m=r,
        intensity=np.zeros(n, dtype=np.uint8),
        t_gps_s=t,
        sd_t_s=np.full(n, 0.003),
    )
    cal = Calibration(
        boresight_rad=(np.pi, 0.001, 0.002),
        sd_boresight_rad=(1e-4, 1e-4, 1e-4),
        lever_arm_m=(0.3, 0.2, -0.5),
        sd_lever_arm_m=(0.001, 0.001, 0.001),
    )
    return shots, traj, cal


def run() -> list[tuple[str, float, str]]:
    shots, traj, cal = _inputs(N_POINTS)
    tab = traj_table(traj)
    n = len(shots)
    warm = slice(0, 1000)
    georeference_rows(tab, shots.t_gps_s[warm], shots.xyz_s_m[warm], cal)
    args = (shots.range_m, shots.h_angle_rad, shots.v_angle_rad, shots.sd_t_s)
    propagate_rows(tab, shots.t_gps_s[warm], *(a[warm] for a in args), cal)
    t0 = time.perf_counter()
    georeference_rows(tab, shots.t_gps_s, shots.xyz_s_m, cal)
    t1 = time.perf_counter()
    propagate_rows(tab, shots.t_gps_s, *args, cal, ScannerErrorModel())
    t2 = time.perf_counter()
    tracemalloc.start()
    cloud, _ = georeference_cloud(shots, traj, cal, crs="EPSG:2154", chunk_size=1_000_000)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del cloud
    return [
        ("georef_throughput", n / (t1 - t0) / 1e6, "Mpts/s"),
        ("uncertainty_throughput", n / (t2 - t1) / 1e6, "Mpts/s"),
        ("georef_peak_mem", peak / 1e6, "MB"),
    ]


if __name__ == "__main__":
    for name, value, unit in run():
        print(f"{name} {value:.3f} {unit}")
