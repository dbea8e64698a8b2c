"""Writer of captures of the scanner link (:class:`ScannerLinkWriter`, for the simulator and tests).

Protocol variant written by :class:`ScannerLinkWriter` (and used by ``mobilemap.sim``)
-------------------------------------------------------------------------------------
The scanner is the FTP **client**; the laptop runs the FTP **server** on port 21::

    scanner -> laptop:21   SYN ...                           (login)
    laptop                 "220 ..."; USER / 331; PASS / 230; TYPE I / 200
    per file (passive mode, the default):
    scanner                "PASV\\r\\n"
    laptop                 "227 Entering Passive Mode (h1,h2,h3,h4,p1,p2)\\r\\n"
    scanner                "STOR scan_000123.bin\\r\\n"   <- the announcement (one segment, PSH|ACK)
    scanner -> laptop:p    SYN, SYN-ACK, ACK                 (data connection, p = p1*256+p2)
    laptop                 "150 Opening BINARY mode data connection for scan_000123.bin\\r\\n"
    scanner -> laptop:p    the file in MSS-sized segments, then FIN (the end of the file)
    laptop                 "226 Transfer complete\\r\\n"
    active mode: "PORT h1,...,p2" / "200 ..." instead of PASV / 227, and the laptop opens the data
    connection from port 20 to the scanner's port.
    end: "QUIT" / "221 ...", FIN both ways.

pcap files written here hold microseconds; pcapng files hold nanoseconds (``if_tsresol=9``).
"""

from __future__ import annotations

import ipaddress
import struct
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Literal

import dpkt
import numpy as np

from mobilemap.io.atomic import atomic_write
from mobilemap.io.pcap import FTP_CONTROL_PORT, FTP_DATA_PORT
from mobilemap.io.pcapframing import ACK, FIN, PSH, SYN

__all__ = ["ScannerLinkWriter"]


class _Conn:
    """One TCP connection being written: endpoints and next sequence number of each side."""

    def __init__(
        self,
        a: tuple[bytes, bytes, int],
        b: tuple[bytes, bytes, int],
        isn_a: int,
        isn_b: int,
    ) -> None:
        self.ends = (a, b)  # (mac, ip, port) of side 0 (the opener) and side 1
        self.seq = [isn_a, isn_b]
        self.acked = [isn_b, isn_a]


_TCP_HDR = struct.Struct(">HHIIBBHHH")
_IP_HDR = struct.Struct(">BBHHHBBH4s4s")
_PSEUDO = struct.Struct(">HH")  # zero byte and protocol, TCP length


def _cksum(b: bytes) -> int:
    """Internet checksum (RFC 1071) of ``b``."""
    if len(b) % 2:
        b += b"\x00"
    s = sum(struct.unpack(f">{len(b) // 2}H", b))
    while s >> 16:
        s = (s & 0xFFFF) + (s >> 16)
    return ~s & 0xFFFF


def _fold(s: np.ndarray) -> np.ndarray:
    """Ones' complement checksum of 16-bit word sums (int64): fold the carries, invert."""
    for _ in range(3):
        s = (s & 0xFFFF) + (s >> 16)
    return np.asarray(~s & 0xFFFF)


def _tcp_frames(
    src: tuple[bytes, bytes, int],
    dst: tuple[bytes, bytes, int],
    seq: np.ndarray,
    ack: np.ndarray,
    flags: int,
    ipid: np.ndarray,
    payload: np.ndarray,
) -> np.ndarray:
    """K Ethernet/IPv4/TCP frames with equal payloads' length, as rows of a (K, 54 + L) array.

    The bytes dpkt gives (:meth:`ScannerLinkWriter._frame`): IPv4 with DF, TTL 64, no options;
    TCP without options, window 65535; both checksums computed, in numpy for all frames at once.

    Parameters
    ----------
    src, dst : (mac, ip, port) of the sender and receiver.
    seq, ack : (K,) sequence and acknowledgement numbers (already mod 2**32; ack 0 without ACK).
    flags : TCP flags.
    ipid : (K,) IP identification.
    payload : (K, L) uint8.
    """
    (smac, sip, sport), (dmac, dip, dport) = src, dst
    k, pl = payload.shape
    tcp_len = 20 + pl
    hdr = bytearray(54)
    hdr[0:6], hdr[6:12], hdr[12:14] = dmac, smac, b"\x08\x00"
    hdr[14:16] = b"\x45\x00"
    hdr[16:18] = (20 + tcp_len).to_bytes(2, "big")
    hdr[20:24] = b"\x40\x00\x40\x06"  # DF, no offset; TTL 64, TCP
    hdr[26:30], hdr[30:34] = sip, dip
    hdr[34:36], hdr[36:38] = sport.to_bytes(2, "big"), dport.to_bytes(2, "big")
    hdr[46], hdr[47] = 0x50, flags
    hdr[48:50] = b"\xff\xff"
    a = np.empty((k, 54 + pl), dtype=np.uint8)
    a[:, :54] = np.frombuffer(bytes(hdr), dtype=np.uint8)
    a[:, 54:] = payload
    seq = np.asarray(seq, dtype=np.int64) & 0xFFFFFFFF
    ack = np.asarray(ack, dtype=np.int64) & 0xFFFFFFFF
    ipid = np.asarray(ipid, dtype=np.int64) & 0xFFFF
    a[:, 18:20] = ipid.astype(">u2").view(np.uint8).reshape(k, 2)
    a[:, 38:42] = seq.astype(">u4").view(np.uint8).reshape(k, 4)
    a[:, 42:46] = ack.astype(">u4").view(np.uint8).reshape(k, 4)
    # IP header: the constant words plus the identification
    w = np.frombuffer(bytes(hdr[14:34]), dtype=">u2").astype(np.int64)
    a[:, 24:26] = _fold(int(w.sum()) + ipid).astype(">u2").view(np.uint8).reshape(k, 2)
    # TCP: pseudo header, header words (checksum 0) and the payload's words (odd: zero-padded)
    const = int(np.frombuffer(sip + dip, dtype=">u2").astype(np.int64).sum()) + 6 + tcp_len
    const += int(np.frombuffer(bytes(hdr[34:54]), dtype=">u2").astype(np.int64).sum())
    s = const + (seq >> 16) + (seq & 0xFFFF) + (ack >> 16) + (ack & 0xFFFF)
    if pl:
        even = pl - pl % 2
        if even:
            s = s + payload[:, :even].copy().view(">u2").astype(np.int64).sum(axis=1)
        if pl % 2:
            s = s + (payload[:, -1].astype(np.int64) << 8)
    a[:, 50:52] = _fold(s).astype(">u2").view(np.uint8).reshape(k, 2)
    return a


_SCANNER_MAC = bytes.fromhex("0050c200000a")
_LAPTOP_MAC = bytes.fromhex("001b21000002")


class ScannerLinkWriter:
    """Write a capture of the scanner link (the protocol variant of the module docstring).

    Packets are built with dpkt (Ethernet II, IPv4 with DF, TCP with correct checksums), collected,
    sorted by time stamp and written on :meth:`close`. The output depends only on the calls and
    ``rng_seed``: there are no wall-clock fields (pcap holds none; the pcapng section and interface
    blocks carry no date or host option).

    Parameters
    ----------
    dest_path : path
        File written on :meth:`close`.
    fmt : {"pcap", "pcapng"}
        pcap (little-endian, microseconds) or pcapng (little-endian, nanoseconds).
    scanner_ip, laptop_ip : str
        IPv4 addresses.
    mss : int
        Largest data segment payload, bytes.
    rng_seed : int or None
        Seed of the generator of ports, initial sequence numbers, reordering and duplication.
    reorder_prob : float
        Probability that a data segment is captured after the next one (their time slots swap).
    duplicate_prob : float
        Probability that a data segment is captured a second time (a retransmission).
    drop : iterable of (str, int), optional
        ``(file_name, segment_index)`` pairs of data segments (0-based within that file's transfer)
        to leave out of the capture, with their duplicates: the reader sees a hole.
    passive : bool
        PASV (True) or PORT data connections.
    isn : int, optional
        Initial sequence number of every connection and side (default: random); use a value near
        2**32 to test sequence wraparound.
    step_s : float
        Spacing of the packets of one exchange (handshakes, command/reply), s.
    ack_every : int
        The receiver acknowledges every ``ack_every`` data segments.
    """

    def __init__(
        self,
        dest_path: str | Path,
        *,
        fmt: Literal["pcap", "pcapng"] = "pcap",
        scanner_ip: str = "192.168.0.10",
        laptop_ip: str = "192.168.0.2",
        mss: int = 1460,
        rng_seed: int | None = None,
        reorder_prob: float = 0.0,
        duplicate_prob: float = 0.0,
        drop: Iterable[tuple[str, int]] | None = None,
        passive: bool = True,
        isn: int | None = None,
        step_s: float = 1e-4,
        ack_every: int = 2,
    ) -> None:
        if fmt not in ("pcap", "pcapng"):
            raise ValueError(f"fmt must be 'pcap' or 'pcapng', got {fmt!r}")
        if not 1 <= mss <= 65495:
            raise ValueError(f"mss must be in [1, 65495], got {mss}")
        for nm, p in (("reorder_prob", reorder_prob), ("duplicate_prob", duplicate_prob)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{nm} must be in [0, 1], got {p}")
        self.dest_path = Path(dest_path)
        self.fmt = fmt
        self.scanner_ip = scanner_ip
        self.laptop_ip = laptop_ip
        self._sip = ipaddress.IPv4Address(scanner_ip).packed
        self._lip = ipaddress.IPv4Address(laptop_ip).packed
        self.mss = int(mss)
        self.reorder_prob = float(reorder_prob)
        self.duplicate_prob = float(duplicate_prob)
        self.drop = {(str(n), int(i)) for n, i in (drop or ())}
        self.passive = passive
        self.isn = isn
        self.step_s = float(step_s)
        self.ack_every = max(1, int(ack_every))
        self._rng = np.random.default_rng(rng_seed)
        self._frames: list[tuple[float, int, bytes]] = []
        self._ctrl_msgs: list[tuple[float, int, int, bytes]] = []  # (t, order, side, payload)
        self._ctrl: _Conn | None = None
        self._ctrl_open_t = 0.0
        self._ctrl_close_t: float | None = None
        self._pending: dict[str, list[tuple[int, float]]] = defaultdict(list)
        self._next_pasv = 50000
        self._next_client_port = 1030 + int(self._rng.integers(0, 2000))
        self._ipid = 0
        self._closed = False
        self._order = 0

    # ---- low level
    def _isn(self) -> int:
        return (
            int(self.isn) & 0xFFFFFFFF
            if self.isn is not None
            else int(self._rng.integers(0, 2**32))
        )

    def _port(self) -> int:
        p = self._next_client_port
        self._next_client_port = 1030 + (self._next_client_port - 1029) % 60000
        return p

    def _pasv_port(self) -> int:
        p = self._next_pasv
        self._next_pasv = 50000 + (self._next_pasv - 49999) % 10000
        return p

    def _frame(
        self, conn: _Conn, side: int, seq: int, ack: int, flags: int, payload: bytes
    ) -> bytes:
        # the bytes dpkt builds (Ethernet II, IPv4 with DF and TTL 64, TCP without options,
        # window 65535, both checksums), packed directly: dpkt's objects cost ~20x more
        (smac, sip, sport), (dmac, dip, dport) = conn.ends[side], conn.ends[1 - side]
        self._ipid = (self._ipid + 1) & 0xFFFF
        ack = (ack & 0xFFFFFFFF) if flags & ACK else 0
        tcp_len = 20 + len(payload)
        tcp = _TCP_HDR.pack(sport, dport, seq & 0xFFFFFFFF, ack, 0x50, flags, 65535, 0, 0)
        c_tcp = _cksum(sip + dip + _PSEUDO.pack(6, tcp_len) + tcp + payload)
        ip = _IP_HDR.pack(0x45, 0, 20 + tcp_len, self._ipid, 0x4000, 64, 6, 0, sip, dip)
        c_ip = _cksum(ip)
        return b"".join(
            (
                dmac, smac, b"\x08\x00",
                ip[:10], c_ip.to_bytes(2, "big"), ip[12:],
                tcp[:16], c_tcp.to_bytes(2, "big"), tcp[18:],
                payload,
            )
        )  # fmt: skip

    def _data_frames(
        self,
        conn: _Conn,
        snd: int,
        rcv: int,
        data: bytes,
        val: np.ndarray,
        kind: np.ndarray,
        ipid: np.ndarray,
        isn_snd: int,
        ack_rcv: int,
    ) -> list[bytes]:
        """The frames of one transfer (:func:`_tcp_frames`), in ``kind``'s order: data segment
        ``val`` (kind 0, PSH|ACK from ``snd``) or the receiver's ACK up to byte ``val`` (1)."""
        mss, n = self.mss, len(data)
        buf = np.frombuffer(data, dtype=np.uint8)
        out: list[bytes] = [b""] * kind.size
        snd_end, rcv_end = conn.ends[snd], conn.ends[rcv]
        # groups of equal payload length: the full segments, the last one, the ACKs
        seg_len = np.minimum(mss, n - val * mss)
        groups = [
            (kind == 0) & (seg_len == mss),
            (kind == 0) & (seg_len != mss),
            kind == 1,
        ]
        for g, sel in enumerate(groups):
            idx = np.flatnonzero(sel)
            if idx.size == 0:
                continue
            if g < 2:
                ln = int(seg_len[idx[0]])
                if g == 0:  # full segments: rows of the data cut at every mss bytes
                    pay = buf[: (n // mss) * mss].reshape(-1, mss)[val[idx]]
                else:
                    pay = buf[(val[idx] * mss)[:, None] + np.arange(ln)]
                rows = _tcp_frames(
                    snd_end, rcv_end, isn_snd + val[idx] * mss,
                    np.full(idx.size, ack_rcv), PSH | ACK, ipid[idx], pay,
                )  # fmt: skip
            else:
                rows = _tcp_frames(
                    rcv_end, snd_end, np.full(idx.size, ack_rcv), isn_snd + val[idx], ACK,
                    ipid[idx], np.zeros((idx.size, 0), dtype=np.uint8),
                )  # fmt: skip
            for j, r in zip(idx.tolist(), rows, strict=True):
                out[j] = r.tobytes()
        return out

    def _push(self, t: float, frame: bytes) -> None:
        if not np.isfinite(t) or t < 0:
            raise ValueError(f"capture time must be finite and >= 0 s, got {t}")
        self._frames.append((float(t), self._order, frame))
        self._order += 1

    def _send(self, t: float, conn: _Conn, side: int, flags: int, payload: bytes = b"") -> None:
        """Send in order from ``side``: advances its sequence number."""
        seq = conn.seq[side]
        self._push(t, self._frame(conn, side, seq, conn.seq[1 - side], flags, payload))
        conn.seq[side] = seq + len(payload) + (1 if flags & (SYN | FIN) else 0)

    def _handshake(self, t: float, conn: _Conn) -> float:
        d = self.step_s
        self._send(t, conn, 0, SYN)
        self._send(t + d, conn, 1, SYN | ACK)
        self._send(t + 2 * d, conn, 0, ACK)
        return t + 2 * d

    def _teardown(self, t: float, conn: _Conn, closer: int) -> float:
        d = self.step_s
        self._send(t, conn, closer, FIN | ACK)
        self._send(t + d, conn, 1 - closer, FIN | ACK)
        self._send(t + 2 * d, conn, closer, ACK)
        return t + 2 * d

    def _ctrl_say(self, t: float, side: int, text: str) -> None:
        """Queue a control line (side 0 scanner, 1 laptop); sent in time order on close."""
        if self._ctrl is None:
            raise ValueError("call login() before using the control connection")
        if t < self._ctrl_open_t:
            raise ValueError(f"control message at {t} s precedes login at {self._ctrl_open_t} s")
        self._ctrl_msgs.append((float(t), self._order, side, (text + "\r\n").encode("latin-1")))
        self._order += 1

    # ---- public
    def login(self, t_pc_s: float) -> None:
        """Open the control connection (scanner -> laptop:21) and log in, starting at ``t_pc_s``."""
        if self._ctrl is not None:
            raise ValueError("login() called twice")
        d = self.step_s
        self._ctrl = _Conn(
            (_SCANNER_MAC, self._sip, self._port()),
            (_LAPTOP_MAC, self._lip, FTP_CONTROL_PORT),
            self._isn(),
            self._isn(),
        )
        t = self._handshake(t_pc_s, self._ctrl)
        self._ctrl_open_t = t
        for k, (side, text) in enumerate(
            [
                (1, "220 mobilemap simulated FTP server ready"),
                (0, "USER gx"),
                (1, "331 Password required"),
                (0, "PASS gx"),
                (1, "230 Logged in"),
                (0, "TYPE I"),
                (1, "200 Type set to I"),
            ]
        ):
            self._ctrl_say(t + (k + 1) * d, side, text)

    def _setup_data(self, t: float) -> int:
        """PASV/227 or PORT/200 at ``t`` and ``t + step``; return the data port."""
        d = self.step_s
        if self.passive:
            port = self._pasv_port()
            h = self.laptop_ip.replace(".", ",")
            self._ctrl_say(t, 0, "PASV")
            self._ctrl_say(t + d, 1, f"227 Entering Passive Mode ({h},{port >> 8},{port & 255})")
        else:
            port = self._port()
            h = self.scanner_ip.replace(".", ",")
            self._ctrl_say(t, 0, f"PORT {h},{port >> 8},{port & 255}")
            self._ctrl_say(t + d, 1, "200 PORT command successful")
        return port

    def announce(self, t_pc_s: float, file_name: str) -> None:
        """Announce ``file_name``: the ``STOR`` segment (PSH) is captured at ``t_pc_s``.

        The PASV (or PORT) exchange is placed ``2 * step_s`` and ``step_s`` before it.
        """
        if "\r" in file_name or "\n" in file_name:
            raise ValueError(f"file name must not hold line breaks: {file_name!r}")
        d = self.step_s
        port = self._setup_data(t_pc_s - 2 * d)
        self._ctrl_say(t_pc_s, 0, f"STOR {file_name}")
        self._pending[file_name].append((port, float(t_pc_s)))

    def transfer(
        self,
        t_start_pc_s: float,
        file_name: str,
        data: bytes,
        rate_bytes_per_s: float = 1.0e6,
    ) -> float:
        """Carry ``data`` on a data connection opened at ``t_start_pc_s``.

        Uses the data port of the oldest pending announcement of ``file_name``; a transfer of a
        name never announced gets its own PASV/PORT exchange but no STOR (a transfer without
        announcement, for tests).

        Parameters
        ----------
        t_start_pc_s : float
            Time of the SYN of the data connection, s.
        file_name : str
        data : bytes
            File content.
        rate_bytes_per_s : float
            Payload rate of the data segments, bytes/s.

        Returns
        -------
        float
            Capture time of the ``226 Transfer complete`` reply, s.
        """
        if rate_bytes_per_s <= 0:
            raise ValueError(f"rate_bytes_per_s must be > 0, got {rate_bytes_per_s}")
        d = self.step_s
        queue = self._pending.get(file_name)
        if queue:
            port, t_ann = queue.pop(0)
            if t_start_pc_s < t_ann:
                raise ValueError(
                    f"transfer of {file_name!r} at {t_start_pc_s} s precedes its announcement "
                    f"at {t_ann} s"
                )
        else:
            port = self._setup_data(t_start_pc_s - 2 * d)
        scanner = (_SCANNER_MAC, self._sip, self._port() if self.passive else port)
        laptop = (_LAPTOP_MAC, self._lip, port if self.passive else FTP_DATA_PORT)
        if self.passive:  # the scanner opens, and sends from side 0
            conn, snd = _Conn(scanner, laptop, self._isn(), self._isn()), 0
        else:  # the laptop opens from port 20; the scanner (side 1) sends
            conn, snd = _Conn(laptop, scanner, self._isn(), self._isn()), 1
        rcv = 1 - snd
        t = self._handshake(t_start_pc_s, conn)
        self._ctrl_say(t, 1, f"150 Opening BINARY mode data connection for {file_name}")
        n = len(data)
        mss = self.mss
        starts = list(range(0, n, mss))
        t0 = t + d
        slots = [t0 + s / rate_bytes_per_s for s in starts]
        content = list(range(len(starts)))
        rng = self._rng
        if self.reorder_prob > 0 and len(starts) > 1:
            u = rng.random(len(starts))
            k = 0
            while k < len(starts) - 1:
                if u[k] < self.reorder_prob:
                    content[k], content[k + 1] = content[k + 1], content[k]
                    k += 2
                else:
                    k += 1
        dup = (
            rng.random(len(starts)) < self.duplicate_prob
            if self.duplicate_prob > 0
            else np.zeros(len(starts), dtype=bool)
        )
        isn_snd = conn.seq[snd]
        ack_rcv = conn.seq[rcv]
        # the frames in the order they are made (each takes the next IP identification): a data
        # segment (pushed once, twice when duplicated) and, every ack_every slots, an ACK
        upto = 0  # highest byte received (the receiver saw every segment; the capture may not)
        order: list[tuple[int, int, float]] = []  # (kind 0 data / 1 ack, seg or upto, time)
        for slot, seg in enumerate(content):
            a = starts[seg]
            ts = slots[slot]
            upto = max(upto, min(a + mss, n))
            if (file_name, seg) not in self.drop:
                order.append((0, seg, ts))
            if (slot + 1) % self.ack_every == 0 or slot == len(content) - 1:
                order.append((1, upto, ts))
        kind = np.array([o[0] for o in order], dtype=np.int64)
        val = np.array([o[1] for o in order], dtype=np.int64)
        ipid = (self._ipid + 1 + np.arange(kind.size)) & 0xFFFF
        self._ipid = (self._ipid + kind.size) & 0xFFFF
        frames = self._data_frames(conn, snd, rcv, data, val, kind, ipid, isn_snd, ack_rcv)
        for (knd, v, ts), fr in zip(order, frames, strict=True):
            if knd == 0:
                self._push(ts, fr)
                if dup[v]:
                    self._push(ts + d / 2, fr)
            else:
                self._push(ts + d / 10, fr)
        conn.seq[snd] = isn_snd + n
        t_end = (slots[-1] if slots else t) + d
        t_end = self._teardown(t_end, conn, snd)
        self._ctrl_say(t_end + d, 1, "226 Transfer complete")
        return t_end + d

    def close(self, t_pc_s: float | None = None) -> None:
        """QUIT and close the control connection, then write the capture file.

        Parameters
        ----------
        t_pc_s : float, optional
            Time of the QUIT; default, and at the earliest, ``step_s`` after the last packet.
        """
        if self._closed:
            return
        d = self.step_s
        if self._ctrl is not None:
            last = max([f[0] for f in self._frames] + [m[0] for m in self._ctrl_msgs], default=0.0)
            # QUIT comes after every other packet of the link
            t = last + d if t_pc_s is None else max(float(t_pc_s), last + d)
            self._ctrl_say(t, 0, "QUIT")
            self._ctrl_say(t + d, 1, "221 Goodbye")
            conn = self._ctrl
            for tm, _o, side, payload in sorted(self._ctrl_msgs):
                self._send(tm, conn, side, PSH | ACK, payload)
                self._send(tm + d / 10, conn, 1 - side, ACK)
            self._teardown(t + 2 * d, conn, 0)
        self._write()
        self._closed = True

    def _write(self) -> None:
        frames = sorted(self._frames, key=lambda f: (f[0], f[1]))
        self.dest_path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.dest_path, "wb") as f:
            if self.fmt == "pcap":
                f.write(bytes(dpkt.pcap.LEFileHdr(snaplen=65535, linktype=dpkt.pcap.DLT_EN10MB)))
                rec = struct.Struct("<IIII")
                for t, _o, fr in frames:
                    us = round(t * 1e6)
                    sec, usec = divmod(us, 1_000_000)
                    f.write(rec.pack(sec, usec, len(fr), len(fr)))
                    f.write(fr)
            else:
                ng = dpkt.pcapng
                f.write(bytes(ng.SectionHeaderBlockLE()))
                opts = [
                    ng.PcapngOptionLE(code=ng.PCAPNG_OPT_IF_TSRESOL, data=b"\x09"),
                    ng.PcapngOptionLE(code=ng.PCAPNG_OPT_ENDOFOPT),
                ]
                idb = ng.InterfaceDescriptionBlockLE(
                    snaplen=65535, linktype=dpkt.pcap.DLT_EN10MB, opts=opts
                )
                f.write(bytes(idb))
                hdr = struct.Struct("<IIIIIII")
                for t, _o, fr in frames:
                    ns = round(t * 1e9)
                    pad = (-len(fr)) % 4
                    blen = 32 + len(fr) + pad
                    f.write(
                        hdr.pack(
                            ng.PCAPNG_BT_EPB, blen, 0, ns >> 32, ns & 0xFFFFFFFF, len(fr), len(fr)
                        )
                    )
                    f.write(fr)
                    f.write(b"\x00" * pad + struct.pack("<I", blen))

    def __enter__(self) -> ScannerLinkWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
