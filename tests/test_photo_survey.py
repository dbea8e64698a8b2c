"""The photo stage end to end (:func:`mobilemap.photo.strip.photo_strip`) on a synthetic survey:
a known trajectory, a facade of points, photos given by a manual tie list, a trajectory with
errors of the kind a GNSS/AHRS filter makes (an attitude offset that stays while its reported
sd grows) - against the truth; blunders in the tie list; bad input.

Seeds 21-24 test (the defaults of [options.photo] were tuned on simulated boulevard surveys 41-43,
none of these).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.errors import ParseError
from mobilemap.io.photo_ties_csv import read_ties_csv
from mobilemap.photo.collinearity import image2pixel, project
from mobilemap.photo.direct import direct_orientations
from mobilemap.photo.frame import StripFrame
from mobilemap.photo.priors import ErrorModel
from mobilemap.photo.strip import photo_strip
from mobilemap.project import PhotoOptions
from mobilemap.records import (
    Calibration,
    CameraInterior,
    PhotoTimes,
    TieObservations,
    Trajectory,
)

CAM = CameraInterior(
    focal_mm=28.0,
    x0_mm=0.01,
    y0_mm=-0.02,
    k1_per_mm2=-3e-5,
    k2_per_mm4=2e-8,
    width_px=546,
    height_px=364,
    pixel_mm=35.8 / 546,
    sd=(0.0, 0.0, 0.0, 0.0, 0.0),
)
CAL = Calibration(
    camera_boresight_rad=tuple(np.radians([75.4, 0.14, 180.0])),  # type: ignore[arg-type]
    sd_camera_boresight_rad=(np.radians(0.01),) * 3,
    camera_lever_arm_m=(0.28, 0.18, -0.80),
    sd_camera_lever_arm_m=(0.001,) * 3,
)
LAT0, LON0, H0 = np.radians(48.58), np.radians(7.765), 190.0
OPTS = PhotoOptions().model_dump()


def _trajectory(t: np.ndarray, pos: np.ndarray, rpy: np.ndarray, sd_pos, sd_rpy) -> Trajectory:
    lat, lon, h = frames.ned2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], LAT0, LON0, H0)
    n = len(t)
    return Trajectory(
        t_gps_s=t,
        lat_rad=np.asarray(lat, float),
        lon_rad=np.asarray(lon, float),
        h_m=np.asarray(h, float),
        vel_ned_mps=np.gradient(pos, t, axis=0),
        rpy_rad=rpy,
        cov_pos_ned_m2=np.einsum("ni,ij->nij", sd_pos**2, np.eye(3)),
        cov_vel_ned_m2ps2=np.full((n, 3, 3), np.nan),
        cov_rpy_rad2=np.einsum("ni,ij->nij", sd_rpy**2, np.eye(3)),
        method="test",
    )


def _survey(seed: int, *, blunder: float = 0.0, n_pts: int = 600):
    """(truth trajectory, measured trajectory, photo times, tie list, true camera poses,
    indices of the blunders)."""
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(0.0, 62.0, 0.05)
    n = len(t)
    v = 0.5
    pos = np.column_stack([v * (t - t[0]), 0.05 * np.sin(t / 9.0), np.zeros(n)])
    rpy = np.column_stack(
        [
            np.radians(0.4) * np.sin(t / 7.0),
            np.radians(0.3) * np.cos(t / 11.0),
            np.radians(1.0) * np.sin(t / 13.0),
        ]
    )
    zero = np.zeros((n, 3))
    truth = _trajectory(t, pos, rpy, zero + 1e-4, zero + 1e-6)
    # the filter's errors: an attitude offset that stays, a little wander, reported sds that grow
    # (roll) or stay; the position a 1 cm Gauss-Markov error
    frac = (t - t[0]) / (t[-1] - t[0])
    sd_rpy = np.column_stack([0.20 + 0.25 * frac, np.full(n, 0.25), np.full(n, 0.35)])
    sd_rpy = np.radians(sd_rpy)
    off = rng.normal(0.0, 1.0, 3) * np.radians([0.2, 0.22, 0.3])
    walk = np.cumsum(rng.normal(0.0, 1.0, (n, 3)), axis=0) * np.radians(0.002)
    e_rpy = off + walk
    a = np.exp(-0.05 / 10.0)
    e_pos = np.zeros((n, 3))
    w = rng.normal(0.0, 0.01, (n, 3))
    e_pos[0] = w[0]
    for i in range(1, n):
        e_pos[i] = a * e_pos[i - 1] + np.sqrt(1 - a * a) * w[i]
    meas = _trajectory(t, pos + e_pos, rpy + e_rpy, np.full((n, 3), 0.012), sd_rpy)
    t_ph = t[0] + 1.0 + 5.0 * np.arange(12)
    names = tuple(f"IMG_{k + 1:04d}.png" for k in range(len(t_ph)))
    model = ErrorModel(10.0, (0.0,) * 6)
    true_eo = direct_orientations(truth, t_ph, np.zeros(len(t_ph)), CAL, model)
    frame = StripFrame(LAT0, LON0, H0, "EPSG:2154")
    c_true = frame.from_geodetic(true_eo.lat_rad, true_eo.lon_rad, true_eo.h_m)
    r_true = frame.turn(true_eo.lat_rad, true_eo.lon_rad) @ true_eo.r_c_n
    # a facade 14 m away along the mean view, with depth (balconies, windows)
    look = -r_true[:, :, 2].mean(axis=0)
    look[2] = 0.0
    look /= np.linalg.norm(look)
    pts = np.column_stack(
        [
            rng.uniform(-8.0, v * 62.0 + 8.0, n_pts),
            np.zeros(n_pts),
            rng.uniform(-12.0, 0.5, n_pts),
        ]
    )
    pts[:, 1] = look[1] / max(abs(look[1]), 1e-9) * (14.0 + rng.normal(0.0, 0.4, n_pts))
    files, labels, px = [], [], []
    for k in range(len(t_ph)):
        xy, front = project(
            CAM.params,
            np.broadcast_to(c_true[k], (n_pts, 3)),
            np.broadcast_to(r_true[k], (n_pts, 3, 3)),
            pts,
        )
        p = image2pixel(CAM, xy)
        ok = front & (p[:, 0] > 0) & (p[:, 0] < 545) & (p[:, 1] > 0) & (p[:, 1] < 363)
        files += [names[k]] * int(ok.sum())
        labels += [f"P{j}" for j in np.flatnonzero(ok)]
        px.append(p[ok] + rng.normal(0.0, 0.3, (int(ok.sum()), 2)))
    px_a = np.concatenate(px)
    bad = np.flatnonzero(rng.random(len(px_a)) < blunder)
    px_a[bad] = rng.uniform([0.0, 0.0], [545.0, 363.0], (len(bad), 2))
    ties = TieObservations(tuple(labels), tuple(files), px_a)
    times = PhotoTimes(
        names,
        t_ph,
        np.full(len(t_ph), 0.001),
        ("file_time",) * len(t_ph),
        np.full(len(t_ph), 0.001),
    )
    return truth, meas, times, ties, true_eo, bad


def _eo_errors(res, true_eo, source: str) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) attitude errors (deg, body roll/pitch/yaw axes) and (K, 6) normalised errors of
    the rows of ``source``, against the truth."""
    rows = [k for k, s in enumerate(res.eo.source) if s == source]
    idx = [res.names.index(res.eo.names[k]) for k in rows]
    r_cb = frames.boresight2dcm(*CAL.camera_boresight_rad)
    att, z = [], []
    frame = StripFrame(LAT0, LON0, H0, "EPSG:2154")
    xyz_true = frame.geodetic2crs(true_eo.lat_rad, true_eo.lon_rad, true_eo.h_m)
    for k, i in zip(rows, idx, strict=True):
        rv = Rotation.from_matrix(true_eo.r_c_n[i] @ res.eo.r_c_n[k].T).as_rotvec()
        rb = true_eo.r_c_n[i] @ r_cb.T
        att.append(np.degrees(rb.T @ rv))
        opk_t = np.array(frames.dcm2boresight(true_eo.r_c_n[i]), float)
        opk_e = np.array(frames.dcm2boresight(res.eo.r_c_n[k]), float)
        dp = res.eo.xyz_m[k] - xyz_true[i]
        z.append(np.r_[dp, frames.wrap_angle(opk_t - opk_e)] / res.eo.sd[k])
    return np.array(att), np.array(z)


def _fused_rpy_error(res, truth: Trajectory, t: np.ndarray) -> np.ndarray:
    f = res.fused
    e = [
        np.interp(t, f.t_gps_s, f.rpy_rad[:, j]) - np.interp(t, truth.t_gps_s, truth.rpy_rad[:, j])
        for j in range(3)
    ]
    return np.degrees(np.column_stack(e))


@pytest.mark.slow
def test_manual_ties_adjusted_within_sigmas_and_roll_not_worse():
    z_all, dir_att, adj_att, fused, direct_traj = [], [], [], [], []
    for seed in (21, 22, 23, 24):
        truth, meas, times, ties, true_eo, _ = _survey(seed)
        res = photo_strip(meas, times, CAL, CAM, {}, None, "EPSG:2154", OPTS, ties=ties)
        assert res.manual_ties and res.bundle is not None
        assert sum(s == "adjusted" for s in res.eo.source) == len(times)
        a, z = _eo_errors(res, true_eo, "adjusted")
        d, _ = _eo_errors(res, true_eo, "direct")
        z_all.append(z)
        adj_att.append(a)
        dir_att.append(d)
        fused.append(_fused_rpy_error(res, truth, times.t_gps_s))
        direct_traj.append(
            np.degrees(
                np.column_stack(
                    [
                        np.interp(times.t_gps_s, meas.t_gps_s, meas.rpy_rad[:, j])
                        - np.interp(times.t_gps_s, truth.t_gps_s, truth.rpy_rad[:, j])
                        for j in range(3)
                    ]
                )
            )
        )
    rms = lambda v: np.sqrt(np.mean(np.square(np.concatenate(v)), axis=0))  # noqa: E731
    nees = float(np.mean(np.square(np.concatenate(z_all))))
    assert 0.5 < nees < 1.6, nees
    # yaw and pitch from the photos; the roll about the track they cannot see stays the
    # trajectory's (it was made worse when a growing sd was read as a growing error)
    assert rms(adj_att)[2] < 0.3 * rms(dir_att)[2]
    assert rms(adj_att)[1] < 0.5 * rms(dir_att)[1]
    assert rms(adj_att)[0] < 1.1 * rms(dir_att)[0]
    assert rms(fused)[2] < 0.3 * rms(direct_traj)[2]
    assert rms(fused)[0] < 1.1 * rms(direct_traj)[0]


@pytest.mark.slow
def test_blunders_in_the_tie_list_rejected_and_result_within_sigmas():
    truth, meas, times, ties, true_eo, bad = _survey(22, blunder=0.05)
    res = photo_strip(meas, times, CAL, CAM, {}, None, "EPSG:2154", OPTS, ties=ties)
    b = res.bundle
    # the tracks keep the list's order, without the points seen in one photo
    n_seen = Counter(ties.points)
    valid = np.array([n_seen[p] >= 2 for p in ties.points])
    at = np.cumsum(valid) - 1
    bad = at[bad[valid[bad]]]
    assert b is not None and len(bad) > 100
    kept = b.kept
    found = ~kept[bad]
    assert found.mean() >= 0.9, found.mean()
    good = np.setdiff1d(np.arange(len(kept)), bad)
    assert (~kept[good]).mean() < 0.05
    assert len(b.rejected) >= found.sum()
    _, z = _eo_errors(res, true_eo, "adjusted")
    assert np.mean(np.square(z)) < 2.0


def test_bad_input_reported_never_a_silent_orientation():
    truth, meas, times, ties, true_eo, _ = _survey(23, n_pts=300)
    # a photo without time: skipped with the reason, no row at all
    t = times.t_gps_s.copy()
    t[3] = np.nan
    no_t = PhotoTimes(times.names, t, times.sd_t_s, times.source, times.resolution_s)
    res = photo_strip(meas, no_t, CAL, CAM, {}, None, "EPSG:2154", OPTS, ties=ties)
    assert (times.names[3], "no GPS time") in res.skipped
    assert times.names[3] not in res.eo.names
    assert sum(s == "adjusted" for s in res.eo.source) == len(times) - 1
    # no overlap: every point in one photo only -> direct orientations, a warning
    first = {}
    keep = [first.setdefault(p, i) == i for i, p in enumerate(ties.points)]
    lone = TieObservations(
        tuple(np.array(ties.points)[keep]), tuple(np.array(ties.files)[keep]), ties.px[keep]
    )
    res = photo_strip(meas, times, CAL, CAM, {}, None, "EPSG:2154", OPTS, ties=lone)
    assert set(res.eo.source) == {"direct"} and res.fused is None
    assert any("no overlap" in w for w in res.warnings)
    # unreadable images (detection needs them): skipped by name, direct orientations only
    images = {n: None for n in times.names}
    errs = {n: f"{n}: not a PNG" for n in times.names}
    res = photo_strip(meas, times, CAL, CAM, images, None, "EPSG:2154", OPTS, image_errors=errs)
    assert [n for n, why in res.skipped if "unreadable" in why] == list(times.names)
    assert set(res.eo.source) == {"direct"}


def test_tie_list_reader(tmp_path: Path):
    p = tmp_path / "ties.csv"
    p.write_text("# hand-measured\npoint,file,col_px,row_px\nA,IMG_0001.png,10.5,20\n"
                 "A,IMG_0002.png,30,20.25\n")  # fmt: skip
    ties = read_ties_csv(p)
    assert ties.points == ("A", "A") and ties.files == ("IMG_0001.png", "IMG_0002.png")
    np.testing.assert_allclose(ties.px, [[10.5, 20.0], [30.0, 20.25]])
    for text, what in (
        ("point,file,col_px\nA,I.png,1\n", "lacks row_px"),
        ("point,file,col_px,row_px\nA,I.png,x,1\n", "col_px 'x'"),
        ("point,file,col_px,row_px\nA,I.png,1,1\nA,I.png,2,2\n", "twice"),
        ("point,file,col_px,row_px\n", "no observation"),
    ):
        p.write_text(text)
        with pytest.raises(ParseError, match=what):
            read_ties_csv(p)


def test_fused_attitude_covariance_is_one_with_correlated_filter_attitude():
    """A filter's roll-yaw correlation with the yaw then taken from the photos: the fused
    attitude covariance stays positive semi-definite (it went indefinite when the filter's
    correlations were kept beside the photos' yaw: NaN sds in the cloud)."""
    from dataclasses import replace

    from mobilemap.photo.fusion import fuse_trajectory

    truth, meas, times, _, _, _ = _survey(21)
    n = len(meas)
    sd = np.sqrt(np.diagonal(meas.cov_rpy_rad2, axis1=1, axis2=2))
    corr = np.array([[1.0, 0.0, 0.9], [0.0, 1.0, 0.0], [0.9, 0.0, 1.0]])
    cov = sd[:, :, None] * corr[None] * sd[:, None, :]
    meas = replace(meas, cov_rpy_rad2=cov)
    model = ErrorModel(10.0, (0.0, 0.0, 0.0, 0.3, 0.3, 0.3))
    d = direct_orientations(meas, times.t_gps_s, np.zeros(len(times)), CAL, model)
    k = len(times)
    # photos far better than the trajectory: their orientations to 0.01 deg, 1 mm
    p_k = np.kron(np.eye(k), np.diag([1e-6] * 3 + [np.radians(0.01) ** 2] * 3))
    fused = fuse_trajectory(meas, d.priors, np.zeros((k, 6)), p_k)
    w = np.linalg.eigvalsh(fused.cov_rpy_rad2)
    assert w.min() > -1e-12 * w.max(), w.min()
    at = np.searchsorted(meas.t_gps_s, times.t_gps_s)
    assert np.all(fused.cov_rpy_rad2[at, 2, 2] < 0.1 * cov[at, 2, 2])
    assert n == len(fused)


def _project(root: Path, seed: int) -> tuple[PhotoTimes, TieObservations]:
    """A project folder that `mobilemap photo` reads: the synthetic survey's measured trajectory,
    calibration and photo times as products, the camera file, a manual tie list, no cloud."""
    from mobilemap.pipeline import products

    _, meas, times, ties, _, _ = _survey(seed, n_pts=300)
    (root / "raw" / "photos").mkdir(parents=True)
    (root / "products").mkdir()
    c = CAM
    (root / "raw" / "camera.toml").write_text(
        f"[interior]\nwidth_px = {c.width_px}\nheight_px = {c.height_px}\npixel_mm = {c.pixel_mm}\n"
        f"focal_mm = {c.focal_mm}\nx0_mm = {c.x0_mm}\ny0_mm = {c.y0_mm}\n"
        f"k1_per_mm2 = {c.k1_per_mm2}\nk2_per_mm4 = {c.k2_per_mm4}\n"
    )
    obs = zip(ties.points, ties.files, ties.px, strict=True)
    rows = [f"{p},{f},{x:.3f},{y:.3f}" for p, f, (x, y) in obs]
    (root / "raw" / "ties.csv").write_text("point,file,col_px,row_px\n" + "\n".join(rows) + "\n")
    (root / "project.toml").write_text(
        'version = 1\ngps_week = 1580\nleap_seconds = 15\n[crs]\noutput = "EPSG:2154"\n'
        '[raw]\nphotos = "raw/photos"\ncamera = "raw/camera.toml"\n'
        '[options.photo]\nties = "raw/ties.csv"\ncloud = false\n'
    )
    products.write_trajectory(root / "products", replace(meas, method="ekf-rts"), "ekf-rts")
    products.write_calibration(root / "products" / products.CALIBRATION, CAL, "test")
    return times, ties


def test_photo_step_names_the_photos_it_cannot_orient(tmp_path: Path):
    """`mobilemap photo` on a project: a photo of the folder that the sync step gave no time
    (not in products/photos.csv), a camera file without [interior] - each named, no row."""
    from mobilemap.errors import ConfigError
    from mobilemap.pipeline import products
    from mobilemap.pipeline.photo_adjust_step import PHOTO_EO, PHOTO_REPORT, run_photo

    root = tmp_path / "p"
    times, _ = _project(root, 24)
    keep = np.arange(len(times)) != 4
    products.write_photos(
        root / "products" / products.PHOTOS,
        PhotoTimes(
            tuple(np.array(times.names)[keep]),
            times.t_gps_s[keep],
            times.sd_t_s[keep],
            tuple(np.array(times.source)[keep]),
            times.resolution_s[keep],
        ),
    )
    for n in times.names:
        (root / "raw" / "photos" / n).write_bytes(b"\x89PNG\r\n\x1a\n not really")
    run = run_photo(root)
    gone, why = times.names[4], "no time in photos.csv: not oriented"
    assert f"skipped {gone}: {why}" in run.summary_lines()
    assert f"- {gone}: skipped, {why}" in (root / "products" / PHOTO_REPORT).read_text()
    assert gone not in (root / "products" / PHOTO_EO).read_text()
    assert sum(s == "adjusted" for s in run.result.eo.source) == len(times) - 1
    (root / "raw" / "camera.toml").write_text('[camera]\nmodel = "Canon EOS 5D, 28 mm"\n')
    with pytest.raises(ConfigError, match=r"camera\.toml: no interior orientation"):
        run_photo(root)


def test_detected_ties_without_overlap_reported():
    """SIFT on photos that share nothing (independent textures): every consecutive pair named
    as without overlap, direct orientations only, no fused trajectory."""
    pytest.importorskip("cv2")
    _, meas, times, _, _, _ = _survey(24, n_pts=50)
    rng = np.random.default_rng(5)
    images = {n: rng.integers(0, 256, (CAM.height_px, CAM.width_px), np.uint8) for n in times.names}
    res = photo_strip(meas, times, CAL, CAM, images, None, "EPSG:2154", OPTS)
    n_pairs = len(times) - 1
    first = f"{times.names[0]}/{times.names[1]}"
    assert f"{n_pairs} consecutive pairs without overlap (first: {first})" in res.warnings
    assert any("no overlap between the photos" in w for w in res.warnings)
    assert set(res.eo.source) == {"direct"} and len(res.eo) == len(times)
    assert res.fused is None and res.bundle is None


def test_fused_position_between_photos_follows_the_fusions_position_model():
    """Photos far better than the trajectory: a smooth (second-order) position error keeps the
    fused position's sd near the photos' between them, a first-order one of the same time lets it
    grow back towards the trajectory's; both covariances positive definite."""
    from mobilemap.photo.fusion import fuse_trajectory

    _, meas, times, _, _, _ = _survey(21, n_pts=50)
    k = len(times)
    p_k = np.kron(np.eye(k), np.diag([1e-6] * 3 + [np.radians(0.01) ** 2] * 3))
    mid = np.searchsorted(meas.t_gps_s, 0.5 * (times.t_gps_s[:-1] + times.t_gps_s[1:]))
    ratio = {}
    for order in (1, 2):
        model = ErrorModel(10.0, (0.0,) * 6, position_order=order)
        d = direct_orientations(meas, times.t_gps_s, np.zeros(k), CAL, model)
        fused = fuse_trajectory(meas, d.priors, np.zeros((k, 6)), p_k)
        w = np.linalg.eigvalsh(fused.cov_pos_ned_m2)
        assert w.min() > 0, w.min()
        sd = np.sqrt(np.diagonal(fused.cov_pos_ned_m2, axis1=1, axis2=2))
        sd0 = np.sqrt(np.diagonal(meas.cov_pos_ned_m2, axis1=1, axis2=2))
        ratio[order] = float(np.median(sd[mid] / sd0[mid]))
    np.testing.assert_allclose(
        ErrorModel(10.0, (0.0,) * 6, position_order=2).position_correlation(np.array([5.0])),
        1.5 * np.exp(-0.5),
    )
    assert ratio[2] < 0.25 < 0.4 < ratio[1], ratio  # theory for two photos: 0.09, 0.49
