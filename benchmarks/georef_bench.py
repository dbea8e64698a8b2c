"""Georeferencing throughput (eq. 7.14 to the output CRS, with and without covariance) and the
memory of a 100 M point cloud streamed to one LAZ file.

Prints ``<name> <value> <unit>`` lines:

- ``georef_rate`` Mpts/s, one core (``numba.set_num_threads(1)``): time-stamped shots ->
  coordinates in Lambert-93 (EPSG:2154, ellipsoidal height) by :func:`mobilemap.georef.passes.run`
  once the per-trajectory tables are built; ``georef_tables_s``: building those tables
  (:func:`~mobilemap.georef.interpolate.traj_table`, :func:`~mobilemap.georef.frame_table`),
  a cost per trajectory, not per point;
- ``georef_cov_rate`` Mpts/s, one core: the same plus each point's full covariance in the
  output frame;
- ``georef_rate_all_cores`` Mpts/s: ``georef_rate`` on every core numba has;
- ``numpy_georef_rate`` Mpts/s: the same product by a plain numpy/scipy/pyproj implementation
  of eq. 7.14 (:func:`numpy_georef`), the baseline; ``numpy_max_diff`` m, its largest distance
  to the kernel's coordinates;
- ``georef_cloud_rate`` Mpts/s: :func:`mobilemap.georef.georeference_cloud` (covariances,
  zero-shot neighbours, resolution, the Cloud), all cores;
- ``stream_peak_rss`` GB: peak resident memory of a fresh process that simulates ``--stream``
  points (default 100 M) in chunks, georeferences them with covariance and streams them to ONE
  LAZ file with :class:`mobilemap.io.las.LasChunkWriter` (laspy's chunked writer, lazrs);
  ``stream_wall`` / ``stream_cpu`` s and ``stream_rate`` Mpts/s for that run.

``--points N`` the shots of the rate figures (default 5 M); ``--stream N`` the streamed points
(0: skip). The machine may be shared: CPU time is printed next to the wall times.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from mobilemap import frames
from mobilemap.records import Calibration, ScanShots, Trajectory

CRS = "EPSG:2154"
SHOT_RATE_HZ = 5000.0  # the Trimble GX shoots ~5 kHz
TRAJ_RATE_HZ = 20.0


def trajectory(duration_s: float, t0: float = 1.4e9) -> Trajectory:
    """A car on a slow circle near Paris, 20 Hz, with constant covariances."""
    tt = t0 + np.arange(0.0, duration_s + 1.0, 1.0 / TRAJ_RATE_HZ)
    m = tt.size
    tau = tt - tt[0]
    yaw = frames.wrap_angle(0.02 * tau)
    north = 75.0 * np.sin(0.02 * tau)  # 1.5 m/s on a circle of 75 m
    east = 75.0 * (1.0 - np.cos(0.02 * tau))
    lat, lon, h = frames.ned2geodetic(north, east, 0.0 * tau, 0.85, 0.04, 150.0)
    return Trajectory(
        t_gps_s=tt,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        vel_ned_mps=np.stack([1.5 * np.cos(yaw), 1.5 * np.sin(yaw), np.zeros(m)], axis=-1),
        rpy_rad=np.stack([0.02 * np.sin(tau), 0.01 * np.cos(tau), yaw], axis=-1),
        cov_pos_ned_m2=np.broadcast_to(np.diag([4e-4, 4e-4, 1e-3]), (m, 3, 3)).copy(),
        cov_rpy_rad2=np.broadcast_to(np.diag([3e-5, 3e-5, 3e-4]), (m, 3, 3)).copy(),
    )


def shots(n: int, t_start: float, rng: np.random.Generator, first_id: int = 0) -> ScanShots:
    """``n`` time-ordered shots from ``t_start`` at the scanner rate, 10 % zero shots."""
    t = t_start + np.arange(n) / SHOT_RATE_HZ
    r = rng.uniform(2.0, 60.0, n)
    ha = rng.uniform(-np.pi, np.pi, n)
    va = rng.uniform(-0.35, 0.66, n)
    r[rng.random(n) < 0.1] = 0.0
    ids = first_id + np.arange(n)
    return ScanShots(
        shot_id=ids.astype(np.uint64),
        column_id=(ids // 500).astype(np.uint32),
        xyz_s_m=frames.spherical2scanner(r, ha, va),
        h_angle_rad=ha,
        v_angle_rad=va,
        range_m=r,
        intensity=np.zeros(n, dtype=np.uint8),
        t_gps_s=t,
        sd_t_s=np.full(n, 0.003),
    )


CAL = Calibration(
    boresight_rad=(np.pi, 0.001, 0.002),
    sd_boresight_rad=(1e-4, 1e-4, 1e-4),
    lever_arm_m=(0.3, 0.2, -0.5),
    sd_lever_arm_m=(0.001, 0.001, 0.001),
)


def numpy_georef(s: ScanShots, traj: Trajectory, cal: Calibration, crs: str) -> np.ndarray:
    """Eq. 7.14 as a user would write it with numpy, scipy and pyproj: (M, 3) in ``crs``.

    Linear position (lat, lon, h) and slerp attitude between the bracketing epochs, the lever arm
    and boresight, NED -> ECEF at the navigation centre, then pyproj ECEF -> ``crs``.
    """
    import pyproj
    from scipy.spatial.transform import Rotation, Slerp

    t = s.t_gps_s
    tt = traj.t_gps_s
    i = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.size - 2)
    w = (t - tt[i]) / (tt[i + 1] - tt[i])
    lat = traj.lat_rad[i] + w * (traj.lat_rad[i + 1] - traj.lat_rad[i])
    lon = traj.lon_rad[i] + w * (traj.lon_rad[i + 1] - traj.lon_rad[i])
    h = traj.h_m[i] + w * (traj.h_m[i + 1] - traj.h_m[i])
    rpy = traj.rpy_rad
    rot = Rotation.from_euler("ZYX", np.c_[rpy[:, 2], rpy[:, 1], rpy[:, 0]])
    r_bn = Slerp(tt, rot)(t)
    r_sb = Rotation.from_matrix(frames.boresight2dcm(*cal.boresight_rad))
    l_b = r_sb.apply(s.xyz_s_m) + np.asarray(cal.lever_arm_m)
    l_n = r_bn.apply(l_b)
    x, y, z = frames.geodetic2ecef(lat, lon, h)
    r_ne = np.swapaxes(frames.dcm_ecef2ned(lat, lon), -1, -2)
    p = np.c_[x, y, z] + np.einsum("nij,nj->ni", r_ne, l_n)
    tr = pyproj.Transformer.from_crs("EPSG:4978", pyproj.CRS(crs).to_3d(), always_xy=True)
    e, n, u = tr.transform(p[:, 0], p[:, 1], p[:, 2])
    return np.c_[e, n, u]


def _timed(fn, *args, **kw):  # type: ignore[no-untyped-def]
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0, time.process_time() - c0


def rates(n: int) -> list[tuple[str, float, str]]:
    from mobilemap.georef import FrameTable, frame_table, georeference_cloud, passes, resolve_output
    from mobilemap.georef.interpolate import TrajTable, traj_table
    from mobilemap.georef.uncertainty import ScannerErrorModel, scan_errors

    rng = np.random.default_rng(0)
    traj = trajectory(n / SHOT_RATE_HZ + 2.0)
    s = shots(n, traj.t_gps_s[0] + 0.5, rng)
    keep = ~s.is_zero
    frame = resolve_output(CRS)
    se = scan_errors(ScannerErrorModel())
    cols = {
        "xyz_s_m": s.xyz_s_m[keep],
        "range_m": s.range_m[keep],
        "h_angle_rad": s.h_angle_rad[keep],
        "v_angle_rad": s.v_angle_rad[keep],
        "sd_t_s": s.sd_t_s[keep],
    }
    t = s.t_gps_s[keep]
    npts = t.size

    def tables() -> tuple[TrajTable, FrameTable]:
        tab = traj_table(traj)
        ftab = frame_table(tab, frame)
        assert ftab is not None
        return tab, ftab

    def georef(cov: bool) -> np.ndarray:
        xyz, _, _ = passes.run(tab, t, cal=CAL, scan_err=se, ftab=ftab, want_cov=cov, **cols)
        return xyz

    out: list[tuple[str, float, str]] = []
    all_threads = numba.config.NUMBA_NUM_THREADS
    tables()  # imports, pyproj objects
    (tab, ftab), wall, cpu = _timed(tables)
    out += [("georef_tables_s", wall, "s"), ("georef_tables_cpu", cpu, "s")]
    out.append(("traj_epochs", float(len(traj)), "epochs"))
    out.append(("frame_segments", float(ftab.xb.shape[0]), "segments"))
    georef(True)  # compile / load the cache
    numba.set_num_threads(1)
    xyz, wall, cpu = _timed(georef, False)
    out += [("georef_rate", npts / wall / 1e6, "Mpts/s"), ("georef_cpu", cpu, "s")]
    _, wall, cpu = _timed(georef, True)
    out += [("georef_cov_rate", npts / wall / 1e6, "Mpts/s"), ("georef_cov_cpu", cpu, "s")]
    numba.set_num_threads(all_threads)
    _, wall, cpu = _timed(georef, False)
    out += [("georef_rate_all_cores", npts / wall / 1e6, "Mpts/s"), ("georef_all_cpu", cpu, "s")]
    out.append(("georef_threads", float(all_threads), "threads"))
    m = min(npts, 1_000_000)
    sub = s.select(np.flatnonzero(keep)[:m])
    ref, wall, cpu = _timed(numpy_georef, sub, traj, CAL, CRS)
    out += [("numpy_georef_rate", m / wall / 1e6, "Mpts/s"), ("numpy_georef_cpu", cpu, "s")]
    # the baseline interpolates the position linearly: compare on a linear-position run
    tab = traj_table(traj, "linear")
    ftab = frame_table(tab, frame)
    assert ftab is not None
    lin, _, _ = passes.run(tab, t[:m], cal=CAL, xyz_s_m=cols["xyz_s_m"][:m], ftab=ftab)
    out.append(("numpy_max_diff", float(np.max(np.abs(lin - ref))), "m"))
    _, wall, cpu = _timed(georeference_cloud, s, traj, CAL, crs=CRS)
    out += [("georef_cloud_rate", npts / wall / 1e6, "Mpts/s"), ("georef_cloud_cpu", cpu, "s")]
    del xyz
    return out


def _peak_rss_b() -> float:
    """Peak resident memory of this process, bytes: VmHWM (ru_maxrss would carry the parent's
    peak across fork + exec)."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024.0  # kB on Linux


def stream(n: int, chunk: int, path: Path) -> list[tuple[str, float, str]]:
    """Simulate ``n`` shots in chunks, georeference with covariance, stream to one LAZ."""
    from mobilemap.georef import georeference_cloud
    from mobilemap.io.las import LasChunkWriter

    rng = np.random.default_rng(1)
    traj = trajectory(n / SHOT_RATE_HZ + 2.0)
    t0, c0 = time.perf_counter(), time.process_time()
    npts = 0
    # scales/offsets for the whole circle (chosen from the first chunk otherwise)
    with LasChunkWriter(path, scales=[0.001] * 3, offsets=[1.0e6, 6.8e6, 0.0]) as w:
        for a in range(0, n, chunk):
            k = min(chunk, n - a)
            s = shots(k, traj.t_gps_s[0] + 0.5 + a / SHOT_RATE_HZ, rng, first_id=a)
            # the trajectory segment the chunk needs (one epoch either side)
            e0, e1 = np.searchsorted(traj.t_gps_s, s.t_gps_s[[0, -1]])
            seg = traj.select(slice(max(e0 - 1, 0), e1 + 1))
            cloud, _ = georeference_cloud(s, seg, CAL, crs=CRS)
            if w.crs_wkt == "":
                w.crs_wkt = cloud.crs_wkt
            w.write(cloud)
            npts += len(cloud)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = _peak_rss_b()
    return [
        ("stream_points", float(npts), "points"),
        ("stream_peak_rss", peak / 1e9, "GB"),
        ("stream_wall", wall, "s"),
        ("stream_cpu", cpu, "s"),
        ("stream_rate", npts / wall / 1e6, "Mpts/s"),
        ("stream_file_size", path.stat().st_size / 1e9, "GB"),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=5_000_000, help="shots of the rate figures")
    ap.add_argument("--stream", type=int, default=100_000_000, help="streamed shots (0: skip)")
    ap.add_argument("--chunk", type=int, default=1_000_000, help="shots per streamed chunk")
    ap.add_argument("--stream-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.stream_only:
        for name, v, unit in stream(a.stream, a.chunk, a.out):
            print(f"{name} {v:.4g} {unit}", flush=True)
        return
    for name, v, unit in rates(a.points):
        print(f"{name} {v:.4g} {unit}", flush=True)
    if a.stream > 0:
        # a fresh process: its peak RSS is the streaming's alone
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, __file__, "--stream-only", "--stream", str(a.stream)]
            cmd += ["--chunk", str(a.chunk), "--out", str(Path(tmp) / "cloud.laz")]
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                sys.stderr.write(res.stderr)
                raise SystemExit(f"streaming run failed (exit {res.returncode})")
            sys.stdout.write(res.stdout)


if __name__ == "__main__":
    main()
