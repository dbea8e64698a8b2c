"""The laptop clock from NMEA ZDA sentences, AHRS/ZDA cross-check, clock source choice (7.5.1)."""

from __future__ import annotations

import datetime as dt
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mobilemap import timebase
from mobilemap.errors import ChecksumError, ConfigError, ParseError
from mobilemap.io.arrival_csv import read_arrival_csv
from mobilemap.io.nmea import read_zda, write_nmea
from mobilemap.pipeline.clock_step import laptop_clock
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.sync_step import run_sync
from mobilemap.project import (
    GnssSensor,
    ProjectConfig,
    RawFiles,
    Sensors,
    load_project,
    save_project,
)
from mobilemap.records import GnssFixes
from mobilemap.sim.clocks import LaptopClock
from mobilemap.sim.nmea_link import nmea_epochs, write_rtk_arrival
from mobilemap.sim.project import simulate_project
from mobilemap.sim.scenario import ClockConfig
from mobilemap.sync.clock_sources import DEFAULT_RTK_OUTPUT_DELAY_S, DEFAULT_SD_RTK_OUTPUT_DELAY_S

T0 = timebase.datetime2gps(dt.datetime(2010, 4, 21, 10, 0, 0, tzinfo=dt.UTC))


def _fixes(n: int, rng: np.random.Generator, t0: float = T0) -> GnssFixes:
    t = t0 + 0.1 * np.arange(n)
    t = t[rng.random(n) > 0.05]  # a few epochs without a fix (no sentence at all)
    m = t.size
    return GnssFixes(
        t_gps_s=t,
        lat_rad=np.full(m, 0.8478) + rng.normal(0, 1e-7, m),
        lon_rad=np.full(m, 0.1355) + rng.normal(0, 1e-7, m),
        h_m=np.full(m, 190.0),
        quality=np.full(m, 4, np.int8),
        n_sats=np.full(m, 9, np.int16),
        hdop=np.full(m, 1.1, np.float32),
        sd_n_m=np.full(m, 0.01),
        sd_e_m=np.full(m, 0.01),
        sd_d_m=np.full(m, 0.02),
        vel_ned_mps=np.tile([3.0, 1.0, 0.0], (m, 1)),
        undulation_m=np.full(m, 49.5),
    )


def _clock_of(truth: dict) -> LaptopClock:
    lap = truth["laptop"]
    return LaptopClock(lap["t0_gps_s"], lap["offset_s"], lap["drift_ppm"])


def _zda_project(d: Path, seed: int, n: int = 300) -> tuple[LaptopClock, float]:
    """A project with only the RTK log and its arrival stamps; returns the clock, output delay."""
    rng = np.random.default_rng(seed)
    (d / "raw").mkdir(parents=True)
    fx = _fixes(n, rng)
    write_nmea(d / "raw" / "rtk.nmea", fx)
    blob = (d / "raw" / "rtk.nmea").read_bytes()
    clock = LaptopClock(T0, 3600.0 + rng.uniform(-30, 30), rng.uniform(-60, 60), 20e-6)
    _, link = write_rtk_arrival(
        d / "raw" / "rtk_arrival.csv", blob, fx.t_gps_s, clock, ClockConfig(), rng
    )
    cfg = ProjectConfig(
        gps_week=int(timebase.gps2week_tow(T0)[0]),
        raw=RawFiles(rtk="raw/rtk.nmea", rtk_arrival="raw/rtk_arrival.csv"),
        sensors=Sensors(rtk=GnssSensor(format="nmea", rate_hz=10.0)),
        options={"sync": {"rtk_baud": 115200, "rtk_logger_delay_s": 0.002,
                          "sd_rtk_logger_delay_s": 0.0005}},
    )  # fmt: skip
    save_project(cfg, d / "project.toml")
    return clock, link.output_delay_s


# --- simulator --------------------------------------------------------------------------------


def test_rtk_arrival_model_and_reproducibility(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    fx = _fixes(200, rng)
    write_nmea(tmp_path / "rtk.nmea", fx)
    blob = (tmp_path / "rtk.nmea").read_bytes()
    clock = LaptopClock(T0, 3600.0, 25.0, 0.0)
    cc = ClockConfig()
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    t_pc, link = write_rtk_arrival(a, blob, fx.t_gps_s, clock, cc, np.random.default_rng(9))
    write_rtk_arrival(b, blob, fx.t_gps_s, clock, cc, np.random.default_rng(9))
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().splitlines()[0] == "sentence_index,byte_offset,t_pc_s"
    off, t_read = read_arrival_csv(a, what="sentence")
    np.testing.assert_array_equal(t_read, t_pc)
    o, end, ep = nmea_epochs(blob)
    np.testing.assert_array_equal(off, o)
    assert ep[-1] + 1 == len(fx) and np.all(np.diff(ep) >= 0)
    assert cc.rtk_output_delay_s_range[0] <= link.output_delay_s <= cc.rtk_output_delay_s_range[1]
    # delay after the epoch minus the modelled fixed part: one-sided jitter, small
    first = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    wire = (end - o[first][ep]) * 10.0 / cc.rtk_baud
    extra = clock.pc2gps(t_pc) - fx.t_gps_s[ep] - link.output_delay_s - wire - cc.rtk_delay_s
    assert extra.min() > -5e-6  # never early (quantisation only)
    assert extra.min() < 2e-4
    assert 1e-3 < np.mean(extra) < 4e-3  # output jitter 2 ms + logger 0.5 ms on average


# --- reader -----------------------------------------------------------------------------------


def test_read_zda_bursts_and_damage(tmp_path: Path) -> None:
    fx = _fixes(20, np.random.default_rng(1))
    write_nmea(tmp_path / "r.nmea", fx)
    blob = (tmp_path / "r.nmea").read_bytes()
    z = read_zda(blob).data
    assert len(z) == len(fx)
    np.testing.assert_allclose(z.t_gps_s, fx.t_gps_s, atol=6e-4)  # ms in the sentence
    lines = blob.split(b"\r\n")
    assert lines[3].startswith(b"$GPZDA") and z.byte_offset[0] == sum(len(s) + 2 for s in lines[:3])
    assert z.burst_offset[0] == 0 and z.end_offset[0] == z.byte_offset[0] + len(lines[3]) + 2
    np.testing.assert_array_equal(z.burst_offset[1:], z.end_offset[:-1])  # bursts back to back
    # a damaged ZDA: raise names the line; skip counts it and keeps the others
    bad = blob.replace(lines[7], lines[7][:-2] + b"00")
    with pytest.raises(ChecksumError, match="line 8"):
        read_zda(bad)
    r = read_zda(bad, on_error="skip")
    assert len(r.data) == len(fx) - 1 and r.report.rejected_by_reason["checksum"] == 1


# --- ZDA clock over seeds (small projects with the RTK log only) ------------------------------


def test_zda_clock_normalised_error_over_seeds(tmp_path: Path) -> None:
    z_all, err_known = [], []
    for seed in range(20):
        d = tmp_path / f"p{seed}"
        clock, d_out = _zda_project(d, seed)
        cfg = load_project(d)
        r = laptop_clock(ProjectInputs(cfg, d))  # auto: no AHRS, so ZDA
        assert r.source == "zda" and r.cross_check is None and set(r.fits) == {"zda"}
        m = r.fit.model
        assert m.sd_offset_s == pytest.approx(np.hypot(DEFAULT_SD_RTK_OUTPUT_DELAY_S, 5e-4), 1e-3)
        t = np.linspace(r.fit.t_pc_s.min(), r.fit.t_pc_s.max(), 5)
        e = m.pc2gps(t) - clock.pc2gps(t)
        z_all.append(e / m.sd_at(t, include_scatter=False))
        # the error is the default delay's error (plus the envelope's ~0.2 ms)
        assert e[2] == pytest.approx(DEFAULT_RTK_OUTPUT_DELAY_S - d_out, abs=1e-3)
        known = laptop_clock(
            ProjectInputs(cfg, d), rtk_output_delay_s=d_out, sd_rtk_output_delay_s=0.0
        ).fit
        err_known.append(known.model.pc2gps(t[2]) - clock.pc2gps(t[2]))
    z = np.concatenate(z_all)
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.6 < rms < 1.4, rms
    assert np.abs(z).max() < 2.0  # a uniform's error never exceeds sqrt(3) sd
    # with the true output delay only the envelope and the logger remain: < 1 ms
    assert np.abs(err_known).max() < 1e-3


# --- simulated projects: AHRS and ZDA together ------------------------------------------------


@pytest.fixture(scope="module")
def projects(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = []
    for seed in (1, 2, 3):
        d = tmp_path_factory.mktemp(f"clk{seed}") / "p"
        simulate_project(d, "boulevard", seed, duration_s=30.0, camera=False, reference=False)
        out.append(d)
    return out


def test_simulated_project_has_rtk_arrival(projects: list[Path]) -> None:
    d = projects[0]
    cfg = load_project(d)
    assert cfg.raw.rtk_arrival == "raw/rtk_arrival.csv"
    truth = tomllib.loads((d / "truth" / "clocks.toml").read_text())
    link = truth["rtk_link"]
    assert link["baud"] == 115200 and 0.02 <= link["output_delay_s"] <= 0.06
    off, _ = read_arrival_csv(d / cfg.raw.rtk_arrival)
    assert off.size == len(nmea_epochs((d / "raw" / "rtk.nmea").read_bytes())[0])


def test_ahrs_and_zda_fits_against_truth_and_cross_check(projects: list[Path]) -> None:
    zs, xs = [], []
    for d in projects:
        truth = tomllib.loads((d / "truth" / "clocks.toml").read_text())
        clock = _clock_of(truth)
        r = laptop_clock(ProjectInputs(load_project(d), d))
        assert r.source == "ahrs" and set(r.fits) == {"ahrs", "zda"}
        x = r.cross_check
        assert x is not None and x.sources == ("ahrs", "zda")
        err = {}
        for k, f in r.fits.items():
            err[k] = float(f.model.pc2gps(x.t_pc_s) - clock.pc2gps(x.t_pc_s))
            zs.append(err[k] / float(f.model.sd_at(x.t_pc_s, include_scatter=False)))
        assert abs(err["ahrs"]) < 1e-3
        # the cross-check is the difference of the two errors, and it is consistent
        assert x.difference_s == pytest.approx(err["ahrs"] - err["zda"], abs=1e-9)
        assert x.sd_s == pytest.approx(np.hypot(0.0005, DEFAULT_SD_RTK_OUTPUT_DELAY_S), rel=0.02)
        assert x.consistent and not r.warnings
        xs.append(x.normalised)
    assert np.abs(zs).max() < 3.0
    assert np.abs(xs).max() < 2.0


def test_sync_with_zda_clock_within_sd(projects: list[Path]) -> None:
    d = projects[0]
    truth = np.loadtxt(d / "truth" / "shots.csv.gz", delimiter=",", skiprows=1, usecols=(0, 1))
    r = run_sync(d, clock_source="zda", write=False)
    assert r.clock_source == "zda"
    np.testing.assert_array_equal(r.shots.shot_id, truth[:, 0].astype(np.uint64))
    err = r.shots.t_gps_s - truth[:, 1]
    assert np.all(np.abs(err) < 3.0 * r.shots.sd_t_s)
    assert np.median(r.shots.sd_t_s) > 0.01  # the output delay's sd is in every shot's sd
    doc = r.to_dict()
    assert doc["clock_source"] == "zda" and doc["clock_cross_check"]["consistent"]
    assert any("clock cross-check: ahrs - zda" in ln for ln in r.summary_lines())
    # the AHRS clock (auto) is the sharper one
    r_a = run_sync(d, write=False)
    assert r_a.clock_source == "ahrs"
    assert np.median(r_a.shots.sd_t_s) < 0.5 * np.median(r.shots.sd_t_s)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("products", "truth"))
    return dst


def _edit_project(d: Path, old: str, new: str) -> None:
    p = d / "project.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new))


def test_clock_source_choice_and_missing_files(projects: list[Path], tmp_path: Path) -> None:
    d = _copy(projects[1], tmp_path / "p")
    cfg = load_project(d)
    assert laptop_clock(ProjectInputs(cfg, d), clock_source="zda").source == "zda"
    with pytest.raises(ConfigError, match="clock_source 'gps'"):
        laptop_clock(ProjectInputs(cfg, d), clock_source="gps")
    _edit_project(d, "[options.sync]\n", '[options.sync]\nclock_source = "zda"\n')
    assert laptop_clock(ProjectInputs(load_project(d), d)).source == "zda"
    # the AHRS arrival log named but absent: auto falls back to ZDA, "ahrs" says what is missing
    (d / "raw" / "ahrs_arrival.csv").unlink()
    _edit_project(d, 'clock_source = "zda"\n', "")
    cfg = load_project(d)
    r = laptop_clock(ProjectInputs(cfg, d))
    assert r.source == "zda" and r.cross_check is None
    with pytest.raises(ConfigError, match=r"missing: the file raw/ahrs_arrival\.csv"):
        laptop_clock(ProjectInputs(cfg, d), clock_source="ahrs")
    # neither source: the error says what each needs
    (d / "raw" / "rtk_arrival.csv").unlink()
    with pytest.raises(ConfigError, match=r"AHRS needs .*ahrs_arrival.*ZDA sentences need .*rtk"):
        run_sync(d, write=False)


def test_damaged_rtk_arrival_is_a_clear_error(projects: list[Path], tmp_path: Path) -> None:
    d = _copy(projects[2], tmp_path / "p")
    p = d / "raw" / "rtk_arrival.csv"
    good = p.read_text().splitlines()
    cases = [
        (good[:5] + ["5,1000,12x.5"] + good[6:], r"rtk_arrival\.csv, line 6.*t_pc_s '12x\.5'"),
        (good[:3] + ["3,40"] + good[4:], r"line 4.*2 fields.*expected 3"),
        (["index,offset,t"] + good[1:], r"line 1.*lacks columns \['byte_offset', 't_pc_s'\]"),
        (good[:4] + [good[2]] + good[5:], r"line 5.*byte_offset \d+ after \d+"),
        (good[:2] + ["1,-7,1271847600.0"] + good[3:], r"line 3.*non-negative integer"),
    ]
    for lines, pattern in cases:
        p.write_text("\n".join(lines) + "\n")
        with pytest.raises(ParseError, match=pattern):
            laptop_clock(ProjectInputs(load_project(d), d), clock_source="zda")
        # as the cross-check's source under "raise" too; under "warn" only the check is lost
        with pytest.raises(ParseError, match=pattern):
            laptop_clock(ProjectInputs(load_project(d), d))
        r = laptop_clock(ProjectInputs(load_project(d), d, "skip"))
        assert r.source == "ahrs" and r.cross_check is None
        assert any("from zda not fitted" in w for w in r.warnings)
    p.write_bytes(b"sentence_index,byte_offset,t_pc_s\n0,0,1.5\xff\n")
    with pytest.raises(ParseError, match="non-ASCII"):
        read_arrival_csv(p)
