"""UBX reader/writer and the mixed-stream scanner, on real u-blox captures and synthetic data."""

from __future__ import annotations

import math
import re
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobilemap import timebase
from mobilemap.errors import (
    ChecksumError,
    ConfigError,
    MobilemapError,
    ParseError,
    TruncatedRecordError,
)
from mobilemap.io.ubx import (
    read_ubx,
    read_ubx_messages,
    scan_frames,
    ubx2quality,
    ubx_checksum,
    write_ubx,
)
from mobilemap.records import FixQuality, GnssFixes
from realdata import REAL

PYUBX2 = REAL / "ublox-pyubx2"
CAPTURES = sorted(PYUBX2.glob("*")) if PYUBX2.is_dir() else []
needs_real = pytest.mark.skipif(not CAPTURES, reason="realdata/ublox-pyubx2 not available")


# --- an independent walk of the frames (no pyubx2, no mobilemap) ------------------------------


def fletcher(body: bytes) -> bytes:
    a = b = 0
    for x in body:
        a = (a + x) & 0xFF
        b = (b + a) & 0xFF
    return bytes((a, b))


def walk(data: bytes) -> list[tuple[str, int, bytes]]:
    """(kind, offset, raw) of every frame, trusting UBX length fields; sentences end at LF."""
    out = []
    i, n = 0, len(data)
    while i < n:
        if data[i] == 0xB5 and (i + 1 == n or data[i + 1] == 0x62):
            if n - i < 6 or i + 8 + int.from_bytes(data[i + 4 : i + 6], "little") > n:
                out.append(("ubx_truncated", i, data[i:]))
                break
            end = i + 8 + int.from_bytes(data[i + 4 : i + 6], "little")
            ok = data[end - 2 : end] == fletcher(data[i + 2 : end - 2])
            out.append(("ubx" if ok else "ubx_checksum", i, data[i:end]))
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
            run = data[i:j]
            out.append(("blank" if run.strip(b" \t\r\n") == b"" else "garbage", i, run))
            i = j
    return out


# --- the scanner ----------------------------------------------------------------------------


def test_ubx_checksum_matches_running_sums():
    rng = np.random.default_rng(1)
    for size in (0, 1, 4, 100, 1000):
        body = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        assert ubx_checksum(body) == fletcher(body)


@needs_real
@pytest.mark.parametrize("path", CAPTURES, ids=lambda p: p.name)
def test_scanner_agrees_with_independent_walk(path):
    data = path.read_bytes()
    mine = [(f.kind, f.offset, f.raw) for f in scan_frames(data)]
    assert mine == walk(data)
    assert b"".join(r for _, _, r in mine) == data


@given(st.binary(max_size=400))
@settings(max_examples=200, deadline=None)
def test_scanner_accounts_for_every_byte(data):
    frames = list(scan_frames(data))
    assert b"".join(f.raw for f in frames) == data
    assert all(f.raw for f in frames)
    for f in frames:
        assert f.line == data.count(b"\n", 0, f.offset) + 1


def test_corrupt_length_does_not_swallow_following_frames():
    f = _fixes(5)
    data = bytearray(_ubx_bytes(f, ("NAV-POSLLH",)))
    data[5] ^= 0x40  # length field of the first frame now claims 16 KB
    res = read_ubx(bytes(data), on_error="skip", week=2200)
    assert len(res.data) == 4
    assert res.report.rejected == 1  # one run of garbage, the first frame's bytes


# --- real captures ---------------------------------------------------------------------------

DAMAGED = {
    "pygpsdata-BADCK2.log": (ChecksumError, "checksum"),
    "pygpsdata-BADEOF1.log": (TruncatedRecordError, "truncated"),
    "pygpsdata-BADEOF2.log": (TruncatedRecordError, "truncated"),
    "pygpsdata-BADEOF3.log": (TruncatedRecordError, "truncated"),
    "pygpsdata-BADHDR.log": (ParseError, "garbage"),
}


@needs_real
@pytest.mark.parametrize("path", CAPTURES, ids=lambda p: p.name)
def test_real_capture_counts_match_independent_walk(path):
    data = path.read_bytes()
    frames = walk(data)
    kinds = Counter(k for k, _, _ in frames)
    res = read_ubx(path, on_error="skip")
    rep = res.report
    assert rep.bytes_read == len(data)
    assert rep.rejected_by_reason["checksum"] == kinds["ubx_checksum"]
    assert rep.rejected_by_reason["truncated"] == kinds["ubx_truncated"]
    assert rep.rejected_by_reason["garbage"] == kinds["garbage"]
    ignored = rep.extra["ignored_by_type"]
    # every frame and sentence is read, rejected by reason or ignored by type, once
    pieces = sum(v for k, v in kinds.items() if k != "blank")
    assert rep.records + rep.rejected + sum(ignored.values()) == pieces
    if rep.extra.get("fixes_from") == "nmea":  # no UBX position: the NMEA sentences are read
        assert rep.records > 0 and len(res.data) == rep.by_type["GGA"]
        assert sum(v for k, v in ignored.items() if "-" in k) == kinds["ubx"]
        return
    assert rep.extra["nmea_sentences_ignored"] == kinds["nmea"]
    assert rep.extra["nmea_sentences_truncated"] == kinds["nmea_truncated"]
    nmea_keys = sum(v for k, v in ignored.items() if k.startswith("NMEA"))
    assert nmea_keys == kinds["nmea"] + kinds["nmea_truncated"]
    # every good UBX frame is read, ignored by type, or rejected for its content
    content_rejects = rep.rejected_by_reason["malformed"] + rep.rejected_by_reason["duplicate"]
    content_rejects += rep.rejected_by_reason["time_order"]
    assert rep.records + sum(ignored.values()) - nmea_keys + content_rejects == kinds["ubx"]
    ids = Counter(r[2:4] for k, _, r in frames if k == "ubx")
    assert rep.by_type["NAV-PVT"] == ids[b"\x01\x07"]
    assert rep.by_type["NAV-POSLLH"] == ids[b"\x01\x02"]
    assert rep.by_type["NAV-STATUS"] == ids[b"\x01\x03"]
    assert rep.by_type["NAV-VELNED"] == ids[b"\x01\x12"]
    skipped = sum(len(r) for k, _, r in frames if k not in ("ubx", "nmea", "nmea_truncated"))
    assert rep.bytes_skipped == skipped
    # read_ubx_messages exposes every good UBX frame and complete sentence
    msgs = read_ubx_messages(path, on_error="skip").data
    assert [m[0] for m in msgs] == [o for k, o, _ in frames if k in ("ubx", "nmea")]


@needs_real
@pytest.mark.parametrize("name", sorted(DAMAGED))
def test_damaged_capture_raises_documented_error(name):
    path = PYUBX2 / name
    err_type, reason = DAMAGED[name]
    bad = [(k, o) for k, o, _ in walk(path.read_bytes()) if k not in ("ubx", "nmea", "blank")]
    assert len(bad) == 1
    with pytest.raises(err_type) as info:
        read_ubx(path)
    if err_type is ParseError:
        assert not isinstance(info.value, ChecksumError | TruncatedRecordError)
    assert info.value.offset == bad[0][1]
    assert name in str(info.value)
    res = read_ubx(path, on_error="skip")
    assert dict(res.report.rejected_by_reason) == {reason: 1}
    with pytest.raises(err_type):
        read_ubx_messages(path)
    with pytest.warns(UserWarning):
        read_ubx(path, on_error="warn")


@needs_real
def test_mixed_capture_values():
    res = read_ubx(PYUBX2 / "pygpsdata-MIXED.log")
    f = res.data
    assert len(f) == 39
    assert res.report.extra["gps_week"] == 2128
    assert np.allclose(np.diff(f.t_gps_s), 1.0)
    week, tow = timebase.gps2week_tow(f.t_gps_s[0])
    assert week == 2128 and tow == pytest.approx(473613.0)
    # the receiver sits still near 53.45 N, 2.24 W
    assert np.degrees(f.lat_rad).mean() == pytest.approx(53.45, abs=0.01)
    assert np.degrees(f.lon_rad).mean() == pytest.approx(-2.24, abs=0.01)
    assert np.all(np.isfinite(f.sd_n_m)) and np.all(f.sd_n_m == f.sd_e_m)


@pytest.mark.skipif(not (REAL / "gnss-imu-walk").is_dir(), reason="realdata not available")
def test_walk_capture_against_rtklib_solution():
    """NAV-PVT of the real walk log against the RTKLIB .pos converted from the same receiver."""
    res = read_ubx(REAL / "gnss-imu-walk" / "gnss_1730.ubx")
    f = res.data
    assert len(f) == 536 and res.report.by_type["NAV-PVT"] == 536
    rows = [
        ln.split()
        for ln in (REAL / "gnss-imu-walk" / "gnss_1730_sf.pos").read_text().splitlines()
        if ln and not ln.startswith("%")
    ]
    ymd, hms = rows[0][0], rows[0][1]
    import datetime as dt

    t0 = (
        timebase.week_tow2gps(0, 0)
        + (
            dt.datetime.strptime(f"{ymd} {hms}", "%Y/%m/%d %H:%M:%S.%f") - dt.datetime(1980, 1, 6)
        ).total_seconds()
    )  # .pos times are GPST: no leap seconds
    pos = np.array([[float(v) for v in r[2:10]] for r in rows])
    assert abs(f.t_gps_s[0] - t0) < 2e-3
    assert len(pos) == len(f)
    np.testing.assert_allclose(np.degrees(f.lat_rad), pos[:, 0], atol=1e-7)
    np.testing.assert_allclose(np.degrees(f.lon_rad), pos[:, 1], atol=1e-7)
    # RTKLIB also takes sd_n = sd_e = hAcc / sqrt(2) and sd_u = vAcc
    np.testing.assert_allclose(f.sd_n_m, pos[:, 5], atol=1e-6)
    np.testing.assert_allclose(f.sd_e_m, pos[:, 6], atol=1e-6)
    np.testing.assert_allclose(f.sd_d_m, pos[:, 7], atol=1e-6)
    # the .pos height column is the receiver's hMSL: ellipsoidal h minus the undulation
    np.testing.assert_allclose(f.h_m - f.undulation_m, pos[:, 2], atol=1e-3)
    assert set(np.unique(f.quality)) <= {FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT}
    assert np.all(pos[f.quality == FixQuality.RTK_FIXED, 3] == 1)


# --- quality mapping -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        ((0, 1, 0, 0), FixQuality.INVALID),
        ((3, 0, 0, 0), FixQuality.INVALID),
        ((5, 1, 0, 0), FixQuality.INVALID),
        ((1, 1, 0, 0), FixQuality.DEAD_RECKONING),
        ((2, 1, 0, 0), FixQuality.SINGLE),
        ((3, 1, 0, 0), FixQuality.SINGLE),
        ((4, 1, 0, 0), FixQuality.SINGLE),
        ((3, 1, 1, 0), FixQuality.DGPS),
        ((3, 1, 1, 1), FixQuality.RTK_FLOAT),
        ((3, 1, 1, 2), FixQuality.RTK_FIXED),
    ],
)
def test_ubx2quality(args, expected):
    assert ubx2quality(*args) == expected


# --- synthetic streams and round trips -------------------------------------------------------

WEEK = 2250
REPRESENTABLE = [0, 1, 2, 4, 5, 6]


def _fixes(n: int, seed: int = 0, t0: float | None = None) -> GnssFixes:
    rng = np.random.default_rng(seed)
    t0 = WEEK * 604800.0 + 300000.0 if t0 is None else t0
    sd = rng.uniform(0.005, 3.0, n)
    return GnssFixes(
        t_gps_s=t0 + 0.2 * np.arange(n) + rng.uniform(0, 0.0004, n),
        lat_rad=np.radians(rng.uniform(-89, 89, n)),
        lon_rad=np.radians(rng.uniform(-180, 180, n)),
        h_m=rng.uniform(-100, 4000, n),
        quality=rng.choice(REPRESENTABLE, n),
        n_sats=rng.integers(0, 40, n),
        hdop=rng.uniform(0.5, 5, n).astype(np.float32),
        sd_n_m=sd,
        sd_e_m=sd,
        sd_d_m=rng.uniform(0.01, 5.0, n),
        vel_ned_mps=rng.normal(0, 10, (n, 3)),
        sd_vel_mps=rng.uniform(0.01, 1.0, n),
        undulation_m=rng.uniform(-100, 80, n),
    )


def _ubx_bytes(f: GnssFixes, messages) -> bytes:
    import io

    buf = io.BytesIO()
    write_ubx(buf, f, messages=messages)
    return buf.getvalue()


def _quantised(f: GnssFixes, vel_unit: float, with_pvt: bool) -> dict[str, np.ndarray]:
    """What the UBX fields hold, computed here from the documented resolutions."""
    h_mm = np.round(f.h_m * 1000)
    hacc_mm = np.round(np.hypot(f.sd_n_m, f.sd_e_m) * 1000)
    v = np.round(f.vel_ned_mps / vel_unit) * vel_unit
    return {
        "t_gps_s": np.round(f.t_gps_s * 1000) / 1000,
        "lat_rad": np.radians(np.round(np.degrees(f.lat_rad) * 1e7) / 1e7),
        "lon_rad": np.radians(np.round(np.degrees(f.lon_rad) * 1e7) / 1e7),
        "h_m": h_mm / 1000,
        "undulation_m": (h_mm - (h_mm - np.round(f.undulation_m * 1000))) / 1000,
        "sd_n_m": hacc_mm / 1000 / math.sqrt(2),
        "sd_d_m": np.round(f.sd_d_m * 1000) / 1000,
        "vel_ned_mps": v,
        "sd_vel_mps": np.round(f.sd_vel_mps / vel_unit) * vel_unit,
        "quality": f.quality,
        "n_sats": f.n_sats if with_pvt else np.zeros(len(f)),
    }


def _check(got: GnssFixes, exp: dict[str, np.ndarray]) -> None:
    for k, v in exp.items():
        np.testing.assert_allclose(getattr(got, k), v, rtol=0, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(got.sd_e_m, got.sd_n_m, rtol=0, atol=0)


def test_round_trip_with_pvt():
    f = _fixes(50, seed=3)
    data = _ubx_bytes(f, ("NAV-PVT", "NAV-DOP"))
    res = read_ubx(data)
    assert res.report.extra["week_source"] == "NAV-PVT"
    assert res.report.rejected == 0 and res.report.by_type == {"NAV-PVT": 50, "NAV-DOP": 50}
    _check(res.data, _quantised(f, 1e-3, with_pvt=True))
    np.testing.assert_allclose(res.data.hdop, np.round(f.hdop * 100) / 100, atol=1e-6)


def test_round_trip_without_pvt_needs_week():
    f = _fixes(40, seed=4)
    data = _ubx_bytes(f, ("NAV-POSLLH", "NAV-VELNED", "NAV-STATUS"))
    with pytest.raises(ConfigError):
        read_ubx(data)
    res = read_ubx(data, week=WEEK)
    assert res.report.extra["week_source"] == "argument"
    _check(res.data, _quantised(f, 1e-2, with_pvt=False))
    tow = read_ubx(data, on_error="skip")
    assert tow.report.extra["time_scale"] == "gps_tow"
    np.testing.assert_allclose(tow.data.t_gps_s, res.data.t_gps_s - WEEK * 604800.0, atol=1e-9)


def test_all_messages_together_and_pvt_precedence():
    f = _fixes(20, seed=5)
    data = _ubx_bytes(f, ("NAV-POSLLH", "NAV-VELNED", "NAV-STATUS", "NAV-PVT", "NAV-DOP"))
    res = read_ubx(data)
    assert len(res.data) == 20
    _check(res.data, _quantised(f, 1e-3, with_pvt=True))  # mm/s velocity: NAV-PVT's


def test_week_rollover_without_pvt():
    n = 30
    f = _fixes(n, seed=6, t0=(WEEK + 1) * 604800.0 - 3.0)
    data = _ubx_bytes(f, ("NAV-POSLLH", "NAV-STATUS"))
    res = read_ubx(data, week=WEEK)
    np.testing.assert_allclose(res.data.t_gps_s, np.round(f.t_gps_s * 1000) / 1000, atol=1e-9)
    assert res.data.t_gps_s[-1] > (WEEK + 1) * 604800.0


def test_nan_rows_and_unknown_sigmas():
    f = _fixes(3, seed=7)
    f = f.replace(
        sd_n_m=np.array([np.nan, 1.0, 1.0]),
        sd_e_m=np.array([np.nan, 1.0, 1.0]),
        vel_ned_mps=np.array([[np.nan] * 3, [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]),
        lat_rad=np.array([0.5, np.nan, 0.5]),
    )
    res = read_ubx(_ubx_bytes(f, ("NAV-POSLLH", "NAV-VELNED")), week=WEEK)
    assert np.isnan(res.data.sd_n_m[0]) and res.data.sd_n_m[1] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.isnan(res.data.vel_ned_mps[0])) and res.report.by_type["NAV-VELNED"] == 2
    assert res.data.lat_rad[1] == 0.0  # UBX has no missing value: NaN is written as 0
    pvt = read_ubx(_ubx_bytes(f, ("NAV-PVT",)))
    assert np.isnan(pvt.data.lat_rad[1]) and np.isnan(pvt.data.h_m[1])  # invalidLlh


def test_duplicate_and_malformed_messages():
    f = _fixes(2, seed=8)
    one = _ubx_bytes(f.select(slice(0, 1)), ("NAV-POSLLH",))
    two = _ubx_bytes(f.select(slice(1, 2)), ("NAV-POSLLH",))
    body = b"\x01\x02\x14\x00" + bytes(20)  # NAV-POSLLH with a 20-byte payload
    short = b"\xb5\x62" + body + ubx_checksum(body)
    with pytest.raises(ParseError, match="duplicate|second NAV-POSLLH"):
        read_ubx(one + one + two, week=WEEK)
    res = read_ubx(one + one + short + two, week=WEEK, on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"duplicate": 1, "malformed": 1}
    assert len(res.data) == 2


def test_nmea_in_ubx_stream_is_counted_not_rejected():
    f = _fixes(3, seed=9)
    gga = b"$GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M, , *42\r\n"
    res = read_ubx(gga + _ubx_bytes(f, ("NAV-PVT",)) + gga)
    assert res.report.extra["nmea_sentences_ignored"] == 2 and res.report.rejected == 0
    assert len(res.data) == 3


# --- property tests: damaged streams ---------------------------------------------------------

_VALID = _ubx_bytes(_fixes(6, seed=11), ("NAV-PVT", "NAV-POSLLH", "NAV-VELNED", "NAV-STATUS"))
_VALID_T = np.round(_fixes(6, seed=11).t_gps_s * 1000) / 1000


def _check_report(res, data):
    rep = res.report
    assert rep.bytes_read == len(data)
    assert 0 <= rep.bytes_skipped <= len(data)
    assert rep.records == sum(rep.by_type.values())
    assert rep.rejected == sum(rep.rejected_by_reason.values())


@given(st.binary(max_size=600))
@settings(max_examples=150, deadline=None)
def test_random_bytes_only_raise_ours(data):
    for fn in (lambda: read_ubx(data, week=WEEK), lambda: read_ubx_messages(data)):
        try:
            fn()
        except MobilemapError:
            pass
    res = read_ubx(data, on_error="skip")
    _check_report(res, data)
    _check_report(read_ubx_messages(data, on_error="skip"), data)


@given(st.integers(0, len(_VALID) * 8 - 1))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_bit_flip_is_detected_and_contained(bit):
    data = bytearray(_VALID)
    data[bit // 8] ^= 1 << (bit % 8)
    data = bytes(data)
    try:
        read_ubx(data)
        raise AssertionError("a flipped bit went unnoticed under on_error='raise'")
    except MobilemapError:
        pass
    res = read_ubx(data, on_error="skip")
    _check_report(res, data)
    assert res.report.rejected >= 1
    # at most the epoch of the damaged frame is lost, and the others keep their time
    assert len(res.data) >= 5
    assert set(np.round(res.data.t_gps_s, 3)) <= set(np.round(_VALID_T, 3))


@given(st.integers(0, len(_VALID)))
@settings(max_examples=100, deadline=None)
def test_truncation(cut):
    data = _VALID[:cut]
    frames = walk(data)
    res = read_ubx(data, on_error="skip")
    _check_report(res, data)
    cut_mid_frame = any(k == "ubx_truncated" for k, _, _ in frames)
    assert res.report.rejected == int(cut_mid_frame)
    if cut_mid_frame:
        with pytest.raises(TruncatedRecordError):
            read_ubx(data)
    complete = sum(1 for k, _, r in frames if k == "ubx" and r[2:4] == b"\x01\x07")
    assert len(res.data) in (complete, complete + 1)  # + an epoch with only POSLLH so far


@given(
    st.integers(0, 23),
    st.binary(min_size=1, max_size=50).filter(lambda b: b"\xb5" not in b and b"$" not in b),
)
@settings(max_examples=100, deadline=None)
def test_inserted_garbage_is_one_skipped_run(k, junk):
    starts = [f.offset for f in scan_frames(_VALID)] + [len(_VALID)]
    at = starts[k]
    data = _VALID[:at] + junk + _VALID[at:]
    res = read_ubx(data, on_error="skip")
    _check_report(res, data)
    blank = junk.strip(b" \t\r\n") == b""
    assert res.report.rejected_by_reason["garbage"] == (0 if blank else 1)
    assert res.report.bytes_skipped == len(junk)
    assert len(res.data) == 6
    np.testing.assert_allclose(res.data.t_gps_s, _VALID_T, atol=1e-9)
    if not blank:
        with pytest.raises(ParseError) as info:
            read_ubx(data)
        assert info.value.offset == at
