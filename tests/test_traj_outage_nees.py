"""Honest smoothed sigmas inside RTK outages, on simulator seeds that no tuning used (issue 11.5).

Mean NEES per degree of freedom of the smoothed (``ekf-rts``) position and attitude, over the
epochs inside the RTK outages only, pooled over two boulevard (cart, AHRS440 A1 samples, HS
receiver) and two trailer surveys of 150 s run through the pipeline as a user runs them
(``mobilemap trajectory``, each project's defaults). Target: between 0.7 and 1.5.

Seeds. The filter defaults (the cart and trailer presets of ``trajectory/platform.py`` are the
``EkfConfig`` defaults) were tuned on boulevard seeds 0-9 (``benchmarks/bench_trajectory.py``),
13, 16, 26, 30 (``test_traj_outages.py``), 1-3 and 5 (``test_traj_embedded.py``, issue 11) and
trailer seeds 1-6 (``test_traj_trailer.py``, ``EkfConfig`` docstring); the car preset on the real
drive. Seeds 51 of both scenarios served the investigation of this test's failure (below). The
seeds here, 52 and 53 of each scenario, were used for nothing else.

Measured when this test was written (position / attitude NEES per dof inside the outages):
boulevard 52 10.99 / 6.57, boulevard 53 1.20 / 1.00, trailer 52 2.02 / 1.10, trailer 53
1.91 / 1.05; pooled 3.88 / 2.35. On boulevard seed 51 (200 s, a 40 s outage) the pitch drifts by
1-2 deg while its sd says 0.14 deg. The vertical row of the non-holonomic constraint is what
makes it so: the truth obeys it (0.3 mm/s in the vibration-free body axes) but the A1
accelerations follow the AHRS's own tilt (a -16 mg forward step at its re-aiding after the
outage), and at 0.6 m/s the row trades 1 cm/s of vertical velocity error for 1 deg of pitch.
With it off boulevard seed 51 goes from 3.91 / 29.2 to 0.76 / 1.35, trailer 51 from 1.75 / 3.48
to 0.47 / 2.85 (its yaw, 0.36 deg rms against a 0.15 deg sd, remains); a loosened row (0.1 or
0.3 m/s) still gives 22 and 7. The row is now dropped on the AHRS's own output (``EkfConfig
.nhc_vertical_sd_mps``). Measured after that change: boulevard 52 1.15 / 15.14, boulevard 53
1.69 / 1.87, trailer 52 0.48 / 0.84, trailer 53 3.92 / 2.07; pooled 1.80 / 4.78: the position
is closer to the target, the attitude of boulevard 52 is not (not investigated: these are test
seeds). On tuning seeds after it (150 s; 200 s for 51) roll and pitch are conservative (per-axis
NEES 0.04-0.55, boulevard 16 roll 1.5); the yaw is what stays optimistic: trailer 51 yaw NEES 4.9
(0.36 deg rms, sd 0.16), and a looser lateral row (``nhc_sd_mps = 0.05``) does not help (trailer
51 yaw 5.2, boulevard 51 yaw 12). The test stays a strict expected failure.

Issue 11 (traj helper, second pass), tuned on seeds 51, 54-61 of both scenarios and the demo
(boulevard 0, 240 s): the accelerometer bias of A1 data is a navigation-frame state
(``ahrs_imu_accel_bias_frame``); inside RTK gaps the heading and the tilt of A1 data get the
random walks of the AHRS's gyro bias correction (``ahrs_imu_yaw_rw_dpsqrts``,
``ahrs_imu_tilt_rw_dpsqrts``, measured on the simulated A1 rate errors); the HS velocity sigma
is scaled by 1.25 (its error is correlated over seconds). Tuning pool (17 surveys) before /
after: pooled 1.35 / 1.50 -> 0.81 / 1.14 per dof (boulevard 51 yaw 7.0 -> 3.4, trailer 51 yaw
4.9 -> 1.2). Test seeds after: boulevard 52 1.08 / 8.65 (yaw 24.5; yaw RMSE 0.89 deg even
outside the outages), boulevard 53 0.81 / 1.19, trailer 52 0.39 / 0.55, trailer 53 2.18 / 0.86;
pooled 1.10 / 2.70 (was 1.80 / 4.78): the position passes, the attitude does not. Tuning seed
boulevard 59 shows the same failure (yaw NEES 15.9 -> 8.7 inside): a 30 s outage without any HS
fix, a free-inertial drift of 55 m in the forward pass (a 0.44 deg pitch step of the A1 rates
leaking gravity); the first single-point fixes after it collapse the yaw sd from 0.75 to 0.19
deg through the position-yaw covariance of that drifted state (a linearisation far outside its
range), and the 40 s stop that follows freezes the 1.2 deg yaw error. Next: re-linearise (or
inflate the heading) when a fix corrects a drift many times larger than the lever arm and the
speed can explain.

Issue 11 (traj helper, third pass): the NMEA velocity sd scaled by HDOP (``vel_sd_hdop``) and
the vertical NHC row on A1 data (gated on velocity aiding), both chosen on boulevard seeds 54-61
(240 s) and 1-16 (the calibration test, measured only). Test seeds, measured only: with the HDOP
scaling alone boulevard 52 1.19 / 6.82, boulevard 53 1.06 / 1.23, trailer 52 0.26 / 0.45,
trailer 53 1.08 / 0.65, pooled 0.89 / 2.20; with the vertical row as well 0.86 / 8.26, 0.96 /
0.64, 0.55 / 0.82, 1.57 / 0.54, pooled 0.98 / 2.45. Boulevard 52 (its yaw) still fails.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.io.truth import truth_outages, truth_trajectory
from mobilemap.pipeline.trajectory_step import run_trajectory
from mobilemap.sim.project import simulate_project
from mobilemap.trajectory.evaluate import errors_vs_truth

#: test seeds, not used by any tuning (see the module docstring)
SEEDS = {"boulevard": (52, 53), "trailer": (52, 53)}
DURATION_S = 150.0


def _inside_nees(scenario: str, seed: int, root: Path) -> tuple[np.ndarray, np.ndarray]:
    """NEES (3 dof each) of position and attitude at the epochs inside the RTK outages."""
    simulate_project(
        root, scenario, seed=seed, duration_s=DURATION_S, camera=False, reference=False
    )
    traj, _ = run_trajectory(root, method="ekf-rts")
    e = errors_vs_truth(traj, truth_trajectory(root / "truth" / "trajectory.npz"))
    inside = np.zeros(e.t_gps_s.size, dtype=bool)
    for a, b in truth_outages(root / "truth"):
        inside |= (e.t_gps_s >= a) & (e.t_gps_s <= b)
    assert inside.sum() > 100, (scenario, seed, "no RTK outage in the survey")
    return e.nees_pos[inside], e.nees_att[inside]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="smoothed yaw optimistic inside outages (boulevard 52: attitude 8.7 per dof)",
)
def test_smoothed_nees_inside_outages(tmp_path_factory: pytest.TempPathFactory) -> None:
    pos, att, per_run = [], [], {}
    for scenario, seeds in SEEDS.items():
        for seed in seeds:
            p, a = _inside_nees(scenario, seed, tmp_path_factory.mktemp(f"{scenario}{seed}"))
            pos.append(p)
            att.append(a)
            per_run[f"{scenario}{seed}"] = (
                round(float(np.nanmean(p) / 3.0), 2),
                round(float(np.nanmean(a) / 3.0), 2),
            )
    per_dof_pos = float(np.nanmean(np.concatenate(pos)) / 3.0)
    per_dof_att = float(np.nanmean(np.concatenate(att)) / 3.0)
    print(per_run, per_dof_pos, per_dof_att)
    assert 0.7 < per_dof_pos < 1.5, (per_dof_pos, per_run)
    assert 0.7 < per_dof_att < 1.5, (per_dof_att, per_run)
