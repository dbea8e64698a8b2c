"""Atomic product writes: a temporary file in the destination's folder, then ``os.replace``.

A reader never sees a half-written product: a process killed at any moment (even by SIGKILL)
leaves the previous file or none, plus at most a stray ``.<name>.<random>.tmp`` that the next
write of the same product does not need and that :func:`remove_stale_temporaries` clears.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "atomic_path",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "commit",
    "discard",
    "remove_stale_temporaries",
    "temporary_for",
]

_TMP_SUFFIX = ".tmp"
# mkstemp makes 0600 files; a product gets the mode an ordinary open() would give it
_UMASK = os.umask(0)
os.umask(_UMASK)
_MODE = 0o666 & ~_UMASK


def temporary_for(path: str | Path) -> Path:
    """A new empty temporary file in the folder of ``path`` (for writers kept open a while)."""
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, _MODE)
    finally:
        os.close(fd)
    return Path(name)


def commit(tmp: str | Path, path: str | Path) -> None:
    """Flush ``tmp`` to the disk, then rename it onto ``path`` (one atomic step)."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def discard(tmp: str | Path) -> None:
    """Remove a temporary file that will not be committed (no error if it is gone)."""
    with contextlib.suppress(OSError):
        Path(tmp).unlink()


@contextlib.contextmanager
def atomic_path(path: str | Path, *, keep_suffix: bool = False) -> Iterator[Path]:
    """A temporary path next to ``path``, renamed onto ``path`` when the block succeeds.

    For writers that want a file name rather than a file object (laspy, numpy, plyfile).

    Parameters
    ----------
    path : str or Path
        The final product.
    keep_suffix : bool
        Give the temporary file the product's suffix too (for libraries that choose their
        encoding from it, e.g. ``.laz``); the name then ends ``.tmp<suffix>``.

    Yields
    ------
    Path
        Where to write. On an exception it is removed and ``path`` is left untouched.
    """
    path = Path(path)
    tmp = temporary_for(path)
    target = tmp.with_name(tmp.name + path.suffix) if keep_suffix else tmp
    if keep_suffix:
        tmp.rename(target)
    try:
        yield target
        commit(target, path)
    except BaseException:
        discard(target)
        raise


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", **open_kw: Any) -> Iterator[IO[Any]]:
    """``open(path, mode)`` that writes a temporary file and renames it on success.

    Parameters
    ----------
    path : str or Path
    mode : {"w", "wb"}
    **open_kw
        Passed to :func:`open` (``encoding``, ``newline``).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode, **open_kw) as fh:
        yield fh


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | Path, text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_write(path, "w", encoding=encoding, newline="") as fh:
        fh.write(text)


def remove_stale_temporaries(folder: str | Path) -> int:
    """Delete the temporaries an interrupted write left in ``folder``; returns how many."""
    n = 0
    for p in Path(folder).glob(f".*{_TMP_SUFFIX}*"):
        if p.is_file():
            with contextlib.suppress(OSError):
                p.unlink()
                n += 1
    return n
