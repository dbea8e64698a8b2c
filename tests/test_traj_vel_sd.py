"""The sd given to NMEA velocities (no sd of their own) follows the geometry (``vel_sd_hdop``).

A Doppler velocity degrades with the satellite geometry as the position does: near a building
mask the simulated HDOP rises to 2-3 times its open-sky value and the true velocity error with
it (:func:`mobilemap.sim.gnss.simulate_rtk`). Against the simulator's true velocity errors, the
normalised squared error of the fixes with HDOP above 1.5 times the median must be near 1 with
the HDOP scaling, and is about 4 with a fixed sd. Seed 71 (boulevard, 150 s) serves this test
only; the scaling has no tuned constant (the default sd is the open-sky one).
"""

from __future__ import annotations

import numpy as np

from mobilemap.sim.sensor_run import simulate_sensor_run
from mobilemap.trajectory import ekf
from mobilemap.trajectory.ekf_config import EkfConfig


def test_nmea_velocity_sd_scaled_by_hdop_matches_true_errors() -> None:
    run = simulate_sensor_run(
        "boulevard", 71, duration_s=150.0, antenna_lever_arm_b_m=np.array([-0.2, 0.0, -1.1])
    )
    g = run.rtk.fixes
    err = run.rtk.truth_vel_error_ned_mps[:, :2]
    nmea = g.replace(sd_vel_mps=np.full(len(g), np.nan))  # VTG carries no sd
    ratio = np.asarray(g.hdop, dtype=float) / np.median(g.hdop)
    near_mask = ratio > 1.5
    assert near_mask.sum() > 30, "no degraded geometry in the survey"
    z2 = {}
    for flag in (True, False):
        sd = ekf._default_vel_sd(nmea, EkfConfig(vel_sd_hdop=flag))
        z2[flag] = (err / sd[:, None]) ** 2
    # scaled: calibrated near the masks and under open sky (measured 0.88 and 0.83)
    assert 0.6 < z2[True][near_mask].mean() < 1.5, z2[True][near_mask].mean()
    assert 0.6 < z2[True][~near_mask].mean() < 1.5, z2[True][~near_mask].mean()
    # a fixed sd is optimistic there by a factor of 3-4 (measured 3.51)
    assert z2[False][near_mask].mean() > 2.5, z2[False][near_mask].mean()
