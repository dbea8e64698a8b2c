"""The settings model of project.toml: every bad setting refused at load, with its key and table.

Each case writes a project.toml, breaks one setting and asserts that ``load_project`` (or the
calibration reader) raises ConfigError naming the key, its table and, for an unknown key, the
closest valid one; ``run_project`` stops before any stage (no products/ folder).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from mobilemap.errors import ConfigError
from mobilemap.io.calibration_toml import read_calibration_toml, write_calibration_toml
from mobilemap.pipeline.run import run_project
from mobilemap.project import (
    ProjectConfig,
    RawFiles,
    TrajectoryOptions,
    load_project,
    resolve_scanner_latency,
    save_project,
)
from mobilemap.records import (
    DEFAULT_SCANNER_LATENCY_S,
    DEFAULT_SD_SCANNER_LATENCY_S,
    Calibration,
)

GOOD = """\
version = 1
gps_week = 1580
leap_seconds = 15

[raw]
rtk = "raw/rtk.nmea"

[options.sync]
ahrs_logger_delay_s = 0.002
sd_ahrs_logger_delay_s = 0.0005
clock_source = "ahrs"

[options.calibration]
antenna_lever_arm_m = [-0.2, 0.0, -1.1]
sd_antenna_lever_arm_m = 0.001

[options.georeference]
range_sd_const_m = 0.005
h_angle_sd_rad = 1e-4
"""


def _project(tmp_path: Path, text: str) -> Path:
    (tmp_path / "project.toml").write_text(text)
    return tmp_path


def _set(table: str, key: str, value: str) -> str:
    """GOOD with ``key = value`` in [table] ("" = top level), in place of the key if there."""
    text = re.sub(rf"(?m)^{key} = .*\n", "", GOOD)
    if table == "":
        return f"{key} = {value}\n" + text
    head = f"[{table}]\n"
    if head in text:
        return text.replace(head, head + f"{key} = {value}\n")
    return text + f"\n{head}{key} = {value}\n"


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_project(_project(tmp_path, text))
    return str(info.value)


def test_good_settings_load_with_defaults_filled(tmp_path: Path) -> None:
    cfg = load_project(_project(tmp_path, GOOD))
    sync = cfg.stage_options("sync")
    assert sync["ahrs_logger_delay_s"] == 0.002 and sync["clock_source"] == "ahrs"
    # defaults filled; keys meaning "the next source" absent
    assert sync["turn_periods"] == 1.0 and sync["shutter_delay_s"] == 0.0
    assert "latency_s" not in sync and "rtk_output_delay_s" not in sync
    assert cfg.stage_options("calibration")["antenna_lever_arm_m"] == [-0.2, 0.0, -1.1]
    assert cfg.stage_options("georeference") == {"range_sd_const_m": 0.005, "h_angle_sd_rad": 1e-4}
    assert cfg.trajectory_options() == TrajectoryOptions()
    # saved as written (no defaults added to the file), read back equal
    save_project(cfg, tmp_path / "again.toml")
    assert load_project(tmp_path / "again.toml") == cfg
    assert "turn_periods" not in (tmp_path / "again.toml").read_text()


@pytest.mark.parametrize(
    ("table", "typo", "valid"),
    [
        ("options.sync", "ahrs_loger_delay_s", "ahrs_logger_delay_s"),
        ("options.sync", "sd_latncy_s", "sd_latency_s"),
        ("options.calibration", "scanner_latency", "scanner_latency_s"),
        ("options.georeference", "range_sd_const", "range_sd_const_m"),
        ("raw", "rtk_arival", "rtk_arrival"),
        ("", "gps_wek", "gps_week"),
    ],
)
def test_unknown_key_names_itself_its_table_and_the_closest_key(
    tmp_path: Path, table: str, typo: str, valid: str
) -> None:
    msg = _error(tmp_path, _set(table, typo, "1"))
    assert f"{typo}: unknown key (did you mean {valid}?)" in msg
    if table:
        assert f"[{table}] {typo}" in msg
    assert str(tmp_path / "project.toml") in msg


def test_unknown_key_without_a_close_one_and_unknown_table(tmp_path: Path) -> None:
    msg = _error(tmp_path, _set("options.sync", "zzz", "1"))
    assert "[options.sync] zzz: unknown key" in msg and "did you mean" not in msg
    msg = _error(tmp_path, GOOD + "\n[options.synk]\nlatency_s = 0.01\n")
    assert "[options.synk]: unknown table (did you mean sync?)" in msg


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [
        ("", "gps_week", '"1580"'),  # a string is not a week number
        ("", "leap_seconds", "15.0"),
        ("options.sync", "ahrs_logger_delay_s", '"0.002"'),
        ("options.sync", "clock_source", '"gps"'),
        ("options.sync", "turn_periods", "true"),
        ("options.calibration", "antenna_lever_arm_m", "[1.0, 2.0]"),
        ("options.calibration", "target_sd_m", '"2 mm"'),
        ("options.sync", "camera_utc_offset", '"1h"'),
    ],
)
def test_wrong_type_refused(tmp_path: Path, table: str, key: str, value: str) -> None:
    msg = _error(tmp_path, _set(table, key, value))
    assert key in msg and "unknown key" not in msg


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [
        ("options.sync", "ahrs_logger_delay_s", "-0.5"),
        ("options.sync", "sd_latency_s", "-0.001"),
        ("options.sync", "latency_s", "-0.015"),
        ("options.sync", "rtk_baud", "0"),
        ("options.sync", "rtk_output_delay_s", "nan"),
        ("options.calibration", "scanner_latency_s", "-0.5"),
        ("options.calibration", "target_sd_m", "0.0"),
        ("options.calibration", "ahrs_run_sd_deg", "[0.5, 0.5, 200.0]"),
        ("options.georeference", "v_angle_sd_rad", "4.0"),
        ("options.georeference", "range_sd_per_m", "-inf"),
    ],
)
def test_out_of_range_refused(tmp_path: Path, table: str, key: str, value: str) -> None:
    msg = _error(tmp_path, _set(table, key, value))
    assert f"[{table}] {key} = " in msg


def test_bad_setting_stops_run_before_any_stage(tmp_path: Path) -> None:
    root = _project(tmp_path, _set("options.sync", "ahrs_loger_delay_s", "0.5"))
    with pytest.raises(ConfigError, match="did you mean ahrs_logger_delay_s"):
        run_project(root)
    assert not (root / "products").exists()


def test_bad_table_in_python_refused() -> None:
    with pytest.raises(ConfigError, match=r"\[options.georeference\] must be a table"):
        ProjectConfig(gps_week=1580, options={"georeference": 3})
    with pytest.raises(ConfigError, match=r"\[options.sync\] ahrs_logger_delay_s = -0.5"):
        ProjectConfig(gps_week=1580, options={"sync": {"ahrs_logger_delay_s": -0.5}})


def test_negative_latency_in_calibration_file_refused(tmp_path: Path) -> None:
    p = tmp_path / "calibration.toml"
    write_calibration_toml(p, Calibration(scanner_latency_s=0.012, sd_scanner_latency_s=0.001))
    assert read_calibration_toml(p).scanner_latency_s == 0.012
    p.write_text(p.read_text().replace("scanner_latency_s = 0.012", "scanner_latency_s = -0.5"))
    with pytest.raises(ConfigError, match=r"calibration.toml: \[time\] scanner_latency_s = -0.5"):
        read_calibration_toml(p)


def test_latency_precedence_table() -> None:
    """One table: argument > [options.calibration] > [options.sync] > files > default."""
    file_cal = Calibration(scanner_latency_s=0.011, sd_scanner_latency_s=0.0007)
    files = [("calibration.toml", lambda: file_cal)]

    def cfg(**tables: dict[str, float]) -> ProjectConfig:
        return ProjectConfig(gps_week=1580, raw=RawFiles(), options=dict(tables))

    both = cfg(
        calibration={"scanner_latency_s": 0.013, "sd_scanner_latency_s": 0.0003},
        sync={"latency_s": 0.012},
    )
    assert resolve_scanner_latency(both, files, latency_s=0.02, sd_latency_s=0.001) == (
        0.02,
        0.001,
        "argument",
    )
    assert resolve_scanner_latency(both, files) == (0.013, 0.0003, "options.calibration")
    # a latency without its sd gets the one default sd
    only_sync = cfg(sync={"latency_s": 0.012})
    assert resolve_scanner_latency(only_sync, files) == (
        0.012,
        DEFAULT_SD_SCANNER_LATENCY_S,
        "options.sync",
    )
    assert resolve_scanner_latency(cfg(), files) == (0.011, 0.0007, "calibration.toml")
    called: list[int] = []
    resolve_scanner_latency(only_sync, [("x", lambda: called.append(1) or file_cal)])
    assert not called  # a file is read only when it is the source
    v, sd, src = resolve_scanner_latency(cfg())
    assert (v, src) == (DEFAULT_SCANNER_LATENCY_S, "default")
    # the default: a uniform over 10-20 ms (thesis 7.5.2), the same as Calibration's
    assert sd == pytest.approx(0.01 / math.sqrt(12.0))
    assert Calibration().sd_scanner_latency_s == sd


@pytest.mark.parametrize("crs", ["EP.csv", "Lambert 93", "EPSG:9999999"])
def test_crs_not_a_definition_refused_quickly(tmp_path: Path, crs: str) -> None:
    """A guessed name is refused by its form, before pyproj searches its database (fuzz: 1.2 s
    for "EP.csv"); an unknown code by pyproj."""
    import time

    text = f'version = 1\ngps_week = 1580\n[crs]\noutput = "{crs}"\n'
    t0 = time.process_time()
    msg = _error(tmp_path, text)
    assert time.process_time() - t0 < 0.5
    assert "crs" in msg and crs in msg
