"""Applanix SBET on the realdata leeward strip, and round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import ParseError
from mobilemap.io.sbet import SBET_DTYPE, read_sbet, write_sbet
from mobilemap.records import Trajectory
from realdata import REAL

SBET = REAL / "leeward" / "sbet.out"
needs_real = pytest.mark.skipif(not SBET.exists(), reason="realdata not available")


@needs_real
def test_leeward_sbet_facts() -> None:
    res = read_sbet(SBET)
    d, rep = res.data, res.report
    tr = d.trajectory
    assert len(tr) == 200 and rep.records == 200 and rep.rejected == 0
    assert rep.extra["time"] == "tow"
    assert tr.t_gps_s[0] == pytest.approx(400825.0, abs=0.01)
    assert tr.t_gps_s[-1] == pytest.approx(400826.0, abs=0.01)
    assert 1.0 / np.median(np.diff(tr.t_gps_s)) == pytest.approx(200.0, rel=1e-3)
    assert d.raw.dtype == SBET_DTYPE and len(d.raw) == 200
    assert np.all((tr.rpy_rad[:, 2] >= -np.pi) & (tr.rpy_rad[:, 2] < np.pi))
    assert d.accel_body_mps2.shape == (200, 3)


@needs_real
def test_leeward_velocity_matches_positions() -> None:
    """The wander-frame velocity converted to NED agrees with differenced positions."""
    tr = read_sbet(SBET).data.trajectory
    e = np.column_stack(frames.geodetic2ecef(tr.lat_rad, tr.lon_rad, tr.h_m))
    v_ecef = (e[-1] - e[0]) / (tr.t_gps_s[-1] - tr.t_gps_s[0])
    v_ned = frames.dcm_ecef2ned(tr.lat_rad[100], tr.lon_rad[100]) @ v_ecef
    np.testing.assert_allclose(tr.vel_ned_mps.mean(axis=0), v_ned, atol=0.05)


@needs_real
def test_sbet_byte_round_trip_and_week(tmp_path: Path) -> None:
    d = read_sbet(SBET).data
    out = tmp_path / "copy.out"
    write_sbet(out, d)
    assert out.read_bytes() == SBET.read_bytes()
    # from the trajectory (zero wander, accelerations not kept) the pose round-trips
    write_sbet(tmp_path / "t.out", d.trajectory)
    back = read_sbet(tmp_path / "t.out", week=2200).data.trajectory
    np.testing.assert_allclose(back.t_gps_s, 2200 * 604800 + d.trajectory.t_gps_s, rtol=0, atol=0)
    np.testing.assert_allclose(back.vel_ned_mps, d.trajectory.vel_ned_mps, atol=1e-12)
    np.testing.assert_allclose(back.rpy_rad, d.trajectory.rpy_rad, atol=1e-12)
    np.testing.assert_array_equal(back.lat_rad, d.trajectory.lat_rad)


def test_trajectory_round_trip_gps_time(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    n = 50
    t = 2300 * 604800 + 604790.0 + np.arange(n) * 0.5  # crosses the end of a week
    tr = Trajectory(
        t_gps_s=t,
        lat_rad=np.full(n, 0.8) + rng.normal(0, 1e-6, n),
        lon_rad=np.full(n, 0.1),
        h_m=rng.normal(100, 1, n),
        vel_ned_mps=rng.normal(0, 5, (n, 3)),
        rpy_rad=np.column_stack([rng.normal(0, 0.1, (n, 2)), rng.uniform(-np.pi, np.pi, n)]),
    )
    wander = rng.uniform(-0.5, 0.5, n)
    write_sbet(tmp_path / "a.out", tr, wander_rad=wander)
    res = read_sbet(tmp_path / "a.out", week=2300)
    back = res.data.trajectory
    np.testing.assert_allclose(back.t_gps_s, t, atol=1e-9)
    np.testing.assert_allclose(back.vel_ned_mps, tr.vel_ned_mps, atol=1e-12)
    np.testing.assert_allclose(res.data.raw["wander_angle"], wander)
    np.testing.assert_allclose(
        frames.wrap_angle(back.rpy_rad[:, 2] - tr.rpy_rad[:, 2]), 0.0, atol=1e-12
    )


def test_sbet_truncated_and_backwards(tmp_path: Path) -> None:
    rec = np.zeros(3, SBET_DTYPE)
    rec["time"] = [10.0, 9.0, 11.0]
    p = tmp_path / "b.out"
    p.write_bytes(rec.tobytes() + b"\0" * 5)
    with pytest.raises(ParseError) as ei:
        read_sbet(p)
    assert ei.value.offset == 3 * 136
    res = read_sbet(p, on_error="skip")
    assert res.report.rejected_by_reason == {"truncated": 1, "time_order": 1}
    np.testing.assert_array_equal(res.data.trajectory.t_gps_s, [10.0, 11.0])
