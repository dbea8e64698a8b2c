"""The per-point loops of the fast georeferencing pass are vectorised by LLVM.

A loop that touches too many separate arrays needs more runtime alias checks than LLVM allows
and is left scalar without a word (the NED covariance loop was, at a quarter of its speed): the
optimised IR of every loop over the points must hold a vector body."""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from mobilemap.georef import fast, kernel


def _vector_bodies(fn: Any, args: tuple[Any, ...]) -> tuple[int, int]:
    """(vector bodies in the optimised IR, loops over the points in the source) of ``fn``."""
    f: Callable[..., None] = numba.njit(fastmath={"contract"}, error_model="numpy")(fn.py_func)
    f(*args)
    ir = f.inspect_llvm(f.signatures[0])  # type: ignore[attr-defined]
    loops = inspect.getsource(fn.py_func).count("    for q in range(")
    return len(re.findall(r"^vector\.body\S*:", ir, re.M)), loops


def _args(n: int) -> dict[str, Any]:
    rng = np.random.default_rng(5)
    return {
        "t": np.sort(rng.uniform(0.0, 0.05, n)),
        "xs": rng.uniform(-10.0, 10.0, 3 * n),
        "c": tuple(tuple(rng.uniform(size=kernel.DEG + 1)) for _ in range(30)),
        "px": tuple(tuple(rng.uniform(size=20)) for _ in range(3)),
        "ob": tuple(rng.uniform(size=3)),
    }


def test_coordinate_loop_is_vectorised() -> None:
    a = _args(64)
    got, loops = _vector_bodies(
        fast._run_xyz, (a["t"], 0.0, 0.05, a["xs"], a["c"], a["px"], a["ob"], np.empty(3 * 64))
    )
    assert loops == 1 and got >= loops


def test_covariance_loops_are_vectorised() -> None:
    n = 64
    a = _args(n)
    rng = np.random.default_rng(6)
    pm = tuple(tuple(rng.uniform(size=10)) for _ in range(9))
    kc, ca = tuple(rng.uniform(size=39)), tuple(rng.uniform(size=24))
    cols = [rng.uniform(0.1, 1.0, n) for _ in range(4)]
    args = (
        a["t"], 0.0, 0.05, a["xs"], *cols, a["c"], a["px"], a["ob"], pm, kc, ca,
        np.empty(3 * n), np.empty(6 * n), np.empty(fast._NSC * fast._SUB),
    )  # fmt: skip
    got, loops = _vector_bodies(fast._run_cov, args)
    assert loops >= 5 and got >= loops, (got, loops)
