"""PLY and E57 round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from mobilemap.errors import ParseError
from mobilemap.io.ply import read_ply, write_ply
from mobilemap.records import Cloud


def _cloud(n: int = 300, seed: int = 5) -> Cloud:
    rng = np.random.default_rng(seed)
    var = rng.uniform(1e-4, 1e-2, (n, 3))
    return Cloud(
        xyz_m=rng.normal(0, 50, (n, 3)) + [651_000.0, 6_862_000.0, 40.0],
        t_gps_s=1.3e9 + np.arange(n) * 1e-3,
        shot_id=np.arange(n),
        column_id=np.arange(n) // 10,
        intensity=rng.integers(0, 65536, n),
        cov6_m2=np.column_stack([var, rng.normal(0, 1e-5, (n, 3))]),
        sigma_3d_m=np.sqrt(var.sum(axis=1)),
        zero_neighbour=rng.integers(0, 4, n),
        classification=rng.integers(0, 10, n),
        crs_wkt='PROJCRS["RGF93 v1 / Lambert-93",\n  ID["EPSG",2154]]',
    )


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path: Path, binary: bool) -> None:
    c = _cloud()
    p = tmp_path / "c.ply"
    write_ply(p, c, binary=binary)
    res = read_ply(p)
    back = res.data
    assert res.report.records == 300 and res.report.extra["binary"] is binary
    if binary:
        np.testing.assert_array_equal(back.xyz_m, c.xyz_m)
        np.testing.assert_array_equal(back.cov6_m2, c.cov6_m2)
    else:
        np.testing.assert_allclose(back.xyz_m, c.xyz_m, rtol=1e-15)
    np.testing.assert_array_equal(back.shot_id, c.shot_id)
    np.testing.assert_array_equal(back.intensity, c.intensity)
    assert back.crs_wkt == 'PROJCRS["RGF93 v1 / Lambert-93", ID["EPSG",2154]]'


def test_ply_foreign_properties_kept(tmp_path: Path) -> None:
    v = np.array(
        [(1.0, 2.0, 3.0, 7, 0.5), (4.0, 5.0, 6.0, 9, 0.25)],
        dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("scalar_intensity", "u2"), ("nx", "f4")],
    )
    p = tmp_path / "f.ply"
    PlyData([PlyElement.describe(v, "vertex")]).write(str(p))
    res = read_ply(p)
    np.testing.assert_array_equal(res.data.xyz_m, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(res.data.intensity, [7, 9])
    np.testing.assert_array_equal(res.report.extra["properties"]["nx"], [0.5, 0.25])
    assert np.isnan(res.data.t_gps_s).all()


def test_ply_without_xyz(tmp_path: Path) -> None:
    v = np.array([(1.0,)], dtype=[("a", "f4")])
    p = tmp_path / "bad.ply"
    PlyData([PlyElement.describe(v, "vertex")]).write(str(p))
    with pytest.raises(ParseError, match="lack"):
        read_ply(p)
    (tmp_path / "junk.ply").write_bytes(b"not a ply")
    with pytest.raises(ParseError):
        read_ply(tmp_path / "junk.ply")


def test_e57_round_trip_with_pose(tmp_path: Path) -> None:
    pytest.importorskip("pye57")
    from mobilemap.io.e57 import read_e57, write_e57

    rng = np.random.default_rng(11)
    a = Cloud(xyz_m=rng.normal(0, 10, (400, 3)), intensity=rng.integers(0, 65536, 400))
    b = Cloud(xyz_m=rng.normal(0, 3, (50, 3)), intensity=rng.integers(0, 65536, 50))
    ang = 0.7
    q = [np.cos(ang / 2), 0.0, 0.0, np.sin(ang / 2)]  # rotation about z
    t = [100.0, -20.0, 3.0]
    p = tmp_path / "s.e57"
    write_e57(p, [a, b], rotations=[q, [1, 0, 0, 0]], translations=[t, [0, 0, 0]])
    local = read_e57(p, apply_pose=False)
    assert len(local.data) == 2 and local.report.records == 450
    np.testing.assert_allclose(local.data[0].xyz_m, a.xyz_m, atol=1e-6)
    np.testing.assert_array_equal(local.data[0].intensity, a.intensity)
    np.testing.assert_allclose(local.report.extra["poses"][0]["translation"], t)
    glob = read_e57(p).data[0].xyz_m
    c, s = np.cos(ang), np.sin(ang)
    expect = a.xyz_m @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + t
    np.testing.assert_allclose(glob, expect, atol=1e-6)
    np.testing.assert_allclose(read_e57(p).data[1].xyz_m, b.xyz_m, atol=1e-6)


def test_ply_keeps_a_non_ascii_crs(tmp_path):
    """The real leeward CRS has degree signs; PLY comments are ASCII (the write once failed)."""
    from mobilemap.io.las import read_las
    from realdata import REAL

    cloud = read_las(REAL / "leeward" / "points.las").data
    assert any(ord(c) > 127 for c in cloud.crs_wkt)
    for binary in (True, False):
        p = tmp_path / f"c{binary}.ply"
        write_ply(p, cloud, binary=binary)
        assert read_ply(p).data.crs_wkt == " ".join(cloud.crs_wkt.split())
