"""Rows of an .npz read in place and an .npz written by parts (io/npz_rows.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import ValidationError
from mobilemap.io.npz_rows import NpzPartsWriter, NpzRows


def _arrays(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    return {
        "a": rng.normal(size=(n, 3)),
        "b": rng.integers(0, 2**60, n, dtype=np.uint64),
        "c": rng.integers(0, 255, (n, 3), dtype=np.uint8),
        "s": np.array('{"x": 1}'),  # a scalar member (the containers' header)
    }


@pytest.mark.parametrize("compressed", [False, True])
def test_rows_equal_numpy(tmp_path: Path, compressed: bool) -> None:
    arr = _arrays(np.random.default_rng(2), 1000)
    p = tmp_path / "x.npz"
    (np.savez_compressed if compressed else np.savez)(p, **arr)
    with NpzRows(p) as z:
        assert sorted(z.names) == sorted(arr)
        assert str(z.read("s")[()]) == '{"x": 1}'
        for a, b in [(0, 1000), (0, 1), (999, 1000), (17, 480), (990, 5000), (500, 500)]:
            for k in "abc":
                got = z.read(k, a, b)
                assert got.dtype == arr[k].dtype and np.array_equal(got, arr[k][a:b])
        assert z.shape("a") == (1000, 3)


def test_parts_writer_equals_savez(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    arr = _arrays(rng, 5000)
    p = tmp_path / "parts.npz"
    w = NpzPartsWriter(p)
    w.set("s", arr["s"])
    cuts = np.unique(np.r_[0, rng.integers(0, 5000, 12), 5000])
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        for k in "abc":
            w.add(k, arr[k][a:b])
    assert np.array_equal(w.rows("a", 100, 2000), arr["a"][100:2000]) and w.n_rows("b") == 5000
    with pytest.raises(ValidationError, match="expected"):
        w.add("a", np.zeros((3, 2)))
    w.close()
    assert not any(tmp_path.glob("*.parts"))  # the spill files are gone
    with np.load(p) as z:
        for k, v in arr.items():
            assert np.array_equal(z[k], v)
    with NpzRows(p) as z:
        assert np.array_equal(z.read("c", 4000, 4100), arr["c"][4000:4100])
