"""The simulator's fast paths equal their plain forms: the compiled CSV formatter (Python's ``%``),
the numpy-built capture frames (dpkt's serialisation), the compiled photo shading (the numpy
texture), the culled ray walk (a brute-force cast), and the same pixels for any thread count."""

from __future__ import annotations

import gzip
from dataclasses import replace

import dpkt
import numba
import numpy as np
import pytest

from mobilemap.io.csvfast import format_csv, write_csv_gz
from mobilemap.io.scannerlink_writer import ScannerLinkWriter
from mobilemap.sim.camera import (
    _SKY_HORIZON,
    _SKY_ZENITH,
    FacadeTexture,
    PhotoRenderer,
    camera_poses,
    draw_camera_calibration,
    draw_interior,
    photo_times,
)
from mobilemap.sim.platform import build_motion, make_track
from mobilemap.sim.project import _rngs, draw_calibration
from mobilemap.sim.scenario import get_scenario
from mobilemap.sim.scene import _KIND, _MID, FOLIAGE, build_scene


@pytest.fixture(scope="module")
def world():
    sc = get_scenario("boulevard", duration_s=60.0)
    rng = _rngs(11)
    track = make_track(sc, rng["track"])
    motion = build_motion(sc, rng["motion"], track=track)
    scene = build_scene(sc, track, rng["scene"])
    cal = draw_calibration(sc, rng["calibration"])
    cal = draw_camera_calibration(cal, sc.camera, np.random.default_rng(3))
    return sc, motion, scene, cal


# ------------------------------------------------------------------------------- CSV formatter
def _values(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(0.0, 1.0, 20_000) * 10.0 ** rng.integers(-9, 10, 20_000)
    ties = (2.0 * np.arange(-300, 300) + 1.0) / 2.0**8  # exact decimal ties at 7+ decimals
    specials = [np.nan, np.inf, -np.inf, -0.0, 0.0, 1 / 256, 0.5e-7, 2.5e-7, -2.5e-7]
    gps = 955879250.3 + rng.random(2000) * 1e3  # GPS seconds: 10**7 * t exceeds 2**53
    return np.concatenate([v, ties, specials, gps])


@pytest.mark.parametrize("dec", [0, 3, 7, 10])
def test_fixed_format_equals_python_percent(dec):
    v = _values(np.random.default_rng(1))  # test seed
    v = v[~(np.abs(v) >= 9e18 / 10.0**dec)]
    got = format_csv({"a": (v, f"%.{dec}f")}).decode().splitlines()
    want = [f"%.{dec}f" % x for x in v.tolist()]
    assert got == want


def test_mixed_columns_and_errors():
    rng = np.random.default_rng(2)  # test seed
    i = rng.integers(-(2**55), 2**55, 3000)
    f = i / 3.0
    got = format_csv({"i": (i, "%d"), "b": (i > 0, "%d"), "f": (f, "%.2f")}).decode()
    rows = zip(i.tolist(), (i > 0).astype(int).tolist(), f.tolist(), strict=True)
    want = "".join("%d,%d,%.2f\n" % r for r in rows)  # noqa: UP031 (the reference is %)
    assert got == want
    with pytest.raises(ValueError, match="format"):
        format_csv({"a": (f, "%g")})
    with pytest.raises(ValueError, match="shape"):
        format_csv({"a": (f, "%.1f"), "b": (f[:-1], "%.1f")})
    with pytest.raises(ValueError, match="too large"):
        format_csv({"a": (np.array([1e18]), "%.3f")})


def test_string_columns_equal_python_percent():
    rng = np.random.default_rng(4)  # test seed
    names = np.array(["facade", "ground", "none", "tree", "glass", ""])
    s1, s2 = names[rng.integers(0, 6, 500)], names[rng.integers(0, 3, 500)]
    i = rng.integers(-5, 5, 500)
    got = format_csv({"a": (s1, "%s"), "i": (i, "%d"), "b": (s2, "%s")}).decode()
    want = "".join("%s,%d,%s\n" % r for r in zip(s1, i.tolist(), s2, strict=True))  # noqa: UP031
    assert got == want
    with pytest.raises(ValueError, match="comma"):
        format_csv({"a": (np.array(["a,b"]), "%s")})


def test_csv_gz_members_decode_and_bytes_do_not_depend_on_threads(tmp_path):
    rng = np.random.default_rng(3)  # test seed
    x = rng.normal(0, 1e3, 25_000)

    def blocks():
        for a in range(0, x.size, 4000):
            yield lambda a=a: {"k": (np.arange(a, min(a + 4000, x.size)), "%d"),
                               "x": (x[a : a + 4000], "%.4f")}  # fmt: skip

    write_csv_gz(tmp_path / "a.csv.gz", "k,x", blocks(), workers=1)
    write_csv_gz(tmp_path / "b.csv.gz", "k,x", blocks(), workers=3)
    assert (tmp_path / "a.csv.gz").read_bytes() == (tmp_path / "b.csv.gz").read_bytes()
    text = gzip.decompress((tmp_path / "a.csv.gz").read_bytes()).decode()
    rows = text.splitlines()
    assert rows[0] == "k,x" and len(rows) == x.size + 1
    assert rows[1:] == [f"{k},{v:.4f}" for k, v in enumerate(x.tolist())]
    data = np.loadtxt(tmp_path / "a.csv.gz", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1], x, atol=5e-5)

    def bad():
        yield lambda: {"x": (x[:5], "%.1f")}

    with pytest.raises(ValueError, match="columns"):
        write_csv_gz(tmp_path / "c.csv.gz", "k,x", bad())


# --------------------------------------------------------------------------- capture frames
@pytest.mark.parametrize(
    ("kw", "mss"),
    [
        ({}, 1460),
        ({"reorder_prob": 0.3, "duplicate_prob": 0.2, "ack_every": 3}, 537),
        ({"passive": False, "isn": 2**32 - 3000, "drop": [("f1", 2)]}, 1),
    ],
)
def test_capture_frames_are_dpkt_frames(tmp_path, kw, mss):
    rng = np.random.default_rng(4)  # test seed
    w = ScannerLinkWriter(tmp_path / "c.pcap", rng_seed=7, mss=mss, **kw)
    w.login(10.0)
    for j, size in enumerate([0, 7, 5001, 14_600]):
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        w.announce(11.0 + j, f"f{j}")
        w.transfer(11.01 + j, f"f{j}", data)
    w.close()  # the control connection's frames are made here
    n_tcp = 0
    for _t, _o, fr in w._frames:
        eth = dpkt.ethernet.Ethernet(fr)
        ip, tcp = eth.data, eth.data.data
        ip.sum = 0
        tcp.sum = 0
        assert bytes(eth) == fr  # dpkt recomputes both checksums: the same bytes
        n_tcp += 1
    assert n_tcp > 40


# ---------------------------------------------------------------------------- photo shading
def test_shading_kernel_equals_numpy_texture(world):
    sc, motion, scene, cal = world
    io, _ = draw_interior(sc.camera, np.random.default_rng(5))
    io = replace(io, width_px=120, height_px=80, pixel_mm=io.pixel_mm * 546 / 120)
    t = photo_times(motion, 5.0)
    poses = camera_poses(motion, t[:3], cal)
    tex = FacadeTexture(seed=12345)
    r = PhotoRenderer(scene, io, tex)
    for k in range(3):
        o3, rot = poses.origin_ned_m[k], poses.r_c_n0[k]
        d = r.rays_c @ rot.T
        hits = scene.cast(np.broadcast_to(o3, d.shape), d, opaque=True, max_range_m=300.0)
        got = tex.shade_rays(o3, d, hits.range_m, hits.material, hits.cos_incidence)
        ok = np.isfinite(hits.range_m)
        assert 0.05 < ok.mean() < 0.95  # both the sky and the street are in view
        want = np.empty_like(got)
        el = np.clip(-d[~ok, 2], 0.0, 1.0)[:, None]
        want[~ok] = _SKY_HORIZON + (_SKY_ZENITH - _SKY_HORIZON) * np.sqrt(el)
        p = o3 + hits.range_m[ok, None] * d[ok]
        want[ok] = tex.rgb(p, hits.material[ok], hits.cos_incidence[ok])
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def test_photo_pixels_do_not_depend_on_threads(world):
    sc, motion, scene, cal = world
    io, _ = draw_interior(sc.camera, np.random.default_rng(6))
    poses = camera_poses(motion, photo_times(motion, 5.0)[:2], cal)
    r = PhotoRenderer(scene, io, FacadeTexture(seed=3))
    n0 = numba.get_num_threads()
    imgs = []
    try:
        for nt in sorted({1, n0}):
            numba.set_num_threads(nt)
            imgs.append(r.render(poses.origin_ned_m[1], poses.r_c_n0[1]))
    finally:
        numba.set_num_threads(n0)
    assert all(np.array_equal(imgs[0], im) for im in imgs)


# ---------------------------------------------------------------------------------- ray walk
def _brute_cast(scene, o, d, max_range):
    """Nearest opaque hit of each ray over every rectangle, sphere and the ground (numpy)."""
    best = np.full(o.shape[0], np.inf)
    mat = np.full(o.shape[0], -1)
    tg = (scene.ground_z_m - o[:, 2]) / np.where(d[:, 2] > 1e-12, d[:, 2], np.nan)
    g = (tg > 1e-6) & (tg < max_range)
    best[g], mat[g] = tg[g], 0
    nrm = np.cross(scene.u, scene.v)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    dn = d @ nrm.T  # (N, M)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("mj,mj->m", scene.p0, nrm)[None, :] - o @ nrm.T
        t = t / dn
        q = o[:, None, :] + t[..., None] * d[:, None, :] - scene.p0[None]
        a = np.einsum("nmj,mj->nm", q, scene.u) / np.einsum("ij,ij->i", scene.u, scene.u)
        b = np.einsum("nmj,mj->nm", q, scene.v) / np.einsum("ij,ij->i", scene.v, scene.v)
    ok = (np.abs(dn) >= 1e-12) & (t > 1e-6) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    t = np.where(ok, t, np.inf)
    k = np.argmin(t, axis=1)
    tr = t[np.arange(t.shape[0]), k]
    take = tr < best
    best[take], mat[take] = tr[take], scene.material[k[take]]
    w = o[:, None, :] - scene.sphere_center[None]
    bb = np.einsum("nkj,nj->nk", w, d)
    disc = bb**2 - (np.einsum("nkj,nkj->nk", w, w) - scene.sphere_radius[None] ** 2)
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(disc)
    t0, t1 = -bb - sq, -bb + sq
    ts = np.where((disc > 0) & (t1 > 1e-6), np.maximum(t0, 1e-6), np.inf)
    tsm = ts.min(axis=1) if ts.shape[1] else np.full(o.shape[0], np.inf)
    take = tsm < best
    best[take], mat[take] = tsm[take], _MID["crown"]
    best[best >= max_range] = np.inf
    mat[~np.isfinite(best)] = -1
    return best, mat


def test_culled_ray_walk_equals_brute_force(world):
    sc, motion, scene, cal = world
    assert (_KIND[scene.material] == FOLIAGE).any()
    rng = np.random.default_rng(7)  # test seed
    n = 3000
    idx = rng.integers(0, len(motion), n)
    o = motion.pos_ned_m[idx] + np.array([0.0, 0.0, -1.5]) + rng.normal(0, 1.0, (n, 3))
    el = np.arcsin(rng.uniform(-0.6, 0.9, n))  # up to 64 deg above the horizon
    az = rng.uniform(-np.pi, np.pi, n)
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)], axis=-1)
    hits = scene.cast(o, d, opaque=True, max_range_m=300.0)
    t_ref, m_ref = _brute_cast(scene, o, d, 300.0)
    fin = np.isfinite(t_ref)
    assert 0.2 < fin.mean() < 0.9
    np.testing.assert_array_equal(np.isfinite(hits.range_m), fin)
    np.testing.assert_allclose(hits.range_m[fin], t_ref[fin], rtol=1e-9, atol=1e-9)
    assert np.mean(hits.material == m_ref) > 0.999  # equal-range ties may pick either


# ------------------------------------------------------------- compiled forms of scipy/numpy
def test_photo_render_equals_numpy_forms(world):
    sc, motion, scene, cal = world
    io, _ = draw_interior(sc.camera, np.random.default_rng(7))
    io = replace(io, width_px=90, height_px=60, pixel_mm=io.pixel_mm * 546 / 90)
    poses = camera_poses(motion, photo_times(motion, 5.0)[:1], cal)
    tex = FacadeTexture(seed=21)
    r = PhotoRenderer(scene, io, tex)
    o3, rot = poses.origin_ned_m[0], poses.r_c_n0[0]
    rc = r.rays_c
    d = rc[:, 0:1] * rot[:, 0] + rc[:, 1:2] * rot[:, 1] + rc[:, 2:3] * rot[:, 2]
    hits = scene.cast(np.broadcast_to(o3, d.shape), d, opaque=True, max_range_m=300.0)
    img = tex.shade_rays(o3, d, hits.range_m, hits.material, hits.cos_incidence)
    want = np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8).reshape(60, 90, 3)
    got = r.render(o3, rot)
    assert np.array_equal(got, want) and 10 < got.std()  # not a blank image


def test_slerp_kernel_equals_scipy_slerp_bits():
    from mobilemap import frames
    from mobilemap.sim.scanner import _slerp_dcm

    rng = np.random.default_rng(8)  # test seed
    for trial in range(8):
        n = int(rng.integers(2, 200))
        tt = 1.4e9 + np.cumsum(rng.uniform(0.005, 0.02, n))
        # small steps (the Taylor branch) and turns of up to a radian a step (sin/cos branch)
        rate = [0.002, 0.002, 0.01 if trial % 2 else 1.0]
        dcm = frames.rpy2dcm(np.cumsum(rng.normal(0.0, rate, (n, 3)), axis=0))
        tq = np.sort(rng.uniform(tt[0], tt[-1], 3000))
        tq[:2], tq[-2:], tq[5:7] = tt[0], tt[-1], tt[1:3]  # ends and epochs exactly
        want = frames.interp_dcm(tq, tt, dcm)
        got = _slerp_dcm(tq, tt, dcm)
        assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
    with pytest.raises(Exception, match="outside"):
        _slerp_dcm(np.array([tt[-1] + 1.0]), tt, dcm)


def test_gauss_markov_recursion_equals_lfilter_bits():
    from scipy.signal import lfilter

    from mobilemap.sim.imu import _ar1

    rng = np.random.default_rng(9)  # test seed
    for n, phi in [(1, 0.5), (7, 0.999), (5000, float(np.exp(-0.01 / 300.0)))]:
        drive = rng.standard_normal((n, 3))
        drive[0, 1] = 0.0
        want = lfilter([1.0], [1.0, -phi], drive, axis=0)
        assert np.array_equal(_ar1(drive, phi).view(np.uint64), want.view(np.uint64))
