"""Rows of the arrays of an uncompressed ``.npz`` read in place, and such a file written by parts.

``np.load`` reads a whole member of an ``.npz`` at once. The pipeline's shot product holds ten
arrays of one row per laser shot (about 90 bytes a shot); :class:`NpzRows` reads rows
``[a, b)`` of a member stored without compression (``np.savez``) by a seek into the zip
file, so a stage can walk a survey of any length in bounded memory. A compressed member is
read whole once (files of older versions) and then sliced.

:class:`NpzPartsWriter` writes such a file from parts: every member's rows are appended to a
spill file next to the target as they come, and :meth:`NpzPartsWriter.close` copies them into
one stored ``.npz`` that ``np.load`` (and :class:`NpzRows`) read, block by block.
"""

from __future__ import annotations

import shutil
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ValidationError

__all__ = ["NpzPartsWriter", "NpzRows"]

_LOCAL_HEADER = struct.Struct("<4sHHHHHIIIHH")  # zip local file header (30 bytes)
_COPY = 1 << 22  # bytes copied at a time
_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


class NpzRows:
    """Row-wise access to the members of an ``.npz`` file.

    Parameters
    ----------
    path : path
        The ``.npz`` file.

    Attributes
    ----------
    names : list of str
        Members (without ``.npy``).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh: Any = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        self._meta: dict[str, tuple[int, np.dtype, tuple[int, ...]]] = {}
        self._whole: dict[str, np.ndarray] = {}
        try:
            with zipfile.ZipFile(self._fh) as zf:
                infos = zf.infolist()
            for info in infos:
                name = info.filename.removesuffix(".npy")
                if info.compress_type != zipfile.ZIP_STORED:
                    self._meta[name] = (-1, np.dtype("V1"), ())
                    continue
                self._fh.seek(info.header_offset)
                head = _LOCAL_HEADER.unpack(self._fh.read(_LOCAL_HEADER.size))
                if head[0] != b"PK\x03\x04":
                    raise ValidationError(f"{self.path}: member {info.filename}: bad zip header")
                self._fh.seek(info.header_offset + _LOCAL_HEADER.size + head[9] + head[10])
                version = np.lib.format.read_magic(self._fh)
                read_header = _HEADER_READERS.get(version)
                if read_header is None:  # a later .npy version: read whole by numpy
                    self._meta[name] = (-1, np.dtype("V1"), ())
                    continue
                shape, fortran, dtype = read_header(self._fh, max_header_size=1 << 20)
                if fortran and len(shape) > 1 or dtype.hasobject:
                    self._meta[name] = (-1, dtype, shape)  # read whole: rows are not contiguous
                    continue
                self._meta[name] = (self._fh.tell(), dtype, tuple(shape))
        except BaseException:
            self._fh.close()
            raise
        self.names = list(self._meta)

    def __enter__(self) -> NpzRows:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._fh.close()
        self._whole.clear()

    def shape(self, name: str) -> tuple[int, ...]:
        """The member's shape (read whole first when it is compressed)."""
        off, _, shape = self._meta[name]
        return shape if off >= 0 else self._load(name).shape

    def _load(self, name: str) -> np.ndarray:
        if name not in self._whole:
            with np.load(self.path, allow_pickle=False) as z:
                self._whole[name] = z[name]
        return self._whole[name]

    def read(self, name: str, a: int = 0, b: int | None = None) -> np.ndarray:
        """Rows ``[a, b)`` of member ``name`` (all rows by default), a new array."""
        off, dtype, shape = self._meta[name]
        if off < 0:
            whole = self._load(name)
            return np.array(whole if whole.ndim == 0 else whole[a:b])
        if not shape:  # a scalar member
            out0 = np.empty((), dtype=dtype)
            self._fh.seek(off)
            self._fh.readinto(out0.reshape(-1).view(np.uint8).data)
            return out0
        n = shape[0]
        b = n if b is None else min(b, n)
        a = min(max(a, 0), b)
        row = dtype.itemsize * int(np.prod(shape[1:], dtype=np.int64))
        out = np.empty((b - a, *shape[1:]), dtype=dtype)
        self._fh.seek(off + a * row)
        got = self._fh.readinto(out.reshape(-1).view(np.uint8).data)
        if got != (b - a) * row:
            raise ValidationError(
                f"{self.path}: member {name} cut short (rows {a}-{b}: {got} of"
                f" {(b - a) * row} bytes)"
            )
        return out


class NpzPartsWriter:
    """Write an uncompressed ``.npz`` whose members arrive in parts of rows.

    ``add(name, part)`` appends rows to member ``name`` (kept in a spill file beside ``path``);
    ``set(name, array)`` gives a small member whole; :meth:`close` writes ``path`` with the
    members in the order they were first given and removes the spill files. Members of one
    name must keep one dtype and trailing shape.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._spill = self.path.with_name(self.path.name + ".parts")
        shutil.rmtree(self._spill, ignore_errors=True)
        self._spill.mkdir(parents=True)
        self._members: dict[str, Any] = {}  # name -> [file, dtype, trailing shape, rows] or array

    def set(self, name: str, array: Any) -> None:
        self._members[name] = np.asarray(array)

    def add(self, name: str, part: np.ndarray) -> None:
        part = np.ascontiguousarray(part)
        m = self._members.get(name)
        if m is None:
            fh = open(self._spill / f"{len(self._members)}.bin", "wb")  # noqa: SIM115
            m = self._members[name] = [fh, part.dtype, part.shape[1:], 0]
        if part.dtype != m[1] or part.shape[1:] != m[2]:
            raise ValidationError(
                f"{name}: part of {part.dtype}{part.shape[1:]}, expected {m[1]}{m[2]}"
            )
        m[0].write(part.reshape(-1).view(np.uint8).data)
        m[3] += part.shape[0]

    def rows(self, name: str, a: int, b: int) -> np.ndarray:
        """Rows ``[a, b)`` of a member given so far by parts (read back from its spill file)."""
        fh, dtype, trail, n = self._members[name]
        fh.flush()
        a, b = min(max(a, 0), n), min(b, n)
        row = dtype.itemsize * int(np.prod(trail, dtype=np.int64))
        out = np.fromfile(fh.name, dtype=dtype, count=(b - a) * row // dtype.itemsize,
                          offset=a * row)  # fmt: skip
        return out.reshape((b - a, *trail))

    def n_rows(self, name: str) -> int:
        """Rows given so far by parts of member ``name`` (0 when none)."""
        m = self._members.get(name)
        return 0 if m is None or isinstance(m, np.ndarray) else int(m[3])

    def close(self) -> Path:
        """Write ``path`` from the parts and remove the spill files."""
        try:
            with zipfile.ZipFile(self.path, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
                for name, m in self._members.items():
                    if isinstance(m, np.ndarray):
                        with zf.open(name + ".npy", "w", force_zip64=True) as out:
                            np.lib.format.write_array(out, m, allow_pickle=False)
                        continue
                    fh, dtype, trail, rows = m
                    fh.close()
                    hdr = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                           "shape": (rows, *trail)}  # fmt: skip
                    with zf.open(name + ".npy", "w", force_zip64=True) as out:
                        np.lib.format.write_array_header_2_0(out, hdr)
                        with open(fh.name, "rb") as src:
                            shutil.copyfileobj(src, out, _COPY)
        finally:
            self.discard()
        return self.path

    def discard(self) -> None:
        """Close and remove the spill files (the target is left as it is)."""
        for m in self._members.values():
            if not isinstance(m, np.ndarray):
                m[0].close()
        shutil.rmtree(self._spill, ignore_errors=True)
