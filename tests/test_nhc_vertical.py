"""The vertical row of the non-holonomic constraint (issue 11.5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import ConfigError
from mobilemap.io.truth import truth_outages, truth_trajectory
from mobilemap.pipeline.trajectory_step import run_trajectory
from mobilemap.project import trajectory_options
from mobilemap.sim.project import simulate_project
from mobilemap.trajectory.ekf import NHC_VERTICAL_OFF_SD_MPS, nhc_vertical_sd
from mobilemap.trajectory.ekf_config import EkfConfig
from mobilemap.trajectory.evaluate import errors_vs_truth


def test_vertical_row_sd() -> None:
    cfg = EkfConfig(nhc_sd_mps=0.2)
    assert nhc_vertical_sd(cfg) == pytest.approx(0.2)
    given = EkfConfig(nhc_sd_mps=0.2, nhc_vertical_sd_mps=0.05)
    assert nhc_vertical_sd(given) == pytest.approx(0.05)


def test_vertical_sd_option_reaches_the_filter() -> None:
    topts = trajectory_options({"nhc_vertical_sd_mps": 0.1})
    assert topts.ekf_overrides()["nhc_vertical_sd_mps"] == pytest.approx(0.1)
    with pytest.raises(ConfigError):
        trajectory_options({"nhc_vertical_sd_mps": -1.0})


@pytest.mark.slow
def test_vertical_row_on_ahrs_output_against_truth(tmp_path: Path) -> None:
    """Boulevard seed 63 (150 s, A1 packets, used by no tuning), as a user runs it.

    Measured with the row (the default) / without it: vertical RMSE inside the RTK outages
    0.032 / 0.432 m, outside 0.012 / 0.231 m; pitch RMSE inside 0.10 / 0.33 deg.
    """
    simulate_project(
        tmp_path, "boulevard", seed=63, duration_s=150.0, camera=False, reference=False
    )
    truth = truth_trajectory(tmp_path / "truth" / "trajectory.npz")
    outages = truth_outages(tmp_path / "truth")
    res = {}
    for name, opts in (("on", {}), ("off", {"nhc_vertical_sd_mps": NHC_VERTICAL_OFF_SD_MPS})):
        traj, _ = run_trajectory(tmp_path, method="ekf-rts", options=opts)
        e = errors_vs_truth(traj, truth)
        ins = np.zeros(e.t_gps_s.size, dtype=bool)
        for a, b in outages:
            ins |= (e.t_gps_s >= a) & (e.t_gps_s <= b)
        assert ins.sum() > 100
        res[name] = (
            float(np.sqrt(np.mean(e.pos_ned_m[ins, 2] ** 2))),
            float(np.sqrt(np.mean(e.pos_ned_m[~ins, 2] ** 2))),
            float(np.degrees(np.sqrt(np.mean(e.rpy_rad[ins, 1] ** 2)))),
        )
    print(res)
    on, off = res["on"], res["off"]
    assert on[0] < 0.1 and on[0] < 0.5 * off[0], res
    assert on[1] < 0.05 and on[1] < 0.5 * off[1], res
    assert on[2] < off[2], res
