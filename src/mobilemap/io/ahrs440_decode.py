"""Numba kernels of the AHRS440 reader: CRC scan and framing, table-driven decoding, times.

:func:`_scan` checks every candidate preamble (CRC, framing, garbage runs) in one pass;
:func:`_decode` decodes every accepted packet straight from the buffer, driven by :data:`_PLAN`,
the packet tables of :mod:`mobilemap.io.ahrs440_tables` flattened into arrays at import;
:func:`_times` unwraps and checks the times of week. The kernels are compiled with
``cache=True``; :func:`mobilemap.io.ahrs440.read_ahrs440` drives them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from mobilemap.io.ahrs440_tables import _TARGETS, PACKET_TABLES
from mobilemap.io.binlayout import FieldTable

__all__: list[str] = []

#: Status codes of :func:`_scan` per candidate preamble.
_ST_INSIDE, _ST_FRAMED, _ST_CHECKSUM, _ST_TRUNCATED = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def _scan(
    buf: np.ndarray, cand: np.ndarray, t8: np.ndarray, t16: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """One pass over the candidate preambles, in file order.

    A candidate at or after the end of the last valid packet is checked (header fits, claimed
    length fits, CRC); a valid one is framed and the scan jumps past it, a failed one consumes
    nothing (the next candidate is examined even if it lies inside the failed one's claimed
    extent). Candidates inside a framed packet are its payload. Bytes that neither a framed packet
    nor a failed candidate's claimed extent (clipped at the next framed packet) explains are
    returned as garbage runs.

    Returns
    -------
    status : uint8 array, one per candidate (_ST_* codes)
    hole_start, hole_len : int64 arrays, the garbage runs
    """
    size = buf.size
    n = cand.size
    status = np.zeros(n, dtype=np.uint8)
    hs = np.empty(n + 1, dtype=np.int64)
    hl = np.empty(n + 1, dtype=np.int64)
    nh = 0
    pos = 0  # end of the last framed packet
    covered = 0  # every byte before this is explained
    for k in range(n):
        c = cand[k]
        if c < pos:
            continue  # _ST_INSIDE
        if c > covered:
            hs[nh] = covered
            hl[nh] = c - covered
            nh += 1
            covered = c
        if c + 5 > size:
            status[k] = _ST_TRUNCATED
            covered = size
            continue
        L = np.int64(buf[c + 4])
        end = c + 7 + L
        if end > size:
            status[k] = _ST_TRUNCATED
            covered = size
            continue
        crc = np.int64(0x1D0F)
        j = c + 2
        stop = c + 5 + L
        while j + 1 < stop:
            w = (np.int64(buf[j]) << 8) | np.int64(buf[j + 1])
            crc = np.int64(t16[crc ^ w])
            j += 2
        if j < stop:
            crc = ((crc << 8) & 0xFFFF) ^ np.int64(t8[((crc >> 8) ^ np.int64(buf[j])) & 0xFF])
        stored = (np.int64(buf[stop]) << 8) | np.int64(buf[stop + 1])
        if crc == stored:
            status[k] = _ST_FRAMED
            pos = end
            covered = end  # a failed candidate's extent is clipped at this packet
        else:
            status[k] = _ST_CHECKSUM
            if end > covered:
                covered = end
    if size > covered:
        hs[nh] = covered
        hl[nh] = size - covered
        nh += 1
    return status, hs[:nh].copy(), hl[:nh].copy()  # copies: free the (N + 1) work arrays


# --- decoding plan, generated from the tables ------------------------------------------------

#: Float output arrays of the reader, and their number of columns.
_FLOAT_OUT: dict[str, int] = {
    "rpy": 3,
    "gyro": 3,
    "accel": 3,
    "mag": 3,
    "vel": 3,
    "lat": 1,
    "lon": 1,
    "h": 1,
    "temp": 1,
}
#: Integer output arrays (raw counts), one column each.
_INT_OUT = ("tow_ms", "status")


@dataclass(frozen=True)
class _Plan:
    """:data:`PACKET_TABLES` and :data:`_TARGETS` flattened into arrays for :func:`_decode`.

    Fields of type ``t`` are rows ``first[t]:first[t + 1]`` of the field arrays; ``pos`` counts
    from the packet's preamble. Outputs that a type does not fill (velocity for A1, the magnetic
    field for N1) are the fill rows ``fill_first[t]:fill_first[t + 1]``: NaN for float outputs,
    0 for integer ones.
    """

    first: np.ndarray
    pos: np.ndarray
    nbytes: np.ndarray
    signed: np.ndarray
    big: np.ndarray
    is_int: np.ndarray
    dst: np.ndarray
    col: np.ndarray
    scale: np.ndarray
    fill_first: np.ndarray
    fill_int: np.ndarray
    fill_dst: np.ndarray
    fill_col: np.ndarray
    #: per type, the float outputs its fields write
    writes: tuple[frozenset[str], ...]

    def ints(self) -> tuple[np.ndarray, ...]:
        """The integer arrays as int64, in the order :func:`_decode` unpacks them."""
        return tuple(
            np.asarray(a, dtype=np.int64)
            for a in (
                self.first, self.pos, self.nbytes, self.signed, self.big, self.is_int, self.dst,
                self.col, self.fill_first, self.fill_int, self.fill_dst, self.fill_col,
            )
        )  # fmt: skip


def _make_plan(tables: dict[str, FieldTable]) -> _Plan:
    float_names = list(_FLOAT_OUT)
    cols: dict[str, list[Any]] = {
        k: [] for k in ("pos", "nbytes", "signed", "big", "is_int", "dst", "col", "scale")
    }
    fills: dict[str, list[int]] = {"int": [], "dst": [], "col": []}
    first, fill_first = [0], [0]
    writes: list[frozenset[str]] = []
    for table in tables.values():
        lay = table.int_layout()
        filled: set[tuple[str, int]] = set()
        for k, f in enumerate(table.fields):
            target, col, factor = _TARGETS[f.name]
            is_int = target in _INT_OUT
            if is_int and (f.scale is not None or factor != 1.0):
                raise ValueError(f"{table.name}.{f.name}: integer output {target} needs raw")
            cols["pos"].append(5 + int(lay["offset"][k]))
            cols["nbytes"].append(int(lay["nbytes"][k]))
            cols["signed"].append(bool(lay["signed"][k]))
            cols["big"].append(bool(lay["big_endian"][k]))
            cols["is_int"].append(is_int)
            cols["dst"].append(_INT_OUT.index(target) if is_int else float_names.index(target))
            cols["col"].append(0 if col is None else col)
            # the same product as ``raw * scale * factor`` of the reference decoding
            cols["scale"].append((1.0 if f.scale is None else f.scale) * factor)
            filled.add((target, 0 if col is None else col))
        for name in float_names:
            for c in range(_FLOAT_OUT[name]):
                if (name, c) not in filled:
                    fills["int"].append(0)
                    fills["dst"].append(float_names.index(name))
                    fills["col"].append(c)
        for i, name in enumerate(_INT_OUT):
            if (name, 0) not in filled:
                fills["int"].append(1)
                fills["dst"].append(i)
                fills["col"].append(0)
        first.append(len(cols["pos"]))
        fill_first.append(len(fills["dst"]))
        writes.append(frozenset(t for t, _ in filled if t in _FLOAT_OUT))
    i64 = np.int64
    return _Plan(
        first=np.array(first, dtype=i64),
        pos=np.array(cols["pos"], dtype=i64),
        nbytes=np.array(cols["nbytes"], dtype=i64),
        signed=np.array(cols["signed"], dtype=np.bool_),
        big=np.array(cols["big"], dtype=np.bool_),
        is_int=np.array(cols["is_int"], dtype=np.bool_),
        dst=np.array(cols["dst"], dtype=i64),
        col=np.array(cols["col"], dtype=i64),
        scale=np.array(cols["scale"], dtype=np.float64),
        fill_first=np.array(fill_first, dtype=i64),
        fill_int=np.array(fills["int"], dtype=np.bool_),
        fill_dst=np.array(fills["dst"], dtype=i64),
        fill_col=np.array(fills["col"], dtype=i64),
        writes=tuple(writes),
    )


_PLAN = _make_plan(PACKET_TABLES)
_PLAN_INTS = _PLAN.ints()
assert len(PACKET_TABLES) < 128  # type index is int8


@njit(cache=True, nogil=True, inline="always")
def _put(
    d: int,
    i: int,
    c: int,
    x: float,
    rpy: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    mag: np.ndarray,
    vel: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    temp: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``out[d][i, c] = x`` over the float outputs, in :data:`_FLOAT_OUT` order (a branch chain:
    indexing a tuple of arrays at run time costs reference counting on every access)."""
    if d == 0:
        rpy[i, c] = x
    elif d == 1:
        gyro[i, c] = x
    elif d == 2:
        accel[i, c] = x
    elif d == 3:
        mag[i, c] = x
    elif d == 4:
        vel[i, c] = x
    elif d == 5:
        lat[i, c] = x
    elif d == 6:
        lon[i, c] = x
    elif d == 7:
        h[i, c] = x
    else:
        temp[i, c] = x


@njit(cache=True, nogil=True)
def _decode(
    buf: np.ndarray,
    start: np.ndarray,
    tix: np.ndarray,
    iplan: tuple[np.ndarray, ...],
    scale: np.ndarray,
    active: np.ndarray,
    rpy: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    mag: np.ndarray,
    vel: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    temp: np.ndarray,
    tow_ms: np.ndarray,
    status: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Decode packet ``i`` (preamble at ``start[i]``, type index ``tix[i]``) into row ``i``.

    ``iplan`` holds the :class:`_Plan` integer arrays (:meth:`_Plan.ints`), ``scale`` its
    scales. Float outputs are (N, C) arrays in :data:`_FLOAT_OUT` order (one-column ones
    reshaped); one with ``active`` False is not written (no packet of the file fills it).
    Integer outputs follow :data:`_INT_OUT`. One pass over the buffer, fields straight into
    the outputs.
    """
    first, pos, nbytes, signed, big, is_int, dst, col, fill_first, fill_int, fill_dst, fill_col = (
        iplan
    )
    for i in range(start.size):
        p = start[i]
        t = np.int64(tix[i])
        for k in range(first[t], first[t + 1]):
            o = p + pos[k]
            nb = nbytes[k]
            v = np.int64(0)
            if big[k]:
                for b in range(nb):
                    v = (v << 8) | np.int64(buf[o + b])
            else:
                for b in range(nb - 1, -1, -1):
                    v = (v << 8) | np.int64(buf[o + b])
            if signed[k]:
                sh = 64 - 8 * nb  # sign extension without a branch (signs are unpredictable)
                v = (v << sh) >> sh
            if is_int[k]:
                if dst[k] == 0:
                    tow_ms[i] = v
                else:
                    status[i] = v
            else:
                x = np.float64(v) * scale[k]
                _put(dst[k], i, col[k], x, rpy, gyro, accel, mag, vel, lat, lon, h, temp)
        for k in range(fill_first[t], fill_first[t + 1]):
            d = fill_dst[k]
            if fill_int[k]:
                if d == 0:
                    tow_ms[i] = 0
                else:
                    status[i] = 0
            elif active[d]:
                _put(d, i, fill_col[k], np.nan, rpy, gyro, accel, mag, vel, lat, lon, h, temp)


@njit(cache=True, nogil=True)
def _times(tow_ms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """Time of week, unwrapped relative time and time checks of the decoded packets.

    Exactly :func:`mobilemap.timebase.unwrap_tow` over the packets with a valid time of week
    (the identity when every time is valid and non-decreasing), fused in one pass.

    Returns
    -------
    tow_s : float64 (N,), ``tow_ms / 1000``
    t_rel : float64 (N,), s since the start of the first valid packet's week (0 for bad times)
    flag : uint8 (N,), 0 valid, 1 ``bad_time`` (tow >= one week), 2 ``time_order`` (before the
        latest earlier valid time)
    """
    n = tow_ms.size
    week_ms = 604_800_000
    tow_s = np.empty(n)
    t_rel = np.empty(n)
    flag = np.zeros(n, dtype=np.uint8)
    nbad = 0
    monotone = True
    for i in range(n):
        tow_s[i] = tow_ms[i] / 1000.0
        if tow_ms[i] >= week_ms:
            flag[i] = 1
            nbad += 1
        if i and tow_s[i] < tow_s[i - 1]:
            monotone = False
    if nbad == 0 and monotone:
        t_rel[:] = tow_s
        return tow_s, t_rel, flag  # no wrap, no packet late
    k = np.int64(0)
    prev = -1
    runmax = -np.inf
    for i in range(n):
        if flag[i]:
            t_rel[i] = 0.0
            continue
        if prev >= 0:
            k -= np.int64(np.rint((tow_s[i] - tow_s[prev]) / 604800.0))
        t = tow_s[i] + np.float64(k * 604800)
        t_rel[i] = t
        if prev >= 0 and t < runmax:
            flag[i] = 2
        if t > runmax:
            runmax = t
        prev = i
    return tow_s, t_rel, flag
