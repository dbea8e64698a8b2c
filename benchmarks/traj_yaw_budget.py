"""What limits the attitude of ``ekf-rts`` on simulated boulevard surveys; what it costs the cloud.

Each seed is a boulevard project (AHRS440 A1 packets, RTK NMEA, HS receiver), simulated once into
``--cache`` and run through the trajectory step's own inputs (the project's defaults, the filter
overrides of ``--set``). Reported per seed and pooled: the yaw RMSE outside the RTK outages
(static and moving epochs apart), the roll RMSE outside, the horizontal RMSE inside, the smoothed
attitude NEES per dof inside the outages, and the cloud's 3D RMSE due to the trajectory alone:
the point error ``dp + dtheta x r`` at the true points of ``truth/shots.csv.gz`` (``r`` from the
navigation centre to the point, ``dtheta`` the attitude error), which on the demo boulevard
(seed 0, 240 s) gave 0.2558 m where ``mobilemap demo`` measured 0.2564 m on the georeferenced
cloud.

``--oracle`` replaces inputs by the truth to measure which error limits the result: ``gyro`` (the
A1 rates by the true interval-mean rates plus a white noise of 0.07 deg/sqrt(s)), ``gyroz`` (the
z rate only), ``acc`` (the specific force, plus 1 m/s/sqrt(h)), ``gnss`` (the RTK positions and
horizontal velocities by the true antenna's). Measured on seeds 54, 55, 57, 58 with the vertical
NHC row off (``--set nhc_vertical_sd_mps=1000``): yaw RMSE moving outside the outages 0.29 deg;
true z rate 0.18, true rates 0.17, true rates and accelerations 0.16, true GNSS alone 0.25 deg.
The A1 z-rate error (the AHRS's running gyro bias estimate: a Gauss-Markov wander of 0.05 deg/s
with 5 s correlation plus 0.07 deg/sqrt(s) on seeds 54-61) is what limits the yaw; a filter
model of that wander alone does not help (0.33).

Run: ``python benchmarks/traj_yaw_budget.py --seeds 54-61 [--duration 240] [--oracle gyro]
[--set nhc_sd_mps=0.01]``. Prints ``<name> <value> <unit>`` lines for the pooled figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.io.truth import read_truth_shots, truth_outages
from mobilemap.pipeline.trajectory_inputs import read_trajectory_inputs
from mobilemap.project import load_project, trajectory_options
from mobilemap.records import Motion, Trajectory
from mobilemap.sim.gnss import antenna_truth
from mobilemap.sim.project import simulate_project
from mobilemap.trajectory.ekf import EkfConfig, ekf_forward
from mobilemap.trajectory.evaluate import errors_vs_truth
from mobilemap.trajectory.platform import platform_preset
from mobilemap.trajectory.rts import rts_smooth

_DEG = np.pi / 180.0


def _project(cache: Path, seed: int, duration_s: float) -> Path:
    root = cache / f"boulevard-{seed}-{int(duration_s)}"
    if not (root / "truth" / "trajectory.npz").exists():
        simulate_project(
            root, "boulevard", seed=seed, duration_s=duration_s, camera=False, reference=False
        )
    return root


def _inputs(root: Path) -> tuple[Any, dict[str, Any]]:
    """The trajectory step's inputs and EkfConfig keywords (as ``compute_trajectory``)."""
    cfg = load_project(root / "project.toml")
    topts = trajectory_options(dict(cfg.stage_options("trajectory")), source="project.toml")
    preset = platform_preset(topts.platform)
    tilt = topts.max_rest_tilt_deg or preset.max_rest_tilt_deg
    inp = read_trajectory_inputs(root, cfg, "ekf-rts", tilt, topts.velocity_lag_s, "warn")
    noise = cfg.sensors.imu.noise() if cfg.sensors.imu is not None else {}
    kw = {
        **preset.ekf,
        **noise,
        **topts.ekf_overrides(),
        "antenna_lever_arm_b_m": inp.lever,
        "velocity_lag_s": inp.velocity_lag_s,
    }
    return inp, kw


def _interval_means(m: Motion, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Mean of ``x`` (true, at the motion's epochs) over each interval ``(t[i-1], t[i]]``."""
    cum = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(m.t_gps_s)[:, None], 0)]
    )
    c = np.stack([np.interp(t, m.t_gps_s, cum[:, k]) for k in range(3)], axis=-1)
    out = np.empty_like(c)
    out[1:] = np.diff(c, axis=0) / np.diff(t)[:, None]
    out[0] = out[1]
    return out


def _oracle(inp: Any, kw: dict[str, Any], m: Motion, modes: set[str]) -> Any:
    """The inputs with the chosen ones replaced by the truth (plus white sensor noise)."""
    rng = np.random.default_rng(1)
    imu = inp.imu
    t = imu.t_gps_s
    dt = float(np.median(np.diff(t)))
    g, a = imu.gyro_radps.copy(), imu.accel_mps2.copy()
    if "gyro" in modes or "gyroz" in modes:
        wt = _interval_means(m, m.omega_ib_b_radps, t)
        wt += rng.standard_normal(wt.shape) * 0.07 * _DEG / np.sqrt(dt)
        axes = [2] if "gyro" not in modes else [0, 1, 2]
        g[:, axes] = wt[:, axes]
    if "acc" in modes:
        a = _interval_means(m, m.f_b_mps2, t) + rng.standard_normal(a.shape) / 60.0 / np.sqrt(dt)
    gn = inp.gnss
    if "gnss" in modes:
        ecef, _, vel, _ = antenna_truth(m, gn.t_gps_s, np.asarray(kw["antenna_lever_arm_b_m"]))
        lat, lon, h = frames.ecef2geodetic(ecef[:, 0], ecef[:, 1], ecef[:, 2])
        v = vel.copy()
        if not np.isfinite(gn.vel_ned_mps[:, 2]).any():
            v[:, 2] = np.nan  # keep the receiver's kind of velocity (NMEA: horizontal)
        gn = gn.replace(lat_rad=lat, lon_rad=lon, h_m=h, vel_ned_mps=v)
    return dataclasses.replace(inp, imu=imu.replace(gyro_radps=g, accel_mps2=a), gnss=gn)


def _shot_offsets(root: Path, m: Motion, crs: str, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Times and NED vectors from the true navigation centre to every ``step``-th true point."""
    import pyproj

    sh = read_truth_shots(root / "truth" / "shots.csv.gz")
    idx = np.flatnonzero(~np.asarray(sh["is_zero"], dtype=bool))[::step]
    t, xyz = sh["t_gps_s"][idx], sh["xyz_m"][idx]
    lat = np.interp(t, m.t_gps_s, m.lat_rad)
    lon = np.interp(t, m.t_gps_s, m.lon_rad)
    h = np.interp(t, m.t_gps_s, m.h_m)
    tr = pyproj.Transformer.from_crs("EPSG:4979", crs, always_xy=True)
    x, y, z = tr.transform(np.degrees(lon), np.degrees(lat), h)
    gam = frames.meridian_convergence(crs, lon, lat)
    de, dn = xyz[:, 0] - x, xyz[:, 1] - y  # grid east, north
    c, s = np.cos(gam), np.sin(gam)  # grid north is true north turned by gamma (clockwise)
    n_true = c * dn - s * de
    e_true = s * dn + c * de
    return t, np.column_stack([n_true, e_true, -(xyz[:, 2] - z)])


def trajectory_point_errors(
    traj: Trajectory, truth: Trajectory, t: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The shots inside the estimate and what the trajectory alone moves them by.

    ``r`` (M, 3): NED vectors from the true navigation centre to the true points at ``t``.
    Returns ``t``, ``r`` kept, the position error ``dp`` (NED m), the small attitude error
    ``dth`` (NED rad) and the true body-to-NED rotations (M, 3, 3); the point error is
    ``dp + dth x r``.
    """
    e = errors_vs_truth(traj, truth)
    ok = (t >= e.t_gps_s[0]) & (t <= e.t_gps_s[-1])
    t, r = t[ok], r[ok]
    dp = np.column_stack([np.interp(t, e.t_gps_s, e.pos_ned_m[:, k]) for k in range(3)])
    rpy_t = frames.slerp_rpy(t, truth.t_gps_s, truth.rpy_rad)
    drpy = np.column_stack([np.interp(t, e.t_gps_s, e.rpy_rad[:, k]) for k in range(3)])
    r_true = frames.rpy2dcm(rpy_t)
    d = np.einsum("nij,nkj->nik", frames.rpy2dcm(rpy_t + drpy), r_true)
    dth = 0.5 * np.column_stack(
        [d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0], d[:, 1, 0] - d[:, 0, 1]]
    )
    return t, r, dp, dth, r_true


def _cloud_rmse(traj: Trajectory, truth: Trajectory, t: np.ndarray, r: np.ndarray) -> float:
    _, r, dp, dth, _ = trajectory_point_errors(traj, truth, t, r)
    return float(np.sqrt(np.mean(np.sum((dp + np.cross(dth, r)) ** 2, axis=1))))


def run_seed(
    cache: Path, seed: int, duration_s: float, over: dict[str, Any], modes: set[str], step: int
) -> dict[str, float]:
    root = _project(cache, seed, duration_s)
    inp, kw = _inputs(root)
    m = Motion.load(root / "truth" / "trajectory.npz")
    if modes:
        inp = _oracle(inp, kw, m, modes)
    fwd = ekf_forward(
        inp.gnss, inp.imu, ahrs=inp.ahrs, hs=inp.hs, config=EkfConfig(**{**kw, **over})
    )
    sm = rts_smooth(fwd).to_trajectory("ekf-rts")
    truth = m.to_trajectory()
    e = errors_vs_truth(sm, truth)
    ins = np.zeros(e.t_gps_s.size, dtype=bool)
    for a, b in truth_outages(root / "truth"):
        ins |= (e.t_gps_s >= a) & (e.t_gps_s <= b)
    mov = np.interp(e.t_gps_s, m.t_gps_s, m.moving.astype(float)) > 0.5
    d = np.degrees(e.rpy_rad)

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")

    crs = load_project(root / "project.toml").crs.output
    t_sh, r_sh = _shot_offsets(root, m, crs, step)
    return {
        "yaw_out": rms(d[~ins, 2]),
        "yaw_static": rms(d[~ins & ~mov, 2]),
        "yaw_moving": rms(d[~ins & mov, 2]),
        "roll_out": rms(d[~ins, 0]),
        "h_in": rms(np.hypot(e.pos_ned_m[ins, 0], e.pos_ned_m[ins, 1])),
        "nees_att_in": float(np.nanmean(e.nees_att[ins]) / 3.0) if ins.any() else float("nan"),
        "cloud": _cloud_rmse(sm, truth, t_sh, r_sh),
    }


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def budget_args(
    description: str, default_seeds: str
) -> tuple[argparse.Namespace, dict[str, object], set[str]]:
    """The command line of the budget scripts: (arguments, EkfConfig overrides, oracle modes)."""
    ap = argparse.ArgumentParser(description=description.split("\n\n")[0])
    ap.add_argument("--seeds", default=default_seeds)
    ap.add_argument("--duration", type=float, default=240.0)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "yaw-budget")
    ap.add_argument("--oracle", default="", help="comma list of gyro, gyroz, acc, gnss")
    ap.add_argument("--set", action="append", default=[], help="EkfConfig override key=value")
    ap.add_argument("--shot-step", type=int, default=10, help="every n-th true point")
    a = ap.parse_args()
    over = {k: eval(v, {}) for k, _, v in (s.partition("=") for s in a.set)}  # noqa: S307
    return a, over, {x for x in a.oracle.split(",") if x}


def main() -> None:
    a, over, modes = budget_args(__doc__, "54-61")
    rows = []
    for seed in _seeds(a.seeds):
        r = run_seed(a.cache, seed, a.duration, over, modes, a.shot_step)
        rows.append(r)
        print(seed, " ".join(f"{k} {v:.3f}" for k, v in r.items()), flush=True)
    for k in rows[0]:
        v = np.array([r[k] for r in rows])
        pooled = float(np.nanmean(v)) if k.startswith("nees") else float(np.sqrt(np.nanmean(v**2)))
        unit = "per_dof" if k.startswith("nees") else ("m" if k in ("h_in", "cloud") else "deg")
        print(f"budget_{k} {pooled:.4f} {unit}")


if __name__ == "__main__":
    main()
