"""Trajectory methods on simulated boulevard surveys with RTK outages (thesis 10.1, 13.1).

For each seed: a boulevard survey, one RTK outage of 20-90 s (drawn per seed) in the moving
part, the raw AHRS440 sensors at 100 Hz, the embedded AHRS solution and the high-sensitivity
receiver; then the ``ahrs``, ``polynomial`` and ``ekf-rts`` methods (the EKF aided by the
high-sensitivity velocities, as the pipeline does with ``raw/hs.ubx``). Prints a per-seed table
(outage length, horizontal RMSE inside/outside per method, NEES of ekf-rts), a table of
horizontal/vertical position RMSE and roll/pitch/yaw RMSE against the truth, inside and outside
the outages, per method (pooled over the seeds), the smoothed NEES per degree of freedom
(whole run, moving and static epochs separately), and lines ``<name> <value> <unit>``.

Run: ``python benchmarks/bench_trajectory.py [n_seeds] [duration_s]`` (default 10 seeds, 300 s).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory import ekf, evaluate
from mobilemap.trajectory.ahrs import ahrs_trajectory
from mobilemap.trajectory.polynomial import polynomial_trajectory
from mobilemap.trajectory.rts import rts_smooth

LEVER = np.array([-0.2, 0.0, -1.1])
METHODS = ("ahrs", "polynomial", "ekf-rts")


def run_seed(seed: int, duration_s: float = 300.0) -> dict[str, object]:
    """Simulate one survey and run every method; per-epoch errors and masks."""
    run = simulate_sensor_run("boulevard", seed, duration_s=duration_s, antenna_lever_arm_b_m=LEVER)
    m = run.motion
    rtk = run.rtk
    hs = run.hs
    raw = run.imu
    ah = run.ahrs
    truth = run.truth
    outage = run.outage
    lever = (float(LEVER[0]), float(LEVER[1]), float(LEVER[2]))
    cfg = ekf.EkfConfig(antenna_lever_arm_b_m=lever, gnss_sd_scale=1.25)  # 1 / gst_factor
    fwd = ekf.ekf_forward(rtk.fixes, raw.samples, ahrs=ah.solution, hs=hs.fixes, config=cfg)
    trajs = {
        "ahrs": ahrs_trajectory(rtk.fixes, ah.solution, antenna_lever_arm_b_m=lever),
        # as the pipeline: the HS log (registration 8.14) and the AHRS rates (motion, 8.1.1.1)
        "polynomial": polynomial_trajectory(
            rtk.fixes, ah.solution, antenna_lever_arm_b_m=lever, hs=hs.fixes, imu=raw.samples
        ),
        "ekf-rts": rts_smooth(fwd).to_trajectory("ekf-rts"),
    }
    errs = {k: evaluate.errors_vs_truth(v, truth) for k, v in trajs.items()}
    e = errs["ekf-rts"]
    moving = np.interp(e.t_gps_s, m.t_gps_s, m.moving.astype(float)) > 0.5
    return {"errors": errs, "outage": outage, "moving": moving}


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def pooled_table(results: list[dict[str, object]]) -> dict[str, dict[str, dict[str, float]]]:
    """Pooled RMSE per method and zone ("inside", "outside" the outages), NEES of ekf-rts."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name in METHODS:
        zones: dict[str, list[np.ndarray]] = {"inside": [], "outside": []}
        for r in results:
            e = r["errors"][name]  # type: ignore[index]
            ins = evaluate.outage_mask(e.t_gps_s, [r["outage"]])  # type: ignore[list-item]
            stack = np.column_stack([e.pos_ned_m, np.degrees(e.rpy_rad)])
            zones["inside"].append(stack[ins])
            zones["outside"].append(stack[~ins])
        out[name] = {}
        for z, parts in zones.items():
            a = np.concatenate(parts)
            out[name][z] = {
                "rmse_h_m": _rmse(np.hypot(a[:, 0], a[:, 1])),
                "rmse_v_m": _rmse(a[:, 2]),
                "rmse_roll_deg": _rmse(a[:, 3]),
                "rmse_pitch_deg": _rmse(a[:, 4]),
                "rmse_yaw_deg": _rmse(a[:, 5]),
            }
    nees: dict[str, dict[str, float]] = {}
    for zone in ("all", "moving", "static"):
        np_, na_ = [], []
        for r in results:
            e = r["errors"]["ekf-rts"]  # type: ignore[index]
            mov = np.asarray(r["moving"])
            sel = np.ones_like(mov) if zone == "all" else (mov if zone == "moving" else ~mov)
            np_.append(e.nees_pos[sel])
            na_.append(e.nees_att[sel])
        nees[zone] = {
            "nees_pos": float(np.nanmean(np.concatenate(np_)) / 3.0),
            "nees_att": float(np.nanmean(np.concatenate(na_)) / 3.0),
        }
    out["ekf-rts-nees"] = nees
    return out


def seed_row(r: dict[str, object]) -> dict[str, float]:
    """Outage length, horizontal RMSE inside/outside per method and NEES/dof of one seed."""
    o = r["outage"]
    row: dict[str, float] = {"outage_s": float(o[1] - o[0])}  # type: ignore[index]
    for name in METHODS:
        e = r["errors"][name]  # type: ignore[index]
        ins = evaluate.outage_mask(e.t_gps_s, [o])  # type: ignore[list-item]
        h = np.hypot(e.pos_ned_m[:, 0], e.pos_ned_m[:, 1])
        row[f"{name}_in"], row[f"{name}_out"] = _rmse(h[ins]), _rmse(h[~ins])
    e = r["errors"]["ekf-rts"]  # type: ignore[index]
    row["nees_pos"] = float(np.nanmean(e.nees_pos) / 3.0)
    row["nees_att"] = float(np.nanmean(e.nees_att) / 3.0)
    return row


def main(n_seeds: int = 10, duration_s: float = 300.0) -> None:
    t0 = time.perf_counter()
    results = [run_seed(s, duration_s) for s in range(n_seeds)]
    tab = pooled_table(results)
    print("horizontal RMSE (m) inside / outside the outage per seed; ekf-rts NEES per dof")
    print(
        f"{'seed':>4} {'outage s':>8} "
        + " ".join(f"{n + ' in':>14} {n + ' out':>14}" for n in METHODS)
        + f" {'nees pos':>8} {'nees att':>8}"
    )
    for i_seed, r in enumerate(results):
        row = seed_row(r)
        print(
            f"{i_seed:>4} {row['outage_s']:8.1f} "
            + " ".join(f"{row[n + '_in']:14.3f} {row[n + '_out']:14.3f}" for n in METHODS)
            + f" {row['nees_pos']:8.2f} {row['nees_att']:8.2f}"
        )
    cols = ("h m", "v m", "roll d", "pitch d", "yaw d")
    print(f"{'method':<11} {'zone':<8} " + " ".join(f"{c:>8}" for c in cols))
    for name in METHODS:
        for z in ("inside", "outside"):
            s = tab[name][z]
            print(
                f"{name:<11} {z:<8} {s['rmse_h_m']:8.3f} {s['rmse_v_m']:8.3f} "
                f"{s['rmse_roll_deg']:8.3f} {s['rmse_pitch_deg']:8.3f} {s['rmse_yaw_deg']:8.3f}"
            )
    for name in METHODS:
        key = name.replace("-", "_")
        for z in ("inside", "outside"):
            for k, v in tab[name][z].items():
                # "rmse_h_m" -> traj_<method>_h_rmse_<zone> <value> m
                _, comp, unit = k.split("_")
                print(f"traj_{key}_{comp}_rmse_{z} {v:.4f} {unit}")
    ratio = tab["polynomial"]["inside"]["rmse_h_m"] / tab["ekf-rts"]["inside"]["rmse_h_m"]
    print(f"traj_polynomial_over_ekf_rts_h_rmse_inside {ratio:.2f} ratio")
    for zone, d in tab["ekf-rts-nees"].items():
        for k, v in d.items():
            print(f"traj_ekf_rts_{k}_{zone} {v:.3f} per_dof")
    print(f"traj_bench_wall {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 10, float(args[1]) if len(args) > 1 else 300.0)
