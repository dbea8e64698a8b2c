"""Declarative binary layouts: a table of fields -> a numpy structured dtype -> vectorised decoding.

A binary record (a packet payload, a scanner record, a file header) is described once, as data, by a
:class:`FieldTable` of :class:`BinField` rows (name, numpy type code, scale, unit, description,
optional offset and sub-array shape). The table gives the numpy structured dtype of the record;
:meth:`FieldTable.decode` turns many records at once (one ``np.frombuffer`` over their concatenated
bytes) into scaled float arrays, and :meth:`FieldTable.encode` does the inverse with rounding to the
nearest count and clipping (or wrapping, for angles) to the type's range. Adding a packet or a
record variant is adding a table; no per-record Python code is involved.

Example
-------
>>> t = FieldTable("demo", (BinField("roll", ">i2", 2 * np.pi / 2**16, "rad"),
...                         BinField("tow", ">u4", 1e-3, "s")))
>>> t.itemsize
6
>>> vals = t.decode(bytes([0x40, 0x00, 0, 0, 0x03, 0xE8]))
>>> float(vals["roll"][0]), float(vals["tow"][0])
(1.5707963267948966, 1.0)
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from mobilemap.errors import ParseError


class ClippingWarning(UserWarning):
    """Values outside a binary field's range were clipped when encoding."""


@dataclass(frozen=True)
class BinField:
    """One field of a binary record.

    Parameters
    ----------
    name : str
        Field name (the key of the decoded mapping).
    code : str
        Numpy type code with byte order, e.g. ``">i2"``, ``"<f4"``, ``"u1"``, ``"S8"``.
    scale : float or None
        Physical value = raw count * ``scale``. ``None`` keeps the raw value (integers stay
        integers, floats are only widened to float64, byte strings stay bytes).
    unit : str
        Unit of the scaled value, for documentation.
    description : str
        What the field holds.
    offset : int or None
        Byte offset in the record; ``None`` places the field right after the previous one.
    shape : tuple of int
        Sub-array shape (``(3,)`` for an RGB triple); ``()`` for a scalar.
    wrap : bool
        Encoding wraps out-of-range counts modulo the type range instead of clipping them
        (for angles: +pi and -pi are the same attitude).
    """

    name: str
    code: str
    scale: float | None = None
    unit: str = ""
    description: str = ""
    offset: int | None = None
    shape: tuple[int, ...] = ()
    wrap: bool = False

    @property
    def np_dtype(self) -> np.dtype[Any]:
        return np.dtype(self.code)

    @property
    def size(self) -> int:
        return int(self.np_dtype.itemsize * int(np.prod(self.shape, dtype=np.int64)))


@dataclass(frozen=True)
class FieldTable:
    """An ordered table of :class:`BinField` describing one fixed-size binary record.

    Parameters
    ----------
    name : str
        Record name, used in error messages (``"A1"``, ``"gx-record-36"``).
    fields : tuple of BinField
        The fields, in byte order. Offsets not given are assigned sequentially.
    itemsize : int or None
        Record size in bytes; bytes past the last field are reserved padding. ``None``: the end of
        the last field.

    Raises
    ------
    ValueError
        When fields overlap, a name repeats, or ``itemsize`` is smaller than the fields need.
    """

    name: str
    fields: tuple[BinField, ...]
    itemsize: int | None = None
    _offsets: tuple[int, ...] = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        offsets: list[int] = []
        pos = 0
        names: set[str] = set()
        for f in self.fields:
            if f.name in names:
                raise ValueError(f"table {self.name}: field name {f.name!r} repeated")
            names.add(f.name)
            off = pos if f.offset is None else f.offset
            if off < pos:
                raise ValueError(
                    f"table {self.name}: field {f.name!r} at byte {off} overlaps the previous"
                    f" field, which ends at byte {pos}"
                )
            offsets.append(off)
            pos = off + f.size
        if self.itemsize is None:
            object.__setattr__(self, "itemsize", pos)
        elif self.itemsize < pos:
            raise ValueError(
                f"table {self.name}: itemsize {self.itemsize} smaller than the {pos} bytes its"
                " fields need"
            )
        object.__setattr__(self, "_offsets", tuple(offsets))

    # -- layout -------------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Record size in bytes."""
        assert self.itemsize is not None
        return self.itemsize

    @property
    def offsets(self) -> dict[str, int]:
        """Byte offset of every field."""
        return {f.name: o for f, o in zip(self.fields, self._offsets, strict=True)}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def __getitem__(self, name: str) -> BinField:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"table {self.name} has no field {name!r}")

    def __contains__(self, name: object) -> bool:
        return any(f.name == name for f in self.fields)

    @property
    def dtype(self) -> np.dtype[Any]:
        """The numpy structured dtype of one record (with reserved padding)."""
        return np.dtype(
            {
                "names": [f.name for f in self.fields],
                "formats": [(f.code, f.shape) if f.shape else f.code for f in self.fields],
                "offsets": list(self._offsets),
                "itemsize": self.size,
            }
        )

    def with_byteorder(self, order: Literal["<", ">"]) -> FieldTable:
        """The same table with every multi-byte field in byte order ``order``."""
        fields = tuple(
            replace(f, code=np.dtype(f.code).newbyteorder(order).str)
            if np.dtype(f.code).itemsize > 1 and np.dtype(f.code).kind in "iuf"
            else f
            for f in self.fields
        )
        return FieldTable(self.name, fields, self.itemsize)

    def int_layout(self) -> dict[str, np.ndarray]:
        """The table as columns of numbers, for a compiled decoder reading fields from raw bytes.

        A numba kernel cannot take a structured dtype; it takes these arrays instead, so the
        kernel stays generic and the layout stays declared once, in the table.

        Returns
        -------
        dict of str to ndarray, each of shape (F,), in field order
            ``offset`` (int64, bytes from the record start), ``nbytes`` (int64: 1, 2, 4 or 8),
            ``signed`` (bool), ``big_endian`` (bool), ``scale`` (float64, NaN for raw fields).

        Raises
        ------
        ValueError
            When a field is not a scalar integer (8-byte fields must be signed).
        """
        for f in self.fields:
            dt = f.np_dtype
            if f.shape or dt.kind not in "iu" or dt.itemsize not in (1, 2, 4, 8):
                raise ValueError(
                    f"table {self.name}: field {f.name!r} ({f.code}{f.shape or ''}) is not a"
                    " scalar integer of 1, 2, 4 or 8 bytes"
                )
            if dt.itemsize == 8 and dt.kind == "u":
                raise ValueError(f"table {self.name}: field {f.name!r}: u8 is not supported")
        dts = [f.np_dtype for f in self.fields]
        return {
            "offset": np.array(self._offsets, dtype=np.int64),
            "nbytes": np.array([d.itemsize for d in dts], dtype=np.int64),
            "signed": np.array([d.kind == "i" for d in dts], dtype=bool),
            # dtype.str spells the byte order explicitly ("<i2", ">i2", "|u1")
            "big_endian": np.array([d.str[0] == ">" for d in dts], dtype=bool),
            "scale": np.array(
                [np.nan if f.scale is None else f.scale for f in self.fields], dtype=np.float64
            ),
        }

    def describe(self) -> str:
        """A Markdown table of the layout (offset, name, type, scale, unit, description)."""
        lines = [
            f"{self.name} ({self.size} bytes)",
            "",
            "| offset | name | type | scale | unit | description |",
            "|---|---|---|---|---|---|",
        ]
        for f, off in zip(self.fields, self._offsets, strict=True):
            code = f.code + (str(f.shape) if f.shape else "")
            scale = "raw" if f.scale is None else f"{f.scale:.10g}"
            lines.append(f"| {off} | {f.name} | {code} | {scale} | {f.unit} | {f.description} |")
        return "\n".join(lines)

    # -- decoding ------------------------------------------------------------------------------
    def frombuffer(
        self, data: bytes | bytearray | memoryview | np.ndarray, *, offset: int = 0, count: int = -1
    ) -> np.ndarray:
        """View ``count`` records of ``data`` from byte ``offset`` as a structured array (no copy).

        Raises
        ------
        ParseError
            When the byte count is not a whole number of records.
        """
        nbytes = (data.nbytes if isinstance(data, np.ndarray | memoryview) else len(data)) - offset
        if count < 0 and nbytes % self.size:
            raise ParseError(
                f"{self.name}: {nbytes} bytes is not a whole number of {self.size}-byte records",
                offset=offset,
            )
        if count >= 0 and count * self.size > nbytes:
            raise ParseError(
                f"{self.name}: {count} records need {count * self.size} bytes, found {nbytes}",
                offset=offset,
            )
        return np.frombuffer(data, dtype=self.dtype, count=count, offset=offset)

    def decode(
        self,
        data: bytes | bytearray | memoryview | np.ndarray,
        *,
        offset: int = 0,
        count: int = -1,
    ) -> dict[str, np.ndarray]:
        """Decode records from raw bytes; see :meth:`decode_records` for the result."""
        if isinstance(data, np.ndarray) and data.dtype == self.dtype:
            return self.decode_records(data)
        return self.decode_records(self.frombuffer(data, offset=offset, count=count))

    def decode_records(self, records: np.ndarray) -> dict[str, np.ndarray]:
        """Scale every field of a structured array of this table's dtype.

        Returns
        -------
        dict of str to ndarray
            ``name -> array of shape (N, *shape)``: float64 ``raw * scale`` for scaled fields,
            native-endian raw values otherwise.
        """
        out: dict[str, np.ndarray] = {}
        for f in self.fields:
            raw = records[f.name]
            if f.scale is not None:
                out[f.name] = raw.astype(np.float64) * f.scale
            elif raw.dtype.kind in "iuf":
                out[f.name] = raw.astype(raw.dtype.newbyteorder("="))
            else:
                out[f.name] = np.array(raw)
        return out

    # -- encoding ------------------------------------------------------------------------------
    def quantise(self, name: str, values: Any) -> tuple[np.ndarray, int]:
        """Physical values of field ``name`` -> raw counts of its type.

        Scaled fields are divided by the scale and rounded to the nearest count; integer counts
        outside the type range are wrapped (``wrap=True``) or clipped.

        Returns
        -------
        raw : ndarray
            Raw values, in the field's dtype.
        n_clipped : int
            How many values were clipped.
        """
        f = self[name]
        dt = f.np_dtype
        if dt.kind in "SUV":
            return np.asarray(values, dtype=dt), 0
        arr = np.asarray(
            values, dtype=np.float64 if (f.scale is not None or dt.kind == "f") else None
        )
        if f.scale is not None:
            arr = np.rint(arr / f.scale)
        if dt.kind == "f":
            return arr.astype(dt), 0
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise ValueError(f"{self.name}.{name}: non-finite value cannot be encoded as {dt}")
        info = np.iinfo(dt)
        if f.wrap:
            span = float(info.max) - float(info.min) + 1.0
            wrapped = np.mod(arr.astype(np.float64) - info.min, span) + info.min
            return wrapped.astype(dt), 0
        lo, hi = info.min, info.max
        too_big = arr > hi
        too_small = arr < lo
        n_clipped = int(np.count_nonzero(too_big) + np.count_nonzero(too_small))
        if n_clipped:
            arr = np.clip(arr, lo, hi)
        return np.asarray(arr).astype(dt), n_clipped

    def encode(
        self, values: Mapping[str, Any], n: int | None = None, *, warn: bool = True
    ) -> tuple[np.ndarray, dict[str, int]]:
        """Physical values -> a structured array of raw records of this table's dtype.

        Parameters
        ----------
        values : mapping of str to array_like
            ``name -> values of shape (N, *shape)``; fields not given are written as zeros.
        n : int, optional
            Number of records (default: the length of the first value).
        warn : bool
            Emit a :class:`ClippingWarning` when values were clipped.

        Returns
        -------
        records : ndarray of shape (N,)
            Structured array, ``records.tobytes()`` is the binary image.
        clipped : dict of str to int
            Number of clipped values per field (only fields with clipping).
        """
        unknown = set(values) - set(self.names)
        if unknown:
            raise KeyError(f"table {self.name} has no field(s) {sorted(unknown)}")
        if n is None:
            n = len(np.asarray(next(iter(values.values())))) if values else 0
        rec = np.zeros(n, dtype=self.dtype)
        clipped: dict[str, int] = {}
        for name, val in values.items():
            raw, nc = self.quantise(name, val)
            rec[name] = raw
            if nc:
                clipped[name] = nc
        if clipped and warn:
            detail = ", ".join(f"{k}: {v}" for k, v in clipped.items())
            warnings.warn(
                f"{self.name}: values outside the field range were clipped ({detail})",
                ClippingWarning,
                stacklevel=2,
            )
        return rec, clipped


def find_all(buf: np.ndarray, pattern: bytes, *, chunk: int = 1 << 23) -> np.ndarray:
    """Start offsets of every (possibly overlapping) occurrence of ``pattern`` in ``buf``.

    Vectorised, in chunks of ``chunk`` bytes so the boolean temporaries stay small.

    Parameters
    ----------
    buf : ndarray of uint8, shape (size,)
    pattern : bytes
        At least one byte.

    Returns
    -------
    ndarray of int64
        Sorted offsets.
    """
    m = len(pattern)
    if m == 0:
        raise ValueError("empty pattern")
    size = buf.size
    last = size - m + 1  # candidate starts are 0 .. last-1
    if last <= 0:
        return np.zeros(0, dtype=np.int64)
    pat = np.frombuffer(pattern, dtype=np.uint8)
    out: list[np.ndarray] = []
    for a in range(0, last, chunk):
        b = min(a + chunk, last)
        hit = buf[a:b] == pat[0]
        for j in range(1, m):
            hit &= buf[a + j : b + j] == pat[j]
        out.append(np.flatnonzero(hit).astype(np.int64) + a)
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def report_events(
    report: Any,
    offsets: np.ndarray,
    reasons: np.ndarray,
    reason_names: tuple[str, ...],
    make_error: Any,
    counts: np.ndarray | None = None,
) -> None:
    """Hand rejections found by a vectorised scan to a :class:`~mobilemap.io.report.ReadReport`.

    Events are reported in file order, so under ``on_error="raise"`` the first problem in the file
    is the one raised. The first ``MAX_KEPT_ISSUES`` events are reported one by one (each with its
    own message and offset); the rest are counted in one call per reason, so that a pathological
    file (millions of false preambles) costs no per-event Python.

    Parameters
    ----------
    report : ReadReport
    offsets : ndarray of int, shape (E,)
        Byte offset of every event.
    reasons : ndarray of int, shape (E,)
        Index into ``reason_names``.
    reason_names : tuple of str
    make_error : callable ``(reason_name, event_index) -> ParseError``
    counts : ndarray of int, shape (E,), optional
        Rejections each event stands for (default 1).
    """
    from mobilemap.io.report import MAX_KEPT_ISSUES

    if offsets.size == 0:
        return
    order = np.argsort(offsets, kind="stable")
    cnt = np.ones(offsets.size, dtype=np.int64) if counts is None else np.asarray(counts)
    head, tail = order[:MAX_KEPT_ISSUES], order[MAX_KEPT_ISSUES:]
    for i in head:
        name = reason_names[int(reasons[i])]
        report.reject(name, make_error(name, int(i)), n=int(cnt[i]))
    if tail.size:
        for r in np.unique(reasons[tail]):
            sel = tail[reasons[tail] == r]
            name = reason_names[int(r)]
            report.reject(name, make_error(name, int(sel[0])), n=int(cnt[sel].sum()))


def gather(buf: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """Copy ``size`` bytes from each offset of ``starts`` into one contiguous (N, size) array.

    The result is ready for ``np.frombuffer(out, dtype)``: one decoding call for all records.
    """
    starts = np.asarray(starts, dtype=np.int64)
    if starts.size == 0 or size == 0:
        return np.zeros((starts.size, size), dtype=np.uint8)
    if starts.min() < 0 or starts.max() + size > buf.size:
        raise IndexError("gather: a record extends past the buffer")
    win = np.lib.stride_tricks.sliding_window_view(buf, size)
    return np.ascontiguousarray(win[starts])
