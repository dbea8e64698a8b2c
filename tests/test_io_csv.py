"""Generic CSV tables, GNSS and IMU CSV readers."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from mobilemap import timebase
from mobilemap.errors import ConfigError, ParseError
from mobilemap.io.csvtable import G0_MPS2, read_csv_table, read_gnss_csv, read_imu_csv
from mobilemap.records import FixQuality

TABLE = """# a comment
time;lat;lon;alt;q
100.0;45.5;4.25;200.0;4
100.5;45.6;4.26;201.0;5

101.0;bad;4.27;202.0;4
101.5;45.7
102.0;45.8;4.28;;1
"""


def test_table_by_name_sniffs_delimiter_and_reports_bad_rows() -> None:
    res = read_csv_table(
        io.StringIO(TABLE),
        {"t": "time", "lat": "lat", "h": "alt"},
        units={"lat": "deg"},
        on_error="skip",
    )
    d, rep = res.data, res.report
    np.testing.assert_array_equal(d["t"], [100.0, 100.5, 102.0])
    np.testing.assert_allclose(d["lat"], np.deg2rad([45.5, 45.6, 45.8]), rtol=0, atol=1e-15)
    assert math.isnan(d["h"][2])
    np.testing.assert_array_equal(d["line"], [3, 4, 8])
    assert rep.records == 3
    assert dict(rep.rejected_by_reason) == {"non_numeric": 1, "malformed": 1}
    assert "line 6" in rep.issues[0] and "'bad'" in rep.issues[0]
    assert "line 7" in rep.issues[1]


def test_table_raise_names_line() -> None:
    with pytest.raises(ParseError) as ei:
        read_csv_table(io.StringIO(TABLE), {"t": "time", "lat": "lat"})
    assert ei.value.line == 6


def test_table_by_index_whitespace_no_header() -> None:
    text = "1 2 3\n4 5 6\n"
    d = read_csv_table(io.StringIO(text), {"a": 2, "b": 0}, units={"a": "mm"}).data
    np.testing.assert_allclose(d["a"], [0.003, 0.006])
    np.testing.assert_array_equal(d["b"], [1.0, 4.0])


def test_unknown_column_and_unit() -> None:
    with pytest.raises(ConfigError, match="'nope'"):
        read_csv_table(io.StringIO(TABLE), {"t": "nope"})
    with pytest.raises(ConfigError, match="furlong"):
        read_csv_table(io.StringIO(TABLE), {"t": "time"}, units={"t": "furlong"})


def test_gnss_csv_week_tow_and_quality() -> None:
    text = "week,tow,lat,lon,h,fix\n2374,345600.0,48.0,2.0,100,4\n2374,345601.0,48.1,2.1,101,5\n"
    fx = read_gnss_csv(
        io.StringIO(text),
        {"week": "week", "tow": "tow", "lat": "lat", "lon": "lon", "h": "h", "quality": "fix"},
        time="week_tow",
    ).data
    np.testing.assert_allclose(fx.t_gps_s, 2374 * 604800 + np.array([345600.0, 345601.0]))
    assert list(fx.quality) == [FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT]
    np.testing.assert_allclose(fx.lat_rad, np.deg2rad([48.0, 48.1]))
    assert np.isnan(fx.vel_ned_mps).all()


def test_gnss_csv_unix_time_uses_leap_seconds() -> None:
    unix = 1_700_000_000.0  # 2023: GPS - UTC = 18 s
    text = f"t,lat,lon,h\n{unix},1,2,3\n{unix + 1},1,2,3\n"
    fx = read_gnss_csv(
        io.StringIO(text), {"t": "t", "lat": "lat", "lon": "lon", "h": "h"}, time="unix"
    ).data
    assert fx.t_gps_s[0] == pytest.approx(unix - 315964800 + 18.0, abs=1e-6)
    assert fx.t_gps_s[0] == pytest.approx(float(timebase.unix2gps(unix)))


def test_gnss_csv_rejects_time_going_back() -> None:
    text = "t,lat,lon,h\n10,1,2,3\n9,1,2,3\n11,1,2,3\n"
    res = read_gnss_csv(
        io.StringIO(text), {"t": "t", "lat": "lat", "lon": "lon", "h": "h"}, on_error="skip"
    )
    np.testing.assert_array_equal(res.data.t_gps_s, [10.0, 11.0])
    assert res.report.rejected_by_reason["time_order"] == 1
    assert res.report.records == 2
    assert "line 3" in res.report.issues[0]


def test_imu_csv_units_converted() -> None:
    text = "t,ax,ay,az,gx,gy,gz\n1000.0,0,0,1,90,0,-180\n1000.01,0.5,0,1,0,0,0\n"
    cmap = {k: k for k in ("t", "ax", "ay", "az", "gx", "gy", "gz")}
    units = {"ax": "g", "ay": "g", "az": "g", "gx": "deg/s", "gy": "deg/s", "gz": "deg/s"}
    imu = read_imu_csv(io.StringIO(text), cmap, units=units, time_offset_s=-0.5).data
    np.testing.assert_allclose(imu.accel_mps2[0], [0, 0, G0_MPS2])
    np.testing.assert_allclose(imu.accel_mps2[1, 0], 0.5 * G0_MPS2)
    np.testing.assert_allclose(imu.gyro_radps[0], [np.pi / 2, 0, -np.pi])
    np.testing.assert_allclose(imu.t_gps_s, [999.5, 999.51])
