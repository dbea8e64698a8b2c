"""LAS/LAZ: real files, round trips with the mobilemap extra bytes, chunked I/O."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
import pyproj
import pytest

from mobilemap.errors import EmptyFileError, FormatNotSupported, ParseError, ValidationError
from mobilemap.io.las import (
    CLOUD_EXTRA_BYTES,
    LasChunkWriter,
    iter_las_chunks,
    read_las,
    write_las,
)
from mobilemap.records import Cloud
from realdata import REAL

needs_real = pytest.mark.skipif(not REAL.exists(), reason="realdata not available")
UTM11 = pyproj.CRS.from_epsg(32611).to_wkt()


def _cloud(n: int, seed: int = 3) -> Cloud:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0, 200, (n, 3)) + [500_000.0, 4_000_000.0, 50.0]
    var = rng.uniform(1e-4, 4e-2, (n, 3))
    off = rng.uniform(-1, 1, (n, 3)) * 1e-4
    cov = np.column_stack([var, off])
    return Cloud(
        xyz_m=xyz,
        t_gps_s=1.4e9 + np.sort(rng.uniform(0, 100, n)),
        shot_id=np.arange(n) * 3,
        column_id=np.arange(n) // 7,
        intensity=rng.integers(0, 65536, n),
        cov6_m2=cov,
        sigma_3d_m=np.sqrt(var.sum(axis=1)),
        zero_neighbour=rng.integers(0, 5, n),
        classification=rng.integers(0, 20, n),
        crs_wkt=UTM11,
    )


@needs_real
def test_leeward_points() -> None:
    res = read_las(REAL / "leeward" / "points.las")
    c, rep = res.data, res.report
    assert len(c) == 1325 and rep.records == 1325
    assert rep.extra["version"] == "1.2" and rep.extra["point_format"] == 3
    assert pyproj.CRS.from_wkt(c.crs_wkt).to_epsg() == 32611
    assert rep.extra["gps_time"] == "week_seconds"
    assert c.t_gps_s.min() == pytest.approx(400825.106, abs=1e-3)
    assert c.t_gps_s.max() == pytest.approx(400825.900, abs=1e-3)
    ecef = read_las(REAL / "leeward" / "points_ecef.las").data
    assert len(ecef) == 1325
    np.testing.assert_array_equal(ecef.t_gps_s, c.t_gps_s)
    r = np.linalg.norm(ecef.xyz_m, axis=1)
    assert np.all((r > 6.3e6) & (r < 6.4e6))


@needs_real
def test_autzen_counts_and_time() -> None:
    a = read_las(REAL / "pdal-autzen-bmx" / "autzen-bmx-2010.las")
    b = read_las(REAL / "pdal-autzen-bmx" / "autzen-bmx-2023.las")
    assert len(a.data) == 829 and len(b.data) == 687
    assert "Oregon" in pyproj.CRS.from_wkt(a.data.crs_wkt).name
    # 2023 stores adjusted standard GPS time without setting the encoding bit
    assert b.report.extra["gps_time"] == "adjusted_standard_inferred"
    assert 1.37e9 < b.data.t_gps_s.min() < 1.38e9
    with_week = read_las(REAL / "pdal-autzen-bmx" / "autzen-bmx-2010.las", week=1590)
    np.testing.assert_allclose(with_week.data.t_gps_s, a.data.t_gps_s + 1590 * 604800)


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_round_trip_extra_bytes(tmp_path: Path, suffix: str) -> None:
    c = _cloud(2000)
    p = tmp_path / f"cloud{suffix}"
    write_las(p, c)
    raw = laspy.read(p)
    assert str(raw.header.version) == "1.4" and raw.header.point_format.id == 6
    assert raw.header.parse_crs().to_epsg() == 32611
    assert list(raw.point_format.extra_dimension_names) == list(CLOUD_EXTRA_BYTES)
    np.testing.assert_allclose(np.asarray(raw["sigma_3d"]), c.sigma_3d_m, rtol=1e-6)
    back = read_las(p).data
    assert np.abs(back.xyz_m - c.xyz_m).max() <= 0.5e-4 + 1e-9
    np.testing.assert_allclose(back.t_gps_s, c.t_gps_s, rtol=0, atol=1e-6)
    for name in ("shot_id", "column_id", "intensity", "zero_neighbour", "classification"):
        np.testing.assert_array_equal(getattr(back, name), getattr(c, name))
    np.testing.assert_allclose(back.cov6_m2, c.cov6_m2, rtol=2e-7, atol=1e-12)
    np.testing.assert_allclose(back.sigma_3d_m, c.sigma_3d_m.astype(np.float32))
    assert pyproj.CRS.from_wkt(back.crs_wkt).to_epsg() == 32611


def test_chunk_writer_and_iterator(tmp_path: Path) -> None:
    c = _cloud(2500, seed=9)
    p = tmp_path / "chunks.laz"
    with LasChunkWriter(p, crs_wkt=UTM11, offsets=[500_000, 4_000_000, 0]) as w:
        for i in range(0, 2500, 1000):
            w.write(c.select(slice(i, i + 1000)))
    assert w.points_written == 2500
    parts = list(iter_las_chunks(p, 700))
    assert [len(x) for x in parts] == [700, 700, 700, 400]
    joined = Cloud.concatenate(parts)
    np.testing.assert_array_equal(joined.shot_id, c.shot_id)
    np.testing.assert_allclose(joined.xyz_m, c.xyz_m, atol=0.5e-4 + 1e-9)
    whole = read_las(p, chunk_size=600).data
    np.testing.assert_array_equal(whole.xyz_m, joined.xyz_m)


def test_scale_grows_for_wide_extent_and_errors(tmp_path: Path) -> None:
    c = Cloud(xyz_m=np.array([[0.0, 0.0, 0.0], [600_000.0, 1.0, 1.0]]))
    write_las(tmp_path / "wide.las", c)
    h = laspy.read(tmp_path / "wide.las").header
    assert h.scales[0] == pytest.approx(1e-3) and h.scales[1] == pytest.approx(1e-4)
    with pytest.raises(FormatNotSupported):
        write_las(tmp_path / "x.las", c, point_format=3)
    with pytest.raises(ValidationError, match="int32"):
        with LasChunkWriter(tmp_path / "y.las", scales=[1e-4] * 3, offsets=[0, 0, 0]) as w:
            w.write(c)


@pytest.mark.parametrize("suffix", [".las", ".laz"])
@pytest.mark.parametrize("keep", [0.02, 0.5, 0.999])
def test_truncated_cloud_is_named(tmp_path: Path, suffix: str, keep: float) -> None:
    """A cloud cut short raises an error naming the file, never a lazrs/laspy internal error."""
    p = tmp_path / f"cloud{suffix}"
    write_las(p, _cloud(3000))
    blob = p.read_bytes()
    p.write_bytes(blob[: int(len(blob) * keep)])
    with pytest.raises(ParseError, match=rf"cloud\{suffix}.*(truncated|not a readable)"):
        read_las(p)
    res = read_las(p, on_error="skip") if keep > 0.1 else None
    if res is not None:  # the points before the cut, counted as a truncation
        assert res.report.rejected_by_reason["truncated"] == 1
        assert len(res.data) < 3000


def test_unfinished_laz_header_is_refused(tmp_path: Path) -> None:
    """laspy writes the point count at close: 0 points before point data is a cut write."""
    p = tmp_path / "cloud.laz"
    write_las(p, _cloud(3000))
    b = bytearray(p.read_bytes())
    b[107:111] = bytes(4)  # legacy point count
    b[247:255] = bytes(8)  # LAS 1.4 point count
    p.write_bytes(bytes(b))
    with pytest.raises(ParseError, match="unfinished write: the header announces 0 points"):
        read_las(p)
    empty = tmp_path / "empty.laz"
    write_las(empty, Cloud.empty())
    assert len(read_las(empty).data) == 0  # a finished empty cloud is fine


def test_empty_las_file_is_named(tmp_path: Path) -> None:
    p = tmp_path / "zero.las"
    p.write_bytes(b"")
    with pytest.raises(EmptyFileError, match="zero.las.*empty file"):
        read_las(p)


def test_writer_failure_keeps_previous_file(tmp_path: Path) -> None:
    """An exception mid-write leaves the previous cloud readable and no temporary file."""
    p = tmp_path / "cloud.laz"
    old = _cloud(500)
    write_las(p, old)
    before = p.read_bytes()
    with pytest.raises(RuntimeError), LasChunkWriter(p) as w:
        w.write(_cloud(500, seed=9))
        assert p.read_bytes() == before  # nothing visible under the name while writing
        raise RuntimeError("killed")
    assert p.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["cloud.laz"]
    np.testing.assert_array_equal(read_las(p).data.t_gps_s, old.t_gps_s)
