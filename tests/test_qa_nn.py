"""The voxel-grid nearest neighbour of cloud to cloud (mobilemap.qa.nn) against scipy's k-d tree."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mobilemap.errors import EstimationError
from mobilemap.qa.nn import build_voxel_index


@pytest.mark.parametrize(
    ("dmax", "cell"),
    [(0.5, None), (0.05, None), (3.0, 0.2), (0.3, 1.5)],
)
def test_nearest_is_exact_inside_and_outside_the_box(dmax: float, cell: float | None) -> None:
    rng = np.random.default_rng(21)  # test seed
    ref = np.c_[rng.uniform(0, 50, 30_000), rng.uniform(0, 5, 30_000), rng.uniform(0, 8, 30_000)]
    ref[:5000, 2] = 0.0  # a plane exactly on voxel faces
    # queries beyond every face of the reference's box, on grid lines and in its gaps
    q = np.c_[rng.uniform(-3, 53, 20_000), rng.uniform(-3, 8, 20_000), rng.uniform(-3, 11, 20_000)]
    q[:500] = np.round(q[:500] * 5.0) / 5.0
    idx = build_voxel_index(ref + 1e5, cell_m=cell)
    d, j, h, v = idx.nearest(q + 1e5, dmax)
    dd, jj = cKDTree(ref).query(q, distance_upper_bound=dmax)
    found = np.isfinite(dd)
    assert np.array_equal(j >= 0, found)
    assert np.allclose(d[found], dd[found], atol=1e-9)
    e = q[found] - ref[j[found]]
    assert np.allclose(h[found], np.hypot(e[:, 0], e[:, 1]))
    assert np.allclose(v[found], np.abs(e[:, 2]))
    assert np.all(np.isinf(d[~found])) and np.all(np.isnan(h[~found]))


def test_wide_extent_widens_the_cells_and_bad_reference_refused() -> None:
    rng = np.random.default_rng(22)  # test seed
    ref = np.c_[rng.uniform(0, 20_000, 5000), rng.uniform(0, 20_000, 5000), np.zeros(5000)]
    idx = build_voxel_index(ref, cell_m=0.5)
    assert idx.ni * idx.nj <= 40_000_000 and idx.cell_m > 0.5
    q = ref[:100] + 1.0
    d, j, _, _ = idx.nearest(q, 50.0)
    dd, jj = cKDTree(ref).query(q, distance_upper_bound=50.0)
    assert np.allclose(d, dd)
    with pytest.raises(EstimationError):
        build_voxel_index(np.array([[0.0, 0.0, np.nan]]))
