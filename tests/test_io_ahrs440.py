"""Crossbow AHRS440 A1/N1 packets: CRC, scale factors, round trips, damaged streams."""

from __future__ import annotations

import struct
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobilemap.errors import (
    ChecksumError,
    EmptyFileError,
    MobilemapError,
    ParseError,
    TruncatedRecordError,
)
from mobilemap.io.ahrs440 import read_ahrs440
from mobilemap.io.ahrs440_tables import A1, G0, N1, crc16_ccitt, crc16_ccitt_rows
from mobilemap.io.ahrs440_writer import write_ahrs440
from mobilemap.io.binlayout import ClippingWarning
from mobilemap.records import AhrsSolution, ImuSamples

A1_LEN, N1_LEN = 7 + 32, 7 + 40


def packet(ptype: bytes, payload: bytes, *, bad_crc: bool = False) -> bytes:
    body = ptype + bytes([len(payload)]) + payload
    crc = crc16_ccitt(body) ^ (0x0101 if bad_crc else 0)
    return b"\x55\x55" + body + struct.pack(">H", crc)


def a1_payload(tow_ms: int = 1000, roll: int = 16384, status: int = 0x0102) -> bytes:
    return struct.pack(
        ">13hIH",
        roll, -16384, 8192,  # roll, pitch, yaw
        1000, -2000, 3000,  # rates
        3277, -3277, 16384,  # accels
        8192, -8192, 100,  # mag
        8192,  # temperature
        tow_ms,
        status,
    )  # fmt: skip


def n1_payload(tow_ms: int = 2000, lon: int = 2**28, lat: int = 2**29, alt: int = 400) -> bytes:
    return struct.pack(
        ">12hiihhI",
        0, 4096, -8192,
        10, 20, 30,
        0, 0, -3277,
        128, -256, 64,  # velocities
        lon, lat, alt,
        -4096,  # temperature
        tow_ms,
    )  # fmt: skip


def sample(n: int, seed: int = 0, position: bool = True) -> tuple[AhrsSolution, ImuSamples]:
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(n) * 0.05
    sol = AhrsSolution(
        t_gps_s=t,
        rpy_rad=rng.uniform(-3.1, 3.1, (n, 3)),
        vel_ned_mps=rng.normal(0, 5, (n, 3)),
        lat_rad=rng.uniform(-1.5, 1.5, n) if position else None,
        lon_rad=rng.uniform(-3.1, 3.1, n) if position else None,
        h_m=rng.uniform(-100, 3000, n) if position else None,
        status=rng.integers(0, 65536, n),
    )
    imu = ImuSamples(
        t_gps_s=t,
        gyro_radps=rng.normal(0, 1, (n, 3)),
        accel_mps2=rng.normal(0, 30, (n, 3)),
        mag_gauss=rng.uniform(-0.9, 0.9, (n, 3)),
        temp_c=rng.uniform(-40, 80, n),
    )
    return sol, imu


# --- tables and CRC -----------------------------------------------------------------------------


def test_tables_match_annex_b_offsets():
    assert A1.size == 32 and N1.size == 40
    assert A1.offsets["timeITOW"] == 26 and A1.offsets["BITstatus"] == 30
    assert N1.offsets["longitudeGPS"] == 24 and N1.offsets["altitudeGPS"] == 32
    assert N1.offsets["timeITOW"] == 36
    assert A1.dtype.itemsize == 32 and A1.dtype["rollAngle"].str == ">i2"


def test_crc_check_value():
    assert crc16_ccitt(b"123456789") == 0xE5CC
    assert crc16_ccitt(b"123456789", init=0xFFFF) == 0x29B1  # CRC-16/CCITT-FALSE
    rows = np.frombuffer(b"123456789" * 3, dtype=np.uint8).reshape(3, 9)
    assert crc16_ccitt_rows(rows).tolist() == [0xE5CC] * 3


def test_crc_rows_agree_with_scalar():
    rng = np.random.default_rng(3)
    rows = rng.integers(0, 256, (20, 35), dtype=np.uint8)
    assert crc16_ccitt_rows(rows).tolist() == [crc16_ccitt(r.tobytes()) for r in rows]


# --- decoding hand-built packets ------------------------------------------------------------------


def test_a1_decode_scale_factors():
    res = read_ahrs440(packet(b"A1", a1_payload(tow_ms=123456789)))
    d = res.data
    assert res.report.records == 1 and res.report.by_type["A1"] == 1
    np.testing.assert_allclose(d.solution.rpy_rad[0], [np.pi / 2, -np.pi / 2, np.pi / 4])
    np.testing.assert_allclose(
        d.imu.gyro_radps[0], np.array([1000, -2000, 3000]) * 7 * np.pi / 2**16
    )
    np.testing.assert_allclose(
        d.imu.accel_mps2[0], np.array([3277, -3277, 16384]) * 20 / 2**16 * G0
    )
    assert d.imu.accel_mps2[0, 2] == pytest.approx(5 * 9.80665)
    np.testing.assert_allclose(d.imu.mag_gauss[0], [0.25, -0.25, 100 * 2 / 2**16])
    assert d.imu.temp_c[0] == pytest.approx(25.0)
    assert d.tow_s[0] == pytest.approx(123456.789)
    assert d.solution.t_gps_s[0] == pytest.approx(123456.789)
    assert d.solution.status[0] == 0x0102
    assert np.isnan(d.solution.vel_ned_mps).all() and np.isnan(d.solution.lat_rad).all()
    assert d.packet_type.tolist() == ["A1"] and d.byte_offset.tolist() == [0]
    assert not d.solution.yaw_is_true
    assert res.report.extra["time_scale"] == "gps_tow"


def test_n1_decode_scale_factors_and_week():
    res = read_ahrs440(packet(b"N1", n1_payload()), week=1500)
    d = res.data
    np.testing.assert_allclose(d.solution.rpy_rad[0], [0.0, np.pi / 8, -np.pi / 4])
    np.testing.assert_allclose(d.solution.vel_ned_mps[0], [1.0, -2.0, 0.5])
    assert d.solution.lon_rad[0] == pytest.approx(np.pi / 8)  # 2^28 counts of 2 pi / 2^32
    assert d.solution.lat_rad[0] == pytest.approx(np.pi / 4)
    assert d.solution.h_m[0] == pytest.approx(100.0)
    assert d.imu.temp_c[0] == pytest.approx(-12.5)
    assert d.imu.accel_mps2[0, 2] == pytest.approx(-3277 * 20 / 2**16 * G0)
    assert np.isnan(d.imu.mag_gauss).all()
    assert d.solution.t_gps_s[0] == 1500 * 604800 + 2.0
    assert res.report.extra["time_scale"] == "gps"
    assert d.solution.yaw_is_true


def test_n1_without_gnss_position_is_nan():
    data = packet(b"N1", n1_payload(lon=0, lat=0, alt=0, tow_ms=5)) + packet(
        b"N1", n1_payload(lon=0, lat=0, alt=4, tow_ms=6)
    )
    sol = read_ahrs440(data).data.solution
    assert np.isnan([sol.lat_rad[0], sol.lon_rad[0], sol.h_m[0]]).all()
    assert sol.h_m[1] == 1.0 and sol.lat_rad[1] == 0.0
    kept = read_ahrs440(data, zero_position_is_missing=False).data.solution
    assert kept.lat_rad[0] == 0.0 and kept.h_m[0] == 0.0


def test_mixed_stream_keeps_file_order():
    pk = [
        packet(b"A1", a1_payload(10)),
        packet(b"N1", n1_payload(20)),
        packet(b"A1", a1_payload(30)),
        packet(b"N1", n1_payload(40)),
    ]
    d = read_ahrs440(b"".join(pk)).data
    assert d.packet_type.tolist() == ["A1", "N1", "A1", "N1"]
    assert d.byte_offset.tolist() == [0, A1_LEN, A1_LEN + N1_LEN, 2 * A1_LEN + N1_LEN]
    np.testing.assert_allclose(d.tow_s, [0.01, 0.02, 0.03, 0.04])
    assert np.isnan(d.imu.mag_gauss[1]).all() and not np.isnan(d.imu.mag_gauss[2]).any()
    assert d.solution.status.tolist() == [0x0102, 0, 0x0102, 0]


def test_week_rollover_is_unwrapped():
    data = packet(b"A1", a1_payload(604_799_900)) + packet(b"A1", a1_payload(100))
    d = read_ahrs440(data, week=2000).data
    np.testing.assert_allclose(np.diff(d.solution.t_gps_s), 0.2, atol=1e-6)
    assert d.solution.t_gps_s[1] == pytest.approx(2001 * 604800 + 0.1, abs=1e-6)


# --- writer and round trips -----------------------------------------------------------------------


@pytest.mark.parametrize("ptype", ["A1", "N1"])
def test_write_read_round_trip_is_exact(tmp_path, ptype):
    sol, imu = sample(200, seed=1)
    path = tmp_path / "ahrs.bin"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClippingWarning)  # accel of 30 m/s^2 sd clips at 10 g
        data = write_ahrs440(path, sol, imu, packet=ptype)
    assert path.read_bytes() == data
    assert len(data) == 200 * (A1_LEN if ptype == "A1" else N1_LEN)
    r1 = read_ahrs440(path)
    assert r1.report.records == 200 and r1.report.bytes_skipped == 0
    d1 = r1.data
    # quantisation steps
    np.testing.assert_allclose(d1.solution.rpy_rad, sol.rpy_rad, atol=np.pi / 2**16 + 1e-12)
    np.testing.assert_allclose(d1.imu.gyro_radps, imu.gyro_radps, atol=3.5 * np.pi / 2**16 + 1e-12)
    np.testing.assert_allclose(d1.solution.t_gps_s, sol.t_gps_s, atol=5e-4)
    # a second cycle is bit-exact
    data2 = write_ahrs440(None, d1.solution, d1.imu, packet=ptype, tow_s=d1.tow_s)
    assert data2 == data
    d2 = read_ahrs440(data2).data
    assert d2.solution == d1.solution.replace(source="<bytes>")
    assert d2.imu == d1.imu.replace(source="<bytes>")


def test_writer_n1_no_position_rule():
    sol, imu = sample(3, position=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClippingWarning)
        data = write_ahrs440(None, sol, imu, packet="N1")
    payload = data[5 : 5 + 40]
    assert payload[24:34] == bytes(10)  # lon, lat, alt all zero counts
    assert np.isnan(read_ahrs440(data).data.solution.lat_rad).all()


def test_writer_clips_and_wraps():
    sol, imu = sample(2, seed=4)
    sol = sol.replace(rpy_rad=np.array([[np.pi, 0.0, -np.pi], [0.1, 0.2, 0.3]]))
    accel = np.array([[12 * G0, 0.0, -30 * G0], [1.0, 2.0, 3.0]])
    imu = imu.replace(accel_mps2=accel)
    with pytest.warns(ClippingWarning, match=r"xAccel: 1, .*zAccel: 1"):
        data = write_ahrs440(None, sol, imu, packet="A1")
    d = read_ahrs440(data).data
    assert d.solution.rpy_rad[0, 0] == pytest.approx(-np.pi)  # wrapped, not clipped
    assert d.imu.accel_mps2[0, 0] == pytest.approx(32767 * 20 / 2**16 * G0)
    assert d.imu.accel_mps2[0, 2] == pytest.approx(-10 * G0)


def test_writer_rejects_nan_needed_value():
    sol, imu = sample(2)
    imu = imu.replace(temp_c=np.array([20.0, np.nan]))
    with pytest.raises(MobilemapError, match="row 1"):
        write_ahrs440(None, sol, imu, packet="A1")


# --- damaged streams ------------------------------------------------------------------------------


def test_garbage_bad_crc_and_truncation_counts_and_offsets():
    p0 = packet(b"A1", a1_payload(100))
    bad = packet(b"A1", a1_payload(200), bad_crc=True)
    p2 = packet(b"A1", a1_payload(300))
    garbage = b"hello"
    tail = packet(b"A1", a1_payload(400))[:20]
    data = p0 + garbage + bad + p2 + tail
    res = read_ahrs440(data, on_error="skip")
    rep = res.report
    assert rep.records == 2
    assert dict(rep.rejected_by_reason) == {"garbage": 1, "checksum": 1, "truncated": 1}
    assert res.data.byte_offset.tolist() == [0, A1_LEN + 5 + A1_LEN]
    assert rep.bytes_skipped == 5 + A1_LEN + 20
    assert rep.bytes_read == len(data)
    assert f"byte {A1_LEN}:" in rep.issues[0] and "5 bytes of garbage" in rep.issues[0]
    assert f"byte {A1_LEN + 5}:" in rep.issues[1]
    assert f"byte {2 * A1_LEN + 5 + A1_LEN}:" in rep.issues[2]
    with pytest.raises(ParseError) as exc:
        read_ahrs440(data)
    assert exc.value.offset == A1_LEN
    with pytest.raises(ChecksumError) as exc2:
        read_ahrs440(p0 + bad + p2)
    assert exc2.value.offset == A1_LEN
    with pytest.raises(TruncatedRecordError) as exc3:
        read_ahrs440(p0 + tail)
    assert exc3.value.offset == A1_LEN
    with pytest.warns(UserWarning):
        assert read_ahrs440(data, on_error="warn").report.rejected == 3


def test_false_preamble_does_not_swallow_next_packet():
    # a preamble in garbage claiming a 32-byte A1 payload that overlaps the real packet
    fake = b"\x55\x55A1\x20" + b"xyz"
    p1 = packet(b"A1", a1_payload(100))
    res = read_ahrs440(fake + p1, on_error="skip")
    assert res.report.records == 1 and res.data.byte_offset.tolist() == [len(fake)]
    assert dict(res.report.rejected_by_reason) == {"checksum": 1}
    assert res.report.bytes_skipped == len(fake)


def test_payload_preamble_inside_valid_packet_is_payload():
    p = packet(b"A1", a1_payload(roll=0x5555))
    res = read_ahrs440(p + p)
    assert res.report.records == 2 and res.report.rejected == 0


def test_unknown_type_counts_by_type():
    p0 = packet(b"A1", a1_payload(100))
    p1 = packet(b"A1", a1_payload(200))
    s1 = packet(b"S1", b"\x01\x02\x03")
    short = packet(b"A1", bytes(10))
    data = p0 + s1 + s1 + short + p1
    res = read_ahrs440(data, on_error="skip")
    rep = res.report
    assert rep.records == 2
    assert dict(rep.rejected_by_reason) == {"unknown_type": 2, "bad_length": 1}
    assert rep.extra["unknown_types"] == {"S1": 2}
    assert rep.bytes_skipped == 2 * len(s1) + len(short)
    with pytest.raises(ParseError, match="'S1'") as exc:
        read_ahrs440(data)
    assert exc.value.offset == A1_LEN


def test_time_going_back_is_rejected():
    data = b"".join(packet(b"A1", a1_payload(t)) for t in (100, 200, 150, 300))
    res = read_ahrs440(data, on_error="skip")
    assert res.data.tow_s.tolist() == [0.1, 0.2, 0.3]
    assert dict(res.report.rejected_by_reason) == {"time_order": 1}
    assert f"byte {2 * A1_LEN}" in res.report.issues[0]


def test_bad_time_of_week_is_rejected():
    data = packet(b"A1", a1_payload(100)) + packet(b"A1", a1_payload(604_800_000))
    res = read_ahrs440(data, on_error="skip")
    assert res.report.records == 1 and dict(res.report.rejected_by_reason) == {"bad_time": 1}


def test_empty_and_tiny_inputs():
    for data in (b"", b"\x55", b"\x55\x55", b"\x55\x55A1"):
        res = read_ahrs440(data, on_error="skip")
        assert res.report.records == 0 and res.report.bytes_skipped == len(data)
        assert len(res.data) == 0


# --- property tests -------------------------------------------------------------------------------


def _accounted(res, size):
    rep = res.report
    assert rep.bytes_read == size
    used = A1_LEN * rep.by_type.get("A1", 0) + N1_LEN * rep.by_type.get("N1", 0)
    assert used + rep.bytes_skipped == size
    assert rep.records == len(res.data)
    assert np.all(np.diff(res.data.byte_offset) > 0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_random_bytes(data):
    res = read_ahrs440(data, on_error="skip")
    _accounted(res, len(data))
    try:
        read_ahrs440(data, on_error="raise")
    except MobilemapError:
        pass


_STREAM = b"".join(
    packet(b"A1", a1_payload(100 * i)) if i % 3 else packet(b"N1", n1_payload(100 * i))
    for i in range(1, 9)
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["flip", "insert", "delete"]),
            st.integers(0, len(_STREAM) - 1),
            st.binary(min_size=1, max_size=8),
        ),
        max_size=4,
    ),
    st.integers(0, len(_STREAM)),
)
def test_corrupted_streams(edits, cut):
    data = bytearray(_STREAM[:cut] if cut else _STREAM)
    for kind, pos, blob in edits:
        pos = min(pos, max(len(data) - 1, 0))
        if kind == "flip" and data:
            data[pos] ^= blob[0] | 1
        elif kind == "insert":
            data[pos:pos] = blob
        elif data:
            del data[pos : pos + len(blob)]
    data = bytes(data)
    res = read_ahrs440(data, on_error="skip")
    _accounted(res, len(data))
    # every accepted packet is one of the originals, unchanged
    originals = {_STREAM[i : i + A1_LEN] for i in range(len(_STREAM))}
    originals |= {_STREAM[i : i + N1_LEN] for i in range(len(_STREAM))}
    for off, t in zip(res.data.byte_offset, res.data.packet_type, strict=True):
        ln = A1_LEN if t == "A1" else N1_LEN
        assert data[off : off + ln] in originals
    try:
        read_ahrs440(data)
    except MobilemapError:
        pass


# --- compiled decoder against the declarative tables ----------------------------------------------


def test_decoder_matches_table_frombuffer_decoding(tmp_path):
    # the numba kernel's plan is generated from the tables: check it against FieldTable.decode
    rng = np.random.default_rng(7)
    a1 = [rng.integers(-(2**15), 2**15, 13).tolist() for _ in range(6)]
    n1 = [rng.integers(-(2**15), 2**15, 12).tolist() for _ in range(6)]
    pay = []
    for i in range(12):
        t = 1000 * (i + 1)
        if i % 2:
            p = struct.pack(">13hIH", *a1[i // 2], t, int(rng.integers(0, 2**16)))
        else:
            lon, lat = (int(v) for v in rng.integers(-(2**31), 2**31, 2))
            p = struct.pack(">12hiihhI", *n1[i // 2], lon, lat, 77, 5, t)
        pay.append((b"A1" if i % 2 else b"N1", p))
    data = b"".join(packet(t, p) for t, p in pay)
    (tmp_path / "m.bin").write_bytes(data)
    res = read_ahrs440(tmp_path / "m.bin")
    d = res.data
    assert d.packet_type.tolist() == [t.decode() for t, _ in pay]
    for i, (t, p) in enumerate(pay):
        table = A1 if t == b"A1" else N1
        ref = table.decode(p)
        yaw = "yawAngleMag" if t == b"A1" else "yawAngleTrue"
        for k, f in enumerate(("rollAngle", "pitchAngle", yaw)):
            assert d.solution.rpy_rad[i, k] == ref[f][0]
        for k, ax in enumerate("xyz"):
            assert d.imu.gyro_radps[i, k] == ref[f"{ax}RateCorrected"][0]
            # the reader folds g -> m/s^2 into the scale: raw * (scale * G0)
            raw = int(table.frombuffer(p)[f"{ax}Accel"][0])
            assert d.imu.accel_mps2[i, k] == raw * (table[f"{ax}Accel"].scale * G0)
        assert d.imu.temp_c[i] == ref["xRateTemp"][0]
        assert d.tow_s[i] == ref["timeITOW"][0] / 1000.0
        if t == b"A1":
            assert d.imu.mag_gauss[i].tolist() == [ref[f"{a}Mag"][0] for a in "xyz"]
            assert d.solution.status[i] == ref["BITstatus"][0]
            assert np.isnan(d.solution.vel_ned_mps[i]).all() and np.isnan(d.solution.lat_rad[i])
        else:
            assert d.solution.vel_ned_mps[i].tolist() == [ref[f"{a}Vel"][0] for a in "ned"]
            assert d.solution.lat_rad[i] == ref["latitudeGPS"][0]
            assert d.solution.lon_rad[i] == ref["longitudeGPS"][0]
            assert d.solution.h_m[i] == ref["altitudeGPS"][0]
            assert np.isnan(d.imu.mag_gauss[i]).all() and d.solution.status[i] == 0
    # the same bytes given directly read the same as the (memory-mapped) file
    same = read_ahrs440(data).data
    for a, b in ((d.solution.rpy_rad, same.solution.rpy_rad), (d.tow_s, same.tow_s)):
        assert np.array_equal(a, b)


def test_columns_no_packet_carries_are_constant_read_only(tmp_path):
    sol, imu = sample(5)
    data = write_ahrs440(None, sol, imu, packet="A1")
    d = read_ahrs440(data).data
    for arr in (d.solution.vel_ned_mps, d.solution.lat_rad, d.solution.h_m, d.packet_type):
        assert not arr.flags.writeable and arr.shape[0] == 5
    assert np.isnan(d.solution.vel_ned_mps).all() and d.packet_type.tolist() == ["A1"] * 5
    assert d.imu.mag_gauss.flags.writeable and np.isfinite(d.imu.mag_gauss).all()
    # rejected rows: the constant columns follow the kept length
    data += packet(b"A1", a1_payload(10))  # goes back in time
    r = read_ahrs440(data, on_error="skip")
    assert len(r.data) == 5 and r.data.solution.lon_rad.shape == (5,)
    (tmp_path / "empty.bin").write_bytes(b"")
    with pytest.raises(EmptyFileError, match="empty.bin: empty file"):  # named, never 0 records
        read_ahrs440(tmp_path / "empty.bin", on_error="skip")
    assert len(read_ahrs440(b"").data) == 0  # an empty buffer is no file


def test_int_layout_of_tables():
    from mobilemap.io.binlayout import BinField, FieldTable

    lay = A1.int_layout()
    assert lay["offset"][-1] == 30 and lay["nbytes"].tolist()[-3:] == [2, 4, 2]
    assert lay["signed"].tolist()[-3:] == [True, False, False] and lay["big_endian"].all()
    assert np.isnan(lay["scale"][-1]) and lay["scale"][0] == 2 * np.pi / 2**16
    little = FieldTable("t", (BinField("a", "<i4"), BinField("b", "u1")))
    assert little.int_layout()["big_endian"].tolist() == [False, False]
    with pytest.raises(ValueError, match="not a scalar integer"):
        FieldTable("t", (BinField("f", ">f4"),)).int_layout()
