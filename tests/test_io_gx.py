"""Trimble GX scan files: annex C record, round trips, configurable layout, damaged files."""

from __future__ import annotations

import datetime as dt
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobilemap.errors import ConfigError, MobilemapError, ParseError, TruncatedRecordError
from mobilemap.io.binlayout import BinField, FieldTable
from mobilemap.io.gx import (
    GX_FILE_HEADER,
    GX_RECORD_36,
    GX_RECORD_39,
    MAGIC,
    GxLayout,
    read_gx,
    write_gx,
)
from mobilemap.records import ScanShots

#: The 29 bytes of the annex C example record (x, y, z, h, v, range, int32, intensity).
ANNEX_C = bytes(
    [146, 10, 199, 63, 33, 192, 95, 65, 216, 225, 221, 63, 55, 204, 226, 189]
    + [219, 10, 251, 61, 225, 212, 98, 65, 4, 0, 0, 0, 255]
)
WHEN = dt.datetime(2009, 6, 17, 14, 3, 21)
BEGIN, END = b"EN-TETE", b"FIN DE TRAME"


def col_header(index: int, n: int, h: float = 0.5, when: dt.datetime = WHEN) -> bytes:
    return struct.pack(
        "<IIfHBBBBBxI", index, n, h, when.year, when.month, when.day, when.hour, when.minute,
        when.second, 0,
    )  # fmt: skip


def file_header(n_columns: int, record_size: int = 36, when: dt.datetime = WHEN) -> bytes:
    head = MAGIC + struct.pack(
        "<HHIHBBBBBxI", 1, record_size, n_columns, when.year, when.month, when.day, when.hour,
        when.minute, when.second, 7,
    )  # fmt: skip
    return head + b"test".ljust(118, b"\0")


def shots(cols: list[int], seed: int = 0, rgb: bool = False) -> ScanShots:
    rng = np.random.default_rng(seed)
    col_id = np.repeat(np.arange(len(cols)) + 10, cols)
    n = col_id.size
    xyz = rng.normal(0, 10, (n, 3)).astype(np.float32)
    rng_m = np.linalg.norm(xyz, axis=1).astype(np.float32)
    zero = rng.random(n) < 0.2
    xyz[zero] = 0.0
    rng_m[zero] = 0.0
    return ScanShots(
        shot_id=np.arange(n),
        column_id=col_id,
        xyz_s_m=xyz,
        h_angle_rad=rng.uniform(-np.pi, np.pi, n).astype(np.float32),
        v_angle_rad=rng.uniform(-0.7, 0.7, n).astype(np.float32),
        range_m=rng_m,
        intensity=rng.integers(0, 256, n),
        rgb=rng.integers(0, 256, (n, 3)) if rgb else None,
        flag=np.full(n, 4),
        file_index=np.zeros(n),
        source="<bytes>",
    )


def test_layout_tables():
    assert GX_FILE_HEADER.size == 146
    assert GX_RECORD_36.size == 36 and GX_RECORD_39.size == 39
    assert GX_RECORD_36.offsets["flag"] == 24 and GX_RECORD_36.offsets["intensity"] == 28
    assert GX_RECORD_39.offsets["rgb"] == 29


def test_annex_c_record():
    expected = dict(
        x=1.55501, y=13.98441, z=1.733455, h_angle=-0.1107411, v_angle=0.1225793, range=14.17697
    )
    vals = GX_RECORD_36.decode(ANNEX_C + bytes(7))
    for k, v in expected.items():
        assert vals[k][0] == pytest.approx(v, rel=2e-6), k
    # through the reader, in a file of our layout
    data = file_header(1) + BEGIN + col_header(3, 1) + ANNEX_C + bytes(7) + END
    res = read_gx(data)
    s = res.data.shots
    assert res.report.records == 1 and res.report.bytes_skipped == 0
    np.testing.assert_allclose(s.xyz_s_m[0], [1.55501, 13.98441, 1.733455], rtol=2e-6)
    assert s.h_angle_rad[0] == pytest.approx(-0.1107411, rel=2e-6)
    assert s.v_angle_rad[0] == pytest.approx(0.1225793, rel=2e-6)
    assert s.range_m[0] == pytest.approx(14.17697, rel=2e-6)
    assert s.flag[0] == 4 and s.intensity[0] == 255
    # the record's range is the norm of its xyz (eq. 6.3)
    assert np.linalg.norm(s.xyz_s_m[0]) == pytest.approx(s.range_m[0], rel=1e-5)
    col = res.data.columns[0]
    assert (col.index, col.n_records, col.byte_offset, col.first_shot_id) == (3, 1, 146, 0)
    assert col.scan_datetime == WHEN and col.h_angle_rad == pytest.approx(0.5)
    assert res.data.header["file_index"] == 7 and res.data.header["text"] == "test"
    assert res.data.header["scan_datetime"] == WHEN


@pytest.mark.parametrize("rgb", [False, True])
@pytest.mark.parametrize("cols", [[5], [4, 6], [3, 0, 7, 1, 2]])
def test_round_trip(tmp_path, rgb, cols):
    sh = shots(cols, seed=len(cols), rgb=rgb)
    layout = GxLayout(record_size=39 if rgb else 36)
    path = tmp_path / "scan.bin"
    cols_nonempty = [c for c in cols if c]
    data = write_gx(path, sh, layout=layout, scan_datetime=WHEN, text="unit test")
    assert path.read_bytes() == data
    rs = 39 if rgb else 36
    assert len(data) == 146 + len(cols_nonempty) * (7 + 24 + 12) + len(sh) * rs
    res = read_gx(path, first_shot_id=0)  # record size from the file header
    assert res.report.rejected == 0 and res.report.bytes_skipped == 0
    assert res.report.records == len(sh)
    got = res.data.shots
    assert got == sh.replace(source=str(path))
    assert [c.n_records for c in res.data.columns] == cols_nonempty
    assert [c.index for c in res.data.columns] == sorted(set(sh.column_id.tolist()))
    assert res.data.header["record_size"] == rs and res.data.header["text"] == "unit test"
    assert data == write_gx(None, got, layout=layout, scan_datetime=WHEN, text="unit test")


def test_float32_quantisation_and_ids():
    sh = shots([3, 3]).replace(xyz_s_m=np.full((6, 3), 0.1))  # 0.1 is not a float32
    res = read_gx(write_gx(None, sh), first_shot_id=1000, file_index=4)
    s = res.data.shots
    np.testing.assert_array_equal(s.xyz_s_m, np.float32(0.1))
    assert s.shot_id.tolist() == list(range(1000, 1006))
    assert (s.file_index == 4).all() and res.data.next_shot_id == 1006
    assert res.data.columns[1].first_shot_id == 1003


def test_zero_shots_kept_with_index():
    sh = shots([10], seed=5)
    s = read_gx(write_gx(None, sh)).data.shots
    zero = s.is_zero
    assert zero.any() and (s.xyz_s_m[zero] == 0).all()
    assert s.shot_id[zero].tolist() == np.flatnonzero(sh.range_m == 0).tolist()


def test_writer_refuses_colours_in_36_byte_records():
    with pytest.raises(MobilemapError, match="record_size=39"):
        write_gx(None, shots([2], rgb=True))


def _two_columns() -> tuple[bytes, int]:
    c1 = BEGIN + col_header(0, 2) + ANNEX_C * 0 + bytes(72) + END
    c2 = BEGIN + col_header(1, 1) + ANNEX_C + bytes(7) + END
    return file_header(2) + c1 + c2, 146 + len(c1)


def test_bad_column_byte_count():
    good, off2 = _two_columns()
    bad = file_header(2) + BEGIN + col_header(0, 2) + bytes(77) + END
    data = bad + good[146 + (off2 - 146) :]
    res = read_gx(data, on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"bad_column": 1}
    assert "77 record bytes" in res.report.issues[0] and "byte 146" in res.report.issues[0]
    assert res.report.records == 1
    # the rejected column's two announced shots keep their ids
    assert res.data.shots.shot_id.tolist() == [2]
    assert res.report.extra["shot_ids_reserved"] == 2
    assert res.report.bytes_skipped == 7 + 24 + 77 + 12
    with pytest.raises(ParseError) as exc:
        read_gx(data)
    assert exc.value.offset == 146


def test_count_disagrees_with_header():
    data = file_header(1) + BEGIN + col_header(0, 3) + bytes(72) + END
    res = read_gx(data, on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"bad_column": 1}
    assert "announces 3" in res.report.issues[0]


def test_missing_end_marker_and_garbage():
    good, off2 = _two_columns()
    data = good[: off2 - 12] + b"junk" + good[off2:]  # end marker of column 0 replaced
    res = read_gx(data, on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"missing_end_marker": 1}
    assert res.report.records == 1 and res.data.columns[0].index == 1
    assert res.data.columns[0].byte_offset == off2 - 12 + 4
    data2 = good[:off2] + b"GARBAGE!" + good[off2:]
    res2 = read_gx(data2, on_error="skip")
    assert dict(res2.report.rejected_by_reason) == {"garbage": 1}
    assert f"byte {off2}:" in res2.report.issues[0] and "8 bytes" in res2.report.issues[0]
    assert res2.report.bytes_skipped == 8 and res2.report.records == 3


def test_truncated_file():
    good, off2 = _two_columns()
    res = read_gx(good[:-5], on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"truncated": 1}
    assert res.report.records == 2 and res.report.bytes_skipped == len(good) - 5 - off2
    with pytest.raises(TruncatedRecordError) as exc:
        read_gx(good[:-5])
    assert exc.value.offset == off2
    res2 = read_gx(good[:100], on_error="skip")
    assert dict(res2.report.rejected_by_reason) == {"truncated": 1}
    assert res2.report.bytes_skipped == 100
    res3 = read_gx(good[:off2], on_error="skip")  # a whole column missing
    assert dict(res3.report.rejected_by_reason) == {"missing_columns": 1}


def test_bad_magic():
    good, _ = _two_columns()
    res = read_gx(b"XXXXXXXX" + good[8:], on_error="skip")
    assert dict(res.report.rejected_by_reason) == {"bad_header": 1}
    assert res.report.records == 3 and res.report.bytes_skipped == 146
    with pytest.raises(ParseError, match="MMGXSCAN"):
        read_gx(b"XXXXXXXX" + good[8:])


def test_custom_layout_big_endian_no_header():
    rec = FieldTable(
        "be",
        (
            BinField("range", "<f4"),
            BinField("h_angle", "<f4"),
            BinField("v_angle", "<f4"),
            BinField("x", "<f4"),
            BinField("y", "<f4"),
            BinField("z", "<f4"),
        ),
        itemsize=28,
    )
    layout = GxLayout(
        header_size=0,
        file_header=None,
        magic=None,
        record_size=28,
        record_tables=(rec,),
        begin_marker=b"<COL>",
        end_marker=b"</COL>",
        column_header_size=4,
        column_header=None,
        little_endian=False,
    )
    rows = [struct.pack(">6f", 10.0, 0.1, 0.2, 1.0, 2.0, 3.0) + bytes(4) for _ in range(3)]
    data = b"<COL>" + bytes(4) + b"".join(rows) + b"</COL>" + b"<COL>" + bytes(4) + rows[0]
    data += b"</COL>"
    res = read_gx(data, layout=layout)
    s = res.data.shots
    assert len(s) == 4 and s.column_id.tolist() == [0, 0, 0, 1]
    np.testing.assert_allclose(s.xyz_s_m[0], [1, 2, 3])
    assert s.range_m[0] == pytest.approx(10.0) and (s.intensity == 0).all()
    assert res.data.columns[0].scan_datetime is None


def test_layout_validation():
    with pytest.raises(ConfigError):
        GxLayout(header_size=100)
    with pytest.raises(ConfigError):
        GxLayout(record_size=40)
    with pytest.raises(ConfigError):
        GxLayout(record_tables=(FieldTable("t", (BinField("x", "<f4"),)),))


# --- property tests -------------------------------------------------------------------------------


def _accounted(res, size, data=None):
    rep = res.report
    used = 0
    if res.data.header:
        used += 146
    for c in res.data.columns:
        used += 7 + 24 + 12 + c.n_records * res.data.header.get("record_size", 36)
    assert used + rep.bytes_skipped == size
    assert rep.records == len(res.data.shots)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=600))
def test_random_bytes(data):
    res = read_gx(data, on_error="skip")
    _accounted(res, len(data))
    try:
        read_gx(data)
    except MobilemapError:
        pass


_FILE = write_gx(None, shots([3, 2, 4], seed=9))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["flip", "insert", "delete"]),
            st.integers(0, len(_FILE) - 1),
            st.binary(min_size=1, max_size=40),
        ),
        max_size=3,
    ),
    st.integers(0, len(_FILE)),
)
def test_corrupted_files(edits, cut):
    data = bytearray(_FILE[:cut] if cut else _FILE)
    for kind, pos, blob in edits:
        pos = min(pos, max(len(data) - 1, 0))
        if kind == "flip" and data:
            data[pos] ^= blob[0] | 1
        elif kind == "insert":
            data[pos:pos] = blob
        elif data:
            del data[pos : pos + len(blob)]
    res = read_gx(bytes(data), on_error="skip")
    _accounted(res, len(data))
    try:
        read_gx(bytes(data))
    except MobilemapError:
        pass


def test_records_encoded_once_for_many_files_give_the_same_bytes():
    from mobilemap.io.gx import encode_gx_records

    sh = shots([4, 3, 5, 2, 6], seed=9)
    recs = encode_gx_records(sh)
    bounds = [0, 7, 14, 20]  # files of two or three columns
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        part = sh.select(slice(a, b))
        want = write_gx(None, part, scan_datetime=WHEN, file_index=a)
        assert write_gx(None, part, scan_datetime=WHEN, file_index=a, records=recs[a:b]) == want
    with pytest.raises(MobilemapError, match="records"):
        write_gx(None, sh.select(slice(0, 7)), records=recs[:6])
    with pytest.raises(MobilemapError, match="record_size=39"):
        encode_gx_records(shots([2], rgb=True))
