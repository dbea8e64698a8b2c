"""simulate_project: the survey folder, its raw files read back, and the truth's consistency."""

from __future__ import annotations

import gzip
import hashlib
import tomllib

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.io.ahrs440 import read_ahrs440
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.gx import read_gx
from mobilemap.io.nmea import read_nmea
from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.trajectory_csv import read_trajectory_csv
from mobilemap.io.ubx import read_ubx
from mobilemap.project import load_project
from mobilemap.records import Motion
from mobilemap.sim.project import simulate_project
from mobilemap.sim.project_common import to_output_crs
from mobilemap.sim.scanner import true_pose

DURATION = 70.0


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("boulevard")
    return simulate_project(out, "boulevard", seed=7, duration_s=DURATION)


def _digests(root):
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
def test_same_seed_same_bytes(sim, tmp_path):
    again = simulate_project(tmp_path / "b", "boulevard", seed=7, duration_s=DURATION)
    a, b = _digests(sim.out_dir), _digests(again.out_dir)
    assert a.keys() == b.keys() and len(a) >= 13
    assert a == b
    other = simulate_project(tmp_path / "c", "boulevard", seed=8, duration_s=DURATION)
    assert _digests(other.out_dir)["raw/scanner.pcap"] != a["raw/scanner.pcap"]


def test_project_file(sim):
    cfg = load_project(sim.out_dir)
    assert cfg.gps_week == 1580 and cfg.leap_seconds == 15
    assert cfg.crs.output == "EPSG:2154" and cfg.crs.height == "ellipsoidal"
    assert cfg.simulation is not None and cfg.simulation.seed == 7
    for rel in (cfg.raw.rtk, cfg.raw.hs, cfg.raw.ahrs, cfg.raw.ahrs_arrival, cfg.raw.scanner):
        assert rel is not None and cfg.resolve(rel, sim.out_dir).is_file()
    assert cfg.sensors.scanner is not None and cfg.sensors.scanner.shots_per_column == 600
    assert sim.files["project"] == sim.out_dir / "project.toml"


def test_raw_files_read_back_without_rejects(sim):
    d = sim.out_dir / "raw"
    rtk = read_nmea(d / "rtk.nmea")
    assert len(rtk.data) == sim.counts["rtk_fixes"] and rtk.report.rejected == 0
    hs = read_ubx(d / "hs.ubx", week=1580)
    assert len(hs.data) == sim.counts["hs_fixes"] and hs.report.rejected == 0
    ah = read_ahrs440(d / "ahrs.bin", week=1580)
    assert len(ah.data.solution) == sim.counts["ahrs_packets"] and ah.report.rejected == 0
    arr = np.genfromtxt(d / "ahrs_arrival.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(arr["byte_offset"], ah.data.byte_offset)
    cap = read_scanner_capture(d / "scanner.pcap")
    assert cap.report.rejected == 0
    assert len(cap.data.announcements.t_pc_s) == sim.counts["scan_files"]
    assert len(cap.data.files) == sim.counts["scan_files"]
    npz = np.load(sim.out_dir / "truth" / "shots_scanner.npz")
    first = 0
    for f in cap.data.files[:5]:
        assert f.complete
        g = read_gx(f.data, first_shot_id=first)
        assert g.report.rejected == 0
        sh = g.data.shots
        sl = slice(first, first + len(sh))
        np.testing.assert_array_equal(sh.range_m, npz["range_rec_m"][sl])
        np.testing.assert_array_equal(sh.xyz_s_m, npz["xyz_rec_s_m"][sl])
        np.testing.assert_array_equal(sh.h_angle_rad, npz["h_rec_rad"][sl])
        first += len(sh)


def test_laptop_clock_in_arrival_and_capture(sim):
    clk = tomllib.loads((sim.out_dir / "truth" / "clocks.toml").read_text())
    lap = clk["laptop"]
    ah = read_ahrs440(sim.out_dir / "raw" / "ahrs.bin", week=1580).data
    arr = np.genfromtxt(sim.out_dir / "raw" / "ahrs_arrival.csv", delimiter=",", names=True)
    from mobilemap.timebase import gps2unix

    t = ah.solution.t_gps_s
    model = (
        np.asarray(gps2unix(t)) + lap["offset_s"] + lap["drift_ppm"] * 1e-6 * (t - lap["t0_gps_s"])
    )
    delay = arr["t_pc_s"] - model
    wire = clk["ahrs_link"]["packet_bytes"] * 10.0 / clk["ahrs_link"]["baud"]
    assert np.all(delay > wire) and np.all(delay < wire + 0.02)
    sc = clk["scanner"]
    t_ann = np.asarray(sc["t_last_shot_gps_s"]) + np.asarray(sc["latency_s"])
    cap = read_scanner_capture(sim.out_dir / "raw" / "scanner.pcap").data
    pc = (
        np.asarray(gps2unix(t_ann))
        + lap["offset_s"]
        + lap["drift_ppm"] * 1e-6 * (t_ann - lap["t0_gps_s"])
    )
    np.testing.assert_allclose(cap.announcements.t_pc_s, pc, atol=1e-4)


def _truth_points(root, motion: Motion, idx: np.ndarray) -> np.ndarray:
    cal = read_calibration_toml(root / "truth" / "calibration.toml")
    z = np.load(root / "truth" / "shots_scanner.npz")
    lat, lon, h, r_b_n = true_pose(motion, z["t_gps_s"][idx])
    body = z["xyz_true_s_m"][idx] @ frames.boresight2dcm(*cal.boresight_rad).T + np.asarray(
        cal.lever_arm_m
    )
    d_e = np.einsum(
        "nji,nj->ni", frames.dcm_ecef2ned(lat, lon), np.einsum("nij,nj->ni", r_b_n, body)
    )
    p = np.column_stack(frames.geodetic2ecef(lat, lon, h)) + d_e
    la, lo, hh = frames.ecef2geodetic(p[:, 0], p[:, 1], p[:, 2])
    return np.column_stack(to_output_crs("EPSG:2154", la, lo, hh))


def test_truth_files_georeference_consistently(sim):
    root = sim.out_dir
    with gzip.open(root / "truth" / "shots.csv.gz", "rt") as f:
        head = f.readline().strip()
        tab = np.loadtxt(f, delimiter=",", usecols=range(7))
    assert head == "shot_id,t_gps_s,x,y,z,is_zero,surface_id,surface_class"
    assert tab.shape[0] == sim.counts["shots"]
    np.testing.assert_array_equal(tab[:, 0], np.arange(tab.shape[0]))
    zero = tab[:, 5] == 1
    assert zero.sum() == sim.counts["zero_shots"] and np.all(np.isnan(tab[zero, 2:5]))
    idx = np.flatnonzero(~zero)[::11]
    # full-precision trajectory: within 1e-6 m
    motion = Motion.load(root / "truth" / "trajectory.npz")
    p = _truth_points(root, motion, idx)
    assert np.abs(p - tab[idx, 2:5]).max() < 1e-6
    # the CSV trajectory: within its printed precision (1e-10 deg, 1e-4 m, 1e-8 deg)
    traj = read_trajectory_csv(root / "truth" / "trajectory.csv").data
    m_csv = motion.replace(
        lat_rad=traj.lat_rad, lon_rad=traj.lon_rad, h_m=traj.h_m, rpy_rad=traj.rpy_rad
    )
    p2 = _truth_points(root, m_csv, idx)
    assert np.abs(p2 - tab[idx, 2:5]).max() < 2e-4


def test_outages_where_the_sky_is_masked(sim):
    z = np.load(sim.out_dir / "truth" / "sky.npz")
    t, masked = z["t_gps_s"], z["masked"]
    assert masked.any() and sim.outages_s.shape[0] >= 1
    dur = np.diff(sim.outages_s, axis=1).ravel()
    assert np.all((dur >= 5.0) & (dur <= 90.0))
    rtk = read_nmea(sim.out_dir / "raw" / "rtk.nmea").data
    inside = np.interp(rtk.t_gps_s, t, masked.astype(float)) > 0.99
    assert not inside.any()


def test_calibration_scenario(tmp_path):
    s = simulate_project(tmp_path, "calibration", seed=3, duration_s=80.0)
    cfg = load_project(tmp_path)
    assert cfg.calibration.source == "targets" and len(cfg.raw.ahrs_runs) == 4
    for rel in cfg.raw.ahrs_runs:
        r = read_ahrs440(tmp_path / rel, week=1580)
        assert len(r.data.solution) > 100 and r.report.rejected == 0
    rows = np.genfromtxt(
        tmp_path / "raw" / "targets.csv", delimiter=",", names=True, dtype=None, encoding="ascii"
    )
    assert rows.size >= 4
    # targets georeferenced with the true calibration and static pose land on their coordinates
    motion = Motion.load(tmp_path / "truth" / "trajectory.npz")
    cal = read_calibration_toml(tmp_path / "truth" / "calibration.toml")
    xyz_s = np.column_stack([rows["x_s_m"], rows["y_s_m"], rows["z_s_m"]])
    r_b_n = frames.rpy2dcm(motion.rpy_rad[0])
    body = xyz_s @ frames.boresight2dcm(*cal.boresight_rad).T + np.asarray(cal.lever_arm_m)
    ned = motion.pos_ned_m[0] + body @ r_b_n.T
    la, lo, hh = frames.ned2geodetic(
        ned[:, 0], ned[:, 1], ned[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    x, y, z = to_output_crs("EPSG:2154", la, lo, hh)
    err = np.column_stack([x - rows["x_m"], y - rows["y_m"], z - rows["z_m"]])
    assert 1e-4 < np.abs(err).max() < 0.01  # the observation noise, 2 mm
    assert s.counts["targets"] == rows.size
