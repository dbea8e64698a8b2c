"""``products/shots.npz`` by blocks of rows: read (:class:`ShotsFile`) and written in two
passes (:class:`ShotsWriter`) without holding every shot, for the run's bounded memory.

:func:`mobilemap.pipeline.products.open_shots` opens the first with the products' error for a
damaged file; both are re-exported by :mod:`mobilemap.pipeline.products`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ValidationError
from mobilemap.io.npz_rows import NpzPartsWriter, NpzRows
from mobilemap.records import ScanShots

__all__ = ["ShotsFile", "ShotsWriter"]


class ShotsFile:
    """``products/shots.npz`` read by blocks of rows (bounded memory), as the georeferencing
    chunks need them; :meth:`block` gives rows ``[a, b)`` as a :class:`ScanShots`."""

    def __init__(self, path: Path) -> None:
        self._rows = NpzRows(path)
        try:
            header = json.loads(str(self._rows.read("__header__")[()]))
            if not isinstance(header, dict) or header.get("container") != "ScanShots":
                raise ValidationError(f"{path}: not a saved ScanShots")
            self._attrs = header.get("attrs", {})
            self._fields = [f.name for f in ScanShots._array_fields() if f.name in self._rows.names]
            self._n = int(self._rows.shape("shot_id")[0])
        except BaseException:
            self._rows.close()
            raise

    def __len__(self) -> int:
        return self._n

    def block(self, a: int, b: int) -> ScanShots:
        """Rows ``[a, b)`` (clipped to the file)."""
        arrays: dict[str, Any] = {f: self._rows.read(f, a, b) for f in self._fields}
        return ScanShots(**arrays, **self._attrs)

    def column(self, name: str) -> Any:
        """One field, every row."""
        return self._rows.read(name)

    def close(self) -> None:
        self._rows.close()


class ShotsWriter:
    """``products/shots.npz`` written in two passes without holding the shots: :meth:`add` the
    decoded shots part by part (their times unknown yet), then :meth:`add_times` their times
    block by block in the same order (read back what they need with :meth:`rows`); the file
    replaces the product when the ``with`` block ends without error."""

    _LATER = ("t_gps_s", "sd_t_s")

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.stem}.partial-{os.getpid()}.npz")
        self._w: NpzPartsWriter | None = None
        self._fields = [f.name for f in ScanShots._array_fields() if f.name not in self._LATER]

    def __enter__(self) -> ShotsWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        try:
            if kind is None:
                if self._w is None:
                    raise ValidationError(f"{self.path}: no shot added")
                self._w.close()
                os.replace(self._tmp, self.path)
        finally:
            if self._w is not None:
                self._w.discard()
            self._tmp.unlink(missing_ok=True)

    def __len__(self) -> int:
        return 0 if self._w is None else self._w.n_rows("shot_id")

    def add(self, part: ScanShots) -> None:
        """The next decoded shots (the first part's ``source`` names the file's)."""
        if self._w is None:
            self._w = NpzPartsWriter(self._tmp)
            header = {"container": "ScanShots", "attrs": {"source": part.source}}
            self._w.set("__header__", np.array(json.dumps(header)))
        for f in self._fields:
            self._w.add(f, getattr(part, f))

    def rows(self, name: str, a: int, b: int) -> Any:
        """Rows ``[a, b)`` of a field added so far."""
        assert self._w is not None
        return self._w.rows(name, a, b)

    def add_times(self, t_gps_s: Any, sd_t_s: Any) -> None:
        """The next block's ``t_gps_s`` and ``sd_t_s`` (s), in the order of the shots."""
        assert self._w is not None
        self._w.add("t_gps_s", np.asarray(t_gps_s, np.float64))
        self._w.add("sd_t_s", np.asarray(sd_t_s, np.float64))
