"""Every frame accounted for, empty and damaged inputs named, products written atomically.

Figures are counted here, independently of the readers (a regex and a Fletcher checksum for
the real u-blox captures), and compared with what the readers and ``inspect --json`` report.
"""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import EmptyFileError, MobilemapError
from mobilemap.inspect import inspect_file
from mobilemap.io import atomic
from mobilemap.io.gnss_log import read_gnss_log
from mobilemap.io.nmea import nmea_checksum, read_nmea, read_zda
from mobilemap.io.trajectory_csv import read_trajectory_csv, write_trajectory_csv
from mobilemap.io.ubx import read_ubx, write_ubx
from mobilemap.records import GnssFixes, Trajectory
from realdata import REAL

PYUBX2 = REAL / "ublox-pyubx2"
needs_real = pytest.mark.skipif(not PYUBX2.is_dir(), reason="realdata not available")


def ubx_frames(b: bytes) -> list[bytes]:
    """Valid UBX frames (sync, length, Fletcher checksum), found by a plain loop."""
    out, i = [], 0
    while (j := b.find(b"\xb5\x62", i)) >= 0 and j + 8 <= len(b):
        end = j + 8 + (b[j + 4] | b[j + 5] << 8)
        if end <= len(b):
            ca = cb = 0
            for x in b[j + 2 : end - 2]:
                ca = (ca + x) & 0xFF
                cb = (cb + ca) & 0xFF
            if bytes((ca, cb)) == b[end - 2 : end]:
                out.append(b[j:end])
                i = end
                continue
        i = j + 1
    return out


def nmea_sentences(b: bytes) -> list[bytes]:
    return re.findall(rb"\$[A-Z]{5}[^\r\n$]*\*[0-9A-F]{2}", b)


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mobilemap", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


@needs_real
def test_nav_log_every_ubx_frame_read_or_ignored_by_type():
    """pygpsdata-NAV.log: 28 valid frames, 6 used; inspect once said nothing of the other 22."""
    path = PYUBX2 / "pygpsdata-NAV.log"
    frames = ubx_frames(path.read_bytes())
    d = inspect_file(path).to_dict()
    ignored = d["ignored_by_type"]
    assert d["records"] + d["rejected"] + sum(ignored.values()) == len(frames) == 28
    assert d["records"] == 6 and sum(ignored.values()) == 22
    assert ignored["NAV-SAT"] == 1 and ignored["NAV-TIMEUTC"] == 1


@needs_real
def test_ubx_log_of_nmea_is_read_as_nmea():
    """COM3: NMEA positions among UBX configuration traffic; once '0 records, 0 rejected'."""
    path = PYUBX2 / "2023-4-17_82912_serial-COM3.ubx"
    data = path.read_bytes()
    sentences = nmea_sentences(data)
    frames = ubx_frames(data)
    gga = [s for s in sentences if s[3:6] == b"GGA"]
    alone = read_ubx(path, on_error="skip").report  # the UBX reader counts what it does not read
    assert alone.records == 0 and alone.extra["ignored_by_type"]["NMEA-GGA"] == 81
    res = read_gnss_log(path, on_error="skip")
    rep = res.report
    assert rep.extra["fixes_from"] == "nmea"
    assert len(res.data) == len(gga) == 81
    # times of the GGA sentences, counted here: hhmmss.ss of day
    tod = [float(s.split(b",")[1][:2]) * 3600 + float(s.split(b",")[1][2:4]) * 60
           + float(s.split(b",")[1][4:]) for s in gga]  # fmt: skip
    got = np.mod(res.data.t_gps_s - 18.0, 86400.0)  # GPS - UTC = 18 s in 2023
    np.testing.assert_allclose(got, tod, atol=1e-6)
    ign = rep.extra["ignored_by_type"]
    assert sum(v for k, v in ign.items() if "-" in k) == len(frames) == 160
    assert rep.records + rep.rejected + sum(ign.values()) == len(frames) + len(sentences)
    d = inspect_file(path).to_dict()
    assert d["records"] == rep.records and d["ignored_by_type"] == ign


@needs_real
def test_nmea_in_a_ubx_stream_counted_by_type():
    """MIXED.log: UBX positions, its NMEA TXT sentences ignored by type, not silently."""
    path = PYUBX2 / "pygpsdata-MIXED.log"
    data = path.read_bytes()
    rep = read_ubx(path, on_error="skip").report
    n_nmea = len(nmea_sentences(data))
    assert n_nmea > 0
    ign = rep.extra["ignored_by_type"]
    assert sum(v for k, v in ign.items() if k.startswith("NMEA-")) == n_nmea
    assert rep.records + rep.rejected + sum(ign.values()) == len(ubx_frames(data)) + n_nmea


def _ubx_epochs(n: int) -> tuple[GnssFixes, list[bytes]]:
    t0 = 2200 * 604800.0 + 1000.0
    f = GnssFixes(
        t_gps_s=t0 + np.arange(n, dtype=float),
        lat_rad=np.full(n, 0.8),
        lon_rad=np.full(n, 0.1),
        h_m=np.arange(n, dtype=float),
    )
    bursts = []
    for i in range(n):
        buf = io.BytesIO()
        write_ubx(buf, f.select(slice(i, i + 1)), messages=("NAV-POSLLH", "NAV-STATUS"))
        bursts.append(buf.getvalue())
    return f, bursts


@pytest.mark.parametrize("late", [True, False])
def test_ubx_epoch_out_of_order_rejected_alone(late):
    """One epoch moved 10 s later (or earlier) in the stream costs itself only."""
    f, bursts = _ubx_epochs(30)
    moved = bursts.pop(5 if late else 25)
    bursts.insert(15, moved)
    res = read_ubx(b"".join(bursts), on_error="skip", week=2200)
    assert res.report.rejected_by_reason == {"time_order": 2}  # its two messages
    assert len(res.data) == 29
    assert res.report.records == 58
    missing = 5 if late else 25
    np.testing.assert_array_equal(res.data.t_gps_s, np.delete(f.t_gps_s, missing))


def test_non_ascii_bytes_in_nmea_are_named_as_such():
    def sentence(body: str) -> bytes:
        return f"${body}*{nmea_checksum(body):02X}\r\n".encode()

    good = sentence("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    later = sentence("GPGGA,123520,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    bad = b"$GPZDA,12351\xe9.00,23,03,1994,00,00*4A\r\n"
    for reader in (read_nmea, read_zda):
        res = reader(good + bad + later, on_error="skip")
        assert res.report.rejected_by_reason == {"not_ascii": 1}, reader
        assert "not ASCII" in res.report.issues[0] and "0xE9" in res.report.issues[0]
        assert "cut short" not in res.report.issues[0]
    at = len(good) + bad.index(b"\xe9")
    with pytest.raises(MobilemapError, match=f"not ASCII text.*0xE9 at byte {at}"):
        read_nmea(good + bad)


@pytest.mark.parametrize("name", ["rtk.nmea", "hs.ubx", "ahrs.bin", "scan.pcap", "x.pos", "x.out"])
def test_empty_file_is_an_error_naming_it(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(b"")
    from mobilemap.io.ahrs440 import read_ahrs440
    from mobilemap.io.pcap import read_scanner_capture
    from mobilemap.io.rtklib import read_rtklib_pos
    from mobilemap.io.sbet import read_sbet

    reader = {
        ".nmea": read_nmea,
        ".ubx": read_ubx,
        ".bin": read_ahrs440,
        ".pcap": read_scanner_capture,
        ".pos": read_rtklib_pos,
        ".out": read_sbet,
    }[p.suffix]
    with pytest.raises(EmptyFileError, match=re.escape(str(p)) + ": empty file"):
        reader(p, on_error="skip")


@needs_real
def test_inspect_good_and_missing_file(tmp_path):
    good = tmp_path / "good.ubx"
    good.write_bytes((PYUBX2 / "pygpsdata-NAV.log").read_bytes())
    solo = run("inspect", "--json", "good.ubx", cwd=tmp_path)
    both = run("inspect", "--json", "good.ubx", "missing.nmea", cwd=tmp_path)
    table = run("inspect", "good.ubx", "missing.nmea", cwd=tmp_path)
    assert solo.returncode == 0 and both.returncode == 2 and table.returncode == 2
    d_solo, d_both = json.loads(solo.stdout), json.loads(both.stdout)
    assert d_both["files"] == d_solo["files"]
    assert [e["path"] for e in d_both["errors"]] == ["missing.nmea"]
    assert both.stderr.strip().splitlines() == ["mobilemap: error: missing.nmea: no such file"]
    assert "good.ubx" in table.stdout and "missing.nmea" in table.stderr


def _traj(n: int, h: float) -> Trajectory:
    return Trajectory(
        t_gps_s=np.arange(n, dtype=float),
        lat_rad=np.full(n, 0.8),
        lon_rad=np.full(n, 0.1),
        h_m=np.full(n, h),
        rpy_rad=np.zeros((n, 3)),
    )


def test_interrupted_product_write_leaves_previous_file(tmp_path, monkeypatch):
    """A write killed before its rename leaves the previous product (here: an exception)."""
    p = tmp_path / "trajectory-ekf.csv"
    write_trajectory_csv(p, _traj(50, 1.0))

    def killed(tmp, path):
        raise KeyboardInterrupt  # the moment between writing and renaming

    monkeypatch.setattr(atomic, "commit", killed)
    with pytest.raises(KeyboardInterrupt):
        write_trajectory_csv(p, _traj(80, 2.0))
    back = read_trajectory_csv(p).data
    assert len(back) == 50 and np.all(back.h_m == 1.0)
    assert [x.name for x in tmp_path.iterdir()] == [p.name]


def test_atomic_write_replaces_whole_file(tmp_path):
    p = tmp_path / "a.json"
    atomic.atomic_write_text(p, json.dumps({"n": 1}))
    atomic.atomic_write_text(p, json.dumps({"n": 2}))
    assert json.loads(p.read_text()) == {"n": 2}
    plain = tmp_path / "plain.json"
    plain.write_text("{}")  # the mode an ordinary write gives, not mkstemp's 0600
    assert p.stat().st_mode == plain.stat().st_mode
    plain.unlink()
    stray = atomic.temporary_for(p)  # what a kill -9 between write and rename leaves
    assert stray.parent == tmp_path and stray.name.startswith(".a.json.")
    assert atomic.remove_stale_temporaries(tmp_path) == 1
    assert [x.name for x in tmp_path.iterdir()] == ["a.json"]


def test_pos_with_a_second_column_header_is_refused(tmp_path):
    """Found by benchmarks/fuzz.py: rows of two widths once ended in a numpy reshape error."""
    src = REAL / "gnss-imu-walk" / "gnss_1730_sf.pos"
    lines = src.read_text().splitlines(keepends=True)
    head = [ln for ln in lines if ln.startswith("%")]
    rows = [ln for ln in lines if not ln.startswith("%")][:6]
    short_head = " ".join(head[-1].split()[:12]) + "\n"  # the last header with fewer columns
    short_rows = [" ".join(r.split()[:13]) + "\n" for r in rows[3:]]
    p = tmp_path / "two.pos"
    p.write_text("".join(head + rows[:3] + [short_head] + short_rows))
    from mobilemap.io.rtklib import read_rtklib_pos

    with pytest.raises(MobilemapError, match="second column header"):
        read_rtklib_pos(p, on_error="skip")


def test_laz_with_impossible_layer_sizes_is_refused_fast(tmp_path):
    """Found by benchmarks/fuzz.py: one flipped byte in a chunk's layer sizes made lazrs read
    600 MB for 25 points (2-3 s); a chunk table count made it allocate 50 GB and abort."""
    import struct
    import time

    from mobilemap.io.las import read_las, write_las
    from mobilemap.records import Cloud

    n = 25
    cloud = Cloud(xyz_m=np.arange(3.0 * n).reshape(n, 3), t_gps_s=np.arange(float(n)) + 1e9)
    p = tmp_path / "c.laz"
    write_las(p, cloud)
    b = bytearray(p.read_bytes())
    start = struct.unpack_from("<I", b, 96)[0]
    first_layer = start + 8 + 67 + 4  # chunk table offset, raw first point, point count
    b[first_layer + 3] = 0x24  # the first layer now claims ~600 MB
    p.write_bytes(bytes(b))
    t0 = time.perf_counter()
    with pytest.raises(MobilemapError, match="damaged LAZ chunk 0"):
        read_las(p)
    assert time.perf_counter() - t0 < 0.5


def _with_checksum(body: str) -> bytes:
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode()


def test_gga_with_an_impossible_satellite_count_is_rejected_alone():
    """Found by benchmarks/fuzz.py: a 20-digit satellite count once overflowed an integer array."""
    good = _with_checksum("GNGGA,072918.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    many = "9" * 20
    bad = _with_checksum(f"GNGGA,072919.00,4807.038,N,01131.000,E,1,{many},0.9,545.4,M,46.9,M,,")
    with pytest.raises(MobilemapError, match=r"line 2.*satellites '9+', expected 0-999"):
        read_nmea(good + bad, on_error="raise")
    res = read_nmea(good + bad, on_error="skip")
    assert res.data.n_sats.tolist() == [8]
    assert res.report.records == 1 and res.report.rejected_by_reason == {"malformed": 1}


def _small_las(tmp_path, suffix: str, n: int = 25):
    from mobilemap.io.las import write_las
    from mobilemap.records import Cloud

    cloud = Cloud(xyz_m=np.arange(3.0 * n).reshape(n, 3), t_gps_s=np.arange(float(n)) + 1e9)
    p = tmp_path / f"c{suffix}"
    write_las(p, cloud)
    return p, bytearray(p.read_bytes())


@pytest.mark.parametrize("chunk", [0, 6_779_503, 15_114_613, 520_143_696])
def test_laz_with_a_damaged_chunk_size_is_refused_fast(tmp_path, chunk):
    """Found by benchmarks/fuzz.py: a chunk size of 6.8 M / 15 M points in the laszip VLR made
    lazrs allocate 0.45 / 1 GB for 25 points (1-2.4 s); 520 M aborted the process (a 35 GB
    allocation); 0 divides."""
    import struct
    import time

    from mobilemap.io.las import read_las

    p, b = _small_las(tmp_path, ".laz")
    data = b.index(b"laszip encoded") + 16 + 2 + 2 + 32  # user id, record id, length, description
    assert struct.unpack_from("<I", b, data + 12)[0] == 50_000  # what laspy writes
    struct.pack_into("<I", b, data + 12, chunk)
    p.write_bytes(bytes(b))
    t0 = time.perf_counter()
    for policy in ("raise", "skip"):
        with pytest.raises(MobilemapError, match=f"chunk size {chunk} points for 25 points"):
            read_las(p, on_error=policy)
    assert time.perf_counter() - t0 < 0.5


def test_las_announcing_billions_of_points_keeps_what_it_holds(tmp_path):
    """Found by benchmarks/fuzz.py: a point count of 4e9 in a 1 kB file took 7 s and 2 GB."""
    import struct

    from mobilemap.io.las import read_las

    p, b = _small_las(tmp_path, ".las")
    struct.pack_into("<I", b, 107, 0)  # the legacy count (0 in LAS 1.4 point formats >= 6)
    struct.pack_into("<Q", b, 247, 4_147_229_696)
    start, record = struct.unpack_from("<I", b, 96)[0], struct.unpack_from("<H", b, 105)[0]
    p.write_bytes(bytes(b[: start + 20 * record]))  # and the last 5 points cut away
    with pytest.raises(MobilemapError, match="truncated: read 20 of the 4147229696 points"):
        read_las(p)
    res = read_las(p, on_error="skip")
    np.testing.assert_array_equal(res.data.xyz_m, np.arange(60.0).reshape(20, 3))
    assert res.report.rejected_by_reason == {"truncated": 1}


def test_a_damaged_las_citation_starts_no_crs_search():
    """Found by benchmarks/fuzz.py: a GeoASCII citation damaged to 'amsTag' made pyproj search
    its whole database (0.5-3 s); names are looked up exactly."""
    import time

    from mobilemap.crs_text import crs_from_text

    assert crs_from_text("WGS 84 / UTM zone 11N").to_epsg() == 32611
    # an ESRI alias, as LAS files of ArcGIS cite it
    assert (
        crs_from_text("NAD_1983_HARN_StatePlane_Oregon_North_FIPS_3601_Feet_Intl").to_epsg() == 2913
    )
    assert crs_from_text("EPSG:2154").to_epsg() == 2154
    t0 = time.perf_counter()
    assert crs_from_text("amsTag") is None and crs_from_text("@e 11N") is None
    assert time.perf_counter() - t0 < 0.05


def test_laz_items_that_do_not_make_the_point_record_are_refused(tmp_path):
    """Found by benchmarks/fuzz.py: an extra-bytes item of 38,181 bytes (for 37) made lazrs
    allocate 400 MB and fail after 1.5 s."""
    import struct

    from mobilemap.io.las import read_las

    p, b = _small_las(tmp_path, ".laz")
    data = b.index(b"laszip encoded") + 16 + 2 + 2 + 32
    n_items = struct.unpack_from("<H", b, data + 32)[0]
    last = data + 34 + 6 * (n_items - 1)
    struct.pack_into("<H", b, last + 2, 38_181)
    p.write_bytes(bytes(b))
    with pytest.raises(MobilemapError, match="items describe 382..-byte points, the header 67"):
        read_las(p, on_error="skip")
    struct.pack_into("<H", b, data + 32, 0)  # no item at all: lazrs divided by zero (a panic)
    p.write_bytes(bytes(b))
    with pytest.raises(MobilemapError, match="items describe 0-byte points, the header 67"):
        read_las(p, on_error="skip")


def test_laz_chunk_table_claiming_more_bytes_than_the_file_is_refused_fast(tmp_path):
    """Found by benchmarks/fuzz.py: a chunk table whose one chunk claims 1.9 GB (garbage after
    the table's header) made lazrs' parallel decoder allocate it for 25 points (9 s, 2 GB)."""
    import io
    import struct
    import time

    import laspy
    import lazrs

    from mobilemap.io.las import read_las

    p, b = _small_las(tmp_path, ".laz")
    start = struct.unpack_from("<I", b, 96)[0]
    table = struct.unpack_from("<q", b, start)[0]
    with laspy.open(p) as r:
        vlr = next(v for v in r.header.vlrs if v.user_id == "laszip encoded")
    lv = lazrs.LazVlr(bytes(vlr.record_data))
    with open(p, "rb") as fh:
        fh.seek(start)
        (entry,) = lazrs.read_chunk_table(fh, lv)
    assert entry[1] <= table - start - 8  # what laspy writes fits
    fake = io.BytesIO()
    lazrs.write_chunk_table(fake, [(entry[0], 1_913_911_105)], lv)
    p.write_bytes(bytes(b[:table]) + fake.getvalue())
    t0 = time.perf_counter()
    for policy in ("raise", "skip"):
        with pytest.raises(MobilemapError, match="1 chunks claim 1913911105 bytes"):
            read_las(p, on_error=policy)
    assert time.perf_counter() - t0 < 0.5


def test_laz_item_of_the_wrong_size_for_its_type_is_refused(tmp_path):
    """Found by benchmarks/fuzz.py: the extra-bytes item (BYTE14, 37 bytes) retyped RGBNIR14 (8
    bytes) still made a 67-byte record, but lazrs read the layer sizes 29 bytes early and
    allocated 2 GB, an abort under a memory limit."""
    import struct

    from mobilemap.io.las import read_las

    p, b = _small_las(tmp_path, ".laz")
    data = b.index(b"laszip encoded") + 16 + 2 + 2 + 32
    n_items = struct.unpack_from("<H", b, data + 32)[0]
    last = data + 34 + 6 * (n_items - 1)
    assert struct.unpack_from("<HH", b, last) == (14, 37)
    struct.pack_into("<H", b, last, 12)
    p.write_bytes(bytes(b))
    with pytest.raises(MobilemapError, match="item type 12 of 37 bytes .expected 8."):
        read_las(p, on_error="skip")
