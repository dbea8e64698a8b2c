"""The GNSS/INS filter on the real car drive with the data authors' outage schedule.

11 RTK outages of 15 s (one every 45 s, the first 40 s after the first GNSS epoch) cut from the
RTKLIB solution; scored against the ORIGINAL RTK-fixed epochs like
``../shared/checks/08-trajectory.py score`` (:mod:`drive_fixture`). The process noise of
:func:`mobilemap.trajectory.ekf_config.platform_settings` ("car") was tuned on this drive (the
only real vehicle recording there is), so these tests check the filter's behaviour on it (no
restarts, the smoother's figures and an honest ellipse), not a generalisation.
"""

from __future__ import annotations

import numpy as np
import pytest
from drive_fixture import DRIVE, LEVER_ARM_B_M, load_drive, score_drive

from mobilemap.trajectory import ekf
from mobilemap.trajectory.ekf_config import platform_settings
from mobilemap.trajectory.rts import rts_smooth

needs_real = pytest.mark.skipif(not DRIVE.exists(), reason="realdata not available")


def _config() -> ekf.EkfConfig:
    return ekf.EkfConfig(
        antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125, **platform_settings("car")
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
def test_zupt_ends_before_the_pull_away() -> None:
    d = load_drive()
    prep = ekf._prepare(d.gnss, d.imu, None, None, None, _config())
    g = d.gnss
    # the pull-away from the GNSS positions (not the lagging velocities): 5 cm from the parked
    # position
    m = 6.37e6
    dn = (g.lat_rad - g.lat_rad[0]) * m
    de = (g.lon_rad - g.lon_rad[0]) * m * np.cos(g.lat_rad[0])
    t_move = float(g.t_gps_s[np.argmax(np.hypot(dn, de) > 0.05)])
    t = d.imu.t_gps_s
    zupt = prep["zupt_ok"]
    first = t < t_move + 5.0
    assert zupt[(t > t[0] + 5.0) & (t < t_move - 3.0)].mean() > 0.9  # parked: ZUPT on
    assert not zupt[first & (t >= t_move - 0.2)].any()  # none from the pull-away on
