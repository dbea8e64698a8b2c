"""What every reader reports: records read, rejected by reason, bytes skipped, and the policy."""

from __future__ import annotations

import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, Literal, TypeVar

from mobilemap.errors import ParseError

OnError = Literal["raise", "warn", "skip"]
ON_ERROR_CHOICES: tuple[str, ...] = ("raise", "warn", "skip")
T = TypeVar("T")

#: How many rejection messages a report keeps verbatim (counts are always complete).
MAX_KEPT_ISSUES = 50


class ReadWarning(UserWarning):
    """Warning emitted for a rejected record under ``on_error="warn"``."""


def check_on_error(on_error: str) -> OnError:
    if on_error not in ON_ERROR_CHOICES:
        raise ValueError(f"on_error must be one of {ON_ERROR_CHOICES}, got {on_error!r}")
    return on_error  # type: ignore[return-value]


@dataclass
class ReadReport:
    """Counts of what a reader read and rejected.

    Attributes
    ----------
    source : str
        The file or stream read.
    format : str
        Short format name (``"nmea"``, ``"ubx"``, ``"ahrs440"``, ...).
    records : int
        Records accepted.
    rejected_by_reason : Counter
        Records rejected, keyed by a short reason (``"checksum"``, ``"truncated"``, ...).
    bytes_read : int
        Bytes consumed from the source.
    bytes_skipped : int
        Bytes that belonged to no accepted record (garbage, rejected records, gaps).
    by_type : Counter
        Accepted records per message type (``"GGA"``, ``"NAV-PVT"``, ``"A1"``).
    issues : list of str
        The first :data:`MAX_KEPT_ISSUES` rejection messages, with their location.
    """

    source: str
    format: str
    on_error: OnError = "raise"
    records: int = 0
    rejected_by_reason: Counter[str] = field(default_factory=Counter)
    bytes_read: int = 0
    bytes_skipped: int = 0
    by_type: Counter[str] = field(default_factory=Counter)
    issues: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def rejected(self) -> int:
        return int(sum(self.rejected_by_reason.values()))

    def accept(self, kind: str | None = None, n: int = 1) -> None:
        self.records += n
        if kind is not None:
            self.by_type[kind] += n

    def reject(self, reason: str, error: ParseError, n: int = 1) -> None:
        """Count a rejected record and apply the ``on_error`` policy.

        Under ``"raise"`` the error is raised; under ``"warn"`` a :class:`ReadWarning` is issued;
        under ``"skip"`` it is only counted.
        """
        if self.on_error == "raise":
            raise error
        self.rejected_by_reason[reason] += n
        if len(self.issues) < MAX_KEPT_ISSUES:
            self.issues.append(str(error))
        if self.on_error == "warn":
            warnings.warn(str(error), ReadWarning, stacklevel=3)

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.source,
            "format": self.format,
            "records": self.records,
            "rejected": self.rejected,
            "rejected_by_reason": dict(self.rejected_by_reason),
            "bytes_read": self.bytes_read,
            "bytes_skipped": self.bytes_skipped,
            "by_type": dict(self.by_type),
            "issues": list(self.issues),
            **self.extra,
        }

    def summary(self) -> str:
        rej = ", ".join(f"{k}={v}" for k, v in sorted(self.rejected_by_reason.items()))
        return (
            f"{self.source}: {self.format}, {self.records} records read, "
            f"{self.rejected} rejected" + (f" ({rej})" if rej else "")
        )


@dataclass(frozen=True)
class ReadResult(Generic[T]):
    """A reader's product: the data and the report of how it was read."""

    data: T
    report: ReadReport


def source_name(src: str | Path | Any) -> str:
    return str(src) if isinstance(src, str | Path) else getattr(src, "name", "<stream>")


def in_time_order(t: Any, *, strict: bool = False) -> Any:
    """Mask of the records to keep so that time never goes back, rejecting as few as possible.

    The kept records are a longest non-decreasing (``strict``: increasing) subsequence of
    ``t``, so one misplaced epoch costs itself alone, not every record after it (which is what
    "reject what is earlier than the latest time so far" does after one epoch from the future).
    Between equally long subsequences the one that keeps the earlier records wins (in
    ``10, 9, 11`` the 9 is rejected, as a reader going forward would).

    Parameters
    ----------
    t : array_like of shape (N,)
        Times; non-finite ones are never kept (the caller counts them under its own reason).
    strict : bool
        Require increasing time (no two records at one time).

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    import bisect

    import numpy as np

    t = np.asarray(t, dtype=np.float64)
    finite = np.isfinite(t)
    idx = np.flatnonzero(finite)
    keep = np.zeros(t.shape, dtype=bool)
    if idx.size == 0:
        return keep
    v = t[idx]
    d = np.diff(v)
    if np.all(d > 0) or (not strict and np.all(d >= 0)):
        keep[idx] = True
        return keep
    # patience sorting on the reversed, negated times (so that ties favour the earlier
    # records): tails[k] = smallest tail of an ordered subsequence of length k + 1
    find = bisect.bisect_left if strict else bisect.bisect_right
    tails: list[float] = []
    tail_at: list[int] = []
    w = -v[::-1]
    parent = np.full(w.size, -1, dtype=np.int64)
    for i, x in enumerate(w.tolist()):
        k = find(tails, x)
        if k == len(tails):
            tails.append(x)
            tail_at.append(i)
        else:
            tails[k] = x
            tail_at[k] = i
        parent[i] = tail_at[k - 1] if k else -1
    j = tail_at[-1]
    while j >= 0:
        keep[idx[w.size - 1 - j]] = True
        j = int(parent[j])
    return keep


def check_not_empty(size: int, source: str | Path, expected: str) -> None:
    """Raise :class:`~mobilemap.errors.EmptyFileError` for a file of 0 bytes.

    An empty file is never "0 records, 0 rejected": it is named, so that the error is not
    blamed later on another file read with it (the arrival stamps of an empty log).
    """
    if size == 0:
        from mobilemap.errors import EmptyFileError

        raise EmptyFileError(f"empty file (0 bytes), expected {expected}", source=source)
