"""The photo stage's estimators on synthetic strips with known truth (collinearity, strip
adjustment with correlated priors and blunders, resection and boresight).

Seeds 1-4 test (none was used to tune the defaults, which were tuned on simulated boulevard
surveys 41-43).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.errors import ConfigError, EstimationError, ParseError
from mobilemap.photo.bundle import BundleInput, adjust_strip
from mobilemap.photo.collinearity import image2pixel, project, project_jacobian
from mobilemap.photo.laser_seed import triangulate
from mobilemap.photo.priors import error_correlation
from mobilemap.photo.resection import camera_boresight, combine_stations, resect
from mobilemap.records import CameraInterior

CAM = CameraInterior(
    focal_mm=28.0,
    x0_mm=0.02,
    y0_mm=-0.03,
    k1_per_mm2=-3e-5,
    k2_per_mm4=2e-8,
    width_px=546,
    height_px=364,
    pixel_mm=35.8 / 546,
    sd=(0.01, 0.01, 0.01, 1.5e-6, 1e-9),
)


def _look_east(tilt_deg: float = 15.0) -> np.ndarray:
    """R_c^o of a camera looking east, tilted up (camera z backwards, x to the image right)."""
    t = np.radians(tilt_deg)
    look = np.array([0.0, np.cos(t), -np.sin(t)])
    z = -look
    x = np.array([-1.0, 0.0, 0.0])
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def _strip(seed: int, k: int = 10, n_pts: int = 500, blunder: float = 0.0, noise_px: float = 0.3):
    rng = np.random.default_rng(seed)
    t = np.arange(k) * 5.0
    centre = np.column_stack([2.5 * np.arange(k), 0.02 * rng.normal(size=k), np.full(k, -1.8)])
    r0 = _look_east()
    r_true = np.stack(
        [Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix() @ r0 for _ in range(k)]
    )
    pts = np.column_stack(
        [
            rng.uniform(-8, 2.5 * k + 8, n_pts),
            14.0 + rng.normal(0, 0.3, n_pts),
            rng.uniform(-12.0, 1.5, n_pts),
        ]
    )
    ph, pt, px = [], [], []
    for i in range(k):
        xy, front = project(
            CAM.params,
            np.broadcast_to(centre[i], (n_pts, 3)),
            np.broadcast_to(r_true[i], (n_pts, 3, 3)),
            pts,
        )
        p = image2pixel(CAM, xy)
        ok = (
            front
            & (p[:, 0] > 0)
            & (p[:, 0] < CAM.width_px - 1)
            & (p[:, 1] > 0)
            & (p[:, 1] < CAM.height_px - 1)
        )
        ph += [i] * int(ok.sum())
        pt += list(np.flatnonzero(ok))
        px.append(p[ok] + rng.normal(0, noise_px, (int(ok.sum()), 2)))
    ph_a, pt_a, px_a = np.array(ph), np.array(pt), np.concatenate(px)
    bad = rng.random(len(ph_a)) < blunder
    px_a[bad] = rng.uniform([0, 0], [CAM.width_px, CAM.height_px], (int(bad.sum()), 2))
    # priors: errors drawn with the covariance model the adjustment is given
    sd = np.r_[np.full(3, 0.01), np.radians([0.3, 0.3, 0.3])]
    rho = error_correlation(t[:, None] - t[None, :], 10.0, 0.8)
    big = np.einsum("ab,ijb,cb->iajc", np.diag(sd), rho, np.diag(sd)).reshape(6 * k, 6 * k)
    e = rng.multivariate_normal(np.zeros(6 * k), big).reshape(k, 6)
    c_prior = centre + e[:, :3]
    r_prior = Rotation.from_rotvec(e[:, 3:]).as_matrix() @ r_true
    # the known interior orientation: the truth plus its sds
    e_io = rng.normal(0, 1, 5) * np.asarray(CAM.sd)
    known = CameraInterior(
        **{
            **CAM.__dict__,
            "focal_mm": CAM.focal_mm + e_io[0],
            "x0_mm": CAM.x0_mm + e_io[1],
            "y0_mm": CAM.y0_mm + e_io[2],
            "k1_per_mm2": CAM.k1_per_mm2 + e_io[3],
            "k2_per_mm4": CAM.k2_per_mm4 + e_io[4],
        }
    )
    x0 = triangulate(known, c_prior, r_prior, ph_a, pt_a, px_a, n_pts)
    inp = BundleInput(
        known,
        c_prior,
        r_prior,
        big,
        ph_a,
        pt_a,
        px_a,
        n_pts,
        x0,
        np.full((n_pts, 3), np.nan),
        np.full(n_pts, np.nan),
    )
    return inp, centre, r_true, bad


def _true_points(seed: int, k: int = 10, n_pts: int = 500) -> np.ndarray:
    """The object points of ``_strip(seed, k, n_pts)`` (the same draws)."""
    rng = np.random.default_rng(seed)
    rng.normal(size=k)
    for _ in range(k):
        rng.normal(0, 0.01, 3)
    return np.column_stack(
        [
            rng.uniform(-8, 2.5 * k + 8, n_pts),
            14.0 + rng.normal(0, 0.3, n_pts),
            rng.uniform(-12.0, 1.5, n_pts),
        ]
    )


def _errors(res, centre, r_true):
    rv = Rotation.from_matrix(r_true @ np.transpose(res.r_c_o, (0, 2, 1))).as_rotvec()
    e = np.column_stack([centre - res.centre, rv])
    z2 = [float(e[i] @ np.linalg.solve(res.cov6[i], e[i])) for i in range(len(e))]
    return e, np.array(z2)


def test_jacobian_matches_differences():
    rng = np.random.default_rng(5)
    c = rng.normal(0, 1, (6, 3))
    r = Rotation.random(6, random_state=5).as_matrix()
    x = c + np.einsum(
        "nij,nj->ni", r, np.column_stack([rng.normal(0, 3, (6, 2)), -np.full(6, 12.0)])
    )
    base, front = project(CAM.params, c, r, x)
    assert front.all()
    jc, ja, jx, _ = project_jacobian(CAM.params, c, r, x)
    h = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        np.testing.assert_allclose(
            (project(CAM.params, c + d, r, x)[0] - base) / h, jc[:, :, k], atol=1e-5
        )
        np.testing.assert_allclose(
            (project(CAM.params, c, r, x + d)[0] - base) / h, jx[:, :, k], atol=1e-5
        )
        ra = Rotation.from_rotvec(d).as_matrix() @ r
        np.testing.assert_allclose(
            (project(CAM.params, c, ra, x)[0] - base) / h, ja[:, :, k], rtol=1e-4, atol=1e-3
        )


def test_strip_adjustment_within_its_sigmas_and_better_than_priors():
    z2, prior_yaw, adj_yaw = [], [], []
    for seed in (1, 2, 3, 4):
        inp, centre, r_true, _ = _strip(seed)
        res = adjust_strip(inp)
        e, z = _errors(res, centre, r_true)
        z2 += list(z)
        adj_yaw += list(e[:, 5])
        prior_yaw += list(
            Rotation.from_matrix(r_true @ np.transpose(inp.r_c_o, (0, 2, 1))).as_rotvec()[:, 2]
        )
        assert 0.8 < res.sigma0 < 1.2
        assert res.sigma_px == pytest.approx(0.3, rel=0.2)
    nees = np.mean(z2) / 6
    assert 0.5 < nees < 1.6, nees
    assert np.sqrt(np.mean(np.square(adj_yaw))) < 0.3 * np.sqrt(np.mean(np.square(prior_yaw)))


def test_laser_ranges_hold_the_strips_yaw_drift():
    """Without the depth of the points the strip's yaw can drift along it (a uniform change of
    the points' inverse depth); laser ranges hold it: the yaw error along the strip and its
    posterior sd are smaller, and the result stays within its sigmas (seeds 5-8)."""
    from dataclasses import replace

    rms_free, rms_rng, z2, sd_free, sd_rng = [], [], [], [], []
    for seed in (5, 6, 7, 8):
        inp, centre, r_true, _ = _strip(seed, k=16)
        pts = _true_points(seed, k=16)
        dist = np.linalg.norm(inp.obs_px - [CAM.width_px / 2, CAM.height_px / 2], axis=1)
        order = np.lexsort((dist, inp.obs_point))
        first = order[np.r_[True, np.diff(inp.obs_point[order]) != 0]]
        photo = np.full(inp.n_points, -1)
        photo[inp.obs_point[first]] = inp.obs_photo[first]
        seen = photo >= 0
        rng = np.random.default_rng(seed + 100)
        rho = np.full(inp.n_points, np.nan)
        rho[seen] = np.linalg.norm(pts[seen] - centre[photo[seen]], axis=1)
        rho[seen] += rng.normal(0.0, 0.02, int(seen.sum()))
        with_r = replace(inp, range_photo=photo, range_m=rho, range_sd=np.where(seen, 0.02, np.nan))
        free, held = adjust_strip(inp), adjust_strip(with_r)
        twice = np.bincount(inp.obs_point, minlength=inp.n_points) >= 2
        assert held.n_ranges == int((seen & twice).sum())
        e0, _ = _errors(free, centre, r_true)
        e1, z = _errors(held, centre, r_true)
        # the drift: the yaw error less its mean over the strip
        rms_free.append(np.std(e0[:, 5]))
        rms_rng.append(np.std(e1[:, 5]))
        sd_free.append(np.sqrt(free.cov6[:, 5, 5]).mean())
        sd_rng.append(np.sqrt(held.cov6[:, 5, 5]).mean())
        z2 += list(z)
    assert np.mean(sd_rng) < 0.85 * np.mean(sd_free), (sd_rng, sd_free)
    assert np.sqrt(np.mean(np.square(rms_rng))) < 0.7 * np.sqrt(np.mean(np.square(rms_free))), (
        rms_rng,
        rms_free,
    )
    assert 0.5 < np.mean(z2) / 6 < 1.6


def test_blunders_found_and_result_within_sigmas():
    inp, centre, r_true, bad = _strip(2, blunder=0.05)
    res = adjust_strip(inp)
    found = ~res.kept
    assert bad.sum() > 50
    assert (found & bad).sum() >= 0.9 * bad.sum()
    # good observations dropped: mostly the other view of a two-view point with a blunder
    assert (found & ~bad).sum() <= 0.05 * (~bad).sum()
    assert len(res.rejected) >= (found & bad).sum() * 0.9
    _, z = _errors(res, centre, r_true)
    assert np.mean(z) / 6 < 2.0


def test_no_overlap_is_an_error():
    inp, _, _, _ = _strip(3, k=2)
    # every point seen once: drop the second photo's observations
    keep = inp.obs_photo == 0
    lone = BundleInput(
        inp.cam,
        inp.centre,
        inp.r_c_o,
        inp.prior_cov,
        inp.obs_photo[keep],
        inp.obs_point[keep],
        inp.obs_px[keep],
        inp.n_points,
        inp.xyz0,
        inp.laser_xyz,
        inp.laser_sd,
    )
    with pytest.raises(EstimationError, match="no overlap"):
        adjust_strip(lone)


def test_resection_boresight_within_sigma_over_ten_stations():
    """Boresight from resections at 10 stations (thesis 11.3), against the truth."""
    rng = np.random.default_rng(11)
    bore_true = np.radians([75.3, 0.2, 179.8])
    arm_true = np.array([0.30, 0.25, -0.80])
    r_c_b = frames.boresight2dcm(*bore_true)
    zs, stations = [], []
    for _ in range(10):
        r_b = frames.rpy2dcm(np.radians([0.5, -0.3, rng.uniform(0, 360)]))
        pos = rng.normal(0, 1, 3)
        c_true = pos + r_b @ arm_true
        r_true = r_b @ r_c_b
        look = -r_true[:, 2]
        tgt = (
            c_true
            + 12 * look
            + np.einsum(
                "ij,nj->ni",
                r_true,
                np.column_stack(
                    [rng.uniform(-4, 4, 12), rng.uniform(-2.5, 2.5, 12), rng.uniform(-1, 1, 12)]
                ),
            )
        )
        xy, _ = project(
            CAM.params, np.broadcast_to(c_true, (12, 3)), np.broadcast_to(r_true, (12, 3, 3)), tgt
        )
        px = image2pixel(CAM, xy) + rng.normal(0, 0.3, (12, 2))
        # the platform's pose with its errors (GNSS 1 cm, averaged AHRS 0.05 deg)
        sd_p, sd_a = 0.01, np.radians(0.05)
        pos_m = pos + rng.normal(0, sd_p, 3)
        r_b_m = Rotation.from_rotvec(rng.normal(0, sd_a, 3)).as_matrix() @ r_b
        start = (
            Rotation.from_rotvec(rng.normal(0, 0.02, 3)).as_matrix()
            @ r_b_m
            @ frames.boresight2dcm(*np.radians([75, 0, 180]))
        )
        res = resect(CAM, tgt, px, pos_m + r_b_m @ np.array([0.3, 0.3, -0.8]), start, sigma_px=0.3)
        st = camera_boresight(res, pos_m, r_b_m, np.eye(3) * sd_p**2, np.eye(3) * sd_a**2)
        d = Rotation.from_matrix(r_c_b @ frames.boresight2dcm(*st.boresight_rad).T).as_rotvec()
        zs.append(np.r_[d, arm_true - st.lever_arm_m] / np.sqrt(np.diag(st.cov6)))
        stations.append(st)
    rms = float(np.sqrt(np.mean(np.square(zs))))
    assert 0.6 < rms < 1.5, rms
    comb = combine_stations(stations)
    d = Rotation.from_matrix(r_c_b @ frames.boresight2dcm(*comb.boresight_rad).T).as_rotvec()
    assert np.all(np.abs(d) < 4 * np.sqrt(np.diag(comb.cov6))[:3])


def test_camera_file_without_interior(tmp_path):
    from mobilemap.io.camera_toml import read_camera_toml

    p = tmp_path / "camera.toml"
    p.write_text('[camera]\nmodel = "Canon EOS 5D, 28 mm"\n')
    with pytest.raises(ConfigError, match=r"camera\.toml.*interior"):
        read_camera_toml(p)


def test_unreadable_image(tmp_path):
    from mobilemap.io.images import read_grey

    p = tmp_path / "IMG_0001.png"
    p.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with pytest.raises(ParseError, match="IMG_0001.png"):
        read_grey(p)
    with pytest.raises(ParseError, match="no such photo"):
        read_grey(tmp_path / "IMG_0002.png")
