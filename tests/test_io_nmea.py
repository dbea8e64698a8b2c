"""NMEA 0183 reader and writer: sentences of annex A, epochs, dates, damage, round trips."""

from __future__ import annotations

import datetime as dt
import io
import math
import re
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mobilemap import timebase
from mobilemap.errors import (
    ChecksumError,
    ConfigError,
    MobilemapError,
    ParseError,
    TruncatedRecordError,
)
from mobilemap.io.nmea import iter_nmea_sentences, read_nmea, write_nmea
from mobilemap.records import FixQuality, GnssFixes
from realdata import REAL

PYUBX2 = REAL / "ublox-pyubx2"
CAPTURES = sorted(PYUBX2.glob("*")) if PYUBX2.is_dir() else []
needs_real = pytest.mark.skipif(not CAPTURES, reason="realdata/ublox-pyubx2 not available")


def cs(body: str) -> str:
    """'$body*hh' with the XOR checksum computed here."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"${body}*{c:02X}"


def nmea(*bodies: str, eol: str = "\r\n") -> bytes:
    return "".join(cs(b) + eol for b in bodies).encode()


# --- independent walk of sentences (no pynmea2, no mobilemap) --------------------------------


def walk_sentences(data: bytes) -> list[tuple[str, int, bytes]]:
    """(kind, offset, raw) of NMEA sentences, skipping UBX frames by their length."""
    out = []
    i, n = 0, len(data)
    while i < n:
        if data[i : i + 2] == b"\xb5\x62" or data[i:] == b"\xb5":
            end = i + 8 + int.from_bytes(data[i + 4 : i + 6], "little") if n - i >= 6 else n + 1
            if end > n and data.find(b"\xb5\x62", i + 2) >= 0:
                # runs past the end but another sync follows: a corrupt length, not a frame
                j = i + 1
                while j < n and data[j] != 0x24 and data[j : j + 2] not in (b"\xb5\x62", b"\xb5"):
                    j += 1
                out.append(("garbage", i, data[i:j]))
                i = j
                continue
            out.append(("ubx" if end <= n else "ubx_truncated", i, data[i:end]))
            i = end
        elif data[i] == 0x24:
            j = data.find(b"\n", i)
            if j < 0:
                done = re.search(rb"\*[0-9A-F]{2}\Z", data[i:]) is not None
                out.append(("nmea" if done else "nmea_truncated", i, data[i:]))
                break
            out.append(("nmea", i, data[i : j + 1]))
            i = j + 1
        else:
            j = i
            while j < n and data[j] != 0x24 and data[j : j + 2] not in (b"\xb5\x62", b"\xb5"):
                j += 1
            assert j > i
            run = data[i:j]
            out.append(("blank" if run.strip(b" \t\r\n") == b"" else "garbage", i, run))
            i = j
    return out


def checksum_ok(raw: bytes) -> bool:
    text = raw.rstrip(b"\r\n").decode()
    star = text.rfind("*")
    if star < 0:
        return False
    c = 0
    for ch in text[1:star]:
        c ^= ord(ch)
    return text[star + 1 :].upper() == f"{c:02X}"


# --- annex A and sentence contents -----------------------------------------------------------


def test_thesis_annex_a_gga_example():
    line = b"$GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M, , *42\r\n"
    res = read_nmea(line, date=dt.date(2011, 5, 3))
    f = res.data
    assert len(f) == 1
    assert np.degrees(f.lat_rad[0]) == pytest.approx(48 + 7.038 / 60, abs=1e-12)
    assert np.degrees(f.lon_rad[0]) == pytest.approx(11 + 31.324 / 60, abs=1e-12)
    assert f.h_m[0] == pytest.approx(545.4 + 46.9)  # MSL + geoid separation = ellipsoidal
    assert f.undulation_m[0] == pytest.approx(46.9)
    assert f.quality[0] == FixQuality.SINGLE and f.n_sats[0] == 8
    assert f.hdop[0] == pytest.approx(0.9)
    # 2011: GPS = UTC + 15 s
    expected = timebase.datetime2gps(dt.datetime(2011, 5, 3, 12, 35, 19))
    assert f.t_gps_s[0] == pytest.approx(expected, abs=1e-6)
    assert (
        f.t_gps_s[0]
        - (dt.datetime(2011, 5, 3, 12, 35, 19) - dt.datetime(1980, 1, 6)).total_seconds()
        == 15
    )


def test_vtg_gst_rmc_zda_and_southern_western_hemispheres():
    data = nmea(
        "GNRMC,101500.00,A,3330.00000,S,07030.00000,W,1.000,45.0,050324,,,A",
        "GNVTG,090.0,T,,M,19.438,N,36.000,K,A",
        "GNGGA,101500.00,3330.00000,S,07030.00000,W,4,12,0.8,100.000,M,20.000,M,1.0,0000",
        "GNGST,101500.00,0.5,0.1,0.05,10.0,0.012,0.034,0.056",
        "GNZDA,101500.00,05,03,2024,00,00",
    )
    res = read_nmea(data)
    f = res.data
    assert res.report.by_type == {"RMC": 1, "VTG": 1, "GGA": 1, "GST": 1, "ZDA": 1}
    assert np.degrees(f.lat_rad[0]) == pytest.approx(-33.5)
    assert np.degrees(f.lon_rad[0]) == pytest.approx(-70.5)
    assert f.quality[0] == FixQuality.RTK_FIXED
    # VTG wins over RMC: 36 km/h due east
    np.testing.assert_allclose(f.vel_ned_mps[0, :2], [0.0, 10.0], atol=1e-12)
    assert np.isnan(f.vel_ned_mps[0, 2])
    assert (f.sd_n_m[0], f.sd_e_m[0], f.sd_d_m[0]) == (0.012, 0.034, 0.056)
    assert f.h_m[0] == pytest.approx(120.0)
    assert f.t_gps_s[0] == pytest.approx(timebase.datetime2gps(dt.datetime(2024, 3, 5, 10, 15)))
    # without VTG, RMC's speed (knots) and course give the velocity
    f2 = read_nmea(nmea(
        "GNRMC,101500.00,A,3330.00000,S,07030.00000,W,1.000,45.0,050324,,,A",
        "GNGGA,101500.00,3330.00000,S,07030.00000,W,4,12,0.8,100.000,M,20.000,M,1.0,0000",
    )).data  # fmt: skip
    v = 1852.0 / 3600.0
    np.testing.assert_allclose(f2.vel_ned_mps[0, :2], [v / math.sqrt(2), v / math.sqrt(2)])


@pytest.mark.parametrize("q", range(9))
def test_every_gga_quality(q):
    data = nmea(f"GPGGA,000001.00,4500.0000,N,00500.0000,E,{q},05,1.0,10.0,M,50.0,M,,")
    f = read_nmea(data, date=dt.date(2020, 1, 1)).data
    assert f.quality[0] == q == FixQuality(q).value


def test_quality_out_of_range_is_malformed():
    data = nmea(
        "GPGGA,000001.00,4500.0000,N,00500.0000,E,9,05,1.0,10.0,M,50.0,M,,",
        "GPGGA,000002.00,4500.0000,N,00500.0000,E,1,05,1.0,10.0,M,50.0,M,,",
    )
    with pytest.raises(ParseError, match="fix quality 9") as info:
        read_nmea(data, date=dt.date(2020, 1, 1))
    assert info.value.line == 1
    res = read_nmea(data, date=dt.date(2020, 1, 1), on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"malformed": 1} and len(res.data) == 1


@pytest.mark.parametrize("talker", ["GP", "GN", "GL", "GA", "BD"])
def test_talkers(talker):
    data = nmea(
        f"{talker}GGA,120000.00,4500.0000,N,00500.0000,E,1,05,1.0,10.0,M,50.0,M,,",
        f"{talker}ZDA,120000.00,01,02,2021,00,00",
    )
    res = read_nmea(data)
    assert len(res.data) == 1 and res.report.extra["talkers"] == {talker: 2}
    assert np.degrees(res.data.lat_rad[0]) == pytest.approx(45.0)


def test_unknown_types_are_ignored_not_rejected():
    data = nmea(
        "GNGSA,A,3,01,02,03,,,,,,,,,,1.5,0.9,1.2",
        "PUBX,00,120000.00,4500.0000,N,00500.0000,E,10.0,G3,1,1,0,0,,1,1,1,5,0,0",
        "GPGGA,120000.00,4500.0000,N,00500.0000,E,1,05,1.0,10.0,M,50.0,M,,",
        "GLGSV,1,1,01,65,10,100,30",
    )
    res = read_nmea(data, date=dt.date(2021, 1, 1))
    assert res.report.extra["ignored_by_type"] == {"GSA": 1, "PUBX": 1, "GSV": 1}
    assert res.report.rejected == 0 and res.report.records == 1


# --- epochs, dates, midnight -----------------------------------------------------------------


def _gga(tod: str) -> str:
    return f"GPGGA,{tod},4500.0000,N,00500.0000,E,1,05,1.0,10.0,M,50.0,M,,"


def test_midnight_crossing_with_date_on_first_epoch_only():
    data = nmea("GPZDA,235959.50,31,12,2016,00,00", _gga("235959.50"), _gga("000000.00"),
                _gga("000000.50"))  # fmt: skip
    f = read_nmea(data).data
    # 2016-12-31 ends with a leap second (GPS - UTC 17 -> 18): 23:59:60 lies between
    t0 = timebase.datetime2gps(dt.datetime(2016, 12, 31, 23, 59, 59, 500000))
    np.testing.assert_allclose(f.t_gps_s - t0, [0.0, 1.5, 2.0], atol=1e-6)


def test_date_carried_backwards_from_a_later_zda():
    data = nmea(_gga("235959.00"), _gga("000001.00"), "GPZDA,000001.00,02,03,2022,00,00")
    f = read_nmea(data).data
    t1 = timebase.datetime2gps(dt.datetime(2022, 3, 2, 0, 0, 1))
    np.testing.assert_allclose(f.t_gps_s, [t1 - 2.0, t1], atol=1e-6)


def test_no_date_raises_or_keeps_seconds_of_day():
    data = nmea(_gga("235958.00"), _gga("235959.00"), _gga("000000.00"))
    with pytest.raises(ConfigError, match="date"):
        read_nmea(data)
    res = read_nmea(data, on_error="skip")
    assert res.report.extra["time_scale"] == "utc_seconds_of_day"
    np.testing.assert_allclose(res.data.t_gps_s, [86398.0, 86399.0, 86400.0])
    arg = read_nmea(data, date=dt.date(2019, 6, 1))
    assert arg.report.extra["time_scale"] == "gps"
    assert arg.data.t_gps_s[2] == pytest.approx(
        timebase.datetime2gps(dt.datetime(2019, 6, 2)), abs=1e-6
    )


def test_vtg_joins_the_epoch_of_the_last_timed_sentence():
    data = nmea(
        "GPRMC,120000.00,A,4500.0,N,00500.0,E,,,010121,,,A", "GPVTG,0.0,T,,M,,N,3.6,K,A",
        _gga("120000.00"), "GPRMC,120001.00,A,4500.0,N,00500.0,E,,,010121,,,A",
        "GPVTG,180.0,T,,M,,N,7.2,K,A", _gga("120001.00"),
    )  # fmt: skip
    f = read_nmea(data).data
    np.testing.assert_allclose(f.vel_ned_mps[:, 0], [1.0, -2.0], atol=1e-12)


def test_backward_time_and_duplicates():
    data = nmea(_gga("120002.00"), _gga("120002.00"), _gga("120001.00"), _gga("120003.00"))
    res = read_nmea(data, date=dt.date(2021, 1, 1), on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"duplicate": 1, "time_order": 1}
    assert len(res.data) == 2
    with pytest.raises(ParseError, match="second GGA") as info:
        read_nmea(data, date=dt.date(2021, 1, 1))
    assert info.value.line == 2


# --- damage ----------------------------------------------------------------------------------


def test_bad_checksums_counted_with_lines():
    good = nmea(_gga("120000.00"), _gga("120001.00"), _gga("120002.00")).decode()
    lines = good.split("\r\n")
    lines[1] = lines[1][:-2] + ("00" if not lines[1].endswith("00") else "01")
    lines[2] = lines[2].split("*")[0]  # no checksum at all
    data = "\r\n".join(lines).encode() + b"\r\n"
    with pytest.raises(ChecksumError) as info:
        read_nmea(data, date=dt.date(2021, 1, 1))
    assert info.value.line == 2 and info.value.offset == len(lines[0]) + 2
    res = read_nmea(data, date=dt.date(2021, 1, 1), on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"checksum": 2} and len(res.data) == 1


def test_garbage_runs_and_blank_lines():
    a, b, c = nmea(_gga("120000.00")), nmea(_gga("120001.00")), nmea(_gga("120002.00"))
    junk1, junk2 = b"\x00\xff\x13garbage", b"\r\n\x01\x02"
    data = a + junk1 + b + b"\r\n\r\n" + c + junk2
    res = read_nmea(data, date=dt.date(2021, 1, 1), on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"garbage": 2}  # blank lines are no garbage
    assert res.report.extra["blank_bytes"] == 4
    assert res.report.bytes_skipped == len(junk1) + len(junk2) + 4
    assert len(res.data) == 3
    with pytest.raises(ParseError) as info:
        read_nmea(data, date=dt.date(2021, 1, 1))
    assert info.value.offset == len(a) and info.value.line == 2


def test_sentence_cut_by_binary_bytes_is_truncated():
    data = b"$GPGGA,120000.00,4500.00" + b"\x00\x01" + nmea(_gga("120001.00"))
    with pytest.raises(TruncatedRecordError):
        read_nmea(data, date=dt.date(2021, 1, 1))
    res = read_nmea(data, date=dt.date(2021, 1, 1), on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"truncated": 1, "garbage": 1}
    assert len(res.data) == 1


@needs_real
@pytest.mark.parametrize("path", CAPTURES, ids=lambda p: p.name)
def test_real_capture_counts_match_independent_walk(path):
    data = path.read_bytes()
    frames = walk_sentences(data)
    kinds = Counter(k for k, _, _ in frames)
    sentences = [r for k, _, r in frames if k == "nmea"]
    bad_ck = sum(not checksum_ok(r) for r in sentences)
    res = read_nmea(path, on_error="skip")
    rep = res.report
    assert rep.bytes_read == len(data)
    assert rep.rejected_by_reason["checksum"] == bad_ck
    assert rep.rejected_by_reason["truncated"] == kinds["nmea_truncated"]
    assert rep.rejected_by_reason["garbage"] == kinds["garbage"]
    ubx = rep.extra["ubx_frames_ignored"] + rep.extra["ubx_frames_damaged"]
    assert ubx == kinds["ubx"] + kinds["ubx_truncated"]
    by_type = rep.extra["ignored_by_type"]
    # the UBX frames are ignored by name (damaged ones under one key), not silently
    ubx_keys = sum(v for k, v in by_type.items() if "-" in k or k.startswith("UBX"))
    assert ubx_keys == ubx
    ignored = sum(by_type.values()) - ubx_keys
    content = sum(rep.rejected_by_reason[r] for r in ("malformed", "duplicate", "time_order"))
    assert rep.records + ignored + content + bad_ck == len(sentences)
    # every piece of the stream is read, rejected by reason, or ignored by type
    pieces = sum(v for k, v in kinds.items() if k != "blank")
    assert rep.records + rep.rejected + sum(by_type.values()) == pieces
    gga = [r for r in sentences if checksum_ok(r) and r[3:6] == b"GGA"]
    assert rep.by_type["GGA"] == len(gga)
    assert [o for _, o, _ in iter_nmea_sentences(path)] == [o for k, o, _ in frames if k == "nmea"]


@needs_real
@pytest.mark.parametrize("name", ["pygpsdata-BADNMEAEOF.log", "pygpsdata-NMEABADEND.log"])
def test_damaged_nmea_capture(name):
    path = PYUBX2 / name
    data = path.read_bytes()
    cut = [o for k, o, _ in walk_sentences(data) if k == "nmea_truncated"]
    assert len(cut) == 1
    with pytest.raises(TruncatedRecordError) as info:
        read_nmea(path, date=dt.date(2022, 1, 18))
    assert info.value.offset == cut[0]
    assert info.value.line == data.count(b"\n", 0, cut[0]) + 1
    res = read_nmea(path, date=dt.date(2022, 1, 18), on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"truncated": 1}


@needs_real
def test_mixed_ubx_nmea_capture():
    path = PYUBX2 / "2023-4-17_82912_serial-COM3.ubx"
    frames = walk_sentences(path.read_bytes())
    res = read_nmea(path)
    rep = res.report
    assert rep.extra["ubx_frames_ignored"] == sum(k == "ubx" for k, _, _ in frames) == 160
    assert rep.rejected == 0
    assert rep.by_type == {"RMC": 90, "VTG": 83, "GGA": 81}
    assert rep.extra["talkers"] == {"GN": 254}
    f = res.data
    assert len(f) == 81 and np.all(f.quality == FixQuality.INVALID)  # no fix yet, indoors
    assert np.all(np.isnan(f.lat_rad))
    first = timebase.datetime2gps(dt.datetime(2023, 4, 17, 7, 29, 18))
    assert f.t_gps_s[0] == pytest.approx(first, abs=1e-6)
    assert np.all(np.diff(f.t_gps_s) > 0)


@pytest.mark.skipif(not (REAL / "gnss-imu-walk").is_dir(), reason="realdata not available")
def test_walk_capture_nmea_agrees_with_ubx_time():
    """GGA UTC time + leap seconds against the same receiver's NAV-PVT GPS time of week."""
    from mobilemap.io.ubx import read_ubx

    path = REAL / "gnss-imu-walk" / "gnss_1730.ubx"
    a, b = read_nmea(path).data, read_ubx(path).data
    assert len(a) == len(b) == 536
    np.testing.assert_allclose(a.t_gps_s, b.t_gps_s, atol=1e-6)
    np.testing.assert_allclose(a.lat_rad, b.lat_rad, atol=1e-9)
    np.testing.assert_allclose(a.h_m, b.h_m, atol=2e-3)
    np.testing.assert_array_equal(a.quality, b.quality)


# --- round trip ------------------------------------------------------------------------------


def _fixes(n: int, seed: int, t0: float) -> GnssFixes:
    rng = np.random.default_rng(seed)
    return GnssFixes(
        t_gps_s=t0 + 0.35 * np.arange(n) + rng.uniform(0, 0.01, n),
        lat_rad=np.radians(rng.uniform(-89.9, 89.9, n)),
        lon_rad=np.radians(rng.uniform(-179.9, 179.9, n)),
        h_m=rng.uniform(-50, 3000, n),
        quality=rng.integers(0, 9, n),
        n_sats=rng.integers(0, 30, n),
        hdop=rng.uniform(0.5, 9, n).astype(np.float32),
        sd_n_m=rng.uniform(0.005, 5, n),
        sd_e_m=rng.uniform(0.005, 5, n),
        sd_d_m=rng.uniform(0.005, 5, n),
        vel_ned_mps=rng.normal(0, 15, (n, 3)),
        undulation_m=rng.uniform(-100, 80, n),
    )


def _expected(f: GnssFixes) -> dict[str, np.ndarray]:
    """The documented quantisation, computed here without the module's helpers."""
    u = np.asarray(timebase.gps2unix(f.t_gps_s))
    und = np.round(f.undulation_m, 4)
    minutes = lambda x: np.sign(x) * np.round(np.abs(np.degrees(x)) * 60, 8) / 60  # noqa: E731
    v = np.hypot(f.vel_ned_mps[:, 0], f.vel_ned_mps[:, 1])
    c = np.radians(
        np.round(np.degrees(np.arctan2(f.vel_ned_mps[:, 1], f.vel_ned_mps[:, 0])) % 360, 4)
    )
    kmh = np.round(v * 3.6, 4) / 3.6
    return {
        "t_gps_s": np.asarray(timebase.unix2gps(np.round(u * 1000) / 1000)),
        "lat_rad": np.radians(minutes(f.lat_rad)),
        "lon_rad": np.radians(minutes(f.lon_rad)),
        "h_m": np.round(f.h_m - f.undulation_m, 4) + und,
        "undulation_m": und,
        "sd_n_m": np.round(f.sd_n_m, 4),
        "sd_e_m": np.round(f.sd_e_m, 4),
        "sd_d_m": np.round(f.sd_d_m, 4),
        "hdop": np.round(f.hdop.astype(np.float64), 2),
        "quality": f.quality,
        "n_sats": f.n_sats,
        "vn": kmh * np.cos(c),
        "ve": kmh * np.sin(c),
    }


@pytest.mark.parametrize("talker", ["GP", "GN"])
def test_round_trip_across_midnight(talker):
    t0 = timebase.datetime2gps(dt.datetime(2023, 8, 1, 23, 59, 50))
    f = _fixes(60, seed=2, t0=t0)
    buf = io.BytesIO()
    write_nmea(buf, f, talker=talker)
    res = read_nmea(buf.getvalue())
    assert res.report.rejected == 0 and len(res.data) == len(f)
    g, exp = res.data, _expected(f)
    np.testing.assert_allclose(g.t_gps_s, exp["t_gps_s"], rtol=0, atol=1e-6)
    for k in ("lat_rad", "lon_rad"):
        np.testing.assert_allclose(getattr(g, k), exp[k], rtol=0, atol=1e-14, err_msg=k)
    for k in ("h_m", "undulation_m", "sd_n_m", "sd_e_m", "sd_d_m"):
        np.testing.assert_allclose(getattr(g, k), exp[k], rtol=0, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(g.hdop, exp["hdop"], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(g.quality, exp["quality"])
    np.testing.assert_array_equal(g.n_sats, exp["n_sats"])
    np.testing.assert_allclose(g.vel_ned_mps[:, 0], exp["vn"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.vel_ned_mps[:, 1], exp["ve"], rtol=0, atol=1e-9)
    assert np.all(np.isnan(g.vel_ned_mps[:, 2]))
    assert res.report.extra["talkers"] == {talker: 4 * len(f)}


def test_round_trip_with_rmc_and_missing_values(tmp_path):
    t0 = timebase.datetime2gps(dt.datetime(2010, 2, 3, 4, 5, 6))
    f = _fixes(5, seed=3, t0=t0)
    f = f.replace(
        lat_rad=np.array([np.nan, *f.lat_rad[1:]]),
        lon_rad=np.array([np.nan, *f.lon_rad[1:]]),
        sd_n_m=np.full(5, np.nan), sd_e_m=np.full(5, np.nan), sd_d_m=np.full(5, np.nan),
    )  # fmt: skip
    path = tmp_path / "out.nmea"
    write_nmea(path, f, sentences=("RMC", "GGA", "GST"))
    res = read_nmea(path)
    assert res.report.by_type == {"RMC": 5, "GGA": 5}  # no GST without sigmas
    assert np.isnan(res.data.lat_rad[0]) and np.isfinite(res.data.lat_rad[1])
    np.testing.assert_allclose(res.data.t_gps_s, _expected(f)["t_gps_s"], atol=1e-6)
    exp = _expected(f)
    np.testing.assert_allclose(res.data.lat_rad[1:], exp["lat_rad"][1:], atol=1e-14)


# --- property tests --------------------------------------------------------------------------

_T0 = timebase.datetime2gps(dt.datetime(2024, 1, 1, 12))
_VALID_FIXES = _fixes(5, seed=9, t0=_T0)
_BUF = io.BytesIO()
write_nmea(_BUF, _VALID_FIXES)
_VALID = _BUF.getvalue()
_REF = read_nmea(_VALID).data


@given(st.binary(max_size=500))
@settings(max_examples=150, deadline=None)
def test_random_bytes_only_raise_ours(data):
    try:
        read_nmea(data, date=dt.date(2024, 1, 1))
    except MobilemapError:
        pass
    res = read_nmea(data, on_error="skip")
    assert res.report.bytes_read == len(data)
    assert res.report.records == sum(res.report.by_type.values())


@given(st.lists(st.sampled_from(["GGA", "VTG", "GST", "ZDA", "RMC", "GSV"]), max_size=12),
       st.binary(max_size=20), st.integers(0, 2**16))  # fmt: skip
@settings(max_examples=100, deadline=None)
def test_text_like_streams_only_raise_ours(kinds, junk, seed):
    rng = np.random.default_rng(seed)
    parts = []
    for k in kinds:
        fields = ",".join(str(x) for x in rng.integers(0, 1000, int(rng.integers(0, 15))))
        parts.append(cs(f"GP{k},{fields}").encode() + b"\r\n")
        if rng.random() < 0.3:
            parts.append(junk)
    data = b"".join(parts)
    try:
        read_nmea(data, date=dt.date(2024, 1, 1))
    except MobilemapError:
        pass
    res = read_nmea(data, on_error="skip", date=dt.date(2024, 1, 1))
    rep = res.report
    n_sentences = sum(k == "nmea" for k, _, _ in walk_sentences(data))
    accounted = (
        rep.records + sum(rep.extra["ignored_by_type"].values())
        + sum(rep.rejected_by_reason[r] for r in ("checksum", "malformed", "duplicate"))
    )  # fmt: skip
    assert accounted == n_sentences


@given(st.integers(0, len(_VALID) * 8 - 1))
@settings(max_examples=200, deadline=None)
def test_bit_flip_detected_or_harmless(bit):
    data = bytearray(_VALID)
    data[bit // 8] ^= 1 << (bit % 8)
    data = bytes(data)
    res = read_nmea(data, on_error="skip")
    if res.report.rejected == 0:
        # e.g. a hex digit flipped to lower case: same checksum, same data
        assert res.data == _REF
    else:
        assert len(res.data) >= len(_REF) - 1
        assert set(res.data.t_gps_s.tolist()) <= set(_REF.t_gps_s.tolist())
        with pytest.raises(MobilemapError):
            read_nmea(data)


@given(st.integers(0, len(_VALID)))
@settings(max_examples=100, deadline=None)
def test_truncation(cut):
    data = _VALID[:cut]
    res = read_nmea(data, on_error="skip", date=dt.date(2024, 1, 1))
    assert res.report.rejected <= 1
    assert len(res.data) <= len(_REF)
    if res.report.rejected:
        with pytest.raises(TruncatedRecordError):
            read_nmea(data, date=dt.date(2024, 1, 1))
    np.testing.assert_array_equal(res.data.t_gps_s, _REF.t_gps_s[: len(res.data)])


@given(
    st.integers(0, 19),
    st.binary(min_size=1, max_size=40).filter(lambda b: b"$" not in b and b"\xb5" not in b),
)
@settings(max_examples=100, deadline=None)
def test_inserted_garbage(k, junk):
    starts = [o for _, o, _ in iter_nmea_sentences(_VALID)] + [len(_VALID)]
    at = starts[k]
    data = _VALID[:at] + junk + _VALID[at:]
    res = read_nmea(data, on_error="skip")
    blank = junk.strip(b" \t\r\n") == b""
    assert res.report.rejected_by_reason["garbage"] == (0 if blank else 1)
    assert res.report.bytes_skipped == len(junk)
    assert res.data == _REF


@needs_real
def test_read_zda_on_a_real_mixed_stream() -> None:
    """The one GNZDA of pyubx2's MIXED2 capture (UBX + NMEA): time, offsets, its burst."""
    import datetime as dt

    from mobilemap.io.nmea import read_zda
    from mobilemap.timebase import datetime2gps

    path = PYUBX2 / "pygpsdata-MIXED2.log"
    raw = path.read_bytes()
    res = read_zda(path, on_error="skip")
    z = res.data
    assert len(z) == 1
    assert z.t_gps_s[0] == datetime2gps(dt.datetime(2021, 2, 22, 9, 8, 2))
    start = raw.find(b"$GNZDA")
    assert z.byte_offset[0] == start
    end = raw.index(b"\n", start) + 1
    assert z.end_offset[0] == end and raw[start:end].rstrip().endswith(b"*78")
    # the burst starts at or before the ZDA, at a sentence of the same epoch (09:08:02)
    b = int(z.burst_offset[0])
    assert b <= start and raw[b : b + 1] == b"$" and b"090802" in raw[b : raw.index(b"\n", b)]
