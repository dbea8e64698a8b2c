"""The simulated camera: pinhole geometry, rendered texture, file times, determinism."""

from __future__ import annotations

import csv
import hashlib
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from mobilemap import frames
from mobilemap.errors import ConfigError
from mobilemap.sim.camera import (
    InteriorOrientation,
    PhotoRenderer,
    camera_poses,
    draw_camera_calibration,
    photo_times,
    project_points,
    read_camera_toml,
    write_camera_toml,
    write_photos,
    write_png,
)
from mobilemap.sim.clocks import draw_clock
from mobilemap.sim.platform import build_motion, make_track, t0_gps_s
from mobilemap.sim.project import _rngs, draw_calibration
from mobilemap.sim.project_common import to_output_crs
from mobilemap.sim.scenario import get_scenario
from mobilemap.sim.scene import _MID, build_scene

SOLID_WALLS = [_MID[m] for m in ("facade", "gable", "balcony")]


@pytest.fixture(scope="module")
def world():
    sc = get_scenario("boulevard", duration_s=60.0)
    sc = replace(sc, camera=replace(sc.camera, interval_s=2.0))
    rng = _rngs(11)
    track = make_track(sc, rng["track"])
    motion = build_motion(sc, rng["motion"], track=track)
    scene = build_scene(sc, track, rng["scene"])
    cal = draw_calibration(sc, rng["calibration"])
    cal = draw_camera_calibration(cal, sc.camera, np.random.default_rng(3))
    clock = draw_clock(sc.clock, t0_gps_s(sc), rng["clock"])
    return sc, motion, scene, cal, clock


@pytest.fixture(scope="module")
def shot(world, tmp_path_factory):
    sc, motion, scene, cal, clock = world
    out = tmp_path_factory.mktemp("cam")
    res = write_photos(
        out, sc.camera, motion, scene, cal, clock, sc.output_crs, np.random.default_rng(5)
    )
    return out, res


def _png(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def _csv(path) -> dict[str, np.ndarray]:
    """Columns of a CSV with a header (numbers as float, the file column as str)."""
    with open(path, encoding="ascii") as f:
        rows = list(csv.DictReader(f))
    return {
        k: np.array([r[k] for r in rows]) if k == "file" else np.array([float(r[k]) for r in rows])
        for k in rows[0]
    }


def _truth_rows(out):
    return _csv(out / "truth" / "photos.csv")


def test_files_and_interior(shot):
    out, res = shot
    names = res["names"]
    assert len(names) >= 10 and names[0] == "IMG_0001.png"
    for n in names:
        assert (out / "raw" / "photos" / n).is_file()
    io_t = read_camera_toml(out / "truth" / "camera.toml")
    io_k = read_camera_toml(out / "raw" / "camera.toml")
    assert (io_t.width_px, io_t.height_px) == (546, 364)
    assert io_t.pixel_mm == pytest.approx(35.8 / 4368 * 8)
    assert io_t.focal_mm == 28.0 and io_t == res["interior_true"]
    # the known interior orientation is close to, but not exactly, the truth
    assert 0 < abs(io_k.focal_mm - io_t.focal_mm) < 0.05
    assert 0 < abs(io_k.x0_mm - io_t.x0_mm) < 0.05
    img = _png(out / "raw" / "photos" / names[0])
    assert img.shape == (364, 546, 3)
    # rich texture: many distinct grey levels and strong local gradients
    g = img.mean(axis=2)
    assert np.unique(img.reshape(-1, 3), axis=0).shape[0] > 500
    assert np.mean(np.abs(np.diff(g, axis=1)) > 20) > 0.02


def test_photo_times_while_moving(world, shot):
    sc, motion, *_ = world
    out, res = shot
    t = res["poses"].t_gps_s
    np.testing.assert_allclose(np.diff(t), 2.0, atol=1e-9)
    idx = np.searchsorted(motion.t_gps_s, t)
    assert motion.moving[idx].all()
    np.testing.assert_array_equal(photo_times(motion, 2.0), t)
    with pytest.raises(ConfigError):
        photo_times(motion, 0.0)


def test_file_times_convert_back_to_gps(world, shot):
    *_, clock = world
    out, res = shot
    rows = _csv(out / "raw" / "photos" / "times.csv")
    assert list(rows["file"]) == res["names"]
    t_pc = rows["t_pc_s"].astype(float)
    # millisecond stamps (truncated), on the laptop clock: an hour off, plus drift
    np.testing.assert_allclose(t_pc * 1000, np.round(t_pc * 1000), atol=1e-3)
    t_gps = _truth_rows(out)["t_gps_s"]
    back = clock.pc2gps(t_pc + 0.0005)  # mid-millisecond: the stamp truncates
    assert np.abs(back - t_gps).max() < 0.0006
    assert np.abs(t_pc - t_gps).min() > 3000.0  # the laptop clock is not GPS time


def test_truth_pose_matches_the_calibration(world, shot):
    sc, motion, scene, cal, clock = world
    out, res = shot
    rows = _truth_rows(out)
    poses = res["poses"]
    r_c_b = frames.boresight2dcm(*cal.camera_boresight_rad)
    # R_c^n = R_b^n R_c^b with the slerped true attitude, and the camera centre in the CRS
    from mobilemap.sim.scanner import true_pose

    lat, lon, h, r_b_n = true_pose(motion, rows["t_gps_s"])
    r = np.column_stack([rows[f"r{i}{j}"] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(-1, 3, 3)
    # the 1 m lever arm changes the local level by ~1e-7 rad only
    np.testing.assert_allclose(r, r_b_n @ r_c_b, atol=1e-6)
    x, y, z = to_output_crs(sc.output_crs, poses.lat_rad, poses.lon_rad, poses.h_m)
    np.testing.assert_allclose(rows["x_m"], x, atol=1e-4)
    np.testing.assert_allclose(rows["z_m"], z, atol=1e-4)
    # the camera looks to the right of the body and up by about 15 degrees
    view_n = r[:, :, 2] * -1.0
    view_b = np.einsum("nji,nj->ni", r_b_n, view_n)
    assert np.all(view_b[:, 1] > 0.9) and np.all(np.abs(view_b[:, 2] + 0.26) < 0.03)


def _pixel_rays(io: InteriorOrientation, col, row):
    x, y = io.pixel2image(col, row)
    return io.image2camera(x, y)


def test_facade_point_projects_where_the_pinhole_says(world, shot):
    sc, motion, scene, cal, clock = world
    out, res = shot
    io = res["interior_true"]
    rows = _truth_rows(out)
    k = len(res["names"]) // 2
    img = _png(out / "raw" / "photos" / res["names"][k])
    # a grid of pixels: cast their rays to find the scene points they show
    col, row = np.meshgrid(np.arange(5, 546, 23.0), np.arange(5, 364, 19.0))
    col, row = col.ravel(), row.ravel()
    pose_c = res["poses"]
    d = _pixel_rays(io, col, row) @ pose_c.r_c_n0[k].T
    o = np.broadcast_to(pose_c.origin_ned_m[k], d.shape)
    hits = scene.cast(o, d, opaque=True, max_range_m=300.0)
    on_wall = np.isin(hits.material, SOLID_WALLS)
    assert on_wall.sum() > 20
    p = o[on_wall] + hits.range_m[on_wall, None] * d[on_wall]
    # the pinhole model by hand, from truth/photos.csv (centre, R_c^n) and eq. 11.4
    cn = np.column_stack(
        frames.geodetic2ned(
            np.deg2rad(rows["lat_deg"][k]), np.deg2rad(rows["lon_deg"][k]), rows["h_m"][k],
            motion.lat0_rad, motion.lon0_rad, motion.h0_m,
        )
    )  # fmt: skip
    r_c_n = np.array([rows[f"r{i}{j}"][k] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(3, 3)
    c_e_n0 = frames.dcm_ecef2ned(motion.lat0_rad, motion.lon0_rad)
    c_e_n = frames.dcm_ecef2ned(np.deg2rad(rows["lat_deg"][k]), np.deg2rad(rows["lon_deg"][k]))
    r_c_n0 = c_e_n0 @ c_e_n.T @ r_c_n
    pc = (p - cn) @ r_c_n0
    assert np.all(pc[:, 2] < 0)
    xu = io.x0_mm - io.focal_mm * pc[:, 0] / pc[:, 2]
    yu = io.y0_mm - io.focal_mm * pc[:, 1] / pc[:, 2]
    rr = (xu - io.x0_mm) ** 2 + (yu - io.y0_mm) ** 2
    s = 1 + io.k1_per_mm2 * rr + io.k2_per_mm4 * rr**2
    xd, yd = io.x0_mm + (xu - io.x0_mm) * s, io.y0_mm + (yu - io.y0_mm) * s
    c2 = xd / io.pixel_mm + (io.width_px - 1) / 2
    r2 = (io.height_px - 1) / 2 - yd / io.pixel_mm
    # csv precision (0.1 mm, 1e-10 in R) at 20 m: well below 0.01 pixel
    np.testing.assert_allclose(c2, col[on_wall], atol=0.01)
    np.testing.assert_allclose(r2, row[on_wall], atol=0.01)
    cc, rw, inside = project_points(p, pose_c.origin_ned_m[k], pose_c.r_c_n0[k], io)
    assert inside.all()
    np.testing.assert_allclose(cc, col[on_wall], atol=1e-6)
    # and the photo holds, at that pixel, the texture of that point
    tex = res["texture"].rgb(p, hits.material[on_wall], hits.cos_incidence[on_wall])
    want = np.clip(np.round(tex * 255), 0, 255)
    got = img[row[on_wall].astype(int), col[on_wall].astype(int)].astype(float)
    np.testing.assert_array_equal(got, want)


def test_same_point_looks_the_same_in_two_photos(world, shot):
    sc, motion, scene, cal, clock = world
    out, res = shot
    io, poses = res["interior_true"], res["poses"]
    k = 3
    a = _png(out / "raw" / "photos" / res["names"][k]).astype(float)
    b = _png(out / "raw" / "photos" / res["names"][k + 1]).astype(float)
    col, row = np.meshgrid(np.arange(2, 544, 3.0), np.arange(2, 362, 3.0))
    col, row = col.ravel(), row.ravel()
    d = _pixel_rays(io, col, row) @ poses.r_c_n0[k].T
    o = np.broadcast_to(poses.origin_ned_m[k], d.shape)
    h1 = scene.cast(o, d, opaque=True, max_range_m=300.0)
    ok = np.isin(h1.material, SOLID_WALLS)
    p = o[ok] + h1.range_m[ok, None] * d[ok]
    c2, r2, inside = project_points(p, poses.origin_ned_m[k + 1], poses.r_c_n0[k + 1], io)
    # visible from the second station too (nothing in front)
    v = p - poses.origin_ned_m[k + 1]
    dist = np.linalg.norm(v, axis=1)
    h2 = scene.cast(
        np.broadcast_to(poses.origin_ned_m[k + 1], v.shape), v / dist[:, None], opaque=True
    )
    vis = inside & (np.abs(h2.range_m - dist) < 1e-3)
    assert vis.sum() > 1000
    ga = a[row[ok][vis].astype(int), col[ok][vis].astype(int)].mean(axis=1)
    gb = b[np.round(r2[vis]).astype(int), np.round(c2[vis]).astype(int)].mean(axis=1)
    same = np.median(np.abs(ga - gb))
    shuffled = np.median(np.abs(ga - np.random.default_rng(0).permutation(gb)))
    assert same < 0.25 * shuffled
    assert np.corrcoef(ga, gb)[0, 1] > 0.7


def test_deterministic_bytes(world, shot, tmp_path):
    sc, motion, scene, cal, clock = world
    _, res = shot

    def digests(root):
        return {
            str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))
            if p.is_file()
        }

    small = replace(sc.camera, interval_s=4.0, reduction=32)
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        write_photos(tmp_path / name, small, motion, scene, cal, clock, sc.output_crs,
                     np.random.default_rng(seed))  # fmt: skip
    da, db, dc = (digests(tmp_path / n) for n in "abc")
    assert len(da) == photo_times(motion, 4.0).size + 4 and da == db
    assert da["raw/photos/IMG_0001.png"] != dc["raw/photos/IMG_0001.png"]
    assert da["truth/photos.csv"] == dc["truth/photos.csv"]  # the poses do not depend on it


def test_png_writer_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (7, 11, 3), dtype=np.uint8)
    write_png(tmp_path / "a.png", img)
    np.testing.assert_array_equal(_png(tmp_path / "a.png"), img)
    grey = rng.integers(0, 256, (5, 4), dtype=np.uint8)
    write_png(tmp_path / "g.png", grey)
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "g.png")), grey)
    with pytest.raises(ValueError):
        write_png(None, img.astype(np.float32))


def test_distortion_round_trip_and_toml_errors(tmp_path):
    io = InteriorOrientation(
        focal_mm=28.0, x0_mm=0.05, y0_mm=-0.03, k1_per_mm2=-3e-5, k2_per_mm4=2e-8,
        width_px=546, height_px=364, pixel_mm=0.0656,
    )  # fmt: skip
    x = np.linspace(-17.9, 17.9, 9)
    y = np.linspace(-11.9, 11.9, 9)
    xd, yd = io.distort(x, y)
    assert np.abs(xd - x).max() > 0.1  # about 1 % at the corner
    xu, yu = io.undistort(xd, yd)
    np.testing.assert_allclose(xu, x, atol=1e-9)
    np.testing.assert_allclose(yu, y, atol=1e-9)
    col, row = io.image2pixel(*io.pixel2image(np.array([0.0, 545.0]), np.array([0.0, 363.0])))
    np.testing.assert_allclose(col, [0, 545])
    np.testing.assert_allclose(row, [0, 363])
    write_camera_toml(tmp_path / "c.toml", io, comment="test")
    assert read_camera_toml(tmp_path / "c.toml") == io
    (tmp_path / "bad.toml").write_text("[interior]\nfocal_mm = 28.0\n")
    with pytest.raises(ConfigError, match="lacks width_px"):
        read_camera_toml(tmp_path / "bad.toml")
    with pytest.raises(ConfigError, match="no such camera file"):
        read_camera_toml(tmp_path / "missing.toml")


def test_renderer_matches_the_pose_function(world):
    sc, motion, scene, cal, clock = world
    t = photo_times(motion, 5.0)
    poses = camera_poses(motion, t[:1], cal)
    io = InteriorOrientation(focal_mm=28.0, width_px=60, height_px=40, pixel_mm=0.6)
    from mobilemap.sim.camera import FacadeTexture

    img = PhotoRenderer(scene, io, FacadeTexture(seed=1)).render(
        poses.origin_ned_m[0], poses.r_c_n0[0]
    )
    assert img.shape == (40, 60, 3) and img.dtype == np.uint8
    # top row sees the sky (bluish) more than the bottom row, which sees the ground
    assert img[0, :, 2].mean() > img[-1, :, 2].mean()
    with pytest.raises(ConfigError):
        camera_poses(motion, t[:1], replace(cal, camera_boresight_rad=None))
