"""Fast writer of numeric CSV tables: compiled formatting, gzip compressed in parallel.

:func:`format_csv` turns a mapping column name -> (array, format) into the CSV rows, exactly as
Python's ``%`` operator would format each value (``"%d"`` or ``"%.<N>f"``: correctly rounded,
ties to even, ``nan``, ``inf``, ``-0.0000``), in a compiled loop instead of one Python call per
value. :func:`write_csv_gz` writes such a table in blocks of rows, each block formatted and
deflated in a thread pool (numba and zlib release the GIL) and written as one gzip member (a
gzip file may hold several members, RFC 1952 2.2; every gzip reader concatenates them). The
bytes depend only on the table, the block size and the compression level, never on the number
of threads.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
import numpy as np

from mobilemap.io.atomic import atomic_write

__all__ = ["Column", "format_csv", "gzip_member", "write_csv_gz"]

#: A column: its values (N,) and a format, ``"%d"`` (integers), ``"%.<N>f"`` (N decimals) or
#: ``"%s"`` (strings without comma, quote or line break).
Column = tuple[np.ndarray, str]

_FIXED = re.compile(r"%\.(\d+)f")
_MAX_DEC = 15  # 10**15 is exact in float64 and the scaled value fits an int64 up to ~9e3


@numba.njit(cache=True, nogil=True, inline="always")
def _put_uint(buf, pos, k, width):  # noqa: ANN001
    """Write the decimal digits of ``k`` >= 0 at ``pos``, at least ``width`` digits."""
    nd = 1
    t = k
    while t >= 10:
        t //= 10
        nd += 1
    if nd < width:
        nd = width
    for j in range(nd - 1, -1, -1):
        buf[pos + j] = 48 + k % 10
        k //= 10
    return pos + nd


@numba.njit(cache=True, nogil=True, inline="always")
def _two_prod(a, b):  # noqa: ANN001
    """p, e with p = fl(a * b) and p + e = a * b exactly (Dekker's split, no FMA needed)."""
    p = a * b
    c = 134217729.0 * a  # 2**27 + 1
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e


@numba.njit(cache=True, nogil=True)
def _put_fixed(buf, pos, v, dec, scale, iscale):  # noqa: ANN001
    """``"%.<dec>f" % v`` at ``pos``: round(|v| * 10**dec) to the nearest integer, ties to even,
    from the exact product (two-product: p + e), so the digits are those of the exact binary
    value, as printf gives them."""
    if np.isnan(v):
        buf[pos] = 110  # n
        buf[pos + 1] = 97  # a
        buf[pos + 2] = 110
        return pos + 3
    neg = v < 0.0 or (v == 0.0 and np.signbit(v))
    a = -v if neg else v
    if neg:
        buf[pos] = 45  # -
        pos += 1
    if np.isinf(a):
        buf[pos] = 105  # i
        buf[pos + 1] = 110  # n
        buf[pos + 2] = 102  # f
        return pos + 3
    p, e = _two_prod(a, scale)
    if p >= 9007199254740992.0:
        # p >= 2**53 is an even integer and e a float: rint rounds it exactly, ties to even
        k = np.int64(p) + np.int64(np.rint(e))
    else:
        fl = np.floor(p)
        f = p - fl  # exact
        k = np.int64(fl) - 1
        # the number of thresholds j + 0.5 (j = -1, 0, 1) the exact remainder f + e exceeds
        # (|e| <= 1/2 here); each f - t is exact, and a rounded sum of two floats has the sign
        # of their exact sum
        for t in (-0.5, 0.5, 1.5):
            s = (f - t) + e
            if s > 0.0:
                k += 1
            else:
                if s == 0.0 and k % 2 == 1:  # a tie: to the even neighbour
                    k += 1
                break
    ip = k // iscale
    pos = _put_uint(buf, pos, ip, 1)
    if dec > 0:
        buf[pos] = 46  # .
        pos = _put_uint(buf, pos + 1, k - ip * iscale, dec)
    return pos


@numba.njit(cache=True, nogil=True)
def _format_rows(ints, floats, kind, idx, dec, scale_f, scale_i, labels, lab_off, buf):  # noqa: ANN001
    """Rows of the table into ``buf``; returns the number of bytes written.

    Column c is ``ints[idx[c]]`` (kind 0) or ``floats[idx[c]]`` with ``dec[c]`` decimals
    (kind 1; ``scale_f[c]``, ``scale_i[c]``: 10**dec[c] as float and as integer), or the label
    ``ints[idx[c]]`` + ``dec[c]`` (kind 2: bytes ``labels[lab_off[j]:lab_off[j + 1]]``).
    """
    ncol = kind.size
    n = ints.shape[1] if ints.shape[0] else floats.shape[1]
    pos = 0
    for i in range(n):
        for c in range(ncol):
            if c:
                buf[pos] = 44  # ,
                pos += 1
            if kind[c] == 2:
                j = ints[idx[c], i] + dec[c]
                for b in range(lab_off[j], lab_off[j + 1]):
                    buf[pos] = labels[b]
                    pos += 1
            elif kind[c] == 0:
                k = ints[idx[c], i]
                if k < 0:
                    buf[pos] = 45
                    pos += 1
                    k = -k
                pos = _put_uint(buf, pos, k, 1)
            else:
                pos = _put_fixed(buf, pos, floats[idx[c], i], dec[c], scale_f[c], scale_i[c])
        buf[pos] = 10  # \n
        pos += 1
    return pos


def _parse(fmt: str) -> tuple[int, int]:
    """(kind, decimals) of a column format."""
    if fmt == "%d":
        return 0, 0
    if fmt == "%s":
        return 2, 0
    m = _FIXED.fullmatch(fmt)
    if m is None or int(m.group(1)) > _MAX_DEC:
        raise ValueError(
            f"column format {fmt!r}: expected '%d', '%s' or '%.Nf' with N <= {_MAX_DEC}"
        )
    return 1, int(m.group(1))


def format_csv(columns: Mapping[str, Column]) -> bytes:
    """The CSV rows (no header) of ``columns``, name -> (values (N,), format), in their order.

    Formats: ``"%d"`` (integer or boolean values, as int64), ``"%.<N>f"`` (float64, N <= 15
    decimals, each value at most 9.2e18 / 10**N in magnitude) or ``"%s"`` (strings without
    comma, quote or line break); every value is formatted as ``fmt % value`` would. Rows end
    with ``\\n``.

    Raises
    ------
    ValueError
        An unknown format, columns of unequal lengths, or a value too large for its format.
    """
    specs = [(np.asarray(a), *_parse(f)) for a, f in columns.values()]
    if not specs:
        return b""
    n = specs[0][0].shape[0]
    for (a, _, _), name in zip(specs, columns, strict=True):
        if a.shape != (n,):
            raise ValueError(f"column {name!r} has shape {a.shape}, expected ({n},)")
    # a string column: the codes of its distinct labels (kind 2), its first label's index in dec
    label_list: list[bytes] = []
    for c, ((a, k, _), name) in enumerate(zip(specs, columns, strict=True)):
        if k == 2:
            uniq, codes = np.unique(a.astype(str), return_inverse=True)
            enc = [str(u).encode() for u in uniq]
            if any(set(e) & {44, 34, 10, 13} for e in enc):
                raise ValueError(f"column {name!r} holds a comma, a quote or a line break")
            specs[c] = (codes.reshape(n), 2, len(label_list))
            label_list += enc
    ints = [a.astype(np.int64) for a, k, _ in specs if k != 1]
    flts = [a.astype(np.float64) for a, k, _ in specs if k == 1]
    kind = np.array([k for _, k, _ in specs], dtype=np.int64)
    dec = np.array([d for _, _, d in specs], dtype=np.int64)
    idx = np.zeros(kind.size, dtype=np.int64)
    idx[kind != 1] = np.arange(len(ints))
    idx[kind == 1] = np.arange(len(flts))
    labels = (
        np.frombuffer(b"".join(label_list), dtype=np.uint8) if label_list else np.zeros(0, np.uint8)
    )
    lab_off = np.cumsum([0] + [len(e) for e in label_list]).astype(np.int64)
    lab_width = max((len(e) for e in label_list), default=0)
    if any(a.size and a.min() == np.iinfo(np.int64).min for a in ints):
        raise ValueError("an integer column holds -2**63, which has no positive counterpart")
    i2 = np.stack(ints) if ints else np.zeros((0, n), dtype=np.int64)
    f2 = np.stack(flts) if flts else np.zeros((0, n))
    if f2.size:
        big = np.abs(f2[np.isfinite(f2)]).max(initial=0.0)
        lim = 9.2e18 / 10.0 ** dec[kind == 1].max()
        if big >= lim:
            raise ValueError(f"a value of {big:g} is too large for {dec[kind == 1].max()} decimals")
    # widest field: sign, 19 integer digits, point and decimals; one comma or newline each
    width = int(np.sum(np.where(kind == 0, 21, np.where(kind == 2, lab_width + 1, 22 + dec))))
    buf = np.empty(n * width, dtype=np.uint8)
    scale_i = np.array(
        [10 ** int(d) if k == 1 else 1 for d, k in zip(dec, kind, strict=True)], dtype=np.int64
    )
    m = _format_rows(
        i2, f2, kind, idx, dec, scale_i.astype(np.float64), scale_i, labels, lab_off, buf
    )
    return buf[:m].tobytes()


def gzip_member(data: bytes, level: int) -> bytes:
    """``data`` as one gzip member (RFC 1952) without name and with mtime 0: reproducible."""
    c = zlib.compressobj(level, zlib.DEFLATED, -15)
    body = c.compress(data) + c.flush()
    head = b"\x1f\x8b\x08\x00\x00\x00\x00\x00\x00\xff"  # no flags, mtime 0, unknown OS
    tail = (zlib.crc32(data) & 0xFFFFFFFF).to_bytes(4, "little") + (
        len(data) & 0xFFFFFFFF
    ).to_bytes(4, "little")
    return head + body + tail


def write_csv_gz(
    path: str | Path,
    header: str,
    blocks: Iterable[Callable[[], Mapping[str, Column]]],
    *,
    level: int = 3,
    workers: int = 2,
) -> None:
    """Write a gzip-compressed CSV table: the header line, then one gzip member per block.

    Parameters
    ----------
    path : path of the ``.csv.gz`` file (written atomically).
    header : the header line, without its newline.
    blocks : callables each returning the columns of one block of rows (see
        :func:`format_csv`), named as the header; they are called in the pool, at most
        ``2 * workers`` ahead of the writing (bounded memory), so they should release the GIL
        where they can.
    level : zlib compression level (1-9).
    workers : threads; the bytes do not depend on it.
    """
    pending = []
    names = header.split(",")

    def job(make: Callable[[], Mapping[str, Column]]) -> bytes:
        cols = make()
        if list(cols) != names:
            raise ValueError(f"a block has the columns {list(cols)}, the header {names}")
        return gzip_member(format_csv(cols), level)

    with (
        atomic_write(Path(path), "wb") as f,
        ThreadPoolExecutor(max_workers=max(1, int(workers))) as pool,
    ):
        f.write(gzip_member((header + "\n").encode("ascii"), level))
        for make in blocks:
            pending.append(pool.submit(job, make))
            if len(pending) > 2 * workers:
                f.write(pending.pop(0).result())
        for fut in pending:
            f.write(fut.result())
