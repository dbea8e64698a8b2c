"""The scanner-latency bench of thesis 7.5.4: estimator, simulator, pipeline step."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from mobilemap.errors import ConfigError, EstimationError, ValidationError
from mobilemap.pipeline.latency_step import run_latency_bench
from mobilemap.project import (
    AhrsSensor,
    LatencyBenchFiles,
    ProjectConfig,
    RawFiles,
    ScannerSensor,
    Sensors,
    load_project,
)
from mobilemap.sim.clocks import draw_clock
from mobilemap.sim.latency_bench import simulate_latency_bench
from mobilemap.sim.platform import t0_gps_s
from mobilemap.sim.project import simulate_project
from mobilemap.sim.project_common import SD_LOGGER_DELAY_S
from mobilemap.sim.scenario import get_scenario
from mobilemap.sync.latency import detect_turns, estimate_latency

DT = 0.0005  # shot period, s
N_V = 300  # shots per column
T = 0.01  # AHRS sample period, s
T0 = 1.0e9  # an arbitrary GPS time, s


def _bench_arrays(
    rng: np.random.Generator,
    *,
    n_col: int = 800,
    latency_s: float = 0.013,
    jitter_s: float = 0.0005,
    noise: float = 0.15,
    turn_s: float = DT,
    v_peak: float = 0.8,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Interval-mean y accelerations of a head turning after every column, and the PSH times.

    Written independently of the simulator: the mean acceleration over ``(t_k - T, t_k]`` is
    ``(v(t_k) - v(t_k - T)) / T`` with the triangular profile's velocity at the boundaries.
    """
    p_col = N_V * DT + turn_s
    start = T0 + rng.uniform(0, T) + np.arange(n_col) * p_col * (1 + 37e-6)
    t_last = start + (N_V - 1) * DT
    centre = t_last + 0.5 * (DT + turn_s)
    t = np.arange(T0 - 1.0, centre[-1] + 1.0, T)

    def vel(tq: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(centre, tq), 1, centre.size - 1)
        d = np.minimum(np.abs(tq - centre[k]), np.abs(tq - centre[k - 1]))
        return v_peak * np.clip(1.0 - d / (0.5 * turn_s), 0.0, None)

    acc = (vel(t) - vel(t - T)) / T + 0.4 + rng.normal(0.0, noise, t.size)
    ann = t_last[1::2] + latency_s + rng.normal(0.0, jitter_s, n_col // 2)
    return t, acc, ann, centre


def test_estimator_recovers_known_latency():
    rng = np.random.default_rng(11)
    t, acc, ann, centre = _bench_arrays(rng)
    est = estimate_latency(t, acc, ann, shot_period_s=DT, shots_per_column=N_V)
    # about turn / T = 5 % of the 800 turns are seen, half of them end a file
    assert 20 <= est.n_turns_detected <= 65
    assert est.n_pairs_used >= 8
    # every detected turn is one of the true turns, pinned within half the turn's duration
    near = np.min(np.abs(est.turn_gps_s[:, None] - centre[None, :]), axis=1)
    assert np.all(near <= 0.5 * DT + 1e-9)
    assert abs(est.latency_s - 0.013) < 4 * est.sd_latency_s
    assert est.sd_latency_s == pytest.approx(
        np.sqrt(est.sd_random_s**2 + est.sd_turn_offset_s**2), rel=1e-12
    )
    assert est.sd_random_s == pytest.approx(est.scatter_s / np.sqrt(est.n_pairs_used))
    assert est.residual_s.shape == (est.n_pairs_used,)
    assert abs(np.mean(est.residual_s)) < 1e-12
    # the turns inside the files confirm two columns per file
    assert est.intra_delay_s.size >= 5
    assert abs(np.mean(est.intra_delay_s) - 0.013) < 5 * est.scatter_s / np.sqrt(
        est.intra_delay_s.size
    )
    assert 0.13 < est.noise_sd_mps2 < 0.17


def test_estimator_without_jitter_is_within_the_turn():
    rng = np.random.default_rng(5)
    t, acc, ann, _ = _bench_arrays(rng, jitter_s=0.0, noise=0.01)
    est = estimate_latency(
        t, acc, ann, shot_period_s=DT, shots_per_column=N_V, sd_clock_offset_s=0.0004
    )
    # only the pin of each turn to its sample boundary is left: |error| <= turn / 2
    assert np.all(np.abs(est.pair_latency_s - 0.013) <= 0.5 * DT + 1e-9)
    assert est.scatter_s < 0.5 * DT
    assert est.sd_clock_s == 0.0004
    assert est.sd_latency_s > 0.0004


def test_long_turn_centroid():
    """A turn lasting several sample periods: the centroid of the boundary velocities."""
    rng = np.random.default_rng(2)
    t, acc, ann, centre = _bench_arrays(rng, turn_s=0.035, v_peak=0.05, noise=0.02, n_col=200)
    det = detect_turns(t, acc)
    assert det.t_gps_s.size >= 190  # a long turn always spans sample boundaries
    assert np.all(det.n_samples >= 3)
    err = det.t_gps_s - centre[np.argmin(np.abs(det.t_gps_s[:, None] - centre), axis=1)]
    assert np.max(np.abs(err)) < 0.002
    est = estimate_latency(t, acc, ann, shot_period_s=DT, shots_per_column=N_V, turn_time_s=0.035)
    assert abs(est.latency_s - 0.013) < 4 * est.sd_latency_s
    assert est.sd_turn_time_s == pytest.approx(T / np.sqrt(12))


def test_outlying_announcement_is_rejected():
    rng = np.random.default_rng(11)
    t, acc, ann, _ = _bench_arrays(rng)
    ref = estimate_latency(t, acc, ann, shot_period_s=DT, shots_per_column=N_V)
    late = ann.copy()
    late[ref.announce_index[0]] += 0.02  # one announcement 20 ms late
    est = estimate_latency(t, acc, late, shot_period_s=DT, shots_per_column=N_V)
    assert est.n_rejected == 1
    assert est.n_pairs_used == ref.n_pairs_used - 1
    assert abs(est.latency_s - ref.latency_s) < 3 * ref.sd_random_s


def test_degenerate_inputs():
    rng = np.random.default_rng(3)
    t, acc, ann, _ = _bench_arrays(rng)
    kw = {"shot_period_s": DT, "shots_per_column": N_V}
    quiet = 0.4 + rng.normal(0.0, 0.15, t.size)
    with pytest.raises(EstimationError, match="no turn detected"):
        estimate_latency(t, quiet, ann, **kw)
    with pytest.raises(EstimationError, match="no announcement"):
        estimate_latency(t, acc, np.zeros(0), **kw)
    # announcements long before every turn cannot be paired
    with pytest.raises(EstimationError, match="could be paired"):
        estimate_latency(t, acc, ann - 1000.0, **kw)
    with pytest.raises(EstimationError, match="expected at least 500"):
        estimate_latency(t, acc, ann, min_pairs=500, **kw)
    with pytest.raises(ValidationError, match="differ"):
        estimate_latency(t, acc[:-1], ann, **kw)
    with pytest.raises(ValidationError, match="not increasing"):
        estimate_latency(t[::-1], acc, ann, **kw)
    with pytest.raises(ValidationError, match="non-finite"):
        estimate_latency(t, np.where(np.arange(t.size) == 7, np.nan, acc), ann, **kw)
    with pytest.raises(ValidationError, match="not shorter than a column"):
        estimate_latency(t, acc, ann, shot_period_s=DT, shots_per_column=N_V, turn_time_s=0.2)
    with pytest.raises(ValidationError, match="positive"):
        estimate_latency(t, acc, ann, shot_period_s=0.0, shots_per_column=N_V)


def _bench_project(out, sc, seed: int, **kw) -> tuple[ProjectConfig, dict]:
    rng = np.random.default_rng(seed)
    r_clock, r_bench, r_delay = rng.spawn(3)
    clock = draw_clock(sc.clock, t0_gps_s(sc), r_clock)
    delay = sc.clock.ahrs_delay_s + float(r_delay.normal(0.0, SD_LOGGER_DELAY_S))
    sim = simulate_latency_bench(out, sc, clock, r_bench, logger_delay_s=delay, **kw)
    rel = {
        k: sim["files"][f"latency_{k}"].relative_to(out).as_posix()
        for k in ("scanner", "ahrs", "ahrs_arrival")
    }
    cfg = ProjectConfig(
        gps_week=sc.gps_week,
        raw=RawFiles(latency_bench=LatencyBenchFiles(**rel)),
        sensors=Sensors(
            ahrs=AhrsSensor(rate_hz=100.0, baud=sc.clock.ahrs_baud),
            scanner=ScannerSensor(
                shot_rate_hz=sim["scan"]["shot_rate_hz"],
                shots_per_column=sim["scan"]["shots_per_column"],
            ),
        ),
        options={
            "sync": {
                "ahrs_logger_delay_s": sc.clock.ahrs_delay_s,
                "sd_ahrs_logger_delay_s": SD_LOGGER_DELAY_S,
            }
        },
    )
    return cfg, sim


def test_simulated_bench_same_seed_same_bytes(tmp_path):
    sc = get_scenario("calibration")
    names = ("scanner.pcap", "ahrs.bin", "ahrs_arrival.csv")
    got = []
    for k in range(2):
        _bench_project(tmp_path / f"b{k}", sc, 4, duration_s=8.0)
        got.append([(tmp_path / f"b{k}" / "raw" / "latency" / n).read_bytes() for n in names])
    assert got[0] == got[1]
    truth = tomllib.loads((tmp_path / "b0" / "truth" / "latency_bench.toml").read_text())
    lat = truth["latency"]
    assert 0.01 <= lat["latency_base_s"] <= 0.02
    assert len(lat["latency_s"]) == len(lat["file_name"]) > 10


@pytest.mark.slow
def test_latency_recovered_over_seeds(tmp_path):
    """20 simulated benches: |error| / sd RMS near 1 and an RMS error well under 1 ms."""
    sc = get_scenario("calibration")
    err, z, err_stat, z_stat = [], [], [], []
    for seed in range(20):
        out = tmp_path / f"s{seed}"
        cfg, sim = _bench_project(out, sc, 100 + seed, duration_s=45.0, v_window_deg=(-5.0, 10.0))
        res = run_latency_bench(cfg, out)
        e = res.latency_s - sim["truth"]["latency_base_s"]
        err.append(e)
        z.append(e / res.sd_latency_s)
        # less the bench logger's delay error (which a survey with the same logger cancels): a
        # logger later than declared makes the converted announcements, hence the latency, early
        d_logger = sim["truth"]["logger_delay_s"] - sc.clock.ahrs_delay_s
        err_stat.append(e + d_logger)
        z_stat.append((e + d_logger) / res.estimate.sd_random_s)
    rms_err = float(np.sqrt(np.mean(np.square(err))))
    rms_z = float(np.sqrt(np.mean(np.square(z))))
    rms_stat = float(np.sqrt(np.mean(np.square(err_stat))))
    rms_z_stat = float(np.sqrt(np.mean(np.square(z_stat))))
    print(
        f"latency bench: rms error {rms_err * 1e3:.3f} ms, rms z {rms_z:.2f},"
        f" rms error less the logger delay error {rms_stat * 1e3:.3f} ms (rms z against"
        f" the scatter term {rms_z_stat:.2f})"
    )
    assert 0.7 <= rms_z <= 1.4
    assert rms_err < 0.8e-3
    assert rms_stat < 0.3e-3
    # the scatter term alone accounts for what is left (the sim's turn is exactly centred)
    assert 0.6 <= rms_z_stat <= 1.5


def test_calibration_scenario_bench(tmp_path):
    s = simulate_project(tmp_path, "calibration", seed=7, duration_s=30.0, reference=False)
    cfg = load_project(tmp_path)
    assert cfg.raw.latency_bench is not None
    for rel in (cfg.raw.latency_bench.scanner, cfg.raw.latency_bench.ahrs):
        assert (tmp_path / rel).stat().st_size > 1000
    assert "latency_scanner" in s.files and s.counts["latency_bench_scan_files"] > 100
    clocks = tomllib.loads((tmp_path / "truth" / "clocks.toml").read_text())
    truth = clocks["latency_bench"]["latency_base_s"]
    png = tmp_path / "products" / "latency_bench.png"
    res = run_latency_bench(tmp_path, plot_path=png)
    assert png.stat().st_size > 10_000
    assert abs(res.latency_s - truth) < 4 * res.sd_latency_s
    assert res.sd_latency_s < 0.001
    assert res.sources == {
        "logger_delay": "options",
        "columns": "capture",
        "shot_period": "sensors.scanner",
    }
    assert (res.shots_per_column, res.columns_per_file) == (300, 2)
    assert res.warnings == []
    doc = json.loads(json.dumps(res.to_dict()))
    assert doc["scanner_latency_s"] == res.latency_s
    assert doc["n_pairs_used"] == res.estimate.n_pairs_used >= 3
    lines = res.summary_lines()
    assert lines[0].startswith("scanner latency") and any("wrote" in x for x in lines)
    # the same project without the bench files: a clear ConfigError
    bare = cfg.model_copy(update={"raw": cfg.raw.model_copy(update={"latency_bench": None})})
    with pytest.raises(ConfigError, match="latency_bench"):
        run_latency_bench(bare, tmp_path)
