"""Zero-point neighbours (8.2.3) and horizontal resolution (eq. 8.18)."""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap.errors import ValidationError
from mobilemap.georef.neighbours import horizontal_resolution, zero_neighbours
from mobilemap.records import ScanShots, Trajectory


def test_zero_neighbours_in_profile_only() -> None:
    sid = np.arange(10)
    col = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    zero = np.array([0, 0, 1, 0, 0, 1, 0, 0, 0, 1], dtype=bool)
    f = zero_neighbours(sid, col, zero)
    # shot 4 is followed by a zero shot of another column: not a neighbour
    np.testing.assert_array_equal(f, [0, 1, 0, 1, 0, 0, 1, 0, 1, 0])
    # input order does not matter
    p = np.random.default_rng(0).permutation(10)
    np.testing.assert_array_equal(zero_neighbours(sid[p], col[p], zero[p]), f[p])
    # a missing shot breaks the adjacency
    keep = sid != 3
    g = zero_neighbours(sid[keep], col[keep], zero[keep])
    np.testing.assert_array_equal(g, [0, 1, 0, 0, 0, 1, 0, 1, 0])
    with pytest.raises(ValidationError, match="duplicated"):
        zero_neighbours(np.array([1, 1]), np.array([0, 0]), np.array([False, True]))


def test_horizontal_resolution() -> None:
    n_v, n_col = 50, 40
    t_col = 1000.0 + np.arange(n_col) * 0.25  # 4 profiles/s
    t_col[20:] += 3.0  # a pause does not change the scan rate
    t = np.repeat(t_col, n_v) + np.tile(np.arange(n_v) * 0.004, n_col)
    shots = ScanShots(
        shot_id=np.arange(t.size),
        column_id=np.repeat(np.arange(n_col), n_v),
        xyz_s_m=np.ones((t.size, 3)),
        h_angle_rad=np.zeros(t.size),
        v_angle_rad=np.zeros(t.size),
        range_m=np.ones(t.size),
        intensity=np.zeros(t.size),
        t_gps_s=t,
    )
    tt = np.arange(990.0, 1020.0, 0.05)
    traj = Trajectory(
        t_gps_s=tt,
        lat_rad=np.full(tt.size, 0.8),
        lon_rad=np.full(tt.size, 0.1),
        h_m=np.zeros(tt.size),
        vel_ned_mps=np.tile([0.3, 0.4, 0.0], (tt.size, 1)),
        rpy_rad=np.zeros((tt.size, 3)),
    )
    r = horizontal_resolution(shots, traj)
    assert r.profiles_per_s == pytest.approx(4.0)
    assert r.mean_speed_mps == pytest.approx(0.5)
    assert r.r_h_m == pytest.approx(0.125)
    assert r.n_profiles == n_col
