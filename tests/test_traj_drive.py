"""The GNSS/INS filter on the real car drive with the data authors' outage schedule.

11 RTK outages of 15 s (one every 45 s, the first 40 s after the first GNSS epoch) cut from the
RTKLIB solution; scored against the ORIGINAL RTK-fixed epochs like
``../shared/checks/08-trajectory.py score`` (:mod:`drive_fixture`). The process noise of
The preset ``mobilemap.trajectory.platform.PLATFORMS["car"]`` was tuned on this drive (the
only real vehicle recording there is), so these tests check the filter's behaviour on it (no
restarts, the smoother's figures and an honest ellipse), not a generalisation.
"""

from __future__ import annotations

import numpy as np
import pytest

from drive_fixture import DRIVE, LEVER_ARM_B_M, load_drive, score_drive
from mobilemap.trajectory import ekf
from mobilemap.trajectory.platform import platform_preset
from mobilemap.trajectory.rts import rts_smooth

needs_real = pytest.mark.skipif(not DRIVE.exists(), reason="realdata not available")


def _config() -> ekf.EkfConfig:
    return ekf.EkfConfig(
        antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125, **platform_preset("car").ekf
    )


@needs_real
@pytest.mark.slow
def test_drive_outages_forward_and_smoother() -> None:
    d = load_drive()
    fwd = ekf.ekf_forward(d.gnss, d.imu, config=_config())
    # every consistent fix taken: no restart, hardly a rejection (two fixes of 2,000 and more)
    assert fwd.n_updates["restarts"] == 0
    assert fwd.n_updates["rejected"] <= 10
    assert fwd.n_updates["heading_resets"] == 0
    f = score_drive(fwd.to_trajectory("ekf"), d)
    s = score_drive(rts_smooth(fwd).to_trajectory("ekf-rts"), d)
    assert f["rms_m"] <= 3.5
    assert s["rms_m"] <= 0.30
    assert s["max_m"] <= 0.60
    assert 0.90 <= s["coverage95"] <= 0.995
    assert s["outside_rms_m"] < 0.03  # the RTK fixes are followed outside the outages


@needs_real
def test_zupt_never_while_the_gnss_positions_move() -> None:
    d = load_drive()
    prep = ekf._prepare(d.gnss, d.imu, None, None, None, _config())
    g = d.gnss_all
    # motion from the RTK positions themselves (not the lagging velocities): more than 5 cm
    # in the 0.5 s around a fix (4 Hz fixes: the neighbours on either side)
    m = 6.37e6
    dn = (g.lat_rad[2:] - g.lat_rad[:-2]) * m
    de = (g.lon_rad[2:] - g.lon_rad[:-2]) * m * np.cos(g.lat_rad[0])
    moving_t = g.t_gps_s[1:-1][np.hypot(dn, de) > 0.05]
    t = d.imu.t_gps_s
    i = np.clip(np.searchsorted(t, moving_t), 0, t.size - 1)
    zupt = prep["zupt_ok"]
    assert zupt.sum() > 1000  # there are stops (200-208 s, 265 s, the end)
    assert not zupt[i].any()
    # and it ends before each pull-away: none in the 0.5 s before the first moving fix
    starts = moving_t[np.r_[True, np.diff(moving_t) > 1.0]]
    for ts in starts:
        assert not zupt[(t >= ts - 0.5) & (t <= ts)].any()
