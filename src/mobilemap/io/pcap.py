"""Network captures (pcap, pcapng) of the scanner link: `.bin` announcements and FTP transfers
(thesis 7.5.2-7.5.3).

The Trimble GX scanner writes one ``.bin`` file per pair of scanned columns and, as soon as the file
exists, sends on a TCP connection a command (a segment with the PSH flag) that holds the file name;
the file then travels on an FTP data connection (Wireshark's "FTP-DATA"). The capture time of the
announcing segment is what time-stamps the shots of the two columns (7.5.2). This module finds the
announcements, rebuilds the transferred files from the reassembled TCP streams
(:mod:`mobilemap.io.tcpstream`) and matches each announcement with its transfer.

:func:`read_scanner_capture` returns the announcements and files in the containers
:class:`Announcements`, :class:`TransferredFile` and :class:`ScannerCapture`. The lower level,
every TCP stream of a capture reassembled with its holes, is
:func:`mobilemap.io.tcpstream.read_tcp_streams`; the writer of a capture of the link (the variant
the simulator writes) is :class:`mobilemap.io.scannerlink_writer.ScannerLinkWriter`.

What the reader accepts
-----------------------
- FTP control connections in either direction (a connection is FTP control when one side uses port
  21 or sends a ``220`` greeting first); data connections located from ``227`` (PASV), ``229``
  (EPSV), ``PORT`` and ``EPRT`` and the transfer commands ``STOR``, ``APPE``, ``STOU``, ``RETR``
  (``LIST``, ``NLST``, ``MLSD`` listings are recognised and not taken as files). The endpoint is
  matched on port and, when it appears in the capture, address (so NAT does not break it). A
  transfer command whose data connection cannot be located is matched, by order, with the data
  connections left between the same hosts.
- Announcements: every FTP transfer command naming a ``.bin`` file, and every PSH segment of any
  other TCP connection (not an FTP data connection) whose payload holds a name ending in ``.bin``,
  provided the segment looks like a message (at most 512 bytes, or three quarters printable).
  Mentions of the same name before its transfer (e.g. a scanner notice then the laptop's RETR) are
  merged into one announcement time-stamped by the earliest; reply lines (``150``, ``226``) are
  never announcements. The time of an announcement is the capture time of the first captured copy
  of the segment that completes it (its last byte).
- Announced files without a transfer (``"unmatched_announcement"``) and transfers of ``.bin`` files
  (or of unnamed data) without an announcement (``"unmatched_transfer"``) are rejections: they raise
  under ``on_error="raise"`` and are counted otherwise. Holes in a file raise
  :class:`~mobilemap.errors.CaptureGapError` under ``"raise"``; otherwise the file is delivered with
  ``complete=False`` and its ``gaps``.

Time stamps are the capture computer's clock (``t_pc_s``); ``mobilemap.sync`` relates them to GPS
time. pcap files written here hold microseconds; pcapng files hold nanoseconds (``if_tsresol=9``).
"""

from __future__ import annotations

import bisect
import re
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobilemap.errors import CaptureGapError, ParseError
from mobilemap.io.pcapframing import PSH, CaptureSource
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error, source_name
from mobilemap.io.tcpstream import (
    TcpCapture,
    TcpStream,
    reassemble_capture,
    report_stream_anomalies,
)

__all__ = [
    "Announcements",
    "FTP_CONTROL_PORT",
    "FTP_DATA_PORT",
    "GENERIC_MAX_BINARY_SEGMENT",
    "ScannerCapture",
    "TransferredFile",
    "read_scanner_capture",
]

FTP_CONTROL_PORT = 21
FTP_DATA_PORT = 20

_FILE_VERBS = {"STOR", "APPE", "STOU", "RETR"}
_LIST_VERBS = {"LIST", "NLST", "MLSD"}
_UPLOAD_VERBS = {"STOR", "APPE", "STOU"}
_HOSTPORT = re.compile(rb"(\d{1,3}),(\d{1,3}),(\d{1,3}),(\d{1,3}),(\d{1,3}),(\d{1,3})")
_EPSV = re.compile(rb"\((.)\1\1(\d{1,5})\1\)")
_REPLY = re.compile(rb"^(\d{3})[ -]")
_GREETING = re.compile(rb"^220[ -]")
_COMMAND = re.compile(rb"^([A-Za-z]{3,4})(?: +(.*))?$")
# A name is a run of path characters ending in ``<c>.bin`` (``<c>`` not a separator or dot) not
# followed by a name character; in a run with several such ends the name goes to the last one.
# Found from the ``.bin`` ends (a literal: a fast scan) and the runs about them, in linear time:
# the single pattern ``[path]*[c]\.bin(?!...)`` backtracks from every start of a run without
# an end (quadratic: 34 s for 40 kB of letters) and tries every byte of a stream, 0.45 s for a
# 16 MB zero-filled gap (fuzz input 180737 of seed 23, 7 kB, over 1 s of CPU in all).
_NAME_LAST = frozenset(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-~+")
_NAME_CHARS = np.zeros(256, dtype=bool)
_NAME_CHARS[list(_NAME_LAST | frozenset(b"./\\:"))] = True  # a name's run: separators, dots too
_NAME_END = re.compile(rb"\.bin(?![A-Za-z0-9_\-])", re.I)  # a literal first: a fast scan
_PRINTABLE = bytes(range(0x20, 0x7F)) + b"\r\n\t"

#: Segments longer than this must be mostly printable to count as a generic announcement, bytes.
GENERIC_MAX_BINARY_SEGMENT = 512


# --------------------------------------------------------------------------------------------
# Containers


@dataclass(frozen=True)
class Announcements:
    """The ``.bin`` announcements of a capture, in capture-time order.

    Attributes
    ----------
    t_pc_s : ndarray of float64, shape (N,)
        Capture time of the announcing segment (laptop clock), s.
    name : ndarray of str, shape (N,)
        File name (base name, as announced).
    connection_id : ndarray of int64, shape (N,)
        TCP connection that carried the announcement.
    packet_index : ndarray of int64, shape (N,)
        0-based index of the announcing packet in the capture.
    record_offset : ndarray of int64, shape (N,)
        Byte offset of the announcing packet's record in the capture file.
    psh : ndarray of bool, shape (N,)
        PSH flag of the announcing segment.
    kind : ndarray of str, shape (N,)
        ``"STOR"``, ``"RETR"``, ... for an FTP command, ``"generic"`` for any other PSH segment.
    file_index : ndarray of int64, shape (N,)
        Index into :attr:`ScannerCapture.files` of the matched transfer, -1 if none.
    """

    t_pc_s: np.ndarray
    name: np.ndarray
    connection_id: np.ndarray
    packet_index: np.ndarray
    record_offset: np.ndarray
    psh: np.ndarray
    kind: np.ndarray
    file_index: np.ndarray

    def __len__(self) -> int:
        return int(self.t_pc_s.size)

    def __getitem__(self, field_name: str) -> np.ndarray:
        """A column by name, as for a structured array (``ann["t_pc_s"]``)."""
        if field_name not in self.__dataclass_fields__:
            raise KeyError(field_name)
        return np.asarray(getattr(self, field_name))

    def to_structured(self) -> np.ndarray:
        """The same table as one numpy structured array."""
        width = max([1, *(len(s) for s in self.name.tolist())])
        dt = np.dtype(
            [
                ("t_pc_s", "f8"),
                ("name", f"U{width}"),
                ("connection_id", "i8"),
                ("packet_index", "i8"),
                ("record_offset", "i8"),
                ("psh", "?"),
                ("kind", "U8"),
                ("file_index", "i8"),
            ]
        )
        out = np.empty(len(self), dtype=dt)
        for k in dt.names or ():
            out[k] = getattr(self, k)
        return out


@dataclass(frozen=True)
class TransferredFile:
    """One file carried by a data connection.

    Attributes
    ----------
    name : str
        File name from the FTP command, or from the announcement matched by order.
    data : bytes
        File content; bytes in ``gaps`` are zero-filled.
    t_first_pc_s, t_last_pc_s : float
        Capture times of the first and last data segments (NaN for an empty file), s.
    n_segments : int
        Data segments captured (retransmissions included).
    complete : bool
        Start and end of the connection captured, no byte missing, not reset.
    gaps : tuple of (int, int)
        Byte ranges ``[start, end)`` of the file never captured.
    announcement_index : int
        Index into :attr:`ScannerCapture.announcements`, -1 if none.
    connection_id : int
        TCP connection of the data.
    command : str
        FTP command of the transfer (``"STOR"``...), ``""`` when matched by order only.
    """

    name: str
    data: bytes
    t_first_pc_s: float
    t_last_pc_s: float
    n_segments: int
    complete: bool
    gaps: tuple[tuple[int, int], ...]
    announcement_index: int
    connection_id: int
    command: str = ""

    @property
    def size(self) -> int:
        return len(self.data)


@dataclass(frozen=True)
class ScannerCapture:
    """What a capture of the scanner link holds.

    Attributes
    ----------
    announcements : Announcements
    files : tuple of TransferredFile
        In order of the data connections' first packet.
    n_packets, n_tcp_packets, n_non_tcp_packets : int
        Packet records read, TCP segments among them, other packets (counted, not rejected).
    n_bytes : int
        Capture file size, bytes.
    control_connections : tuple of int
        Connection ids of FTP control connections.
    streams : list of TcpStream
        Every reassembled TCP stream (for inspection).
    """

    announcements: Announcements
    files: tuple[TransferredFile, ...]
    n_packets: int
    n_tcp_packets: int
    n_non_tcp_packets: int
    n_bytes: int
    control_connections: tuple[int, ...] = ()
    streams: list[TcpStream] = field(default_factory=list, repr=False)


# --------------------------------------------------------------------------------------------
# Reading


@dataclass
class _Candidate:
    t: float
    name: str
    conn: int
    packet_index: int
    record_offset: int
    psh: bool
    kind: str
    file_idx: int = -1


@dataclass
class _Line:
    text: bytes
    t: float
    packet_index: int
    record_offset: int
    psh: bool


@dataclass
class _Xfer:
    verb: str
    arg: str
    line: _Line
    conn: int
    client_ip: str
    setup: tuple[str | None, int, float] | None
    data_conn: int = -1


def _basename(name: str) -> str:
    return re.split(r"[/\\:]", name.strip())[-1]


def _lines(stream: TcpStream) -> list[_Line]:
    """Complete lines of a text stream, each time-stamped by the segment holding its last byte."""
    data = stream.data
    ends: list[int] = []
    starts: list[int] = []
    p = 0
    while True:
        q = data.find(b"\n", p)
        if q < 0:
            break
        starts.append(p)
        ends.append(q)
        p = q + 1
    if not ends:
        return []
    segs = stream.first_arrivals(np.asarray(ends, dtype=np.int64))
    gap_starts = [g.start for g in stream.gaps]
    out = []
    for a, e, k in zip(starts, ends, segs.tolist(), strict=True):
        if k < 0:
            continue
        i = bisect.bisect_right(gap_starts, e) - 1
        if i >= 0 and stream.gaps[i].end > a:  # the line crosses a hole: unreadable
            continue
        s = stream.segments[k]
        text = data[a:e].rstrip(b"\r")
        out.append(
            _Line(
                text,
                float(s["t_pc_s"]),
                int(s["packet_index"]),
                int(s["record_offset"]),
                bool(s["flags"] & PSH),
            )
        )
    return out


def _parse_hostport(text: bytes) -> tuple[str | None, int] | None:
    m = _HOSTPORT.search(text)
    if not m:
        return None
    v = [int(x) for x in m.groups()]
    if max(v) > 255:
        return None
    return ".".join(str(x) for x in v[:4]), v[4] * 256 + v[5]


def _parse_eprt(arg: bytes) -> tuple[str | None, int] | None:
    if len(arg) < 2:
        return None
    parts = arg.split(arg[:1])
    if len(parts) < 4 or not parts[3].isdigit():
        return None
    return parts[2].decode("ascii", "replace"), int(parts[3])


def bin_names(data: bytes) -> list[tuple[int, bytes]]:
    r"""Every ``.bin`` file name in ``data``: (offset just past the name, the name's bytes).

    The same matches, in the same order, as ``re.finditer`` of
    ``[A-Za-z0-9_\-.~+/\\:]*[A-Za-z0-9_\-~+]\.bin(?![A-Za-z0-9_\-])`` (case-insensitive),
    in time linear in ``len(data)``.
    """
    ends = np.asarray(
        [m.end() for m in _NAME_END.finditer(data, 1) if data[m.start() - 1] in _NAME_LAST],
        dtype=np.int64,
    )
    if not len(ends):
        return []
    in_run = _NAME_CHARS[np.frombuffer(data, dtype=np.uint8)].view(np.int8)
    starts = np.flatnonzero(np.diff(in_run, prepend=np.int8(0)) == 1)
    run = np.searchsorted(starts, ends - 5, side="right") - 1  # an end's 5 bytes lie in one run
    last = np.r_[run[1:] != run[:-1], True]  # greedy: the name goes to its run's last end
    return [
        (int(e), data[int(starts[r]) : int(e)]) for e, r in zip(ends[last], run[last], strict=True)
    ]


def _generic_candidates(stream: TcpStream) -> list[_Candidate]:
    data = stream.data
    out: list[_Candidate] = []
    matches = bin_names(data)
    if not matches:
        return out
    segs = stream.first_arrivals(np.asarray([end - 1 for end, _ in matches], dtype=np.int64))
    for (_, raw_name), k in zip(matches, segs.tolist(), strict=True):
        if k < 0:
            continue
        s = stream.segments[k]
        if not s["flags"] & PSH:
            continue
        ln = int(s["length"])
        if ln > GENERIC_MAX_BINARY_SEGMENT:
            a = int(s["offset"])
            chunk = data[a : a + ln]
            if len(chunk.translate(None, _PRINTABLE)) > ln // 4:
                continue
        name = _basename(raw_name.decode("ascii"))
        if len(name) <= 4:
            continue
        out.append(
            _Candidate(
                float(s["t_pc_s"]),
                name,
                stream.connection_id,
                int(s["packet_index"]),
                int(s["record_offset"]),
                True,
                "generic",
            )
        )
    return out


def _pick_stream(streams: list[TcpStream], sender_ip: str | None) -> TcpStream:
    """The direction that carries the file."""
    with_data = [s for s in streams if len(s.data)]
    if len(with_data) == 1:
        return with_data[0]
    pool = with_data or streams
    if sender_ip is not None:
        for s in pool:
            if s.src == sender_ip:
                return s
    return max(pool, key=lambda s: len(s.data))


def _analyse(cap: TcpCapture, report: ReadReport) -> ScannerCapture:
    src = report.source
    by_conn: dict[int, list[TcpStream]] = defaultdict(list)
    for st in cap.streams:
        by_conn[st.connection_id].append(st)

    def conn_open(c: int) -> float:
        return min(s.t_open_pc_s for s in by_conn[c])

    # ---- FTP control connections
    control: dict[int, tuple[TcpStream | None, TcpStream | None]] = {}  # conn -> (client, server)
    for c, sts in by_conn.items():
        srv: TcpStream | None = next((s for s in sts if s.sport == FTP_CONTROL_PORT), None)
        if srv is None:
            srv = next((s for s in sts if _GREETING.match(s.data)), None)
        if srv is None:
            if any(s.dport == FTP_CONTROL_PORT for s in sts):
                control[c] = (next(s for s in sts if s.dport == FTP_CONTROL_PORT), None)
            continue
        control[c] = (next((s for s in sts if s is not srv), None), srv)

    hosts: set[str] = set()
    candidates: list[_Candidate] = []
    xfers: list[_Xfer] = []
    setup_ports: set[int] = set()  # every data port announced by PASV/EPSV/PORT/EPRT
    for c, (client, server) in control.items():
        for s in (client, server):
            if s is not None:
                hosts.update((s.src, s.dst))
                report_stream_anomalies(s, report, "FTP control", gap_reason="control_gap")
        events: list[tuple[float, int, int, Any]] = []
        if server is not None:
            for i, ln in enumerate(_lines(server)):
                m = _REPLY.match(ln.text)
                if not m:
                    continue
                code = m.group(1)
                hp = None
                if code == b"227":
                    hp = _parse_hostport(ln.text[4:])
                elif code == b"229":
                    e = _EPSV.search(ln.text)
                    hp = (None, int(e.group(2))) if e else None
                if hp is not None:
                    events.append((ln.t, 0, i, ("setup", hp, ln.t)))
        client_ip = client.src if client is not None else (server.dst if server else None)
        if client is not None:
            for i, ln in enumerate(_lines(client)):
                m = _COMMAND.match(ln.text)
                if not m:
                    continue
                verb = m.group(1).decode("ascii").upper()
                arg = m.group(2) or b""
                if verb in ("PORT", "EPRT"):
                    hp = _parse_hostport(arg) if verb == "PORT" else _parse_eprt(arg)
                    if hp is not None:
                        events.append((ln.t, 0, i, ("setup", hp, ln.t)))
                elif verb in _FILE_VERBS or verb in _LIST_VERBS:
                    events.append((ln.t, 1, i, ("xfer", verb, arg.decode("latin-1"), ln)))
        events.sort(key=lambda e: (e[0], e[1], e[2]))
        setup: tuple[str | None, int, float] | None = None
        for ev in events:
            payload = ev[3]
            if payload[0] == "setup":
                (ip, port), t = payload[1], payload[2]
                setup = (ip, port, t)
                setup_ports.add(port)
            else:
                xfers.append(_Xfer(payload[1], payload[2], payload[3], c, client_ip or "", setup))
                setup = None

    # ---- locate data connections (indexed by port: captures hold thousands of them)
    claimed: set[int] = set(control)
    by_port: dict[int, list[tuple[float, int, set[tuple[str, int]]]]] = defaultdict(list)
    for c, sts in by_conn.items():
        if c in claimed:
            continue
        ends = {(s.src, s.sport) for s in sts} | {(s.dst, s.dport) for s in sts}
        for p in {p for _, p in ends}:
            by_port[p].append((conn_open(c), c, ends))
    for lst in by_port.values():
        lst.sort(key=lambda r: (r[0], r[1]))
    head: dict[int, int] = defaultdict(int)  # per port: entries before it are all claimed

    def first_free(port: int, t0: float, ip: str | None) -> int | None:
        lst = by_port.get(port, [])
        k = head[port]
        while k < len(lst) and lst[k][1] in claimed:
            k += 1
        head[port] = k
        hits = [r for r in lst[k:] if r[0] >= t0 and r[1] not in claimed]
        if not hits:
            return None
        exact = [r for r in hits if ip is not None and (ip, port) in r[2]]
        return (exact or hits)[0][1]

    for x in sorted(xfers, key=lambda x: x.line.t):
        if x.setup is not None:
            best = first_free(x.setup[1], x.setup[2], x.setup[0])
        else:  # active mode with the default port: the server connects from port 20
            best = first_free(FTP_DATA_PORT, x.line.t - 1.0, None)
        if best is not None:
            x.data_conn = best
            claimed.add(best)

    # ---- generic announcements on other connections
    notice_conns: set[int] = set()
    for c, sts in by_conn.items():
        if c in claimed:
            continue
        for s in sts:
            g = _generic_candidates(s)
            if g:
                notice_conns.add(c)
                hosts.update((s.src, s.dst))
                report_stream_anomalies(s, report, "announcement stream", gap_reason="control_gap")
            candidates.extend(g)

    # ---- data connections left between the link's hosts: matched by order
    orphans = []
    n_other = 0
    for c, sts in by_conn.items():
        if c in claimed or c in notice_conns:
            continue
        if not any(len(s.data) for s in sts):
            report.by_type["empty_tcp_connection"] += 1
            continue
        if all(s.src in hosts and s.dst in hosts for s in sts):
            orphans.append(c)
        else:
            n_other += 1
    report.extra["other_tcp_connections"] = n_other
    orphans.sort(key=lambda c: min(s.t_first_pc_s for s in by_conn[c] if len(s.data)))
    # Only transfer commands without a data-port setup are matched by order, and only with
    # connections on no announced data port: a known port that matches nothing is a lost transfer.
    pending = sorted(
        [x for x in xfers if x.data_conn < 0 and x.verb in _FILE_VERBS and x.setup is None],
        key=lambda x: x.line.t,
    )
    left, by_order = [], []
    for c in orphans:
        t_data = min(s.t_first_pc_s for s in by_conn[c] if len(s.data))
        on_setup_port = any(s.sport in setup_ports or s.dport in setup_ports for s in by_conn[c])
        if on_setup_port:
            left.append(c)
        elif pending and pending[0].line.t <= t_data:
            pending.pop(0).data_conn = c
        else:
            left.append(c)
            by_order.append(c)

    # ---- files
    file_rows: list[tuple[float, TcpStream, str, str, _Xfer | None]] = []
    for x in xfers:
        if x.data_conn < 0:
            continue
        if x.verb in _LIST_VERBS:
            report.by_type["ftp_listing"] += 1
            continue
        sender = x.client_ip if x.verb in _UPLOAD_VERBS else None
        st = _pick_stream(by_conn[x.data_conn], sender)
        if sender is None and x.verb == "RETR":
            others = [s for s in by_conn[x.data_conn] if s.src != x.client_ip]
            st = _pick_stream(others or by_conn[x.data_conn], None)
        file_rows.append((conn_open(x.data_conn), st, _basename(x.arg), x.verb, x))
    orderable: set[int] = set()
    for c in left:
        st = _pick_stream(by_conn[c], None)
        if c in by_order:
            orderable.add(st.stream_id)
        file_rows.append((conn_open(c), st, "", "", None))
    file_rows.sort(key=lambda r: r[0])

    # candidates from FTP transfer commands naming .bin files
    for i, (_t, _st, name, verb, xf) in enumerate(file_rows):
        if xf is not None and name.lower().endswith(".bin"):
            ln = xf.line
            candidates.append(
                _Candidate(ln.t, name, xf.conn, ln.packet_index, ln.record_offset, ln.psh, verb, i)
            )
    for x in xfers:
        name = _basename(x.arg)
        if x.data_conn < 0 and x.verb in _FILE_VERBS and name.lower().endswith(".bin"):
            ln = x.line
            candidates.append(
                _Candidate(ln.t, name, x.conn, ln.packet_index, ln.record_offset, ln.psh, x.verb)
            )

    # ---- merge mentions of one name before one transfer
    t_ref_by_name: dict[str, list[float]] = defaultdict(list)
    for _t, st, name, _verb, xf in file_rows:
        if xf is not None:
            t_ref = st.t_first_pc_s if len(st.data) else st.t_open_pc_s
            t_ref_by_name[name].append(t_ref)
    for v in t_ref_by_name.values():
        v.sort()
    candidates.sort(key=lambda c: (c.t, c.packet_index))
    ann: list[_Candidate] = []
    groups: dict[tuple[str, int], list[_Candidate]] = defaultdict(list)
    merged = 0
    for cnd in candidates:
        epoch = bisect.bisect_left(t_ref_by_name.get(cnd.name, []), cnd.t)
        grp = groups[(cnd.name, epoch)]
        host = next((a for a in grp if a.file_idx < 0 or cnd.file_idx < 0), None)
        if host is None:
            grp.append(cnd)
            ann.append(cnd)
        else:
            host.file_idx = max(host.file_idx, cnd.file_idx)
            merged += 1
    report.extra["merged_mentions"] = merged

    # ---- unnamed data matched by order with announcements left
    # (an FTP transfer command whose data port is known is never paired by order)
    free = [a for a in ann if a.file_idx < 0 and a.kind == "generic"]
    unnamed = [i for i, r in enumerate(file_rows) if r[4] is None and r[1].stream_id in orderable]
    unnamed.sort(key=lambda i: file_rows[i][1].t_first_pc_s)
    j = 0
    for i in unnamed:
        t_data = file_rows[i][1].t_first_pc_s
        while j < len(free) and free[j].file_idx >= 0:
            j += 1
        if j < len(free) and free[j].t <= t_data:
            free[j].file_idx = i
            r = file_rows[i]
            file_rows[i] = (r[0], r[1], free[j].name, "", None)
            j += 1
    ann_of_file = {a.file_idx: k for k, a in enumerate(ann) if a.file_idx >= 0}

    files: list[TransferredFile] = []
    for i, (_t, st, name, verb, _x) in enumerate(file_rows):
        k = ann_of_file.get(i, -1)
        label = f"file {name!r}" if name else "unnamed data transfer"
        report_stream_anomalies(st, report, label)
        complete = st.complete and not st.rst_seen
        if not st.syn_seen:
            report.reject(
                "tcp_no_syn",
                CaptureGapError(
                    f"connection {st.connection_id} ({st.name}), {label}: the SYN was not "
                    "captured, the start of the file may be missing",
                    source=src,
                    offset=int(st.segments["record_offset"][0]),
                ),
            )
        if not st.fin_seen:
            report.reject(
                "transfer_reset" if st.rst_seen else "tcp_no_fin",
                CaptureGapError(
                    f"connection {st.connection_id} ({st.name}), {label}: "
                    + (
                        "reset before its FIN, the transfer was aborted"
                        if st.rst_seen
                        else "no FIN captured, the end of the file may be missing"
                    ),
                    source=src,
                    offset=int(st.segments["record_offset"][-1]),
                ),
            )
        if k < 0:
            if name and not name.lower().endswith(".bin"):
                report.by_type["other_file"] += 1
            else:
                report.reject(
                    "unmatched_transfer",
                    ParseError(
                        f"connection {st.connection_id} ({st.name}), {label}: {len(st.data)} bytes "
                        f"transferred at {st.t_first_pc_s:.6f} s with no .bin announcement",
                        source=src,
                        offset=int(st.segments["record_offset"][0]),
                    ),
                )
        else:
            report.by_type["bin_file"] += 1
        files.append(
            TransferredFile(
                name=name,
                data=st.data,
                t_first_pc_s=st.t_first_pc_s,
                t_last_pc_s=st.t_last_pc_s,
                n_segments=st.n_payload_segments,
                complete=complete,
                gaps=tuple((g.start, g.end) for g in st.gaps),
                announcement_index=k,
                connection_id=st.connection_id,
                command=verb,
            )
        )
    for a in ann:
        if a.file_idx < 0:
            report.reject(
                "unmatched_announcement",
                ParseError(
                    f"announcement of {a.name!r} at {a.t:.6f} s (packet {a.packet_index}, "
                    f"connection {a.conn}) has no transfer in the capture",
                    source=src,
                    offset=a.record_offset,
                ),
            )
        else:
            report.by_type["announcement"] += 1
    announcements = Announcements(
        t_pc_s=np.array([a.t for a in ann], dtype=np.float64),
        name=np.array([a.name for a in ann], dtype=str),
        connection_id=np.array([a.conn for a in ann], dtype=np.int64),
        packet_index=np.array([a.packet_index for a in ann], dtype=np.int64),
        record_offset=np.array([a.record_offset for a in ann], dtype=np.int64),
        psh=np.array([a.psh for a in ann], dtype=bool),
        kind=np.array([a.kind for a in ann], dtype=str),
        file_index=np.array([a.file_idx for a in ann], dtype=np.int64),
    )
    report.extra.update(announcements=len(ann), files=len(files))
    return ScannerCapture(
        announcements=announcements,
        files=tuple(files),
        n_packets=cap.n_packets,
        n_tcp_packets=cap.n_tcp_packets,
        n_non_tcp_packets=cap.n_non_tcp_packets,
        n_bytes=cap.n_bytes,
        control_connections=tuple(sorted(control)),
        streams=cap.streams,
    )


def read_scanner_capture(
    source: CaptureSource, *, on_error: OnError = "raise"
) -> ReadResult[ScannerCapture]:
    """Read a capture of the scanner link: announcements, transferred files, their matching.

    Parameters
    ----------
    source : path or bytes
        pcap or pcapng file (or its content) recorded on the laptop.
    on_error : {"raise", "warn", "skip"}
        Policy for damaged records (``"truncated"``, ``"bad_record"``, ``"bad_block"``...), holes in
        files (``"tcp_gap"``, :class:`~mobilemap.errors.CaptureGapError`), holes in control streams
        (``"control_gap"``), missing SYN/FIN (``"tcp_no_syn"``, ``"tcp_no_fin"``,
        ``"transfer_reset"``), disagreeing retransmissions (``"tcp_overlap_mismatch"``) and
        matching failures (``"unmatched_announcement"``, ``"unmatched_transfer"``).

    Returns
    -------
    ReadResult of ScannerCapture
        ``report.records`` counts packets; ``report.by_type`` counts packets by kind (``"tcp"``,
        ``"udp"``, ``"arp"``...) and ``"announcement"``, ``"bin_file"``; ``report.extra`` holds
        ``packets_total``, ``tcp_packets``, ``non_tcp_packets``, ``announcements``, ``files``.

    Raises
    ------
    FormatNotSupported
        Not a pcap/pcapng file (under ``"raise"``).
    TruncatedRecordError
        Capture cut inside a record (under ``"raise"``).
    CaptureGapError, ParseError
        See ``on_error`` (under ``"raise"``).
    """
    report = ReadReport(
        source=source_name(source), format="pcap", on_error=check_on_error(on_error)
    )
    cap = reassemble_capture(source, report)
    return ReadResult(_analyse(cap, report), report)
