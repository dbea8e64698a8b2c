"""Containers: declared layouts, validation with clear errors, save/load round trips."""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap.errors import (
    ConfigError,
    DamagedProductError,
    MobilemapError,
    ParseError,
    ValidationError,
)
from mobilemap.io.report import ReadReport
from mobilemap.records import (
    AhrsSolution,
    Calibration,
    Cloud,
    FixQuality,
    GnssFixes,
    ImuSamples,
    ScanShots,
    Trajectory,
)


def _traj(n: int = 5) -> Trajectory:
    rng = np.random.default_rng(1)
    return Trajectory(
        t_gps_s=1e9 + np.arange(n) * 0.05,
        lat_rad=np.full(n, 0.85),
        lon_rad=np.full(n, 0.13),
        h_m=rng.normal(190, 1, n),
        rpy_rad=rng.normal(0, 0.1, (n, 3)),
        cov_pos_ned_m2=np.tile(np.eye(3) * 1e-4, (n, 1, 1)),
        method="test",
    )


def test_optional_arrays_are_filled():
    t = _traj()
    assert t.vel_ned_mps.shape == (5, 3)
    assert np.isnan(t.vel_ned_mps).all()
    assert t.cov_rpy_rad2.shape == (5, 3, 3)
    g = GnssFixes(t_gps_s=[0.0, 1.0], lat_rad=[0.1, 0.1], lon_rad=[0.2, 0.2], h_m=[1.0, 2.0])
    assert g.quality.dtype == np.int8 and (g.quality == 0).all()


def test_dtypes_are_cast_once():
    s = ScanShots(
        shot_id=[0, 1],
        column_id=[0, 0],
        xyz_s_m=np.zeros((2, 3)),
        h_angle_rad=[0.0, 0.0],
        v_angle_rad=[0.1, 0.2],
        range_m=[0.0, 12.5],
        intensity=[0, 255],
    )
    assert s.shot_id.dtype == np.uint64
    assert s.intensity.dtype == np.uint8
    assert s.is_zero.tolist() == [True, False]


@pytest.mark.parametrize("cls", [Trajectory, GnssFixes, ImuSamples, AhrsSolution, ScanShots, Cloud])
def test_empty_save_load(cls, tmp_path):
    c = cls.empty()
    assert len(c) == 0
    c.save(tmp_path / "c.npz")
    assert cls.load(tmp_path / "c.npz") == c


def test_save_load_round_trip(tmp_path):
    t = _traj(50)
    t.save(tmp_path / "t.npz")
    back = Trajectory.load(tmp_path / "t.npz")
    assert back == t
    assert back.method == "test"
    assert np.array_equal(back.cov_pos_ned_m2, t.cov_pos_ned_m2)


def test_load_wrong_container(tmp_path):
    _traj().save(tmp_path / "t.npz")
    with pytest.raises(ValidationError, match="holds a Trajectory, expected a Cloud"):
        Cloud.load(tmp_path / "t.npz")


def test_load_not_npz(tmp_path):
    p = tmp_path / "x.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(DamagedProductError, match="x.npz is truncated or damaged.*rerun") as ei:
        Trajectory.load(p)
    assert ei.value.path == str(p)


@pytest.mark.parametrize("keep", [0, 0.5, 0.99])
def test_load_truncated_names_the_file(tmp_path, keep):
    """A save cut short (an in-place write killed mid-way) is named, not a BadZipFile."""
    p = tmp_path / "shots.npz"
    _traj().save(p)
    blob = p.read_bytes()
    p.write_bytes(blob[: int(len(blob) * keep)])
    with pytest.raises(DamagedProductError, match="shots.npz is truncated"):
        Trajectory.load(p)


def test_save_is_atomic(tmp_path, monkeypatch):
    """A save that fails half-way leaves the previous file intact and no temporary behind."""
    p = tmp_path / "traj.npz"
    old = _traj()
    old.save(p)
    before = p.read_bytes()

    def boom(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        old.save(p)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["traj.npz"]
    assert Trajectory.load(p) == old


def test_time_must_increase():
    t = _traj()
    bad = t.t_gps_s.copy()
    bad[3] = bad[1]
    with pytest.raises(ValidationError, match="at row 3; expected increasing time"):
        t.replace(t_gps_s=bad)
    # GNSS fixes only need non-decreasing time
    GnssFixes(t_gps_s=[0.0, 0.0, 1.0], lat_rad=[0] * 3, lon_rad=[0] * 3, h_m=[0] * 3)


def test_shape_and_length_errors():
    with pytest.raises(ValidationError, match=r"rpy_rad: expected shape \(N, 3\)"):
        Trajectory(t_gps_s=[0.0], lat_rad=[0.0], lon_rad=[0.0], h_m=[0.0], rpy_rad=[0.0])
    with pytest.raises(ValidationError, match="length 2 differs"):
        ImuSamples(t_gps_s=[0.0], gyro_radps=np.zeros((2, 3)), accel_mps2=np.zeros((1, 3)))


def test_non_finite_rejected_where_not_allowed():
    with pytest.raises(ValidationError, match="non-finite value at row 1"):
        ImuSamples(
            t_gps_s=[0.0, 1.0],
            gyro_radps=[[0, 0, 0], [np.nan, 0, 0]],
            accel_mps2=np.zeros((2, 3)),
        )
    # NaN marks a missing value where declared
    GnssFixes(t_gps_s=[0.0], lat_rad=[np.nan], lon_rad=[np.nan], h_m=[np.nan])


def test_select_and_concatenate():
    t = _traj(10)
    a, b = t.select(slice(0, 4)), t.select(slice(4, None))
    assert len(a) == 4 and len(b) == 6
    assert Trajectory.concatenate([a, b]) == t
    assert len(t.select(t.h_m > 190)) == int((t.h_m > 190).sum())


def test_fix_quality_is_gga_scale():
    assert FixQuality.RTK_FIXED == 4 and FixQuality.RTK_FLOAT == 5 and FixQuality.SINGLE == 1


def test_calibration_validation():
    c = Calibration(lever_arm_m=[0.1, 0.2, -0.5], sd_lever_arm_m=(0.001, 0.001, 0.002))
    assert c.lever_arm_m == (0.1, 0.2, -0.5)
    with pytest.raises(ConfigError, match="negative standard deviation"):
        Calibration(sd_boresight_rad=(-1.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="expected 3 values"):
        Calibration(lever_arm_m=(1.0, 2.0))
    with pytest.raises(ConfigError, match="non-finite"):
        Calibration(scanner_latency_s=float("nan"))


def test_errors_share_one_root():
    for exc in (ValidationError("x"), ConfigError("x"), ParseError("x")):
        assert isinstance(exc, MobilemapError)
    e = ParseError("bad CRC", source="a.bin", offset=1234)
    assert str(e) == "a.bin, byte 1234: bad CRC"
    assert e.offset == 1234


def test_report_policies():
    r = ReadReport(source="f", format="x", on_error="skip")
    r.accept("A1", 3)
    r.reject("checksum", ParseError("bad", source="f", offset=5))
    assert r.records == 3 and r.rejected == 1 and r.by_type["A1"] == 3
    assert r.to_dict()["rejected_by_reason"] == {"checksum": 1}
    strict = ReadReport(source="f", format="x", on_error="raise")
    with pytest.raises(ParseError):
        strict.reject("checksum", ParseError("bad"))
    warn = ReadReport(source="f", format="x", on_error="warn")
    with pytest.warns(UserWarning, match="bad"):
        warn.reject("checksum", ParseError("bad"))
    assert warn.rejected == 1
