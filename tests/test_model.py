"""mobilemap.model: weighted plane fit and its honest sds, contours, RANSAC planes and
vegetation against the simulator's truth, bad input (thesis 12, 8.2)."""

from __future__ import annotations

import gzip
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from mobilemap.errors import EstimationError, ValidationError
from mobilemap.georef.neighbours import zero_neighbours
from mobilemap.model.contour import outline_rings
from mobilemap.model.plane_fit import fit_weighted_plane
from mobilemap.model.profiles import fixed_interval_profiles
from mobilemap.model.street import model_cloud

E0 = np.array([651_000.0, 6_861_000.0, 150.0])  # projected coordinates: large numbers


def _ou(t: np.ndarray, sd: float, tau: float, rng: np.random.Generator) -> np.ndarray:
    """An Ornstein-Uhlenbeck process (sd, correlation time tau) sampled at sorted times t."""
    out = np.empty(t.size)
    out[0] = rng.normal(0.0, sd)
    a = np.exp(-np.diff(t) / tau)
    e = rng.normal(0.0, 1.0, t.size)
    for i in range(1, t.size):
        out[i] = a[i - 1] * out[i - 1] + sd * math.sqrt(1.0 - a[i - 1] ** 2) * e[i]
    return out


def test_plane_fit_sds_honest_with_correlated_errors() -> None:
    """A facade scanned profile by profile over 40 s, its points moved together by a slowly
    varying error (sd 3 cm, 10 s) plus 3 mm of noise: the offset and angle the fit claims match
    the spread over 300 draws; treating the errors as independent claims far less."""
    rng = np.random.default_rng(5)  # test seed
    t_prof = np.linspace(0.0, 40.0, 120)
    z = np.linspace(0.0, 10.0, 60)
    tt = np.repeat(t_prof, z.size)
    x = np.repeat(t_prof * 0.5, z.size)  # 20 m facade in x, normal along y
    zz = np.tile(z, t_prof.size)
    cov6 = np.zeros((tt.size, 6))
    cov6[:, :3] = 0.03**2 + 0.003**2
    offs, angs, sd_o, sd_a, sd_o_ind = [], [], [], [], []
    for _ in range(300):
        e_prof = _ou(t_prof, 0.03, 10.0, rng)
        y = np.repeat(e_prof, z.size) + rng.normal(0.0, 0.003, tt.size)
        f = fit_weighted_plane(np.c_[x, y, zz], cov6, tt, correlation_time_s=10.0)
        n = f.normal if f.normal[1] > 0 else -f.normal
        offs.append(f.centre_m[1])
        angs.append(math.acos(min(1.0, n[1])))
        sd_o.append(f.sd_offset_m)
        sd_a.append(f.sd_angle_rad)
        sd_o_ind.append(f.sd_offset_independent_m)
    emp_o = float(np.std(offs))
    emp_a = float(np.sqrt(np.mean(np.square(angs))))
    assert 0.75 < np.median(sd_o) / emp_o < 1.33
    assert 0.6 < np.median(sd_a) / emp_a < 1.6
    assert np.median(sd_o_ind) < emp_o / 10  # the independent share alone is far too small


def test_plane_fit_bad_input() -> None:
    with pytest.raises(EstimationError, match="at least 3"):
        fit_weighted_plane(np.zeros((2, 3)))
    line = np.c_[np.linspace(0, 10, 50), np.zeros(50), np.zeros(50)]
    with pytest.raises(EstimationError, match="line"):
        fit_weighted_plane(line)
    # large coordinates: precise about a local origin
    rng = np.random.default_rng(2)
    p = np.c_[rng.uniform(0, 10, 500), rng.uniform(0, 10, 500), rng.normal(0, 0.002, 500)]
    f = fit_weighted_plane(p, origin_m=E0)
    assert abs(abs(f.normal[2]) - 1.0) < 1e-5
    assert abs(f.d_m - float(f.normal @ (E0 + [5.0, 5.0, 0.0]))) < 0.01


def test_plane_fit_independent_weights() -> None:
    """Weights given as the independent errors' inverse sds: a point's large correlated share
    (in its covariance) no longer pulls the plane; bad weights are an error."""
    rng = np.random.default_rng(4)  # test seed
    n = 2000
    p = np.c_[rng.uniform(0, 20, n), rng.uniform(0, 10, n), rng.normal(0, 0.003, n)]
    p[:, 2] += np.where(p[:, 0] > 10, 0.02, 0.0)  # the far half moved 2 cm by the trajectory
    cov6 = np.zeros((n, 6))
    cov6[:, :3] = np.where(p[:, :1] > 10, 0.05, 0.01) ** 2  # ... and its sigmas say so
    plain = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)[2][2]
    by_sigma = fit_weighted_plane(p, cov6)
    by_ind = fit_weighted_plane(p, cov6, weights=np.full(n, 1 / 0.003))
    assert abs(abs(by_ind.normal @ plain) - 1.0) < 1e-12
    assert abs(abs(by_sigma.normal @ plain) - 1.0) > 1e-8  # 1 / sigma_0 weights tilt it
    assert by_ind.sd_offset_m > 0.005  # the correlated share still in the covariance
    with pytest.raises(EstimationError, match="weights"):
        fit_weighted_plane(p, cov6, weights=np.zeros(n))


def test_outline_of_a_wall_with_a_window() -> None:
    """Profiles 0.15 m apart, points 4 cm apart along them, a 10 x 6 m wall with a 1.2 x 1.6 m
    window: the outer ring's corners within 5 cm of the wall's, one hole of the window's area."""
    u = np.arange(0.0, 10.0 + 1e-9, 0.15)
    v = np.arange(0.0, 6.0 + 1e-9, 0.04)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    uv = np.c_[uu.ravel(), vv.ravel()]
    win = (uv[:, 0] > 4.0) & (uv[:, 0] < 5.2) & (uv[:, 1] > 2.0) & (uv[:, 1] < 3.6)
    rings = outline_rings(uv[~win], 0.6, tolerance_m=0.05)
    outer = [r for r in rings if not r.hole]
    holes = [r for r in rings if r.hole]
    assert len(outer) == 1 and len(holes) == 1
    last_u = u[-1]
    for c in ([0, 0], [last_u, 0], [last_u, 6], [0, 6]):
        d = np.min(np.hypot(*(outer[0].uv_m - c).T))
        assert d < 0.05
    assert abs(abs(holes[0].area_m2) - 1.2 * 1.6) < 0.6
    assert np.all(outer[0].residual_m < 0.05)


def test_model_bad_input() -> None:
    with pytest.raises(ValidationError, match="no point"):
        model_cloud(np.zeros((0, 3)))
    with pytest.raises(ValidationError, match="rows"):
        model_cloud(np.zeros((10, 3)), t_gps_s=np.zeros(5))


def test_model_collinear_points() -> None:
    """Points on a line: no plane, every point unclassified, said in a note (no error)."""
    x = np.linspace(0.0, 50.0, 5000)
    p = np.c_[x, 2 * x, np.zeros_like(x)] + E0
    m = model_cloud(p, cov6_m2=np.tile([1e-4, 1e-4, 1e-4, 0, 0, 0], (x.size, 1)))
    assert not m.planes and np.all(m.segment_id == 0) and np.all(m.classification == 1)
    assert any("collinear" in n for n in m.notes)


def _wall(u0: float, u1: float, rng: np.random.Generator) -> np.ndarray:
    """Points of the wall y = 10 between u0 and u1 (x), 0-6 m high, 5 cm apart, 3 mm noise."""
    u, z = np.meshgrid(np.arange(u0, u1, 0.05), np.arange(0.0, 6.0, 0.05), indexing="ij")
    return np.c_[u.ravel(), 10.0 + rng.normal(0.0, 0.003, u.size), z.ravel()]


def test_gaps_joined_when_occluded_not_when_a_hole() -> None:
    """A wall in two pieces 2 m apart, scanned from y = 0: joined when a post in front hides
    the gap, apart when the rays through the gap hit a wall 0.3 m behind (two balconies)."""
    from mobilemap.model.gaps import merge_across_gaps

    rng = np.random.default_rng(3)  # test seed
    a, b = _wall(0.0, 8.0, rng), _wall(10.0, 18.0, rng)
    view_of = lambda q: np.c_[q[:, 0], np.zeros(len(q)), np.full(len(q), 2.0)]  # noqa: E731
    for behind in (False, True):
        # what the rays towards the gap (x 8-10) hit: a post at y = 5, or a wall at y = 10.3
        u, z = np.meshgrid(np.arange(8.0, 10.0, 0.05), np.arange(0.0, 6.0, 0.05), indexing="ij")
        uu, zz = u.ravel(), z.ravel()
        if behind:
            o = np.c_[uu, np.zeros(uu.size), np.full(uu.size, 2.0)]
            q = o + (np.c_[uu, np.full(uu.size, 10.0), zz] - o) * (10.3 / 10.0)
        else:
            q = np.c_[uu, np.full(uu.size, 5.0), 2.0 + (zz - 2.0) * 0.5]
        p = np.vstack([a, b, q])
        lab = np.r_[np.zeros(len(a), np.int64), np.ones(len(b), np.int64), np.full(len(q), -1)]
        out, joined = merge_across_gaps(p, lab, view_of(p))
        assert joined == (0 if behind else 1)
        assert (out[: len(a)] == out[len(a) : len(a) + len(b)][0]).all() != behind
    # without viewpoints: only touching pieces
    p = np.vstack([a, b])
    lab = np.r_[np.zeros(len(a), np.int64), np.ones(len(b), np.int64)]
    assert merge_across_gaps(p, lab, None)[1] == 0


def test_gaps_join_a_warped_wall_across_a_wide_occlusion() -> None:
    """A wall bowed by the trajectory (its two pieces' normals 2 deg apart, continuous across the
    gap) hidden over 5 m by a post: one plane (the old 1.5 deg / 4 m left it in two)."""
    from mobilemap.model.gaps import GapSettings, merge_across_gaps

    rng = np.random.default_rng(8)  # test seed
    k = math.radians(2.0) / (2 * 13.0)  # y = 10 + k (x - 10.5)^2: slopes 2 deg apart at x 4, 17
    pieces = []
    for u0, u1 in ((0.0, 8.0), (13.0, 21.0)):
        u, z = np.meshgrid(np.arange(u0, u1, 0.05), np.arange(0.0, 6.0, 0.05), indexing="ij")
        uu = u.ravel()
        y = 10.0 + k * (uu - 10.5) ** 2 + rng.normal(0.0, 0.005, uu.size)
        pieces.append(np.c_[uu, y, z.ravel()])
    a, b = pieces
    u, z = np.meshgrid(np.arange(8.0, 13.0, 0.05), np.arange(0.0, 6.0, 0.05), indexing="ij")
    post = np.c_[u.ravel(), np.full(u.size, 5.0), 2.0 + (z.ravel() - 2.0) * 0.5]
    p = np.vstack([a, b, post])
    view = np.c_[p[:, 0], np.zeros(len(p)), np.full(len(p), 2.0)]
    lab = np.r_[np.zeros(len(a), np.int64), np.ones(len(b), np.int64), np.full(len(post), -1)]
    out, joined = merge_across_gaps(p, lab, view)
    n_wall = len(a) + len(b)
    assert joined == 1 and np.all(out[:n_wall] == 0) and np.all(out[n_wall:] < 0)
    old = GapSettings(max_gap_m=4.0, angle_deg=1.5)
    assert merge_across_gaps(p, lab, view, old)[1] == 0


def test_assignment_follows_the_local_surface() -> None:
    """A road and a wall whose foot (x 0-6, 1 m high) the trajectory moved 5 cm off the wall's
    plane: the foot's points stay on the wall's plane, the nearest to them of its local surface
    (its points' mean residual about them), rather than going to the strips along the corner that
    are nearer than the wall's plane itself. The trajectory moves the points smoothly: the shift
    fades out over 1.5 m about the foot (a 5 cm discontinuity inside a wall reads as a plinth,
    its own surface, since patches part at steps)."""
    from mobilemap.model.normals import local_shape
    from mobilemap.model.ransac import segment_planes

    rng = np.random.default_rng(9)  # test seed
    gx, gy = np.meshgrid(np.arange(-5.0, 25.0, 0.05), np.arange(0.0, 9.95, 0.05), indexing="ij")
    road = np.c_[gx.ravel(), gy.ravel(), rng.normal(0.0, 0.003, gx.size)]
    wx, wz = np.meshgrid(np.arange(-5.0, 25.0, 0.05), np.arange(0.0, 8.0, 0.025), indexing="ij")
    wx, wz = wx.ravel(), wz.ravel()
    foot = (wx >= 0.0) & (wx < 6.0) & (wz < 1.0)
    out = np.maximum.reduce([np.zeros(wx.size), -wx, wx - 6.0, wz - 1.0])
    shift = 0.05 * np.clip(1.0 - out / 1.5, 0.0, 1.0)
    wall = np.c_[wx, 10.0 - shift + rng.normal(0.0, 0.003, wx.size), wz]
    p = np.vstack([road, wall])
    cov = np.tile([1e-4, 1e-4, 1e-4, 0.0, 0.0, 0.0], (len(p), 1))
    seg = segment_planes(p, cov, local_shape(p), 0.05)
    lw, lr = seg.labels[len(road) :], seg.labels[: len(road)]
    wall_id = np.bincount(lw[lw >= 0]).argmax()
    assert np.mean(lw[foot & (wz > 0.05)] == wall_id) > 0.88
    assert np.mean(lw[~foot] == wall_id) > 0.98
    # the road keeps its own points
    assert np.mean(lr == np.bincount(lr[lr >= 0]).argmax()) > 0.98


def test_small_plane_amid_foliage_is_a_crown_face() -> None:
    """A 150-point flat patch inside a crown (the relaxed pass' plane on a dense crown's face, no
    zero-point neighbour) is left out as foliage; the same patch beside a facade stays a plane."""
    from mobilemap.model.plane_fit import fit_weighted_plane
    from mobilemap.model.street import ModelSettings, _drop_crown_faces

    rng = np.random.default_rng(10)  # test seed
    patch = np.c_[rng.uniform(0, 1.5, 150), rng.normal(0, 0.01, 150), rng.uniform(0, 1.5, 150)]
    crown = rng.normal(0.0, 1.0, (3000, 3)) * [1.5, 1.5, 1.5] + [0.75, 1.0, 0.75]
    gx, gz = np.meshgrid(np.arange(-3.0, 5.0, 0.05), np.arange(-2.0, 4.0, 0.05), indexing="ij")
    facade = np.c_[gx.ravel(), np.full(gx.size, 0.8), gz.ravel()]
    s = ModelSettings()
    for around, is_veg, dropped in ((crown, True, True), (facade, False, False)):
        p = np.vstack([patch, around])
        idx_p = np.arange(150)
        idx_a = np.arange(150, len(p))
        fits = [(0, fit_weighted_plane(p[idx_p]), idx_p)]
        labels = np.full(len(p), -1, np.int64)
        labels[idx_p] = 0
        veg = np.zeros(len(p), bool)
        if is_veg:
            veg[idx_a] = True
        else:  # the facade a large plane
            fits.append((1, fit_weighted_plane(p[idx_a]), idx_a))
            labels[idx_a] = 1
        notes: list[str] = []
        out, cls, por = _drop_crown_faces(
            p, fits, [6] * len(fits), np.zeros(0, np.int64), veg, labels, s, notes
        )
        assert (len(out) == len(fits) - 1) == dropped
        assert np.all(labels[idx_p] == -1) == dropped and np.all(veg[idx_p]) == dropped
        assert bool(notes) == dropped


def test_profiles_every_interval() -> None:
    col = np.repeat(np.arange(100), 20)
    t = np.repeat(np.arange(100) * 0.3, 20)
    tr_t = np.linspace(0.0, 30.0, 301)
    prof = fixed_interval_profiles(col, t, 5.0, track_t_s=tr_t, track_station_m=tr_t * 1.0)
    st = np.array([p.station_m for p in prof])
    assert prof and np.allclose(np.diff(st), 5.0, atol=0.31)
    assert all(p.index.size == 20 for p in prof)


# --- against the simulator's truth -------------------------------------------------------------


@pytest.fixture(scope="module")
def survey(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 100 s boulevard survey (test seed 11; the defaults were tuned on other seeds)."""
    from mobilemap.sim.project import simulate_project

    out = tmp_path_factory.mktemp("model") / "s11"
    simulate_project(out, "boulevard", seed=11, duration_s=100.0, camera=False, reference=False)
    return out


def _truth_cloud(root: Path, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The true shots as a cloud: a slowly varying error shared by the points of each moment
    (sd 2 cm per axis, correlated over 10 m of track: the scale of the pipeline's clouds, whose
    facades keep about 1 cm RMS about their plane) plus 4 mm of noise, and the covariance."""
    with gzip.open(root / "truth" / "shots.csv.gz", "rt") as fh:
        head = fh.readline().strip().split(",")
    a = np.loadtxt(root / "truth" / "shots.csv.gz", delimiter=",", skiprows=1,
                   usecols=[head.index(c) for c in ("shot_id", "t_gps_s", "x", "y", "z",
                                                    "is_zero", "surface_id")])  # fmt: skip
    cls = np.loadtxt(root / "truth" / "shots.csv.gz", delimiter=",", skiprows=1, dtype=str,
                     usecols=[head.index("surface_class")])  # fmt: skip
    col = np.load(root / "truth" / "shots_scanner.npz")["column_id"]
    zero = a[:, 5] > 0
    zn = zero_neighbours(a[:, 0].astype(np.int64), col, zero)
    keep = ~zero
    t = a[keep, 1]
    true = a[keep, 2:5]
    # the error varies along the track (over about 10 m), not while the platform stands still
    from mobilemap.io.truth import read_truth_motion

    mo = read_truth_motion(root / "truth" / "trajectory.npz")
    sp = np.linalg.norm(mo.vel_ned_mps, axis=1)
    dist = np.r_[0.0, np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(mo.t_gps_s))]
    order = np.argsort(t, kind="stable")
    s_ = np.interp(t[order], mo.t_gps_s, dist) + 1e-6 * np.arange(t.size)  # strictly increasing
    err = np.empty((t.size, 3))
    for k in range(3):
        err[order, k] = _ou(s_, 0.02, 10.0, rng)
    xyz = true + err + rng.normal(0.0, 0.004, true.shape)
    cov6 = np.zeros((t.size, 6))
    cov6[:, :3] = 0.02**2 + 0.004**2
    return dict(xyz=xyz, true=true, t=t, cov6=cov6, col=col[keep], zn=zn[keep].astype(np.uint8),
                surf=a[keep, 6].astype(np.int64), cls=cls[keep])  # fmt: skip


@pytest.mark.slow
def test_model_against_simulated_truth(survey: Path) -> None:
    rng = np.random.default_rng(12)  # test seed
    c = _truth_cloud(survey, rng)
    m = model_cloud(c["xyz"], cov6_m2=c["cov6"], t_gps_s=c["t"], column_id=c["col"],
                    zero_neighbour=c["zn"])  # fmt: skip
    seg = m.segment_id.astype(np.int64)
    key = np.where(c["cls"] == "ground", 10_000, c["surf"])
    solid = ~np.isin(c["cls"], ["glass", "crown", "canopy", "none"])
    # precision: planes whose majority is one solid surface
    good = 0
    for p in m.planes:
        k, cnt = np.unique(key[seg == p.plane_id], return_counts=True)
        maj = k[np.argmax(cnt)]
        good += int(maj >= 0 and solid[(seg == p.plane_id) & (key == maj)].all())
    assert m.planes and good / len(m.planes) >= 0.9
    # recall of the large facades, each against its true plane: errors honest against the sds
    z = []
    big = [s for s in np.unique(c["surf"][c["cls"] == "facade"])
           if (c["surf"] == s).sum() >= 3000]  # fmt: skip
    assert big
    for s in big:
        on = c["surf"] == s
        segs, cnt = np.unique(seg[on & (seg > 0)], return_counts=True)
        assert segs.size, f"facade {s} in no plane"
        # the facade's points in planes; a facade occluded by trees comes in pieces (each one
        # connected patch: a known shortfall against the check's one plane per facade)
        assert cnt.sum() >= 0.8 * on.sum()
        tp = c["true"][on]
        cen = tp.mean(axis=0)
        n_true = np.linalg.svd(tp - cen, full_matrices=False)[2][2]
        for sg, k in zip(segs, cnt, strict=True):
            if k < 2000:
                continue
            p = m.planes[int(sg) - 1]
            assert np.mean(on[seg == sg]) > 0.95  # the piece is that facade
            ang = math.acos(min(1.0, abs(float(p.fit.normal @ n_true))))
            foot = c["xyz"][seg == sg].mean(axis=0)
            off = float(n_true @ (foot - cen)) - float(p.fit.normal @ foot - p.fit.d_m) * float(
                p.fit.normal @ n_true
            )
            assert math.degrees(ang) < 1.0 and abs(off) < 0.12
            z += [ang / p.fit.sd_angle_rad, off / p.fit.sd_offset_m]
    assert 0.2 < float(np.sqrt(np.mean(np.square(z)))) < 3.0
    # ground under the street, buildings on the facades
    assert np.mean(m.classification[np.isin(c["cls"], ["ground", "sidewalk"])] == 2) > 0.8
    assert np.mean(m.classification[c["cls"] == "facade"] == 6) > 0.8


@pytest.mark.slow
def test_vegetation_against_simulated_truth(survey: Path) -> None:
    c = _truth_cloud(survey, np.random.default_rng(12))  # test seed
    m = model_cloud(c["xyz"], cov6_m2=c["cov6"], t_gps_s=c["t"], column_id=c["col"],
                    zero_neighbour=c["zn"])  # fmt: skip
    # against the true crowns (trunks left out)
    veg = np.isin(m.classification, [3, 4, 5])
    tv = c["cls"] == "crown"
    use = c["cls"] != "trunk"
    tp_, fp, fn = (veg & tv & use).sum(), (veg & ~tv & use).sum(), (~veg & tv & use).sum()
    assert tv.sum() > 500
    f1 = 2 * tp_ / (2 * tp_ + fp + fn)
    # was 0.33 when balcony slabs (an L of slab and parapet scatters the local shape) were taken
    # as foliage and the dense crowns (3-4 % zero-point neighbours) were missed
    assert f1 >= 0.9, (tp_, fp, fn)


@pytest.mark.slow
def test_model_without_covariance_warns(survey: Path) -> None:
    """No covariance: unweighted with a warning, the sds from the residuals only."""
    c = _truth_cloud(survey, np.random.default_rng(13))  # test seed
    sub = slice(None, None, 3)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        m = model_cloud(c["xyz"][sub], column_id=c["col"][sub])
    assert any("unweighted" in str(w.message) for w in rec)
    assert not m.weighted and m.planes
    assert all(p.fit.sd_offset_m == p.fit.sd_offset_independent_m for p in m.planes)


@pytest.mark.slow
def test_run_with_model_option(tmp_path: Path) -> None:
    """``[options.run] model = true``: ``mobilemap run`` ends with the model step, whose planes
    and classified cloud are written beside the cloud; without it, no model stage."""
    from mobilemap.pipeline.run import run_project
    from mobilemap.sim.project import simulate_project

    out = tmp_path / "s7"
    simulate_project(out, "boulevard", seed=7, duration_s=30.0, camera=False, reference=False)
    toml = out / "project.toml"
    toml.write_text(toml.read_text() + "\n[options.run]\nmodel = true\n")
    res = run_project(out)
    st = [s for s in res.stages if s.stage == "model"]
    assert len(st) == 1 and not st[0].cached
    assert st[0].accounting["planes"] >= 1
    assert (out / "products" / "planes.csv").exists()
    assert (out / "products" / "cloud-model.laz") in st[0].outputs
    lines = (out / "products" / "planes.csv").read_text().splitlines()
    assert len(lines) == st[0].accounting["planes"] + 1


def test_facade_set_back_from_its_neighbour_is_its_own_plane() -> None:
    """Two touching facades 5 cm apart (a setback the cloud's 1 cm noise and thresholds of a few
    cm hide) are two planes; the same wall without the setback is one. Before, one candidate
    took both (neighbouring cells' distances within 8 cm) and the merge of touching planes
    joined them again (centroids within 6 cm): with those settings they are one plane."""
    from mobilemap.model.normals import local_shape
    from mobilemap.model.ransac import RansacSettings, segment_planes

    rng = np.random.default_rng(12)  # test seed
    u, z = np.meshgrid(np.arange(0.0, 16.0, 0.17), np.arange(0.0, 6.0, 0.03), indexing="ij")
    uu, zz = u.ravel(), z.ravel()
    right = uu >= 7.0
    road = np.c_[rng.uniform(-1, 17, 8000), rng.uniform(0, 9.9, 8000), rng.normal(0, 0.01, 8000)]
    for setback in (0.05, 0.0):
        wall = np.c_[uu, 10.0 + setback * right + rng.normal(0.0, 0.01, uu.size), zz]
        p = np.vstack([wall, road])
        cov = np.tile([9e-4, 9e-4, 9e-4, 0.0, 0.0, 0.0], (len(p), 1))
        lab = segment_planes(p, cov, local_shape(p), 0.17).labels[: len(wall)]
        main_l = np.bincount(lab[~right & (lab >= 0)]).argmax()
        main_r = np.bincount(lab[right & (lab >= 0)]).argmax()
        assert (main_l != main_r) == (setback > 0)
        assert np.mean(lab[~right] == main_l) > 0.95 and np.mean(lab[right] == main_r) > 0.95
    old = RansacSettings(step_m=0.08, step_sd=0.0, merge_step_m=9.0)
    wall = np.c_[uu, 10.0 + 0.05 * right + rng.normal(0.0, 0.01, uu.size), zz]
    p = np.vstack([wall, road])
    cov = np.tile([9e-4, 9e-4, 9e-4, 0.0, 0.0, 0.0], (len(p), 1))
    lab = segment_planes(p, cov, local_shape(p), 0.17, old).labels[: len(wall)]
    assert (
        np.bincount(lab[~right & (lab >= 0)]).argmax()
        == np.bincount(lab[right & (lab >= 0)]).argmax()
    )


def test_merge_of_a_noisy_slab_piece_tilted_a_few_degrees() -> None:
    """A 1 m slab in two touching pieces, one noisy (6 cm, seen from far below) and tilted 3 deg
    by the trajectory about the slab's axis: one plane (the old 2 deg limit kept two); the same
    pieces 15 cm apart where they meet (a step) stay two."""
    from mobilemap.model.ransac import (
        RansacSettings,
        _cells,
        _dilated,
        _Found,
        _merge,
        _plane_axes,
    )

    rng = np.random.default_rng(13)  # test seed
    x, y = np.meshgrid(np.arange(0.0, 20.0, 0.1), np.arange(0.0, 1.0, 0.05), indexing="ij")
    x, y = x.ravel(), y.ravel()
    in_a = x < 12.0
    tilt = math.tan(math.radians(3.0))
    s = RansacSettings()
    for step, merged in ((0.0, True), (0.15, False)):
        z = np.where(in_a, (y - 0.5) * tilt + rng.normal(0, 0.06, x.size), step)
        z = z + np.where(in_a, 0.0, rng.normal(0, 0.01, x.size))
        p = np.c_[x, y, z]
        planes = []
        for m in (in_a, ~in_a):
            idx = np.flatnonzero(m)
            f = fit_weighted_plane(p[idx])
            keys = np.unique(_cells(p[idx] @ _plane_axes(f.normal).T, 0.3))
            planes.append(
                _Found(
                    f.normal,
                    float(f.normal @ f.centre_m),
                    _dilated(keys),
                    0.3,
                    0.3,
                    idx,
                    float(idx.size) * 0.005,
                    f.rms_m,
                )  # fmt: skip
            )
        ang = math.degrees(math.acos(abs(float(planes[0].normal @ planes[1].normal))))
        assert ang > s.merge_angle_deg
        assert (len(_merge(p, None, planes, s)) == 1) == merged
        assert len(_merge(p, None, planes, RansacSettings(merge_wide_deg=2.0))) == 2
