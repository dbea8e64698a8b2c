"""TCP stream reassembly of capture files (pcap, pcapng).

This module reads a network capture made by Wireshark, tcpdump or dumpcap and rebuilds, for every
TCP connection and direction, the byte stream that was sent, with the capture time of every segment.
It knows nothing about the protocol carried; :mod:`mobilemap.io.pcap` builds the scanner link
(FTP control and data connections) on top of it.

Capture framing (record walkers, link/IP/TCP header decoding, :data:`CaptureSource`, the TCP
flags) lives in :mod:`mobilemap.io.pcapframing`; this module reassembles the segments it files.

Reassembly
----------
A *stream* is one direction of one TCP connection; a connection is a 4-tuple and its generation
(a new SYN with another initial sequence number on the same 4-tuple opens a new connection).
Stream offsets count payload bytes from the byte after the SYN (offset 0 is the first payload byte)
or, when the SYN was not captured, from the lowest sequence number seen. Sequence numbers are
unwrapped modulo 2**32 from one segment to the next in capture order, so streams may cross 2**32
and may be longer than 4 GiB. Segments are placed by sequence number (out-of-order segments land
where they belong); bytes received more than once are kept once and compared, a disagreement being
recorded as a :class:`TcpOverlap`. Bytes that were never captured (a segment lost by the capture,
a packet cut by the snap length, a fragmented segment) are recorded as a :class:`TcpGap` with their
byte range and the capture times around them; they are zero-filled in :attr:`TcpStream.data` so that
offsets stay true, and the stream is flagged incomplete. A jump of more than ``max_gap_fill`` bytes
is not filled: the segments beyond it are rejected as ``"tcp_out_of_window"`` (they are almost
always corrupt sequence numbers).

Time stamps are the capture computer's clock (``t_pc_s``, seconds as written in the file: Unix time
for Wireshark), as float64; pcap gives microseconds (or nanoseconds), pcapng its ``if_tsresol``.
TCP and IP checksums are not verified: captures made on the sending host usually hold checksums
left to the network card.
"""

from __future__ import annotations

import bisect
import heapq
import ipaddress
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobilemap.errors import ParseError, TruncatedRecordError
from mobilemap.io.pcapframing import (
    _PCAP_MAGICS,
    _PCAPNG_SHB,
    FIN,
    RST,
    SYN,
    CaptureSource,
    _Acc,
    _Decoder,
    _open_source,
    _reject_format,
    _walk_pcap,
    _walk_pcapng,
)
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error, source_name

__all__ = [
    "TcpGap",
    "TcpOverlap",
    "TcpStream",
    "TcpCapture",
    "SEGMENT_DTYPE",
    "reassemble_capture",
    "read_tcp_streams",
    "report_stream_anomalies",
]

#: Largest hole (bytes) that is zero-filled; a larger sequence jump rejects the segments beyond it.
DEFAULT_MAX_GAP_FILL = 16 * 1024 * 1024

#: One row per captured segment of a stream, in capture order.
SEGMENT_DTYPE = np.dtype(
    [
        ("offset", "i8"),  # stream offset of the first payload byte (after the SYN flag)
        ("length", "i4"),  # payload bytes captured
        ("wire_length", "i4"),  # payload bytes sent (larger when the snap length cut the packet)
        ("flags", "u1"),  # TCP flags
        ("t_pc_s", "f8"),  # capture time, s
        ("packet_index", "i8"),  # 0-based index of the packet in the capture
        ("record_offset", "i8"),  # byte offset of the packet record in the capture file
    ]
)


@dataclass(frozen=True)
class TcpGap:
    """Bytes of a stream that were never captured.

    Attributes
    ----------
    start, end : int
        Stream byte range ``[start, end)``.
    t_before_pc_s, t_after_pc_s : float
        Capture times of the segments just before and just after the hole in sequence order
        (NaN at the start or end of the stream), s.
    record_offset : int
        Byte offset in the capture file of the packet after the hole (of the FIN for a hole at
        the end, of the first data packet for a hole at the start), -1 if unknown.
    """

    start: int
    end: int
    t_before_pc_s: float
    t_after_pc_s: float
    record_offset: int = -1

    @property
    def size(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class TcpOverlap:
    """Bytes received twice with different content; the first received in sequence order is kept."""

    start: int
    end: int
    t_pc_s: float
    record_offset: int


@dataclass(frozen=True)
class TcpStream:
    """One direction of one TCP connection, reassembled.

    Attributes
    ----------
    stream_id : int
        0-based index of the stream in the capture, in order of first packet.
    connection_id : int
        0-based index of the connection (both directions share it).
    src, dst : str
        IP addresses of sender and receiver.
    sport, dport : int
        TCP ports of sender and receiver.
    data : bytes
        Payload bytes in stream order; holes listed in ``gaps`` are zero-filled.
    segments : ndarray of SEGMENT_DTYPE, shape (M,)
        Every captured segment of this direction (payload or not), in capture order.
    syn_seen, fin_seen, rst_seen : bool
        Whether the SYN (so the true start), a FIN (so the true end) or a RST was captured.
    isn : int or None
        Initial sequence number (from the SYN), None when the SYN was not captured.
    gaps : tuple of TcpGap
        Holes, in stream order.
    overlaps : tuple of TcpOverlap
        Bytes received more than once with disagreeing content.
    n_duplicate_segments : int
        Payload segments whose bytes had all been received already (retransmissions).
    bytes_outside : int
        Captured payload bytes dropped because they lie before the SYN, after the FIN or beyond an
        unfilled jump (see ``max_gap_fill``).
    """

    stream_id: int
    connection_id: int
    src: str
    sport: int
    dst: str
    dport: int
    data: bytes
    segments: np.ndarray
    syn_seen: bool
    fin_seen: bool
    rst_seen: bool
    isn: int | None
    gaps: tuple[TcpGap, ...] = ()
    overlaps: tuple[TcpOverlap, ...] = ()
    n_duplicate_segments: int = 0
    bytes_outside: int = 0
    _first_record_offset: int = field(default=-1, repr=False)

    @property
    def complete(self) -> bool:
        """True when start (SYN) and end (FIN) were captured and no byte is missing."""
        return self.syn_seen and self.fin_seen and not self.gaps and not self.bytes_outside

    @property
    def payload_mask(self) -> np.ndarray:
        return self.segments["length"] > 0

    @property
    def n_payload_segments(self) -> int:
        return int(np.count_nonzero(self.payload_mask))

    @property
    def t_first_pc_s(self) -> float:
        """Capture time of the first payload segment (NaN if none), s."""
        t = self.segments["t_pc_s"][self.payload_mask]
        return float(t.min()) if t.size else float("nan")

    @property
    def t_last_pc_s(self) -> float:
        """Capture time of the last payload segment (NaN if none), s."""
        t = self.segments["t_pc_s"][self.payload_mask]
        return float(t.max()) if t.size else float("nan")

    @property
    def t_open_pc_s(self) -> float:
        """Capture time of the first segment of this direction, s."""
        return float(self.segments["t_pc_s"][0]) if self.segments.size else float("nan")

    @property
    def t_close_pc_s(self) -> float:
        """Capture time of the first FIN or RST of this direction (NaN if none), s."""
        m = (self.segments["flags"] & (FIN | RST)) != 0
        return float(self.segments["t_pc_s"][m][0]) if m.any() else float("nan")

    @property
    def name(self) -> str:
        return f"{self.src}:{self.sport} -> {self.dst}:{self.dport}"

    def first_arrivals(self, offsets: np.ndarray) -> np.ndarray:
        """Index (into ``segments``) of the first captured segment holding each stream offset.

        Parameters
        ----------
        offsets : ndarray of int, shape (Q,)
            Stream byte offsets.

        Returns
        -------
        ndarray of int64, shape (Q,)
            Segment index of the earliest capture (in capture order) of that byte, -1 if the byte
            was never captured.
        """
        q = np.asarray(offsets, dtype=np.int64)
        out = np.full(q.shape, -1, dtype=np.int64)
        seg = self.segments
        has = np.flatnonzero(seg["length"] > 0)
        if not q.size or not has.size:
            return out
        starts = seg["offset"][has]
        by_start = has[np.argsort(starts, kind="stable")]
        qorder = np.argsort(q, kind="stable")
        heap: list[tuple[int, int]] = []  # (capture index, end) of segments started at or before q
        j = 0
        n = by_start.size
        seg_off = seg["offset"]
        seg_len = seg["length"]
        for qi in qorder:
            b = int(q[qi])
            while j < n and int(seg_off[by_start[j]]) <= b:
                k = int(by_start[j])
                heapq.heappush(heap, (k, k))
                j += 1
            while heap:
                k = heap[0][0]
                if int(seg_off[k]) + int(seg_len[k]) > b:
                    out[qi] = k
                    break
                # this segment ends before b; later queries are larger, so it never matches again
                heapq.heappop(heap)
        return out


@dataclass(frozen=True)
class TcpCapture:
    """Every TCP stream of a capture and the packet counts.

    Attributes
    ----------
    streams : list of TcpStream
        In order of first packet.
    n_packets, n_tcp_packets, n_non_tcp_packets : int
        Packet records read (rejected records excluded), TCP segments among them, others.
    n_bytes : int
        Size of the capture file, bytes.
    linktypes : tuple of int
        Link types of the interfaces seen.
    """

    streams: list[TcpStream]
    n_packets: int
    n_tcp_packets: int
    n_non_tcp_packets: int
    n_bytes: int
    linktypes: tuple[int, ...]


# --------------------------------------------------------------------------------------------
# Reassembly


def _signed32(x: np.ndarray) -> np.ndarray:
    return ((x + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


def _assemble(acc: _Acc, buf: memoryview, max_gap_fill: int) -> TcpStream:
    rows = acc.rows
    seg = np.empty(len(rows), dtype=SEGMENT_DTYPE)
    seq = np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows))
    seg["length"] = np.fromiter((r[1] for r in rows), dtype=np.int32, count=len(rows))
    seg["wire_length"] = np.fromiter((r[2] for r in rows), dtype=np.int32, count=len(rows))
    flags = np.fromiter((r[3] for r in rows), dtype=np.uint8, count=len(rows))
    seg["flags"] = flags
    seg["t_pc_s"] = np.fromiter((r[4] for r in rows), dtype=np.float64, count=len(rows))
    seg["packet_index"] = np.fromiter((r[5] for r in rows), dtype=np.int64, count=len(rows))
    seg["record_offset"] = np.fromiter((r[6] for r in rows), dtype=np.int64, count=len(rows))
    # unwrap sequence numbers from one segment to the next (each step taken modulo 2**32)
    unwrapped = seq[0] + np.concatenate(([0], np.cumsum(_signed32(np.diff(seq)))))
    syn = (flags & SYN) != 0
    # the SYN consumes one sequence number: payload starts at seq + 1
    start = unwrapped + syn.astype(np.int64)
    length = seg["length"].astype(np.int64)
    has = length > 0
    syn_seen = acc.syn_seq is not None
    if syn_seen:
        syn_idx = int(np.flatnonzero(syn)[0])
        base = int(unwrapped[syn_idx]) + 1
    elif has.any():
        first = int(start[np.flatnonzero(has)[0]])
        near = start[has & (start >= first - max_gap_fill)]
        base = int(near.min())
    else:
        base = int(start[0])
    rel = start - base
    seg["offset"] = rel
    fin = (flags & FIN) != 0
    rst_seen = bool(((flags & RST) != 0).any())
    fin_pos: int | None = None
    if fin.any():
        fi = int(np.flatnonzero(fin)[0])
        fin_pos = int(rel[fi] + seg["wire_length"][fi])
    order = np.lexsort((np.arange(len(rows)), rel))
    order = order[has[order]]
    chunks: list[Any] = []
    chunk_starts: list[int] = []
    gaps: list[TcpGap] = []
    overlaps: list[TcpOverlap] = []
    n_dup = 0
    outside = 0
    cursor = 0
    t_prev = float("nan")
    payload = acc.payload
    t_arr = seg["t_pc_s"]
    roff_arr = seg["record_offset"]
    limit = fin_pos if fin_pos is not None else None

    def assembled(s: int, e: int) -> bytes:
        # bytes [s, e) of what has been placed so far (s >= 0, e <= cursor)
        i = bisect.bisect_right(chunk_starts, s) - 1
        parts = []
        while s < e:
            c0 = chunk_starts[i]
            c = chunks[i]
            take = min(e, c0 + len(c))
            parts.append(bytes(c[s - c0 : take - c0]))
            s = take
            i += 1
        return b"".join(parts)

    for k in order.tolist():
        s = int(rel[k])
        ln = int(length[k])
        e = s + ln
        pay_off = payload[k][0]
        if s < 0:  # bytes before the SYN
            cut = min(-s, ln)
            outside += cut
            s += cut
            if s >= e:
                continue
        if limit is not None and e > limit:
            cut = min(e - limit, e - s)
            outside += cut
            e -= cut
            if s >= e:
                continue
        if s > cursor:
            if s - cursor > max_gap_fill:
                outside += e - s
                continue
            gaps.append(TcpGap(cursor, s, t_prev, float(t_arr[k]), int(roff_arr[k])))
            chunk_starts.append(cursor)
            chunks.append(bytes(s - cursor))
            cursor = s
        if e <= cursor:
            n_dup += 1
            old = assembled(s, e)
            new = bytes(buf[pay_off + (s - int(rel[k])) : pay_off + (e - int(rel[k]))])
            if old != new:
                overlaps.append(TcpOverlap(s, e, float(t_arr[k]), int(roff_arr[k])))
            continue
        if s < cursor:
            skip = s - int(rel[k])
            old = assembled(s, cursor)
            new = bytes(buf[pay_off + skip : pay_off + skip + (cursor - s)])
            if old != new:
                overlaps.append(TcpOverlap(s, cursor, float(t_arr[k]), int(roff_arr[k])))
            s = cursor
        a = pay_off + (s - int(rel[k]))
        chunk_starts.append(cursor)
        chunks.append(buf[a : a + (e - s)])
        cursor = e
        t_prev = float(t_arr[k])
    if fin_pos is not None and cursor < fin_pos and fin_pos - cursor <= max_gap_fill:
        fi = int(np.flatnonzero(fin)[0])
        gaps.append(TcpGap(cursor, fin_pos, t_prev, float(t_arr[fi]), int(roff_arr[fi])))
        chunks.append(bytes(fin_pos - cursor))
        cursor = fin_pos
    data = b"".join(chunks)
    for c in chunks:
        if isinstance(c, memoryview):
            c.release()
    src_ip, sport, dst_ip, dport = acc.key
    return TcpStream(
        stream_id=acc.stream_id,
        connection_id=acc.conn,
        src=str(ipaddress.ip_address(src_ip)),
        sport=sport,
        dst=str(ipaddress.ip_address(dst_ip)),
        dport=dport,
        data=data,
        segments=seg,
        syn_seen=syn_seen,
        fin_seen=fin_pos is not None,
        rst_seen=rst_seen,
        isn=acc.syn_seq,
        gaps=tuple(gaps),
        overlaps=tuple(overlaps),
        n_duplicate_segments=n_dup,
        bytes_outside=outside,
        _first_record_offset=int(roff_arr[0]),
    )


def reassemble_capture(
    source: CaptureSource,
    report: ReadReport,
    *,
    max_gap_fill: int = DEFAULT_MAX_GAP_FILL,
) -> TcpCapture:
    """Read a capture and reassemble every TCP stream, without judging the streams.

    Framing and header problems are passed to ``report`` (which applies its ``on_error`` policy);
    stream anomalies (gaps, disagreeing overlaps) are only recorded in the streams, for the caller
    to report in its own terms (see :func:`report_stream_anomalies`).

    Parameters
    ----------
    source : path or bytes
        A pcap or pcapng file, or its content.
    report : ReadReport
        Receives counts and rejections; ``report.records`` counts packets.
    max_gap_fill : int
        Largest hole zero-filled, bytes.
    """
    src_name = report.source
    owner, buf, mm = _open_source(source)
    try:
        n = len(buf)
        report.bytes_read = n
        dec = _Decoder(report, src_name)
        used = 0
        head = bytes(buf[:4])
        if n == 0:
            report.reject(
                "truncated",
                TruncatedRecordError(
                    "empty file, expected a pcap or pcapng header", source=src_name, offset=0
                ),
            )
        elif head in _PCAP_MAGICS:
            report.format = "pcap"
            used = _walk_pcap(buf, dec, report, src_name)
        elif head == _PCAPNG_SHB:
            report.format = "pcapng"
            used = _walk_pcapng(buf, dec, report, src_name)
        elif n < 4:
            report.reject(
                "truncated",
                TruncatedRecordError(
                    f"file of {n} bytes, expected a pcap or pcapng header",
                    source=src_name,
                    offset=0,
                ),
            )
        else:
            _reject_format(
                report,
                f"magic {head.hex()} is neither pcap (a1b2c3d4, a1b23c4d) nor pcapng (0a0d0d0a)",
                src_name,
                0,
            )
        report.bytes_skipped += n - used
        streams = [_assemble(acc, buf, max_gap_fill) for acc in dec.accs]
        report.accept(None, dec.n_packets)
        report.extra.update(
            packets_total=dec.n_packets,
            tcp_packets=dec.n_tcp,
            non_tcp_packets=dec.n_non_tcp,
            tcp_streams=len(streams),
            tcp_connections=dec.n_conns,
        )
        return TcpCapture(
            streams=streams,
            n_packets=dec.n_packets,
            n_tcp_packets=dec.n_tcp,
            n_non_tcp_packets=dec.n_non_tcp,
            n_bytes=n,
            linktypes=tuple(sorted(dec.linktypes)),
        )
    finally:
        del owner
        buf.release()
        if mm is not None:
            mm.close()


def report_stream_anomalies(
    stream: TcpStream, report: ReadReport, what: str, *, gap_reason: str = "tcp_gap"
) -> None:
    """Pass a stream's gaps and disagreeing overlaps to ``report`` (applying its policy).

    Parameters
    ----------
    stream : TcpStream
    report : ReadReport
    what : str
        How to name the stream in messages (e.g. ``"file 'scan_000001.bin'"``).
    gap_reason : str
        Rejection reason used for gaps.
    """
    from mobilemap.errors import CaptureGapError

    where = f"connection {stream.connection_id} ({stream.name}), {what}"
    for g in stream.gaps:
        report.reject(
            gap_reason,
            CaptureGapError(
                f"{where}: stream bytes {g.start}-{g.end} ({g.size} bytes) never captured, "
                f"between capture times {g.t_before_pc_s:.6f} s and {g.t_after_pc_s:.6f} s",
                source=report.source,
                offset=g.record_offset if g.record_offset >= 0 else None,
            ),
        )
    for o in stream.overlaps:
        report.reject(
            "tcp_overlap_mismatch",
            ParseError(
                f"{where}: stream bytes {o.start}-{o.end} received again at {o.t_pc_s:.6f} s with "
                "different content (the first copy is kept)",
                source=report.source,
                offset=o.record_offset,
            ),
        )
    if stream.bytes_outside:
        report.reject(
            "tcp_out_of_window",
            ParseError(
                f"{where}: {stream.bytes_outside} captured bytes lie before the SYN, after the FIN "
                f"or beyond a sequence jump larger than the gap limit; they were not used",
                source=report.source,
                offset=stream._first_record_offset,
            ),
        )


def read_tcp_streams(
    source: CaptureSource,
    *,
    on_error: OnError = "raise",
    max_gap_fill: int = DEFAULT_MAX_GAP_FILL,
) -> ReadResult[list[TcpStream]]:
    """Read a pcap/pcapng capture and reassemble every TCP stream.

    Parameters
    ----------
    source : path or bytes
        The capture file or its content.
    on_error : {"raise", "warn", "skip"}
        Policy for damaged records, truncated headers and stream anomalies: holes (reason
        ``"tcp_gap"``, :class:`~mobilemap.errors.CaptureGapError`), bytes received twice with
        different content (``"tcp_overlap_mismatch"``) and unusable bytes (``"tcp_out_of_window"``).
    max_gap_fill : int
        Largest hole zero-filled, bytes.

    Returns
    -------
    ReadResult of list of TcpStream
        Streams in order of first packet; ``report.records`` counts packets,
        ``report.extra`` holds ``packets_total``, ``tcp_packets``, ``non_tcp_packets``,
        ``tcp_streams``, ``tcp_connections``.

    Raises
    ------
    FormatNotSupported
        Not a pcap/pcapng file (under ``"raise"``).
    TruncatedRecordError, ParseError, CaptureGapError
        Under ``"raise"``.
    """
    report = ReadReport(
        source=source_name(source), format="pcap", on_error=check_on_error(on_error)
    )
    cap = reassemble_capture(source, report, max_gap_fill=max_gap_fill)
    for st in cap.streams:
        report_stream_anomalies(st, report, "stream")
    return ReadResult(cap.streams, report)
