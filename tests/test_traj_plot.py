"""The trajectory comparison figure: written, valid PNG, with and without truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.records import FixQuality, GnssFixes, Trajectory
from mobilemap.trajectory.plot import _quality_runs, gnss_quality_class, plot_trajectory_comparison

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
LAT0, LON0, H0 = np.radians(48.85), np.radians(2.35), 60.0


def _truth(t: np.ndarray) -> Trajectory:
    # a curve at 8 m/s whose heading sweeps across +/-180 deg (yaw wraps)
    yaw = np.asarray(frames.wrap_angle(np.pi - 0.2 + 0.01 * (t - t[0])))
    v = 8.0
    n = np.cumsum(v * np.cos(yaw)) * (t[1] - t[0])
    e = np.cumsum(v * np.sin(yaw)) * (t[1] - t[0])
    d = -0.5 * np.sin(0.05 * (t - t[0]))
    lat, lon, h = frames.ned2geodetic(n, e, d, LAT0, LON0, H0)
    rpy = np.stack([0.02 * np.sin(0.3 * t), 0.01 * np.cos(0.2 * t), yaw], axis=-1)
    return Trajectory(t_gps_s=t, lat_rad=lat, lon_rad=lon, h_m=h, rpy_rad=rpy, method="truth")


def _estimate(
    truth: Trajectory, rng: np.random.Generator, sd_m: float, sd_rad: float, step: int, name: str
) -> Trajectory:
    tr = truth.select(slice(0, None, step))
    n = len(tr)
    n_, e_, d_ = frames.geodetic2ned(tr.lat_rad, tr.lon_rad, tr.h_m, LAT0, LON0, H0)
    dp = rng.normal(0.0, sd_m, (n, 3))
    lat, lon, h = frames.ned2geodetic(n_ + dp[:, 0], e_ + dp[:, 1], d_ + dp[:, 2], LAT0, LON0, H0)
    rpy = tr.rpy_rad + rng.normal(0.0, sd_rad, (n, 3))
    rpy[:, 2] = frames.wrap_angle(rpy[:, 2])
    cov_p = np.broadcast_to(np.eye(3) * sd_m**2, (n, 3, 3)).copy()
    cov_a = np.broadcast_to(np.eye(3) * sd_rad**2, (n, 3, 3)).copy()
    return Trajectory(
        t_gps_s=tr.t_gps_s,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        rpy_rad=rpy,
        cov_pos_ned_m2=cov_p,
        cov_rpy_rad2=cov_a,
        method=name,
    )


def _gnss(truth: Trajectory) -> GnssFixes:
    tr = truth.select(slice(0, None, 10))
    q = np.full(len(tr), FixQuality.RTK_FIXED, dtype=np.int8)
    q[20:30] = FixQuality.RTK_FLOAT
    q[30:35] = FixQuality.SINGLE
    q[35:38] = FixQuality.INVALID
    keep = np.ones(len(tr), dtype=bool)
    keep[60:75] = False  # a gap with no fix logged
    return GnssFixes(
        t_gps_s=tr.t_gps_s[keep],
        lat_rad=tr.lat_rad[keep],
        lon_rad=tr.lon_rad[keep],
        h_m=tr.h_m[keep],
        quality=q[keep],
    )


@pytest.fixture(scope="module")
def data() -> tuple[Trajectory, dict[str, Trajectory], GnssFixes]:
    rng = np.random.default_rng(7)
    t = 1.4e9 + np.arange(0.0, 120.0, 0.1)
    truth = _truth(t)
    est = {
        "ekf": _estimate(truth, rng, 0.05, np.radians(0.2), 1, "ekf"),
        "ahrs": _estimate(truth.select(slice(30, -30)), rng, 0.3, np.radians(1.0), 2, "ahrs"),
    }
    return truth, est, _gnss(truth)


def _check_png(path: Path) -> None:
    assert path.exists()
    raw = path.read_bytes()
    assert raw[:8] == PNG_MAGIC
    # IHDR: width, height of the 12 x 19 in figure at 100 dpi
    w, h = int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")
    assert (w, h) == (1200, 1900)
    assert len(raw) > 60_000  # a figure with content, not an empty canvas


def test_with_truth_outages_and_gnss(tmp_path: Path, data: tuple) -> None:
    truth, est, gnss = data
    t0 = float(truth.t_gps_s[0])
    out = plot_trajectory_comparison(
        est, truth, outages=[(t0 + 40.0, t0 + 55.0)], gnss=gnss, path_png=tmp_path / "a" / "c.png"
    )
    assert out == tmp_path / "a" / "c.png"
    _check_png(out)


def test_without_truth_differences_to_first(tmp_path: Path, data: tuple) -> None:
    _, est, gnss = data
    out = plot_trajectory_comparison(est, None, gnss=gnss, path_png=tmp_path / "d.png")
    _check_png(out)
    # a single estimate and nothing else still gives a figure (its own 2 sigma only)
    one = plot_trajectory_comparison({"ekf": est["ekf"]}, None, path_png=tmp_path / "one.png")
    _check_png(one)


def test_estimate_outside_truth_span_is_noted_not_fatal(tmp_path: Path, data: tuple) -> None:
    truth, est, _ = data
    late = est["ekf"].replace(t_gps_s=est["ekf"].t_gps_s + 1000.0)
    out = plot_trajectory_comparison({"late": late}, truth, path_png=tmp_path / "l.png")
    _check_png(out)


def test_rejects_empty_input(tmp_path: Path, data: tuple) -> None:
    truth, est, _ = data
    with pytest.raises(ValidationError, match="no estimate"):
        plot_trajectory_comparison({}, truth, path_png=tmp_path / "x.png")
    with pytest.raises(ValidationError, match="'e' has no epoch"):
        plot_trajectory_comparison({"e": Trajectory.empty()}, truth, path_png=tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_quality_classes_and_runs(data: tuple) -> None:
    _, _, gnss = data
    cls = gnss_quality_class(gnss)
    assert cls[:20].tolist() == [0] * 20
    assert cls[20:30].tolist() == [1] * 10
    assert cls[30:35].tolist() == [2] * 5
    assert cls[35:38].tolist() == [3] * 3
    runs = _quality_runs(gnss)
    kinds = [k for k, _, _ in runs]
    # fixed, float, single, none, fixed, gap (none), fixed
    assert kinds == [0, 1, 2, 3, 0, 3, 0]
    t = gnss.t_gps_s
    assert runs[0][1] == t[0] and runs[1][1] == pytest.approx(t[20])
    gap = runs[5]
    assert gap[1] == pytest.approx(t[59] + 1.0) and gap[2] == pytest.approx(t[60])
    assert runs[-1][2] == pytest.approx(t[-1] + 1.0)
    # runs tile the span without overlap
    assert all(a[2] <= b[1] + 1e-9 for a, b in zip(runs[:-1], runs[1:], strict=True))


@pytest.mark.slow
def test_run_trajectory_writes_plot(tmp_path: Path) -> None:
    from mobilemap.pipeline.trajectory_step import run_trajectory
    from mobilemap.sim.project import simulate_project

    simulate_project(tmp_path, "boulevard", seed=1, duration_s=80)
    run_trajectory(tmp_path, method="ahrs", plot=True)
    png = tmp_path / "products" / "trajectory-ahrs.png"
    assert png.exists()
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert png.stat().st_size > 60_000
