"""EKF+RTS across long RTK outages (20-90 s) on simulated boulevard surveys (thesis 8.1.2, 13.1).

The data are built as in ``benchmarks/bench_trajectory.py`` (one outage per seed, drawn in the
moving part; raw AHRS440 sensors at 100 Hz, the embedded AHRS solution, the high-sensitivity
receiver whose velocities aid the filter). Seeds chosen for their outage lengths: 24, 55, 88 and
90 s. Acceptance: ekf-rts beats the polynomial method by a factor 2 in horizontal RMSE inside
the outages, is no worse outside them, and its smoothed covariance is honest (NEES per degree of
freedom of position and attitude between 0.7 and 1.5 over the pooled runs).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory import ekf, evaluate
from mobilemap.trajectory.polynomial import polynomial_trajectory
from mobilemap.trajectory.rts import rts_smooth

LEVER = np.array([-0.2, 0.0, -1.1])
SEEDS = (13, 16, 26, 30)


def _run(seed: int, duration_s: float = 300.0) -> dict[str, object]:
    run = simulate_sensor_run("boulevard", seed, duration_s=duration_s, antenna_lever_arm_b_m=LEVER)
    rtk = run.rtk
    hs = run.hs
    raw = run.imu
    ah = run.ahrs
    truth = run.truth
    outage = run.outage
    lever = (float(LEVER[0]), float(LEVER[1]), float(LEVER[2]))
    cfg = ekf.EkfConfig(antenna_lever_arm_b_m=lever, gnss_sd_scale=1.25)
    fwd = ekf.ekf_forward(rtk.fixes, raw.samples, ahrs=ah.solution, hs=hs.fixes, config=cfg)
    sm = rts_smooth(fwd).to_trajectory("ekf-rts")
    # the polynomial chain as the pipeline runs it: HS registration (8.14), motion from the rates
    poly = polynomial_trajectory(
        rtk.fixes, ah.solution, antenna_lever_arm_b_m=lever, hs=hs.fixes, imu=raw.samples
    )
    return {
        "outage": outage,
        "ekf": evaluate.errors_vs_truth(sm, truth),
        "fwd": evaluate.errors_vs_truth(fwd.to_trajectory(), truth),
        "poly": evaluate.errors_vs_truth(poly, truth),
        "n": fwd.n_updates,
    }


@lru_cache(maxsize=1)
def _results() -> tuple[dict[str, object], ...]:
    return tuple(_run(s) for s in SEEDS)


def _h2(e: evaluate.TrajectoryErrors, outage: tuple[float, float]) -> tuple[np.ndarray, ...]:
    ins = evaluate.outage_mask(e.t_gps_s, [outage])
    h2 = e.pos_ned_m[:, 0] ** 2 + e.pos_ned_m[:, 1] ** 2
    return h2[ins], h2[~ins]


@pytest.mark.slow
def test_outage_lengths_span_20_to_90_s() -> None:
    lengths = [r["outage"][1] - r["outage"][0] for r in _results()]  # type: ignore[index]
    assert min(lengths) < 30.0 and max(lengths) > 85.0
    for r in _results():
        n = r["n"]
        # the high-sensitivity velocities aided the filter, every RTK fix after the outages
        # passed the gate or was taken after inflation (no divergence to reject them)
        assert n["hs_vel"] > 0.8 * (r["outage"][1] - r["outage"][0])  # type: ignore[index,operator]
        assert n["rejected"] <= 3  # type: ignore[index,operator]


@pytest.mark.slow
def test_ekf_rts_beats_polynomial_inside_outages() -> None:
    res = _results()
    ins_e, out_e, ins_p, out_p = [], [], [], []
    for r in res:
        a, b = _h2(r["ekf"], r["outage"])  # type: ignore[arg-type]
        c, d = _h2(r["poly"], r["outage"])  # type: ignore[arg-type]
        ins_e.append(a)
        out_e.append(b)
        ins_p.append(c)
        out_p.append(d)
        # the forward filter alone stays bounded (no free-inertial divergence to 100 m)
        f_in, _ = _h2(r["fwd"], r["outage"])  # type: ignore[arg-type]
        assert np.sqrt(f_in.max()) < 5.0
        assert np.sqrt(a.max()) < 2.0
    rms = {
        k: float(np.sqrt(np.concatenate(v).mean()))
        for k, v in {"ekf_in": ins_e, "ekf_out": out_e, "poly_in": ins_p, "poly_out": out_p}.items()
    }
    print(rms)
    assert rms["ekf_in"] < 0.5 * rms["poly_in"]
    assert rms["ekf_out"] <= rms["poly_out"]
    assert rms["ekf_in"] < 0.6  # HS velocity bounds the drift to decimetres


@pytest.mark.slow
def test_smoothed_nees_is_honest() -> None:
    res = _results()
    nees_pos = np.concatenate([r["ekf"].nees_pos for r in res])  # type: ignore[attr-defined]
    nees_att = np.concatenate([r["ekf"].nees_att for r in res])  # type: ignore[attr-defined]
    per_dof_pos = float(np.nanmean(nees_pos) / 3.0)
    per_dof_att = float(np.nanmean(nees_att) / 3.0)
    print(per_dof_pos, per_dof_att)
    assert 0.7 < per_dof_pos < 1.5
    assert 0.7 < per_dof_att < 1.5
