"""Capture file framing (pcap, pcapng) and per-packet link/IP/TCP header decoding.

The record walkers and the packet decoder of :mod:`mobilemap.io.tcpstream`: they file every TCP
segment of a capture under its stream direction (:class:`_Acc`), for the reassembly there.

Capture framing
---------------
- pcap: microsecond and nanosecond magics, both byte orders, the "modified" (Kuznetzov) variant.
- pcapng: every section (each with its own byte order), every interface (each with its own link
  type, ``if_tsresol`` and ``if_tsoffset``), enhanced packet blocks and obsolete packet blocks.
  Simple packet blocks carry no time stamp and are rejected (reason ``"no_timestamp"``); other
  block types (statistics, name resolution, custom...) are counted in ``report.by_type``.
- Link types: Ethernet (with 802.1Q / QinQ tags), raw IP (101, 12, 14, 228, 229), BSD loopback
  (0, 108) and Linux cooked capture v1 and v2 (113, 276).
- IPv4 (with options) and IPv6 (with extension headers). IP fragments are counted, not
  reassembled: a fragmented TCP segment shows as a gap in its stream.

The record framing is walked here with ``struct`` rather than with ``dpkt.pcap.Reader`` /
``dpkt.pcapng.Reader`` because those do not report the byte offset of a record, silently return a
short final packet, and read only the first interface of a pcapng file; dpkt's constants and
header classes are used for the file headers. Ethernet/IP/TCP headers are decoded with
``struct.unpack_from`` on the record in place (about ten times faster than building dpkt objects).
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dpkt

from mobilemap.errors import FormatNotSupported, ParseError, TruncatedRecordError
from mobilemap.io.report import ReadReport, check_not_empty

__all__ = [
    "ACK",
    "FIN",
    "MAX_RECORD_LEN",
    "PSH",
    "RST",
    "SUPPORTED_LINKTYPES",
    "SYN",
    "CaptureSource",
]

CaptureSource = str | Path | bytes | bytearray | memoryview

# TCP flags
FIN, SYN, RST, PSH, ACK = 0x01, 0x02, 0x04, 0x08, 0x10

#: Largest captured length accepted for one packet record (bytes); beyond it the record is corrupt.
MAX_RECORD_LEN = 1 << 20

# Link-layer types (LINKTYPE_* of the pcap/pcapng specification, plus the DLT_RAW aliases).
LINK_NULL = dpkt.pcap.DLT_NULL
LINK_ETHERNET = dpkt.pcap.DLT_EN10MB
LINK_LOOP = 108
LINK_RAW = {101, 12, 14}
LINK_IPV4 = dpkt.pcap.DLT_IPV4
LINK_IPV6 = dpkt.pcap.DLT_IPV6
LINK_SLL = dpkt.pcap.DLT_LINUX_SLL
LINK_SLL2 = dpkt.pcap.DLT_LINUX_SLL2
SUPPORTED_LINKTYPES = {
    LINK_NULL,
    LINK_ETHERNET,
    LINK_LOOP,
    LINK_IPV4,
    LINK_IPV6,
    LINK_SLL,
    LINK_SLL2,
}
SUPPORTED_LINKTYPES |= LINK_RAW

# pcap file magics, as read little-endian from the first 4 bytes.
_PCAP_MAGICS: dict[bytes, tuple[str, int, int]] = {
    # first 4 bytes -> (struct byte order, ticks per second, record header length)
    struct.pack("<I", dpkt.pcap.TCPDUMP_MAGIC): ("<", 10**6, 16),
    struct.pack(">I", dpkt.pcap.TCPDUMP_MAGIC): (">", 10**6, 16),
    struct.pack("<I", dpkt.pcap.TCPDUMP_MAGIC_NANO): ("<", 10**9, 16),
    struct.pack(">I", dpkt.pcap.TCPDUMP_MAGIC_NANO): (">", 10**9, 16),
    struct.pack("<I", dpkt.pcap.MODPCAP_MAGIC): ("<", 10**6, 24),
    struct.pack(">I", dpkt.pcap.MODPCAP_MAGIC): (">", 10**6, 24),
}
_PCAPNG_SHB = struct.pack("<I", dpkt.pcapng.PCAPNG_BT_SHB)  # palindromic: 0A 0D 0D 0A
_PCAPNG_BOM_LE = struct.pack("<I", dpkt.pcapng.BYTE_ORDER_MAGIC)
_PCAPNG_BOM_BE = struct.pack(">I", dpkt.pcapng.BYTE_ORDER_MAGIC)

_U16 = struct.Struct(">H")
_IPV4 = struct.Struct(">BBHHHBBH4s4s")
_TCP = struct.Struct(">HHIIBB")


# --------------------------------------------------------------------------------------------
# Reading the source


def _open_source(source: CaptureSource) -> tuple[Any, memoryview, Any]:
    """Return (owner, memoryview over the bytes, mmap or None)."""
    if isinstance(source, bytes | bytearray | memoryview):
        mv = memoryview(source).cast("B") if isinstance(source, memoryview) else memoryview(source)
        return source, mv, None
    path = Path(source)
    with path.open("rb") as f:
        check_not_empty(path.stat().st_size, path, "a pcap or pcapng capture")
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return mm, memoryview(mm), mm


# --------------------------------------------------------------------------------------------
# Per-packet decoding


class _Acc:
    """Segments of one stream direction, accumulated in capture order."""

    __slots__ = ("conn", "key", "rows", "payload", "syn_seq", "stream_id")

    def __init__(self, conn: int, key: tuple[bytes, int, bytes, int], stream_id: int) -> None:
        self.conn = conn
        self.key = key
        self.rows: list[tuple[int, int, int, int, float, int, int]] = []
        self.payload: list[tuple[int, int]] = []  # (buffer offset, captured length) per row
        self.syn_seq: int | None = None
        self.stream_id = stream_id


class _Decoder:
    """Walks packet records, decodes link/IP/TCP headers and files segments per stream."""

    def __init__(self, report: ReadReport, src_name: str) -> None:
        self.report = report
        self.src_name = src_name
        self.n_packets = 0
        self.n_tcp = 0
        self.n_non_tcp = 0
        self.accs: list[_Acc] = []
        self.current: dict[tuple[bytes, int, bytes, int], _Acc] = {}
        self.conn_of: dict[tuple[tuple[bytes, int], tuple[bytes, int]], int] = {}
        self.n_conns = 0
        self.linktypes: set[int] = set()

    def _kind(self, kind: str) -> None:
        self.n_non_tcp += 1
        self.report.by_type[kind] += 1

    def _truncated(self, what: str, rec_off: int) -> None:
        self.n_non_tcp += 1
        self.report.reject(
            "truncated_header",
            TruncatedRecordError(
                f"packet cut inside its {what} header by the capture",
                source=self.src_name,
                offset=rec_off,
            ),
        )

    def packet(
        self, buf: memoryview, off: int, caplen: int, linktype: int, t: float, rec_off: int
    ) -> None:
        idx = self.n_packets
        self.n_packets += 1
        end = off + caplen
        # ---- link layer -> (l3 offset, ethertype-like protocol or IP version)
        if linktype == LINK_ETHERNET:
            if caplen < 14:
                return self._truncated("Ethernet", rec_off)
            etype = _U16.unpack_from(buf, off + 12)[0]
            p = off + 14
            while etype in (0x8100, 0x88A8, 0x9100):
                if p + 4 > end:
                    return self._truncated("VLAN", rec_off)
                etype = _U16.unpack_from(buf, p + 2)[0]
                p += 4
        elif linktype in LINK_RAW or linktype in (LINK_IPV4, LINK_IPV6):
            if caplen < 1:
                return self._truncated("IP", rec_off)
            v = buf[off] >> 4
            etype = 0x0800 if v == 4 else 0x86DD if v == 6 else -1
            p = off
        elif linktype == LINK_SLL:
            if caplen < 16:
                return self._truncated("Linux cooked", rec_off)
            etype = _U16.unpack_from(buf, off + 14)[0]
            p = off + 16
        elif linktype == LINK_SLL2:
            if caplen < 20:
                return self._truncated("Linux cooked v2", rec_off)
            etype = _U16.unpack_from(buf, off)[0]
            p = off + 20
        elif linktype in (LINK_NULL, LINK_LOOP):
            if caplen < 4:
                return self._truncated("loopback", rec_off)
            fam_le = struct.unpack_from("<I", buf, off)[0]
            fam_be = struct.unpack_from(">I", buf, off)[0]
            fams = {fam_le, fam_be}
            etype = 0x0800 if 2 in fams else 0x86DD if fams & {24, 28, 30} else -1
            p = off + 4
        else:  # unsupported interface link type (pcapng may mix them)
            return self._kind(f"linktype_{linktype}")
        # ---- network layer
        if etype == 0x0800:
            if p + 20 > end:
                return self._truncated("IPv4", rec_off)
            vihl, _tos, tot, _id, frag, _ttl, proto, _sum, src, dst = _IPV4.unpack_from(buf, p)
            ihl = (vihl & 0x0F) * 4
            if vihl >> 4 != 4 or ihl < 20:
                return self._kind("ipv4_bad_header")
            if frag & 0x3FFF:
                return self._kind("tcp_fragment" if proto == 6 else "ip_fragment")
            l4 = p + ihl
            l4_wire_end = p + tot if tot else end  # total length 0: segmentation offload
            if proto != 6:
                return self._kind({17: "udp", 1: "icmp"}.get(proto, f"ip_proto_{proto}"))
        elif etype == 0x86DD:
            if p + 40 > end:
                return self._truncated("IPv6", rec_off)
            plen = _U16.unpack_from(buf, p + 4)[0]
            nxt = buf[p + 6]
            src = bytes(buf[p + 8 : p + 24])
            dst = bytes(buf[p + 24 : p + 40])
            l4 = p + 40
            l4_wire_end = l4 + plen if plen else end
            while nxt in (0, 43, 60, 51, 44):
                if nxt == 44:
                    return self._kind("tcp_fragment")
                if l4 + 8 > end:
                    return self._truncated("IPv6 extension", rec_off)
                hlen = (buf[l4 + 1] + 2) * 4 if nxt == 51 else (buf[l4 + 1] + 1) * 8
                nxt = buf[l4]
                l4 += hlen
            proto = nxt
            if proto != 6:
                return self._kind({17: "udp", 58: "icmpv6"}.get(proto, f"ip_proto_{proto}"))
        elif etype == 0x0806:
            return self._kind("arp")
        elif 0 <= etype <= 1500:
            return self._kind("llc")
        else:
            return self._kind(f"ethertype_0x{etype & 0xFFFF:04x}")
        # ---- TCP
        if l4 + 20 > end:
            return self._truncated("TCP", rec_off)
        sport, dport, seq, _ack, offx, flags = _TCP.unpack_from(buf, l4)
        thl = (offx >> 4) * 4
        if thl < 20:
            self.n_non_tcp += 1
            self.report.reject(
                "bad_tcp_header",
                ParseError(
                    f"TCP data offset {thl} bytes, expected at least 20",
                    source=self.src_name,
                    offset=rec_off,
                ),
            )
            return None
        pay = l4 + thl
        wire = max(0, l4_wire_end - pay)
        cap = max(0, min(end, l4_wire_end) - pay)
        self.n_tcp += 1
        self.report.by_type["tcp"] += 1
        key = (bytes(src), sport, bytes(dst), dport)
        acc = self.current.get(key)
        if flags & SYN and not flags & ACK and acc is not None and acc.rows and acc.syn_seq != seq:
            # a new SYN on a used 4-tuple opens a new connection (port reuse)
            a, b = (key[0], key[1]), (key[2], key[3])
            self.conn_of.pop((a, b) if a <= b else (b, a), None)
            self.current.pop(key, None)
            self.current.pop((key[2], key[3], key[0], key[1]), None)
            acc = None
        if acc is None:
            a, b = (key[0], key[1]), (key[2], key[3])
            ck = (a, b) if a <= b else (b, a)
            conn = self.conn_of.get(ck)
            if conn is None:
                conn = self.conn_of[ck] = self.n_conns
                self.n_conns += 1
            acc = _Acc(conn, key, len(self.accs))
            self.accs.append(acc)
            self.current[key] = acc
        elif flags & SYN and acc.syn_seq is not None and acc.syn_seq != seq:
            # SYN-ACK with a new ISN on a reused 4-tuple whose SYN was not captured
            acc = _Acc(acc.conn, key, len(self.accs))
            self.accs.append(acc)
            self.current[key] = acc
        if flags & SYN and acc.syn_seq is None:
            acc.syn_seq = seq
        acc.rows.append((seq, cap, wire, flags, t, idx, rec_off))
        acc.payload.append((pay, cap))
        return None


def _reject_format(report: ReadReport, message: str, src_name: str, offset: int) -> None:
    """A file that is not a capture: FormatNotSupported under "raise", counted otherwise."""
    if report.on_error == "raise":
        raise FormatNotSupported(f"{src_name}, byte {offset}: {message}")
    report.reject("format_not_supported", ParseError(message, source=src_name, offset=offset))


def _walk_pcap(buf: memoryview, dec: _Decoder, report: ReadReport, src_name: str) -> int:
    """Walk a pcap file; return the number of bytes consumed by accepted records."""
    n = len(buf)
    if n < 24:
        report.reject(
            "truncated",
            TruncatedRecordError(
                f"pcap file header cut at {n} bytes, expected 24", source=src_name, offset=0
            ),
        )
        return 0
    order, ticks, rhl = _PCAP_MAGICS[bytes(buf[:4])]
    vmaj, _vmin, _zone, _sig, _snap, network = struct.unpack_from(order + "HHiIII", buf, 4)
    linktype = network & 0x0FFFFFFF & 0xFFFF
    if vmaj != dpkt.pcap.PCAP_VERSION_MAJOR:
        _reject_format(report, f"pcap version {vmaj}, expected 2", src_name, 4)
        return 0
    if linktype not in SUPPORTED_LINKTYPES:
        _reject_format(report, f"pcap link type {linktype} not supported", src_name, 20)
        return 0
    dec.linktypes.add(linktype)
    rec = struct.Struct(order + "IIII")
    off = 24
    packet = dec.packet
    while off < n:
        if off + rhl > n:
            report.reject(
                "truncated",
                TruncatedRecordError(
                    f"packet record header cut at {n - off} bytes, expected {rhl}",
                    source=src_name,
                    offset=off,
                ),
            )
            break
        sec, frac, incl, _orig = rec.unpack_from(buf, off)
        data = off + rhl
        if incl > MAX_RECORD_LEN:
            report.reject(
                "bad_record",
                ParseError(
                    f"packet record of {incl} captured bytes, expected at most {MAX_RECORD_LEN}",
                    source=src_name,
                    offset=off,
                ),
            )
            break
        if data + incl > n:
            report.reject(
                "truncated",
                TruncatedRecordError(
                    f"packet record cut at {n - data} of {incl} bytes", source=src_name, offset=off
                ),
            )
            break
        packet(buf, data, incl, linktype, sec + frac / ticks, off)
        off = data + incl
    return off


@dataclass
class _Iface:
    linktype: int
    divisor: float
    tsoffset: int
    snaplen: int


def _idb_options(body: memoryview, order: str) -> tuple[float, int]:
    """(ticks per second, offset s) from IDB options."""
    divisor, tsoffset = 1e6, 0
    p = 0
    while p + 4 <= len(body):
        code, olen = struct.unpack_from(order + "HH", body, p)
        if code == dpkt.pcapng.PCAPNG_OPT_ENDOFOPT:
            break
        val = body[p + 4 : p + 4 + olen]
        if code == dpkt.pcapng.PCAPNG_OPT_IF_TSRESOL and olen >= 1:
            r = val[0]
            divisor = float(2 ** (r & 0x7F)) if r & 0x80 else float(10 ** (r & 0x7F))
        elif code == dpkt.pcapng.PCAPNG_OPT_IF_TSOFFSET and olen >= 8:
            tsoffset = struct.unpack_from(order + "q", val)[0]
        p += 4 + ((olen + 3) & ~3)
    return divisor, tsoffset


def _walk_pcapng(buf: memoryview, dec: _Decoder, report: ReadReport, src_name: str) -> int:
    n = len(buf)
    off = 0
    order = "<"
    ifaces: list[_Iface] = []
    packet = dec.packet
    bt_shb = dpkt.pcapng.PCAPNG_BT_SHB
    bt_idb = dpkt.pcapng.PCAPNG_BT_IDB
    bt_epb = dpkt.pcapng.PCAPNG_BT_EPB
    bt_pb = dpkt.pcapng.PCAPNG_BT_PB
    bt_spb = 3
    while off < n:
        if off + 12 > n:
            report.reject(
                "truncated",
                TruncatedRecordError(
                    f"pcapng block cut at {n - off} bytes, expected at least 12",
                    source=src_name,
                    offset=off,
                ),
            )
            break
        if bytes(buf[off : off + 4]) == _PCAPNG_SHB:
            bom = bytes(buf[off + 8 : off + 12])
            if bom == _PCAPNG_BOM_LE:
                order = "<"
            elif bom == _PCAPNG_BOM_BE:
                order = ">"
            else:
                report.reject(
                    "bad_block",
                    ParseError(
                        f"section header byte-order magic {bom.hex()}, expected 1a2b3c4d",
                        source=src_name,
                        offset=off + 8,
                    ),
                )
                break
        btype, blen = struct.unpack_from(order + "II", buf, off)
        if blen < 12 or blen % 4:
            report.reject(
                "bad_block",
                ParseError(
                    f"pcapng block length {blen}, expected a multiple of 4 >= 12",
                    source=src_name,
                    offset=off + 4,
                ),
            )
            break
        if off + blen > n:
            report.reject(
                "truncated",
                TruncatedRecordError(
                    f"pcapng block of {blen} bytes cut at {n - off}", source=src_name, offset=off
                ),
            )
            break
        (trail,) = struct.unpack_from(order + "I", buf, off + blen - 4)
        if trail != blen:
            report.reject(
                "bad_block",
                ParseError(
                    f"pcapng block trailing length {trail}, expected {blen}",
                    source=src_name,
                    offset=off + blen - 4,
                ),
            )
            break
        body = off + 8
        body_len = blen - 12
        if btype == bt_shb:
            if body_len < 16:
                report.reject(
                    "bad_block",
                    ParseError("section header block too short", source=src_name, offset=off),
                )
                break
            vmaj = struct.unpack_from(order + "H", buf, body + 4)[0]
            if vmaj != dpkt.pcapng.PCAPNG_VERSION_MAJOR:
                _reject_format(report, f"pcapng version {vmaj}, expected 1", src_name, off + 12)
                break
            ifaces = []  # interfaces are numbered per section
            report.by_type["pcapng_section"] += 1
        elif btype == bt_idb:
            if body_len < 8:
                report.reject(
                    "bad_block",
                    ParseError("interface block too short", source=src_name, offset=off),
                )
            else:
                linktype, _res, snap = struct.unpack_from(order + "HHI", buf, body)
                divisor, tsoffset = _idb_options(buf[body + 8 : body + body_len], order)
                ifaces.append(_Iface(linktype, divisor, tsoffset, snap))
                dec.linktypes.add(linktype)
        elif btype == bt_epb or btype == bt_pb:
            if btype == bt_epb:
                hdr = struct.unpack_from(order + "IIIII", buf, body) if body_len >= 20 else None
            else:
                hdr = None
                if body_len >= 20:
                    iface_h, _drops, th, tl, cl, ol = struct.unpack_from(
                        order + "HHIIII", buf, body
                    )
                    hdr = (iface_h, th, tl, cl, ol)
            if hdr is None or hdr[3] > body_len - 20:
                report.reject(
                    "bad_block",
                    ParseError(
                        "packet block shorter than its captured length", source=src_name, offset=off
                    ),
                )
            elif hdr[0] >= len(ifaces):
                report.reject(
                    "unknown_interface",
                    ParseError(
                        f"packet on interface {hdr[0]}, but {len(ifaces)} interface(s) described",
                        source=src_name,
                        offset=off,
                    ),
                )
            else:
                ifc = ifaces[hdr[0]]
                t = ifc.tsoffset + ((hdr[1] << 32) | hdr[2]) / ifc.divisor
                packet(buf, body + 20, hdr[3], ifc.linktype, t, off)
        elif btype == bt_spb:
            report.reject(
                "no_timestamp",
                ParseError("simple packet block has no time stamp", source=src_name, offset=off),
            )
        else:
            report.by_type[f"pcapng_block_0x{btype:08x}"] += 1
        off += blen
    return off
