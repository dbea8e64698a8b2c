"""Which sd the vertical row of the non-holonomic constraint gets (issue 11.5)."""

from __future__ import annotations

import pytest

from mobilemap.errors import ConfigError
from mobilemap.project import trajectory_options
from mobilemap.trajectory.ekf import NHC_VERTICAL_OFF_SD_MPS, nhc_vertical_sd
from mobilemap.trajectory.ekf_config import EkfConfig


def test_vertical_row_dropped_on_ahrs_output_only() -> None:
    cfg = EkfConfig(nhc_sd_mps=0.2)
    assert nhc_vertical_sd(cfg, ahrs_imu=True) == NHC_VERTICAL_OFF_SD_MPS
    assert nhc_vertical_sd(cfg, ahrs_imu=False) == pytest.approx(0.2)
    given = EkfConfig(nhc_sd_mps=0.2, nhc_vertical_sd_mps=0.05)
    assert nhc_vertical_sd(given, ahrs_imu=True) == pytest.approx(0.05)
    assert nhc_vertical_sd(given, ahrs_imu=False) == pytest.approx(0.05)


def test_vertical_sd_option_reaches_the_filter() -> None:
    topts = trajectory_options({"nhc_vertical_sd_mps": 0.1})
    assert topts.ekf_overrides()["nhc_vertical_sd_mps"] == pytest.approx(0.1)
    with pytest.raises(ConfigError):
        trajectory_options({"nhc_vertical_sd_mps": -1.0})
