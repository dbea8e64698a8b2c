"""RTKLIB .pos, .tag and tagged IMU CSV, on the realdata gnss-imu recordings."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import FormatNotSupported, ParseError
from mobilemap.io.rtklib import read_imu_csv_rtklib, read_rtklib_pos, read_rtklib_tag
from mobilemap.records import FixQuality
from realdata import REAL

DRIVE = REAL / "gnss-imu-drive"
WALK = REAL / "gnss-imu-walk"
needs_real = pytest.mark.skipif(not DRIVE.exists(), reason="realdata not available")


def _gpst(*args: int) -> float:
    return (dt.datetime(*args) - dt.datetime(1980, 1, 6)).total_seconds()


@needs_real
def test_drive_pos_facts() -> None:
    res = read_rtklib_pos(DRIVE / "gnss_1934_sf.pos")
    fx, rep = res.data, res.report
    assert rep.rejected == 0 and rep.records == len(fx) == 2197
    assert rep.extra["time_system"] == "GPST"
    # first epoch 2025/07/08 19:34:18.499 GPST, 4 Hz, 549 s
    assert fx.t_gps_s[0] == pytest.approx(_gpst(2025, 7, 8, 19, 34, 18) + 0.499, abs=1e-6)
    np.testing.assert_allclose(np.diff(fx.t_gps_s), 0.25, atol=1e-6)
    assert fx.t_gps_s[-1] - fx.t_gps_s[0] == pytest.approx(549.0, abs=0.01)
    assert np.rad2deg(fx.lat_rad[0]) == pytest.approx(40.0966268, abs=1e-9)
    assert np.rad2deg(fx.lon_rad[0]) == pytest.approx(-105.1474483, abs=1e-9)
    assert fx.h_m[0] == pytest.approx(1601.474)
    assert set(np.unique(fx.quality)) <= {FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT}
    assert (fx.quality == FixQuality.RTK_FIXED).sum() == 2189
    assert fx.n_sats[0] == 21
    assert fx.sd_n_m[0] == pytest.approx(0.0098995) and fx.sd_d_m[0] == pytest.approx(0.01)
    # vu = 0.009 up -> vd = -0.009
    np.testing.assert_allclose(fx.vel_ned_mps[0], [0.01, -0.002, -0.009])
    assert fx.sd_vel_mps[0] == pytest.approx(0.0586899)
    assert set(rep.extra["columns"]) >= {"sdne", "sdeu", "sdun", "age", "ratio", "sdvun"}


@needs_real
def test_walk_pos_fixed_then_float() -> None:
    fx = read_rtklib_pos(WALK / "gnss_1730_sf.pos").data
    q = fx.quality
    assert set(np.unique(q)) == {FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT}
    assert q[0] == FixQuality.RTK_FIXED and q[-1] == FixQuality.RTK_FLOAT
    assert fx.t_gps_s[-1] - fx.t_gps_s[0] == pytest.approx(133.75, abs=1e-6)


def _pos_text(time_label: str, rows: list[str]) -> str:
    head = (
        "% program   : RTKLIB\n"
        f"%  {time_label}   latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)"
        "   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n"
    )
    return head + "\n".join(rows) + "\n"


def test_pos_utc_converted_and_bad_rows(tmp_path: Path) -> None:
    row = "2020/01/01 00:00:{s} 45.0 5.0 300.0 5 8 1.0 1.0 2.0 0 0 0 0.0 0.0"
    text = _pos_text(
        "UTC", [row.format(s="00.000"), "2020/01/01 00:00:01.000 45.0 5.0", row.format(s="02.000")]
    )
    p = tmp_path / "a.pos"
    p.write_text(text)
    with pytest.raises(ParseError) as ei:
        read_rtklib_pos(p)
    assert ei.value.line == 4
    res = read_rtklib_pos(p, on_error="skip")
    # 2020: GPS = UTC + 18 s
    assert res.data.t_gps_s[0] == pytest.approx(_gpst(2020, 1, 1) + 18.0, abs=1e-6)
    assert res.data.quality[0] == FixQuality.SINGLE
    assert res.report.rejected_by_reason == {"malformed": 1}
    assert np.isnan(res.data.vel_ned_mps).all()


def test_pos_week_tow_and_unsupported_format(tmp_path: Path) -> None:
    p = tmp_path / "b.pos"
    p.write_text(_pos_text("GPST", ["2100 345600.000 45.0 5.0 300.0 1 8 1 1 2 0 0 0 0 0"]))
    fx = read_rtklib_pos(p).data
    assert fx.t_gps_s[0] == 2100 * 604800 + 345600.0
    assert fx.quality[0] == FixQuality.RTK_FIXED
    q = tmp_path / "c.pos"
    q.write_text("%  GPST  x-ecef(m) y-ecef(m) z-ecef(m) Q ns\n")
    with pytest.raises(FormatNotSupported, match="lat/lon/height"):
        read_rtklib_pos(q)


@needs_real
def test_tag_header_and_records() -> None:
    res = read_rtklib_tag(DRIVE / "imu_1934.csv.tag")
    tag = res.data
    assert tag.text == "TIMETAG RTKLIB demo5"
    assert tag.tick_f_ms == 1132621244
    assert tag.t_start_gps_s == pytest.approx(1752003261 - 315964800 + 0.854, abs=1e-9)
    assert len(tag.tick_ms) == 37632 and res.report.extra["record_size"] == 8
    assert tag.tick_ms[0] == 131 and int(tag.fpos[0]) == 37
    assert np.all(np.diff(tag.fpos.astype(np.int64)) >= 0)


def test_tag_truncated(tmp_path: Path) -> None:
    hdr = np.zeros(1, [("text", "S60"), ("tick_f", "<u4"), ("time", "<u4"), ("sec", "<f8")])
    hdr["text"], hdr["time"], hdr["sec"] = b"TIMETAG RTKLIB test", 315964800 + 1000, 0.5
    rec = np.array([(10, 100), (20, 250)], dtype=[("tick", "<u4"), ("fpos", "<u4")])
    p = tmp_path / "x.tag"
    p.write_bytes(hdr.tobytes() + rec.tobytes() + b"\x01\x02\x03")
    with pytest.raises(ParseError) as ei:
        read_rtklib_tag(p)
    assert ei.value.offset == 76 + 16
    res = read_rtklib_tag(p, on_error="skip")
    assert res.data.t_start_gps_s == 1000.5
    np.testing.assert_allclose(res.data.times_gps_s(), [1000.51, 1000.52])
    assert res.report.rejected_by_reason == {"truncated": 1}


@needs_real
def test_drive_imu_facts() -> None:
    res = read_imu_csv_rtklib(DRIVE / "imu_1934.csv")
    imu, rep = res.data, res.report
    assert len(imu) == 54860 and rep.rejected == 0
    span = imu.t_gps_s[-1] - imu.t_gps_s[0]
    assert span == pytest.approx(549.0, abs=0.5)
    assert (len(imu) - 1) / span == pytest.approx(100.0, rel=0.002)
    assert rep.extra["line_ending"] == "lf-from-crlf"
    # IMU crystal vs GPS-disciplined PC clock: tens of ppm at most
    assert abs(rep.extra["clock_scale"] - 1.0) < 1e-4
    assert rep.extra["fit_residual_std_s"] < 0.01
    # first sample arrives a fraction of a second after the file was opened
    assert 0.0 < imu.t_gps_s[0] - rep.extra["t_start_gps_s"] < 0.5
    # at rest: about 1.013 g on z, in m/s^2
    assert np.linalg.norm(imu.accel_mps2[:100].mean(axis=0)) == pytest.approx(
        1.013 * 9.80665, rel=0.01
    )
    assert imu.accel_mps2[0, 0] == pytest.approx(0.119 * 9.80665)
    assert imu.gyro_radps[0, 1] == pytest.approx(np.deg2rad(3.082))


@needs_real
def test_walk_imu_cut_lines_and_duration() -> None:
    with pytest.raises(ParseError) as ei:
        read_imu_csv_rtklib(WALK / "imu_1730.csv")
    assert ei.value.line == 1
    res = read_imu_csv_rtklib(WALK / "imu_1730.csv", on_error="skip", time_offset_s=-0.125)
    imu, rep = res.data, res.report
    assert rep.rejected_by_reason == {"malformed": 1, "truncated": 1}
    assert len(imu) == 20455
    span = imu.t_gps_s[-1] - imu.t_gps_s[0]
    assert span == pytest.approx(134.25, abs=0.1)
    # rows at ~152 Hz but the IMU updates at 100 Hz: repeated rows are kept and counted
    distinct = len(imu) - rep.extra["repeated_samples"]
    assert distinct / span == pytest.approx(100.0, rel=0.02)


@pytest.mark.parametrize("shift", [1, 40, 200])
def test_swapped_pos_epochs_rejected_alone(tmp_path: Path, shift: int) -> None:
    """Two real epochs that change places cost those two epochs, counted as time_order.

    The reader once rejected every epoch earlier than the latest time so far: one epoch from
    20 s in the future then dropped the 80 after it (503 of 536 with a larger swap), silently.
    """
    src = WALK / "gnss_1730_sf.pos"
    lines = src.read_text().splitlines(keepends=True)
    data = [i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("%")]
    a, b = data[len(data) // 2 - shift], data[len(data) // 2 + shift]
    lines[a], lines[b] = lines[b], lines[a]
    p = tmp_path / "swapped.pos"
    p.write_text("".join(lines))
    ref = read_rtklib_pos(src).data
    res = read_rtklib_pos(p, on_error="skip")
    rep = res.report
    want = 2
    assert rep.rejected_by_reason == {"time_order": want}
    assert rep.records == len(data) - want == len(res.data)
    assert np.all(np.diff(res.data.t_gps_s) >= 0)
    # every kept epoch is one of the original file, at its own time
    assert np.isin(res.data.t_gps_s, ref.t_gps_s).all()
    j = np.searchsorted(ref.t_gps_s, res.data.t_gps_s)
    np.testing.assert_array_equal(res.data.lat_rad, ref.lat_rad[j])
    with pytest.raises(ParseError, match="out of time order"):
        read_rtklib_pos(p)


def _imu_files(tmp_path: Path, lines: list[str], crlf: bool) -> Path:
    """An IMU CSV and its tag (8-byte records: one write per line, 10 ms apart)."""
    from mobilemap.io.rtklib import TAG_HEADER_DTYPE, TAG_RECORD4_DTYPE

    end = "\r\n" if crlf else "\n"
    data = "".join(s + end for s in lines).encode("ascii")
    csv = tmp_path / "imu.csv"
    csv.write_bytes(data)
    h = np.zeros(1, TAG_HEADER_DTYPE)
    h["text"] = b"TIMETAG RTKLIB demo5"
    h["time"] = 1_700_000_000
    rec = np.zeros(len(lines), TAG_RECORD4_DTYPE)
    rec["tick"] = 10 * np.arange(1, len(lines) + 1)
    rec["fpos"] = np.cumsum([len(s) + len(end) for s in lines])
    (tmp_path / "imu.csv.tag").write_bytes(h.tobytes() + rec.tobytes())
    return csv


@pytest.mark.parametrize("crlf", [False, True])
def test_imu_csv_whole_file_reading_equals_line_by_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, crlf: bool
) -> None:
    """The vectorised reading of a clean file gives the bytes of the line-by-line one."""
    import mobilemap.io.rtklib as rtk

    rng = np.random.default_rng(5)
    v = rng.normal(size=(400, 6)) * [0.3, 0.3, 1.0, 50.0, 50.0, 50.0]
    lines = [
        ",".join(f"{x:.{3 + i % 4}f}" for x in row) + f", {1000 + 10 * i}"
        for i, row in enumerate(v)
    ]
    lines[7] = " " + lines[7] + " "  # blanks around a line, as float() reads them
    csv = _imu_files(tmp_path, lines, crlf)
    fast = read_imu_csv_rtklib(csv)
    assert rtk._imu_lines_fast(csv.read_bytes(), csv.read_text(), *_nl_starts(csv)) is not None
    monkeypatch.setattr(rtk, "_imu_lines_fast", lambda *a: None)
    slow = read_imu_csv_rtklib(csv)
    for f in ("t_gps_s", "accel_mps2", "gyro_radps"):
        assert getattr(fast.data, f).tobytes() == getattr(slow.data, f).tobytes()
    assert fast.report.records == slow.report.records == 400
    assert fast.report.extra.keys() == slow.report.extra.keys()
    for k, x in fast.report.extra.items():
        assert x == slow.report.extra[k]


def _nl_starts(csv: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    buf = csv.read_bytes()
    nl = np.flatnonzero(np.frombuffer(buf, np.uint8) == 10)
    return nl, np.r_[0, nl[:-1] + 1], np.zeros(nl.size + 1, dtype=np.int64)


@pytest.mark.parametrize("bad", ["1,2,3,4,5,6", "1,2,x,4,5,6,1040", "1,2,,4,5,6,1040", "   "])
def test_imu_csv_bad_line_read_line_by_line(tmp_path: Path, bad: str) -> None:
    """A line with another field count, a non-numeric or empty field, or a blank line: the
    whole-file reading gives way to the line-by-line one, which rejects (or skips) it alone."""
    lines = [f"0.1,0.2,1.0,0.5,0.6,0.7,{1000 + 10 * i}" for i in range(20)]
    lines[4] = bad
    res = read_imu_csv_rtklib(_imu_files(tmp_path, lines, False), on_error="skip")
    assert len(res.data) == 19
    expected = {} if not bad.strip() else {"malformed" if bad.count(",") != 6 else "non_numeric": 1}
    assert res.report.rejected_by_reason == expected
