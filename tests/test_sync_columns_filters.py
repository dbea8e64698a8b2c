"""The column split's window filters equal the numpy / scipy ones they replace, to the last bit
(random data, seed 0: nothing is tuned on it)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import maximum_filter1d

from mobilemap.sync.columns import _max_filter, _sliding_median


@pytest.mark.parametrize("w", [1, 2, 3, 8, 9])
@pytest.mark.parametrize("block", [5, 1 << 20])
def test_sliding_median_is_numpy_median(w: int, block: int) -> None:
    x = np.random.default_rng(0).normal(size=2000)
    x[::7] = x[1::7]  # ties
    want = np.median(np.lib.stride_tricks.sliding_window_view(x, w), axis=1)
    assert np.array_equal(_sliding_median(x, w, block), want)


@pytest.mark.parametrize("size", [1, 3, 17])
def test_max_filter_is_scipy(size: int) -> None:
    x = np.random.default_rng(0).normal(size=500)
    assert np.array_equal(_max_filter(x, size), maximum_filter1d(x, size=size, mode="nearest"))
