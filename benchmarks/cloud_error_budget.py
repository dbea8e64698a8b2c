"""What the cloud error of ``ekf-rts`` on simulated boulevard surveys is made of.

Each seed is a boulevard project simulated once into ``--cache`` and run through the trajectory
step's own inputs (as :mod:`traj_yaw_budget`, whose helpers this reuses; ``--set`` and
``--oracle`` as there). At every ``--shot-step``-th true point of ``truth/shots.csv.gz`` the point
error that the trajectory alone gives, ``dp + dtheta x r`` (``r`` from the true navigation centre
to the point; on the demo boulevard this proxy gives 0.312 m where ``mobilemap demo`` measures
0.314 m on the georeferenced cloud, so the scanner, range, calibration and timing terms are a
few millimetres), is split in the body frame into

- ``pos_h``, ``pos_v``: the navigation-centre position error, horizontal and vertical;
- ``roll``, ``pitch``, ``yaw``: the attitude error about the body x, y and z axes times ``r``.

Printed per seed and pooled (RMS over seeds): the cloud RMSE (``cloud``), each term's RMS
(``term_<t>``), the cloud RMSE with that one term removed (``without_<t>``: what perfecting it
would give; the terms are not independent), the same inside and outside the RTK outages
(``in_``/``out_`` prefixes, with the share of points inside), the cloud RMSE per range band, and
for the roll the bound a GNSS/INS filter cannot pass on a straight track: ``roll_level``, the
RMS over the moving epochs of the 5 s mean of ``-e_y / g``, ``e_y`` the lateral error of the
inertial accelerations against the truth (on a track that does not turn, a roll error and a
lateral accelerometer error move the velocity alike and no GNSS or NHC update tells them apart,
so the filter's roll is the levelling of its accelerations), beside ``roll_moving``, the
filter's roll RMSE over the same epochs. ``yaw_range`` is the heading span of the true track.

Measured figures: ``docs/trajectory-error-budget.md``.

Run: ``python benchmarks/cloud_error_budget.py --seeds 0 [--duration 240] [--set key=value]
[--oracle acc]``. Prints ``<name> <value> <unit>`` lines for the pooled figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import traj_yaw_budget as tb
from mobilemap.io.truth import truth_outages
from mobilemap.project import load_project
from mobilemap.records import Motion
from mobilemap.trajectory.ekf import EkfConfig, ekf_forward
from mobilemap.trajectory.evaluate import errors_vs_truth
from mobilemap.trajectory.rts import rts_smooth

_G = 9.80665
TERMS = ("pos_h", "pos_v", "roll", "pitch", "yaw")
BANDS = ((0.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 60.0), (60.0, np.inf))


def point_terms(
    traj: Any, truth: Any, t: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """The shot times and offsets kept (inside the estimate), each term's (M, 3) error, the total.

    ``r`` (M, 3): NED vectors from the true navigation centre to the true points at ``t``.
    """
    t, r, dp, dth, r_true = tb.trajectory_point_errors(traj, truth, t, r)
    dth_b = np.einsum("nji,nj->ni", r_true, dth)  # attitude error about the body axes
    r_b = np.einsum("nji,nj->ni", r_true, r)
    terms = {
        "pos_h": np.column_stack([dp[:, 0], dp[:, 1], np.zeros(t.size)]),
        "pos_v": np.column_stack([np.zeros((t.size, 2)), dp[:, 2]]),
    }
    for k, name in enumerate(("roll", "pitch", "yaw")):
        axis = np.zeros((t.size, 3))
        axis[:, k] = dth_b[:, k]
        # back to NED so that every term shares the frame of the total
        terms[name] = np.einsum("nij,nj->ni", r_true, np.cross(axis, r_b))
    total = dp + np.cross(dth, r)
    return t, r, terms, total


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x**2, axis=-1)))) if x.size else float("nan")


def _level_roll(inp: Any, m: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Times and the 5 s mean of ``-e_y / g`` (rad) of the inertial accelerations."""
    t = inp.imu.t_gps_s
    e_y = inp.imu.accel_mps2[:, 1] - tb._interval_means(m, m.f_b_mps2, t)[:, 1]
    w = max(int(round(5.0 / float(np.median(np.diff(t))))), 1)
    return t, -np.convolve(e_y, np.ones(w) / w, mode="same") / _G


def run_seed(
    cache: Path, seed: int, duration_s: float, over: dict[str, Any], modes: set[str], step: int
) -> dict[str, float]:
    root = tb._project(cache, seed, duration_s)
    inp, kw = tb._inputs(root)
    m = Motion.load(root / "truth" / "trajectory.npz")
    if modes:
        inp = tb._oracle(inp, kw, m, modes)
    fwd = ekf_forward(
        inp.gnss, inp.imu, ahrs=inp.ahrs, hs=inp.hs, config=EkfConfig(**{**kw, **over})
    )
    sm = rts_smooth(fwd).to_trajectory("ekf-rts")
    truth = m.to_trajectory()
    crs = load_project(root / "project.toml").crs.output
    t_sh, r_sh = tb._shot_offsets(root, m, crs, step)
    t, r_sh, terms, total = point_terms(sm, truth, t_sh, r_sh)
    ins = np.zeros(t.size, dtype=bool)
    for a, b in truth_outages(root / "truth"):
        ins |= (t >= a) & (t <= b)
    out: dict[str, float] = {"cloud": _rms(total), "in_share": float(ins.mean())}
    for sel, pre in ((np.ones(t.size, dtype=bool), ""), (ins, "in_"), (~ins, "out_")):
        if pre:
            out[f"{pre}cloud"] = _rms(total[sel])
        for k in TERMS:
            out[f"{pre}term_{k}"] = _rms(terms[k][sel])
            if not pre:
                out[f"without_{k}"] = _rms((total - terms[k])[sel])
    rng = np.linalg.norm(r_sh, axis=1)
    for a, b in BANDS:
        sel = (rng >= a) & (rng < b)
        out[f"band_{int(a)}_{'inf' if np.isinf(b) else int(b)}"] = _rms(total[sel])
    e = errors_vs_truth(sm, truth)
    mov = np.interp(e.t_gps_s, m.t_gps_s, m.moving.astype(float)) > 0.5
    t_l, lvl = _level_roll(inp, m)
    lvl_e = np.interp(e.t_gps_s, t_l, lvl)[mov]
    out["roll_level"] = float(np.degrees(np.sqrt(np.mean(lvl_e**2))))
    out["roll_moving"] = float(np.degrees(np.sqrt(np.mean(e.rpy_rad[mov, 0] ** 2))))
    out["yaw_range"] = float(np.degrees(np.ptp(np.unwrap(m.rpy_rad[:, 2]))))
    return out


def _unit(name: str) -> str:
    if name.endswith("share"):
        return "fraction"
    return "deg" if name.startswith(("roll_", "yaw_")) else "m"


def main() -> None:
    a, over, modes = tb.budget_args(__doc__, "0")
    rows = []
    for seed in tb._seeds(a.seeds):
        r = run_seed(a.cache, seed, a.duration, over, modes, a.shot_step)
        rows.append(r)
        print(seed, " ".join(f"{k} {v:.3f}" for k, v in r.items()), flush=True)
    for k in rows[0]:
        v = np.array([r[k] for r in rows])
        pooled = float(np.nanmean(v)) if k.endswith("share") else float(np.sqrt(np.nanmean(v**2)))
        print(f"budget_{k} {pooled:.4f} {_unit(k)}")


if __name__ == "__main__":
    main()
