"""Tests of the capture reader (TCP reassembly, scanner link) and writer."""

from __future__ import annotations

import struct
from pathlib import Path

import dpkt
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobilemap.errors import (
    CaptureGapError,
    FormatNotSupported,
    MobilemapError,
    ParseError,
    TruncatedRecordError,
)
from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.scannerlink_writer import ScannerLinkWriter
from mobilemap.io.tcpstream import read_tcp_streams

SCANNER, LAPTOP = "192.168.0.10", "192.168.0.2"
T0 = 1_700_000_000.0  # a Unix-epoch laptop clock, as Wireshark writes it


def _files(n: int, seed: int, max_size: int = 12_000) -> dict[str, bytes]:
    rng = np.random.default_rng(seed)
    return {f"scan_{i:06d}.bin": rng.bytes(int(rng.integers(0, max_size))) for i in range(n)}


def _write_link(
    path: Path, files: dict[str, bytes], *, t0: float = T0, **kw: object
) -> dict[str, float]:
    """Write a capture announcing and transferring ``files``; return the announcement times."""
    times = {}
    with ScannerLinkWriter(path, **kw) as w:  # type: ignore[arg-type]
        w.login(t0)
        t = t0 + 1.0
        for name, data in files.items():
            w.announce(t, name)
            times[name] = t
            w.transfer(t + 0.003, name, data, rate_bytes_per_s=2e6)
            t += 0.0371
    return times


# ---- raw capture helpers (independent of the writer)


def _tcp(
    src: str,
    sport: int,
    dst: str,
    dport: int,
    seq: int,
    flags: int,
    payload: bytes = b"",
    ack: int = 0,
) -> bytes:
    import ipaddress

    tcp = dpkt.tcp.TCP(
        sport=sport, dport=dport, seq=seq & 0xFFFFFFFF, ack=ack, flags=flags, data=payload
    )
    ip = dpkt.ip.IP(
        src=ipaddress.IPv4Address(src).packed, dst=ipaddress.IPv4Address(dst).packed, p=6, data=tcp
    )
    return bytes(dpkt.ethernet.Ethernet(src=b"\x02" * 6, dst=b"\x04" * 6, type=0x0800, data=ip))


def _pcap(frames: list[tuple[float, bytes]], linktype: int = 1, order: str = "<") -> bytes:
    out = [struct.pack(order + "IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, linktype)]
    for t, fr in frames:
        sec, usec = divmod(round(t * 1e6), 1_000_000)
        out.append(struct.pack(order + "IIII", sec, usec, len(fr), len(fr)) + fr)
    return b"".join(out)


def _records(buf: bytes) -> list[tuple[float, bytes]]:
    """(time, frame) of a little-endian microsecond pcap."""
    out, off = [], 24
    while off < len(buf):
        sec, usec, incl, _ = struct.unpack_from("<IIII", buf, off)
        out.append((sec + usec / 1e6, buf[off + 16 : off + 16 + incl]))
        off += 16 + incl
    return out


# ---- round trip


@pytest.mark.parametrize("fmt", ["pcap", "pcapng"])
@pytest.mark.parametrize("passive", [True, False])
def test_round_trip_reordered_duplicated(tmp_path: Path, fmt: str, passive: bool) -> None:
    files = _files(25, seed=1)
    files["scan_000003.bin"] = b""  # an empty file
    path = tmp_path / f"link.{fmt}"
    times = _write_link(
        path, files, fmt=fmt, rng_seed=7, reorder_prob=0.3, duplicate_prob=0.2, passive=passive
    )
    res = read_scanner_capture(path)
    cap = res.data
    assert res.report.rejected == 0
    assert len(cap.announcements) == len(files) == len(cap.files)
    np.testing.assert_array_equal(cap.announcements.name, list(files))
    # pcap holds microseconds, pcapng nanoseconds: within one tick plus float64 rounding at 1.7e9 s
    tol = 1e-6 if fmt == "pcap" else 3e-7
    np.testing.assert_allclose(cap.announcements.t_pc_s, list(times.values()), rtol=0, atol=tol)
    if fmt == "pcap":  # and exactly the microsecond the file holds
        ticks = [divmod(round(t * 1e6), 10**6) for t in times.values()]
        np.testing.assert_array_equal(cap.announcements.t_pc_s, [s + u / 1e6 for s, u in ticks])
    assert set(cap.announcements.kind.tolist()) == {"STOR"}
    assert cap.announcements.psh.all()
    for f in cap.files:
        assert f.data == files[f.name]
        assert f.complete and f.gaps == ()
        assert f.command == "STOR"
        assert cap.announcements.name[f.announcement_index] == f.name
        assert cap.announcements.file_index[f.announcement_index] == cap.files.index(f)
        if f.data:
            assert f.t_first_pc_s > times[f.name]
            assert f.t_last_pc_s - f.t_first_pc_s == pytest.approx(
                (len(f.data) - 1) // 1460 * 1460 / 2e6, abs=2e-4
            )
    dups = sum(s.n_duplicate_segments for s in cap.streams)
    assert dups > 0  # duplicates were written and removed
    assert cap.n_non_tcp_packets == 0 and cap.n_tcp_packets == cap.n_packets > 0
    table = cap.announcements.to_structured()
    assert table["name"][5] == "scan_000005.bin" and table.dtype.names is not None


def test_writer_is_deterministic_and_dpkt_reads_it(tmp_path: Path) -> None:
    files = _files(4, seed=2)
    for fmt in ("pcap", "pcapng"):
        a, b = tmp_path / f"a.{fmt}", tmp_path / f"b.{fmt}"
        _write_link(a, files, fmt=fmt, rng_seed=5, reorder_prob=0.5, duplicate_prob=0.5)
        _write_link(b, files, fmt=fmt, rng_seed=5, reorder_prob=0.5, duplicate_prob=0.5)
        assert a.read_bytes() == b.read_bytes()
        with a.open("rb") as fh:
            rd = dpkt.pcap.Reader(fh) if fmt == "pcap" else dpkt.pcapng.Reader(fh)
            pkts = list(rd)
        assert float(pkts[0][0]) == pytest.approx(T0, abs=1e-6)
        for _t, fr in pkts:  # checksums as dpkt computes them
            ip = dpkt.ethernet.Ethernet(fr).data
            tcp = ip.data
            s_ip, s_tcp = ip.sum, tcp.sum
            ip.sum = tcp.sum = 0  # dpkt recomputes zeroed checksums when serialising
            rebuilt = dpkt.ip.IP(bytes(ip))
            assert (rebuilt.sum, rebuilt.data.sum) == (s_ip, s_tcp)
    other = tmp_path / "c.pcap"
    _write_link(other, files, rng_seed=6, reorder_prob=0.5)
    assert other.read_bytes() != (tmp_path / "a.pcap").read_bytes()


# ---- gaps


@pytest.mark.parametrize("seg", [3, 0, 6])
def test_dropped_segment_is_a_gap(tmp_path: Path, seg: int) -> None:
    files = {"scan_000000.bin": bytes(range(256)) * 40, "scan_000001.bin": b"x" * 5000}
    n = len(files["scan_000000.bin"])  # 10240 bytes: segments 0..7, the last one short
    path = tmp_path / "gap.pcap"
    _write_link(path, files, rng_seed=1, drop=[("scan_000000.bin", seg)])
    with pytest.raises(CaptureGapError) as ei:
        read_scanner_capture(path)
    msg = str(ei.value)
    lo, hi = seg * 1460, min(n, (seg + 1) * 1460)
    assert f"bytes {lo}-{hi}" in msg and "scan_000000.bin" in msg and "connection" in msg
    res = read_scanner_capture(path, on_error="skip")
    f0, f1 = res.data.files
    assert res.report.rejected_by_reason["tcp_gap"] == 1
    assert not f0.complete and f0.gaps == ((lo, hi),)
    want = bytearray(files["scan_000000.bin"])
    want[lo:hi] = bytes(hi - lo)  # holes are zero-filled: offsets stay true
    assert f0.data == bytes(want)
    assert f1.complete and f1.data == files["scan_000001.bin"]
    streams = read_tcp_streams(path, on_error="skip").data
    gap = next(s for s in streams if s.gaps).gaps[0]
    assert (gap.start, gap.end) == (lo, hi)
    assert gap.t_after_pc_s > T0
    assert np.isnan(gap.t_before_pc_s) == (seg == 0)


def test_sequence_wraparound(tmp_path: Path) -> None:
    data = np.random.default_rng(3).bytes(60_000)
    path = tmp_path / "wrap.pcap"
    # every ISN 20 kB below 2**32: the data stream crosses zero
    _write_link(
        path,
        {"scan_000000.bin": data},
        isn=2**32 - 20_000,
        reorder_prob=0.4,
        duplicate_prob=0.2,
        rng_seed=4,
    )
    res = read_scanner_capture(path)
    (f,) = res.data.files
    assert f.data == data and f.complete
    data_stream = next(s for s in res.data.streams if len(s.data) == len(data))
    assert data_stream.isn == 2**32 - 20_000
    seg_seq = (data_stream.isn + 1 + data_stream.segments["offset"]) % 2**32
    assert seg_seq.min() < 20_000 < seg_seq.max()  # segments on both sides of the wrap


# ---- damaged and odd captures


@pytest.mark.parametrize("fmt", ["pcap", "pcapng"])
def test_empty_capture(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / f"empty.{fmt}"
    with ScannerLinkWriter(path, fmt=fmt):  # type: ignore[arg-type]
        pass
    res = read_scanner_capture(path)
    assert res.data.files == () and len(res.data.announcements) == 0
    assert res.data.n_packets == 0 and res.report.rejected == 0
    assert res.report.bytes_read == path.stat().st_size > 0


def test_truncated_capture(tmp_path: Path) -> None:
    path = tmp_path / "link.pcap"
    _write_link(path, _files(3, seed=4))
    buf = path.read_bytes()
    last = _records(buf)[-1]
    last_off = len(buf) - 16 - len(last[1])
    cut = buf[:-10]
    with pytest.raises(TruncatedRecordError) as ei:
        read_scanner_capture(cut)
    assert ei.value.offset == last_off
    res = read_scanner_capture(cut, on_error="skip")
    assert res.report.rejected_by_reason["truncated"] == 1
    assert res.report.bytes_skipped == len(cut) - last_off
    assert len(res.data.files) == 3  # the lost packet was the control connection's last ACK
    with pytest.raises(TruncatedRecordError):
        read_scanner_capture(buf[: last_off + 7])  # inside a record header
    ng = tmp_path / "link.pcapng"
    _write_link(ng, _files(3, seed=4), fmt="pcapng")
    with pytest.raises(TruncatedRecordError):
        read_tcp_streams(ng.read_bytes()[:-3])


def test_bad_magic_and_tiny_files() -> None:
    with pytest.raises(FormatNotSupported, match="magic"):
        read_scanner_capture(b"GARBAGE! not a capture at all")
    res = read_scanner_capture(b"GARBAGE! not a capture at all", on_error="skip")
    assert res.report.rejected_by_reason["format_not_supported"] == 1
    assert res.data.files == ()
    with pytest.raises(TruncatedRecordError):
        read_tcp_streams(b"")
    with pytest.raises(TruncatedRecordError):
        read_tcp_streams(b"\xd4\xc3\xb2\xa1\x02\x00")


def test_non_tcp_packets_counted_not_rejected(tmp_path: Path) -> None:
    path = tmp_path / "link.pcap"
    files = _files(3, seed=5)
    _write_link(path, files)
    recs = _records(path.read_bytes())
    udp = dpkt.ethernet.Ethernet(
        src=b"\x02" * 6,
        dst=b"\xff" * 6,
        type=0x0800,
        data=dpkt.ip.IP(
            src=b"\x01\x02\x03\x04",
            dst=b"\x05\x06\x07\x08",
            p=17,
            data=dpkt.udp.UDP(sport=123, dport=123, data=b"ntp?"),
        ),
    )
    arp = dpkt.ethernet.Ethernet(src=b"\x02" * 6, dst=b"\xff" * 6, type=0x0806, data=dpkt.arp.ARP())
    icmp = dpkt.ethernet.Ethernet(
        src=b"\x02" * 6,
        dst=b"\xff" * 6,
        type=0x0800,
        data=dpkt.ip.IP(
            src=b"\x01\x02\x03\x04",
            dst=b"\x05\x06\x07\x08",
            p=1,
            data=dpkt.icmp.ICMP(type=8, data=dpkt.icmp.ICMP.Echo(id=1, seq=1)),
        ),
    )
    extra = [bytes(udp), bytes(arp), bytes(icmp), b"\x00" * 14 + b"\x88\xcc"]
    mixed = []
    for i, r in enumerate(recs):
        mixed.append(r)
        if i % 10 == 0:
            mixed.append((r[0], extra[(i // 10) % len(extra)]))
    n_extra = len(mixed) - len(recs)
    res = read_scanner_capture(_pcap(mixed))
    cap = res.data
    assert res.report.rejected == 0
    assert cap.n_non_tcp_packets == n_extra and cap.n_tcp_packets == len(recs)
    assert res.report.by_type["udp"] + res.report.by_type["arp"] + res.report.by_type["icmp"] > 0
    assert [f.data for f in cap.files] == list(files.values())


def test_link_types_and_big_endian(tmp_path: Path) -> None:
    path = tmp_path / "link.pcap"
    files = _files(2, seed=6)
    _write_link(path, files, reorder_prob=0.3, rng_seed=2)
    recs = _records(path.read_bytes())
    variants = {
        "raw": _pcap([(t, fr[14:]) for t, fr in recs], linktype=101),
        "sll": _pcap(
            [
                (t, b"\x00\x00\x00\x01\x00\x06" + b"\x00" * 8 + b"\x08\x00" + fr[14:])
                for t, fr in recs
            ],
            linktype=113,
        ),
        "vlan": _pcap([(t, fr[:12] + b"\x81\x00\x00\x05" + fr[12:]) for t, fr in recs]),
        "big_endian": _pcap(recs, order=">"),
    }
    for name, buf in variants.items():
        res = read_scanner_capture(buf)
        assert [f.data for f in res.data.files] == list(files.values()), name
        assert res.data.n_tcp_packets == len(recs), name


def test_ipv6_stream() -> None:
    a, b = b"\xfe\x80" + b"\x00" * 13 + b"\x01", b"\xfe\x80" + b"\x00" * 13 + b"\x02"
    frames = []
    payload = [b"hello ", b"over ", b"IPv6"]
    seq = 1000
    for i, flags in enumerate([0x02, 0x18, 0x18, 0x18, 0x11]):
        data = payload[i - 1] if 1 <= i <= 3 else b""
        tcp = dpkt.tcp.TCP(sport=4000, dport=21, seq=seq, flags=flags, data=data)
        ip6 = dpkt.ip6.IP6(src=a, dst=b, nxt=6, hlim=64, data=tcp, plen=len(bytes(tcp)))
        frames.append(
            (
                T0 + i,
                bytes(
                    dpkt.ethernet.Ethernet(src=b"\x02" * 6, dst=b"\x04" * 6, type=0x86DD, data=ip6)
                ),
            )
        )
        seq += len(data) + (1 if flags & 0x03 else 0)
    (s,) = read_tcp_streams(_pcap(frames)).data
    assert s.src == "fe80::1" and s.dport == 21 and s.data == b"hello over IPv6" and s.complete


def test_overlap_mismatch_and_retransmission() -> None:
    frames = [
        (T0, _tcp(SCANNER, 5000, LAPTOP, 80, 99, 0x02)),
        (T0 + 0.1, _tcp(SCANNER, 5000, LAPTOP, 80, 100, 0x18, b"abcdef")),
        (T0 + 0.2, _tcp(SCANNER, 5000, LAPTOP, 80, 100, 0x18, b"abcdef")),  # retransmission
        (T0 + 0.3, _tcp(SCANNER, 5000, LAPTOP, 80, 103, 0x18, b"XYZghi")),  # disagrees on "def"
        (T0 + 0.4, _tcp(SCANNER, 5000, LAPTOP, 80, 109, 0x11)),
    ]
    buf = _pcap(frames)
    with pytest.raises(ParseError, match="different content"):
        read_tcp_streams(buf)
    res = read_tcp_streams(buf, on_error="skip")
    (s,) = res.data
    assert s.data == b"abcdefghi" and s.n_duplicate_segments == 1
    assert [(o.start, o.end) for o in s.overlaps] == [(3, 6)]
    assert res.report.rejected_by_reason["tcp_overlap_mismatch"] == 1
    np.testing.assert_array_equal(s.first_arrivals(np.array([0, 5, 6, 8, 9])), [1, 1, 3, 3, -1])


def test_port_reuse_opens_a_new_connection() -> None:
    frames = []
    for k, isn in enumerate([500, 90_000]):
        t = T0 + 10 * k
        frames += [
            (t, _tcp(SCANNER, 5000, LAPTOP, 80, isn, 0x02)),
            (t + 1, _tcp(SCANNER, 5000, LAPTOP, 80, isn + 1, 0x18, b"run %d" % k)),
            (t + 2, _tcp(SCANNER, 5000, LAPTOP, 80, isn + 6, 0x11)),
        ]
    s0, s1 = read_tcp_streams(_pcap(frames)).data
    assert (s0.data, s1.data) == (b"run 0", b"run 1")
    assert s0.connection_id != s1.connection_id


# ---- announcement and transfer matching


def test_generic_psh_announcement_matched_by_order() -> None:
    """No FTP at all: a notice connection carries PSH segments naming .bin files."""
    rng = np.random.default_rng(8)
    blobs = [rng.bytes(3000), rng.bytes(100)]
    frames = [(T0, _tcp(SCANNER, 7000, LAPTOP, 7001, 10, 0x02))]
    seq = 11
    t_notice = []
    for i, blob in enumerate(blobs):
        t = T0 + 1 + i
        msg = b"\x00\x1c\x01NEW " + b"C:\\gx\\scan_%06d.bin\x00" % i
        frames.append((t, _tcp(SCANNER, 7000, LAPTOP, 7001, seq, 0x18, msg)))
        frames.append((t + 0.05, _tcp(SCANNER, 7000, LAPTOP, 7001, seq, 0x18, msg)))  # resent
        t_notice.append(t)
        seq += len(msg)
        port = 40000 + i
        frames.append((t + 0.1, _tcp(SCANNER, port, LAPTOP, 7002, 0, 0x02)))
        frames.append((t + 0.2, _tcp(SCANNER, port, LAPTOP, 7002, 1, 0x10, blob[:1460])))
        frames.append((t + 0.3, _tcp(SCANNER, port, LAPTOP, 7002, 1461, 0x10, blob[1460:2920])))
        frames.append((t + 0.4, _tcp(SCANNER, port, LAPTOP, 7002, 2921, 0x18, blob[2920:])))
        frames.append((t + 0.5, _tcp(SCANNER, port, LAPTOP, 7002, 1 + len(blob), 0x11)))
    frames.append((T0 + 5, _tcp("10.0.0.1", 80, "10.0.0.2", 3333, 1, 0x18, b"unrelated")))
    res = read_scanner_capture(_pcap(frames))
    ann, files = res.data.announcements, res.data.files
    assert res.report.rejected == 0
    assert ann.name.tolist() == ["scan_000000.bin", "scan_000001.bin"]
    assert ann.kind.tolist() == ["generic", "generic"]
    np.testing.assert_allclose(ann.t_pc_s, t_notice, atol=1e-6)  # first copy, not the resend
    assert [f.data for f in files] == blobs
    assert [f.name for f in files] == ["scan_000000.bin", "scan_000001.bin"]
    assert [f.announcement_index for f in files] == [0, 1]
    assert res.report.extra["other_tcp_connections"] == 1


def test_unmatched_announcement_and_transfer(tmp_path: Path) -> None:
    path = tmp_path / "odd.pcap"
    with ScannerLinkWriter(path, rng_seed=3) as w:
        w.login(T0)
        w.announce(T0 + 1, "scan_000000.bin")
        w.transfer(T0 + 1.01, "scan_000000.bin", b"a" * 3000)
        w.announce(T0 + 2, "scan_000001.bin")  # never transferred
        w.transfer(T0 + 3, "scan_000002.bin", b"b" * 100)  # never announced
    with pytest.raises(ParseError, match="unmatched|no transfer|no .bin announcement"):
        read_scanner_capture(path)
    res = read_scanner_capture(path, on_error="skip")
    r = res.report.rejected_by_reason
    assert r["unmatched_announcement"] == 1 and r["unmatched_transfer"] == 1
    ann, files = res.data.announcements, res.data.files
    assert ann.name.tolist() == ["scan_000000.bin", "scan_000001.bin"]
    assert ann.file_index.tolist() == [0, -1]
    assert [f.data for f in files] == [b"a" * 3000, b"b" * 100]
    assert [f.announcement_index for f in files] == [0, -1]


def test_writer_argument_checks(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        ScannerLinkWriter(tmp_path / "x", fmt="erf")  # type: ignore[arg-type]
    w = ScannerLinkWriter(tmp_path / "x.pcap")
    with pytest.raises(ValueError, match="login"):
        w.announce(T0, "scan.bin")
    w.login(T0)
    w.announce(T0 + 1, "a.bin")
    with pytest.raises(ValueError, match="precedes"):
        w.transfer(T0 + 0.5, "a.bin", b"x")


# ---- robustness


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_random_bytes_only_raise_mobilemap_errors(data: bytes) -> None:
    for prefix in (b"", b"\xd4\xc3\xb2\xa1\x02\x00\x04\x00", b"\x0a\x0d\x0d\x0a"):
        buf = prefix + data
        try:
            read_scanner_capture(buf)
        except MobilemapError:
            pass
        res = read_scanner_capture(buf, on_error="skip")
        assert res.report.bytes_read == len(buf)


_VALID: dict[str, bytes] = {}


def _valid(fmt: str) -> bytes:
    if fmt not in _VALID:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / f"v.{fmt}"
            _write_link(
                p,
                _files(3, seed=9, max_size=4000),
                fmt=fmt,
                rng_seed=1,
                reorder_prob=0.2,
                duplicate_prob=0.2,
            )
            _VALID[fmt] = p.read_bytes()
    return _VALID[fmt]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    fmt=st.sampled_from(["pcap", "pcapng"]),
    edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=8),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_corrupted_captures_only_raise_mobilemap_errors(
    fmt: str, edits: list[tuple[float, int]], cut: float | None
) -> None:
    buf = bytearray(_valid(fmt))
    for pos, val in edits:
        buf[min(len(buf) - 1, int(pos * len(buf)))] = val
    if cut is not None:
        buf = buf[: int(cut * len(buf))]
    try:
        read_scanner_capture(bytes(buf))
    except MobilemapError:
        pass
    res = read_scanner_capture(bytes(buf), on_error="skip")
    assert res.report.bytes_read == len(buf)
    for f in res.data.files:
        assert not (f.complete and f.gaps)


def test_fallback_by_order_without_data_port_replies(tmp_path: Path) -> None:
    """The laptop -> scanner direction of the control connection was not captured: no 227
    replies, so the STOR commands are paired with the data connections by order."""
    path = tmp_path / "link.pcap"
    files = _files(6, seed=11)
    _write_link(path, files, rng_seed=2)
    recs = [
        (t, fr)
        for t, fr in _records(path.read_bytes())
        if dpkt.ethernet.Ethernet(fr).data.data.sport != 21
    ]
    res = read_scanner_capture(_pcap(recs), on_error="skip")
    cap = res.data
    assert [f.name for f in cap.files] == list(files)
    assert [f.data for f in cap.files] == list(files.values())
    assert [f.announcement_index for f in cap.files] == list(range(6))
    assert res.report.rejected == 0


def test_bin_names_equal_the_single_pattern_in_linear_time() -> None:
    """The announcement finder gives ``re.finditer``'s matches of the one pattern it replaces
    (names, ends, order) on random bytes rich in name characters, and reads a 2 MB run of
    letters with no end, for which the backtracking pattern needed hours (34 s for 40 kB)."""
    import re

    from mobilemap.io.pcap import bin_names

    pattern = re.compile(rb"[A-Za-z0-9_\-.~+/\\:]*[A-Za-z0-9_\-~+]\.bin(?![A-Za-z0-9_\-])", re.I)
    rng = np.random.default_rng(5)
    tokens = [b"a", b"Z", b"9", b".", b"/", b"\\", b":", b"~", b"+", b"-", b"_", b" ", b"\x00"]
    tokens += [b"\xff", b".bin", b".BIN", b".bIn", b"x.bin", b"n"]
    n_found = 0
    for _ in range(3000):
        data = b"".join(tokens[i] for i in rng.integers(0, len(tokens), rng.integers(0, 40)))
        want = [(m.end(), m.group()) for m in pattern.finditer(data)]
        assert bin_names(data) == want, data
        n_found += len(want)
    assert n_found > 500  # the alphabet makes names often: the cases are exercised
    assert bin_names(b"x" * 2_000_000) == []
    long_name = b"d/" * 1_000_000 + b"scan_7.bin"
    assert bin_names(b"\x00" + long_name + b"\x00") == [(len(long_name) + 1, long_name)]
