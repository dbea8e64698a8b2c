"""Arrival logs of a project: the laptop's stamp of every packet or sentence of a raw log.

``raw/ahrs_arrival.csv`` (AHRS packets) and ``raw/rtk_arrival.csv`` (the RTK receiver's NMEA
sentences): a CSV with a header naming at least ``byte_offset`` (of the packet's first byte, or
the sentence's ``$``, in the raw log) and ``t_pc_s`` (laptop clock, s), one row per packet or
sentence (``packet_index`` / ``sentence_index`` columns are allowed and ignored). The pipeline
joins the rows to the raw log's records on the byte offset.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from mobilemap.errors import ParseError

__all__ = ["read_arrival_csv"]


def read_arrival_csv(path: str | Path, *, what: str = "packet") -> tuple[np.ndarray, np.ndarray]:
    """An arrival log (``raw/ahrs_arrival.csv``, ``raw/rtk_arrival.csv``): offsets and stamps.

    Parameters
    ----------
    path : path
    what : str
        What a row stamps (``"packet"``, ``"sentence"``), for the messages.

    Returns
    -------
    byte_offset : ndarray of shape (N,), int64
        Offset of each logged record in its raw log, strictly increasing.
    t_pc_s : ndarray of shape (N,), s
        Its arrival stamp on the laptop clock.

    Raises
    ------
    ParseError
        Not ASCII, no header or a header without ``byte_offset`` and ``t_pc_s``, a row with the
        wrong number of fields or a field that is not a number, a byte offset that is negative,
        not an integer or not increasing, a stamp that is not finite (with the line).
    """
    p = Path(path)
    try:
        text = p.read_bytes().decode("ascii")
    except UnicodeDecodeError as exc:
        raise ParseError(
            f"non-ASCII byte {exc.object[exc.start : exc.start + 1]!r}; expected a CSV of"
            f" {what} arrival stamps",
            source=str(p),
            offset=exc.start,
        ) from None
    lines = text.splitlines()
    expected = f"expected a header line with byte_offset and t_pc_s ({what}_index optional)"
    if not lines or not lines[0].strip():
        raise ParseError(f"empty first line; {expected}", source=str(p), line=1)
    header = [c.strip() for c in lines[0].split(",")]
    missing = [c for c in ("byte_offset", "t_pc_s") if c not in header]
    if missing:
        raise ParseError(
            f"header {header} lacks columns {missing}; {expected}", source=str(p), line=1
        )
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if i > 0 and ln.strip()]
    ncol = len(header)
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0)
    line_no = np.array([i for i, _ in rows], dtype=np.int64)
    try:
        data = np.loadtxt(
            io.StringIO("\n".join(ln for _, ln in rows)),
            delimiter=",",
            ndmin=2,
            dtype=np.float64,
        )
        if data.shape[1] != ncol:
            raise ValueError("column count")
    except ValueError:
        for i, ln in rows:  # the slow way, to say where
            parts = ln.split(",")
            if len(parts) != ncol:
                raise ParseError(
                    f"{len(parts)} fields in {ln[:60]!r}, expected {ncol} ({', '.join(header)})",
                    source=str(p),
                    line=i,
                ) from None
            for name, v in zip(header, parts, strict=True):
                try:
                    float(v)
                except ValueError:
                    raise ParseError(
                        f"{name} {v.strip()!r} is not a number", source=str(p), line=i
                    ) from None
        raise  # pragma: no cover - loadtxt and float() disagree
    off_f = data[:, header.index("byte_offset")]
    t_pc = data[:, header.index("t_pc_s")]
    bad = ~np.isfinite(off_f) | (off_f < 0) | (off_f != np.round(off_f))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ParseError(
            f"byte_offset {off_f[k]!r}, expected a non-negative integer",
            source=str(p),
            line=int(line_no[k]),
        )
    if not np.all(np.isfinite(t_pc)):
        k = int(np.flatnonzero(~np.isfinite(t_pc))[0])
        raise ParseError(f"t_pc_s {t_pc[k]!r} is not finite", source=str(p), line=int(line_no[k]))
    off = off_f.astype(np.int64)
    dec = np.flatnonzero(np.diff(off) <= 0)
    if dec.size:
        k = int(dec[0]) + 1
        raise ParseError(
            f"byte_offset {off[k]} after {off[k - 1]} (line {line_no[k - 1]}): expected one row"
            f" per {what} in log order, offsets increasing",
            source=str(p),
            line=int(line_no[k]),
        )
    return off, t_pc
