"""Simulator core: scenario, kinematics, ray casting, GX scanning, clocks, project file."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.errors import ConfigError
from mobilemap.project import (
    ProjectConfig,
    RawFiles,
    TrajectoryOptions,
    load_project,
    save_project,
)
from mobilemap.records import Calibration
from mobilemap.sim.clocks import LaptopClock, draw_clock
from mobilemap.sim.platform import build_motion, make_track
from mobilemap.sim.scanner import range_sd_m, simulate_scanner, true_pose
from mobilemap.sim.scenario import ClockConfig, get_scenario
from mobilemap.sim.scene import Scene, build_scene
from mobilemap.timebase import leap_seconds_at


@pytest.fixture(scope="module")
def world():
    sc = get_scenario("boulevard", duration_s=120.0)
    track = make_track(sc, np.random.default_rng(1))
    motion = build_motion(sc, np.random.default_rng(2), track=track)
    scene = build_scene(sc, track, np.random.default_rng(3))
    cal = Calibration(
        boresight_rad=tuple(np.deg2rad([180.3, -0.25, 0.4])),
        lever_arm_m=(0.35, 0.22, -0.6),
    )
    scan = simulate_scanner(sc, motion, scene, cal, np.random.default_rng(4))
    return sc, track, motion, scene, cal, scan


# --- scenario ----------------------------------------------------------------------------------


def test_scenarios_and_eras():
    b, t = get_scenario("boulevard"), get_scenario("trailer")
    assert 0.5 <= b.motion.speed_mps <= 0.7
    assert t.motion.speed_mps == pytest.approx(3.3)
    from mobilemap.sim.platform import t0_gps_s

    assert int(leap_seconds_at(t0_gps_s(b))) == 15
    assert int(leap_seconds_at(t0_gps_s(t))) == 18
    with pytest.raises(ConfigError, match="unknown scenario"):
        get_scenario("tram")
    with pytest.raises(ConfigError, match="no time to move"):
        get_scenario("boulevard", duration_s=10.0)


# --- platform ----------------------------------------------------------------------------------


def test_specific_force_at_rest_level_is_minus_g():
    sc = get_scenario("boulevard", duration_s=80.0)
    sc = replace(sc, motion=replace(sc.motion, crossfall=0.0, grade=0.0, heading0_deg=0.0))
    m = build_motion(sc, np.random.default_rng(0))
    g = frames.gravity_ned(m.lat_rad[0], m.h_m[0])
    np.testing.assert_allclose(m.f_b_mps2[0], [0.0, 0.0, -g], atol=1e-9)
    # at rest the gyro reads the Earth rate only
    assert np.linalg.norm(m.omega_ib_b_radps[0]) == pytest.approx(frames.OMEGA_IE, rel=1e-6)
    assert not m.moving[0] and m.moving.any()


def test_specific_force_at_rest_tilted(world):
    _, _, m, *_ = world
    r_n_b = frames.rpy2dcm(m.rpy_rad[0]).T
    g = frames.gravity_ned(m.lat_rad[0], m.h_m[0])
    np.testing.assert_allclose(m.f_b_mps2[0], r_n_b @ [0.0, 0.0, -g], atol=1e-9)


def test_motion_is_smooth_and_consistent(world):
    sc, _, m, *_ = world
    dt = 1.0 / sc.motion_rate_hz
    # velocity derivative matches the acceleration (C2 position)
    acc_fd = np.gradient(m.vel_ned_mps, dt, axis=0)
    assert np.max(np.abs(acc_fd - m.acc_ned_mps2)[5:-5]) < 2e-3
    jerk = np.abs(np.diff(m.acc_ned_mps2, axis=0)) / dt
    assert jerk.max() < 5.0
    assert np.rad2deg(np.abs(m.rpy_rad[:, :2])).max() < 5.0
    # integrating the body rate (minus Earth and transport rates) reproduces the attitude
    w_ie = frames.earth_rate_ned(m.lat_rad)
    w_en = frames.transport_rate_ned(m.lat_rad, m.h_m, m.vel_ned_mps)
    r = frames.rpy2dcm(m.rpy_rad)
    w_nb = m.omega_ib_b_radps - np.einsum("nji,nj->ni", r, w_ie + w_en)
    k = 3000
    w_mid = 0.5 * (w_nb[k] + w_nb[k + 1])
    from scipy.spatial.transform import Rotation

    r1 = r[k] @ Rotation.from_rotvec(w_mid * dt).as_matrix()
    assert np.linalg.norm(r1 - r[k + 1]) < 1e-6
    # speed as configured
    v = np.linalg.norm(m.vel_ned_mps[m.moving], axis=1)
    assert 0.4 < np.median(v) < 0.8


# --- scene -------------------------------------------------------------------------------------


def _one_wall_scene(material: int = 3) -> Scene:
    return Scene(
        p0=np.array([[10.0, -5.0, -10.0]]),
        u=np.array([[0.0, 10.0, 0.0]]),
        v=np.array([[0.0, 0.0, 9.0]]),  # from 10 m up to 1 m above the road
        material=np.array([material]),
        sphere_center=np.array([[5.0, 20.0, -5.0]]),
        sphere_radius=np.array([2.0]),
        mask_zones=np.zeros((0, 4)),
        foliage_density_per_m=0.5,
    )


def test_cast_wall_ground_sky():
    s = _one_wall_scene()
    o = np.zeros((4, 3))
    o[:, 2] = -1.5
    d = np.array([[1.0, 0.0, 0.0], [0.6, 0.0, 0.8], [0.0, 0.0, -1.0], [1.0, 0.0, -0.05]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = s.cast(o, d, np.zeros((4, 2)))
    assert h.range_m[0] == pytest.approx(10.0)
    assert h.material[0] == 3 and h.cos_incidence[0] == pytest.approx(1.0)
    assert h.range_m[1] == pytest.approx(1.5 / 0.8) and h.material[1] == 0  # the road
    assert not np.isfinite(h.range_m[2]) and h.material[2] == -1  # sky
    assert h.range_m[3] == pytest.approx(10.0 / d[3, 0])


def test_foliage_returns_with_beer_lambert_probability():
    s = _one_wall_scene()
    n = 20000
    o = np.tile([5.0, 10.0, -5.0], (n, 1))
    d = np.tile([0.0, 1.0, 0.0], (n, 1))  # through the crown centre: chord 4 m
    rng = np.random.default_rng(0)
    h = s.cast(o, d, rng.random((n, 2)))
    ret = h.material == 8
    assert ret.mean() == pytest.approx(1.0 - np.exp(-0.5 * 4.0), abs=0.015)
    assert np.all((h.range_m[ret] >= 8.0) & (h.range_m[ret] <= 12.0))
    # opaque mode (sky masking) always blocks
    assert np.all(s.cast(o[:10], d[:10], opaque=True).material == 8)


def test_street_scene_and_sky_mask(world):
    sc, track, m, scene, *_ = world
    assert scene.n_rectangles > 100 and scene.sphere_radius.size > 3
    mats = set(scene.material.tolist())
    assert {0, 1, 2, 3, 4, 6} <= mats or {1, 2, 3, 4, 6} <= mats
    masked = scene.sky_masked(m.pos_ned_m[::10] + [0, 0, -1.0])
    assert masked.any() and not masked[0]
    # masked exactly where a canopy or arcade lies over the track
    z0, z1 = scene.mask_zones[0, :2]
    ne, _, _ = track.at(np.array([0.5 * (z0 + z1), z1 + 30.0]))
    under = np.array([[ne[0, 0], ne[0, 1], -2.0], [ne[1, 0], ne[1, 1], -2.0]])
    assert scene.sky_masked(under).tolist()[0] is True


def test_cast_speed():
    # 1.2 M rays must take seconds, not minutes (the 10-minute survey budget)
    sc = get_scenario("boulevard")
    track = make_track(sc, np.random.default_rng(1))
    scene = build_scene(sc, track, np.random.default_rng(3))
    n = 200_000
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 300, n)
    ne, psi, _ = track.at(s)
    o = np.column_stack([ne, np.full(n, -1.5)])
    el = rng.uniform(-0.3, 0.7, n)
    az = psi + np.pi / 2
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
    scene.cast(o[:10], d[:10], rng.random((10, 2)))
    import time

    t = time.perf_counter()
    h = scene.cast(o, d, rng.random((n, 2)), max_range_m=200.0)
    assert time.perf_counter() - t < 2.0
    assert np.isfinite(h.range_m).mean() > 0.5


# --- scanner -----------------------------------------------------------------------------------


def test_scanner_rates_mirror_and_files(world):
    sc, _, m, _, _, scan = world
    cfg = sc.scanner
    n_v = scan.shots_per_column
    assert n_v == 600
    dt = np.diff(scan.t_gps_s.reshape(-1, n_v), axis=1)
    np.testing.assert_allclose(dt, 1.0 / cfg.shot_rate_hz, atol=3e-7)  # float64 at 1e9 s
    # profiles per second (pauses excluded) between 3 and 4
    col_t = scan.t_gps_s[::n_v]
    gaps = np.diff(col_t)
    rate = 1.0 / np.median(gaps)
    assert 3.0 <= rate <= 4.0
    assert rate == pytest.approx(cfg.shot_rate_hz / (n_v + 1), rel=1e-4)
    # the mirror alternates: up, then down
    v = scan.v_true_rad.reshape(-1, n_v)
    assert np.all(np.diff(v[0]) > 0) and np.all(np.diff(v[1]) < 0)
    # one file per pair, announced latency after its last shot
    assert len(scan.files) * 2 == col_t.size
    f = scan.files[3]
    assert f.t_last_shot_gps_s == scan.t_gps_s[8 * n_v - 1]
    lat = np.array([x.latency_s for x in scan.files])
    assert np.all((lat > 0.008) & (lat < 0.022))


def test_scanner_pauses(world):
    sc, _, _, _, _, scan = world
    assert scan.pauses_gps_s.shape[0] >= 1
    dur = np.diff(scan.pauses_gps_s, axis=1).ravel()
    assert np.all((dur >= 0.5) & (dur <= 5.0))
    n_v = scan.shots_per_column
    gaps = np.diff(scan.t_gps_s[::n_v])
    normal = np.median(gaps)
    assert np.sum(gaps > normal + 0.4) == scan.pauses_gps_s.shape[0]
    np.testing.assert_allclose(np.sort(gaps)[-dur.size :], np.sort(dur + normal), atol=1e-6)


def test_range_noise_and_zero_shots(world):
    sc, _, _, _, _, scan = world
    rec = scan.recorded
    z = scan.is_zero
    assert 0.05 < z.mean() < 0.8
    assert np.all(rec.range_m[z] == 0.0) and np.all(rec.xyz_s_m[z] == 0.0)
    assert np.all(rec.intensity[z] == 0) and np.all(rec.intensity[~z] > 0)
    ok = ~z
    e = (rec.range_m[ok] - scan.range_true_m[ok]) / range_sd_m(sc.scanner, scan.range_true_m[ok])
    assert np.std(e) == pytest.approx(1.0, abs=0.1)
    assert abs(np.mean(e)) < 0.05
    # x, y, z recomputed from the noisy spherical values (eq. 6.3)
    xyz = frames.spherical2scanner(rec.range_m, rec.h_angle_rad, rec.v_angle_rad)
    np.testing.assert_allclose(rec.xyz_s_m[ok], xyz[ok], atol=1e-4)
    # the model: 12 mm at 100 m
    assert range_sd_m(sc.scanner, np.array([100.0]))[0] == pytest.approx(0.012)


def test_truth_georeferencing_motion_level(world):
    """Eq. 7.14 with the true pose, measurement and calibration gives the true point (1e-6 m)."""
    _, _, m, _, cal, scan = world
    ok = np.flatnonzero(~scan.is_zero)[::7]
    lat, lon, h, r_b_n = true_pose(m, scan.t_gps_s[ok])
    r_s_b = frames.boresight2dcm(*cal.boresight_rad)
    body = scan.xyz_true_s_m[ok] @ r_s_b.T + np.asarray(cal.lever_arm_m)
    d_n = np.einsum("nij,nj->ni", r_b_n, body)
    d_e = np.einsum("nji,nj->ni", frames.dcm_ecef2ned(lat, lon), d_n)
    x, y, z = frames.geodetic2ecef(lat, lon, h)
    p = np.column_stack([x, y, z]) + d_e
    hit = scan.hit_ned_m[ok]
    xe, ye, ze = frames.ned2ecef(hit[:, 0], hit[:, 1], hit[:, 2], m.lat0_rad, m.lon0_rad, m.h0_m)
    err = np.linalg.norm(p - np.column_stack([xe, ye, ze]), axis=1)
    assert err.max() < 1e-6


def test_scanner_deterministic(world):
    sc, _, m, scene, cal, scan = world
    again = simulate_scanner(sc, m, scene, cal, np.random.default_rng(4))
    assert again.recorded == scan.recorded
    np.testing.assert_array_equal(again.t_gps_s, scan.t_gps_s)


# --- clocks ------------------------------------------------------------------------------------


def test_laptop_clock():
    cfg = ClockConfig()
    clk = draw_clock(cfg, 1e9, np.random.default_rng(0))
    assert 3600 - 40 <= clk.offset_s <= 3600 + 40 and 10 <= abs(clk.drift_ppm) <= 60
    t = 1e9 + np.array([0.0, 100.0, 1000.0])
    pc = clk.gps2pc(t)
    np.testing.assert_array_equal(pc, np.round(pc * 1e6) / 1e6)
    np.testing.assert_allclose(clk.pc2gps(pc), t, atol=2e-6)
    d = np.diff(pc)
    np.testing.assert_allclose(d, np.diff(t) * (1 + clk.drift_ppm * 1e-6), atol=2e-6)
    fixed = LaptopClock(t0_gps_s=1e9, offset_s=2.0, drift_ppm=0.0)
    from mobilemap.timebase import gps2unix

    assert fixed.gps2pc(np.array([1e9]))[0] == pytest.approx(gps2unix(1e9) + 2.0, abs=1e-6)


# --- project file ------------------------------------------------------------------------------


def test_project_roundtrip_and_errors(tmp_path):
    cfg = ProjectConfig(
        name="x",
        gps_week=1580,
        leap_seconds=15,
        raw=RawFiles(rtk="raw/rtk.nmea", ahrs_runs=["a.bin", "b.bin"]),
    )
    p = save_project(cfg, tmp_path)
    assert load_project(tmp_path) == cfg
    assert load_project(p).raw.ahrs_runs == ["a.bin", "b.bin"]
    p.write_text('gps_week = 1580\n[crs]\noutput = "EPSG:999999"\n')
    with pytest.raises(ConfigError, match=r"\[crs\] output = .EPSG:999999.: CRS"):
        load_project(p)
    p.write_text("gps_week = 1580\nbogus = 1\n")
    with pytest.raises(ConfigError, match="bogus"):
        load_project(p)
    p.write_text("gps_week = [\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_project(p)
    with pytest.raises(ConfigError, match="no such project file"):
        load_project(tmp_path / "missing.toml")


def test_stage_options_are_tables() -> None:
    """[options.<stage>]: the validated table with its defaults, a clear error when not a table."""
    cfg = ProjectConfig(gps_week=1580, options={"sync": {"latency_s": 0.012}})
    sync = cfg.stage_options("sync")
    assert sync["latency_s"] == 0.012 and sync["clock_source"] == "auto"
    assert "sd_latency_s" not in sync  # absent: the next source gives it
    assert cfg.trajectory_options() == TrajectoryOptions.model_validate({})
    assert cfg.stage_options("georeference") == {}
    with pytest.raises(ConfigError, match=r"\[options.georeference\] must be a table"):
        ProjectConfig(gps_week=1580, options={"georeference": 3})
