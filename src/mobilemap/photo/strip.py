"""The photo stage: direct orientations, tie points, laser seeds, adjustment, fusion (thesis 11).

:func:`photo_strip` takes the containers the pipeline read (trajectory, photo times,
calibration, interior orientation, the grey images, the laser cloud) and returns the exterior
orientations (direct and adjusted), the adjustment and the photo-fused trajectory. Photos it
cannot use are listed in ``skipped`` with the reason (no time, outside the trajectory, no image),
never dropped silently: a photo without an image keeps its direct orientation only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobilemap.photo.bundle import BundleInput, BundleResult, adjust_strip
from mobilemap.photo.direct import DirectEO, direct_orientations, opk_sd
from mobilemap.photo.frame import StripFrame
from mobilemap.photo.fusion import fuse_trajectory
from mobilemap.photo.laser_seed import seed_points, triangulate
from mobilemap.photo.matching import Tracks, detect, match_strip, select_tracks
from mobilemap.records import (
    Calibration,
    CameraInterior,
    Cloud,
    PhotoOrientations,
    PhotoTimes,
    Trajectory,
)

__all__ = ["StripResult", "photo_strip"]


@dataclass(eq=False)
class StripResult:
    """What :func:`photo_strip` found (``eo``: a direct row per usable photo, an adjusted row per
    adjusted photo; ``fused``: None when nothing was adjusted)."""

    eo: PhotoOrientations
    direct: DirectEO | None
    names: tuple[str, ...]
    frame: StripFrame | None
    bundle: BundleResult | None = None
    tracks: Tracks | None = None
    strip_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    fused: Trajectory | None = None
    skipped: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    n_laser_found: int = 0


def _eo_rows(
    frame: StripFrame,
    names: list[str],
    t: np.ndarray,
    centre: np.ndarray,
    r_c_o: np.ndarray,
    cov6: np.ndarray,
    source: str,
) -> PhotoOrientations:
    lat, lon, h = frame.to_geodetic(centre)
    turn_t = np.transpose(frame.turn(lat, lon), (0, 2, 1))  # frame -> local NED at the centre
    r_c_n = turn_t @ r_c_o
    cp = turn_t @ cov6[:, :3, :3] @ np.transpose(turn_t, (0, 2, 1))
    ca = turn_t @ cov6[:, 3:, 3:] @ np.transpose(turn_t, (0, 2, 1))
    j = frame.ne2crs_jacobian(lat, lon, h)
    cxy = j @ cp[:, :2, :2] @ np.transpose(j, (0, 2, 1))
    sd = np.column_stack(
        [np.sqrt(cxy[:, 0, 0]), np.sqrt(cxy[:, 1, 1]), np.sqrt(cp[:, 2, 2]), opk_sd(r_c_n, ca)]
    )
    return PhotoOrientations(
        tuple(names),
        np.asarray(t, float),
        frame.geodetic2crs(lat, lon, h),
        r_c_n,
        sd,
        (source,) * len(names),
    )


def _concat(parts: list[PhotoOrientations]) -> PhotoOrientations:
    return PhotoOrientations(
        tuple(n for p in parts for n in p.names),
        np.concatenate([p.t_gps_s for p in parts]),
        np.concatenate([p.xyz_m for p in parts]).reshape(-1, 3),
        np.concatenate([p.r_c_n for p in parts]).reshape(-1, 3, 3),
        np.concatenate([p.sd for p in parts]).reshape(-1, 6),
        tuple(s for p in parts for s in p.source),
    )


def _fractions(opts: dict[str, Any]) -> tuple[float, ...]:
    """The constant parts of the prior correlation: position (3), then attitude (3)."""
    fp, fa = float(opts["position_correlated_fraction"]), float(opts["correlated_fraction"])
    return (fp, fp, fp, fa, fa, fa)


def _empty() -> PhotoOrientations:
    return PhotoOrientations(
        (), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 6)), ()
    )


def photo_strip(
    traj: Trajectory,
    times: PhotoTimes,
    cal: Calibration,
    cam: CameraInterior,
    images: dict[str, np.ndarray | None],
    cloud: Cloud | None,
    crs: str,
    opts: dict[str, Any],
    *,
    image_errors: dict[str, str] | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> StripResult:
    """Orient the photos and fuse them with the trajectory (see the module docstring).

    ``images`` maps a photo name to its grey image (None: unreadable, the reason in
    ``image_errors``); ``opts`` is ``[options.photo]`` with its defaults.
    """
    say = progress or (lambda s, f: None)
    skipped: list[tuple[str, str]] = []
    t = np.asarray(times.t_gps_s, float)
    timed = np.isfinite(t)
    inside = timed & (t >= traj.t_gps_s[0]) & (t <= traj.t_gps_s[-1])
    for n, ok_t, ok_in in zip(times.names, timed, inside, strict=True):
        if not ok_t:
            skipped.append((n, "no GPS time"))
        elif not ok_in:
            skipped.append((n, "time outside the trajectory"))
    use = np.flatnonzero(inside)
    if use.size == 0:
        return StripResult(
            _empty(), None, (), None, skipped=skipped, warnings=["no photo to orient"]
        )
    names = [times.names[i] for i in use]
    d = direct_orientations(
        traj,
        t[use],
        np.nan_to_num(times.sd_t_s[use]),
        cal,
        attitude_correlation=bool(opts["attitude_correlation"]),
    )
    frame = StripFrame(float(d.lat_rad[0]), float(d.lon_rad[0]), float(d.h_m[0]), crs)
    centre = frame.from_geodetic(d.lat_rad, d.lon_rad, d.h_m)
    turn = frame.turn(d.lat_rad, d.lon_rad)
    r_c_o = turn @ d.r_c_n
    t6 = np.zeros((len(use), 6, 6))
    t6[:, :3, :3], t6[:, 3:, 3:] = turn, turn
    cov6 = t6 @ d.cov6 @ np.transpose(t6, (0, 2, 1))
    direct_rows = _eo_rows(frame, names, t[use], centre, r_c_o, cov6, "direct")
    res = StripResult(direct_rows, d, tuple(names), frame, skipped=skipped)
    errs = image_errors or {}
    strip = [k for k, n in enumerate(names) if images.get(n) is not None]
    for n in names:
        if images.get(n) is None:
            skipped.append(
                (
                    n,
                    f"image missing or unreadable ({errs.get(n, 'not given')}):"
                    " direct orientation only",
                )
            )
    if len(strip) < 2:
        res.warnings.append(
            f"{len(strip)} readable photos: nothing to adjust, direct orientations only"
        )
        return res
    kps = []
    for i, k in enumerate(strip):
        kps.append(detect(images[names[k]], int(opts["n_features"])))  # type: ignore[arg-type]
        say("features", (i + 1) / len(strip))
    tr = match_strip(
        kps,
        max_gap=int(opts["max_gap"]),
        ratio=float(opts["ratio"]),
        ransac_px=float(opts["ransac_px"]),
        min_inliers=int(opts["min_inliers"]),
    )
    lonely = [
        names[strip[p.i]] + "/" + names[strip[p.j]]
        for p in tr.pairs
        if p.j == p.i + 1 and p.inliers == 0
    ]
    if lonely:
        res.warnings.append(f"{len(lonely)} consecutive pairs without overlap (first: {lonely[0]})")
    if tr.n_points == 0:
        res.warnings.append(
            "no overlap between the photos (no pair matched): direct orientations only"
        )
        return res
    tr = select_tracks(tr, int(opts["max_points"]))
    res.tracks, res.strip_index = tr, np.asarray(strip, int)
    sc, sr, scov = centre[strip], r_c_o[strip], cov6[strip].copy()
    if not opts["prior_cross_covariance"]:
        # the trajectory gives no position-attitude correlation; the lever arm's alone would
        # let a centre correction steer the attitude (its roll about the track above all)
        scov[:, :3, 3:] = 0.0
        scov[:, 3:, :3] = 0.0
    xyz0 = triangulate(cam, sc, sr, tr.photo, tr.point, tr.px, tr.n_points)
    lx = np.full((tr.n_points, 3), np.nan)
    lsd = np.full(tr.n_points, np.nan)
    if cloud is not None and len(cloud):
        pts = frame.crs2frame(cloud.xyz_m)
        sig = np.nan_to_num(np.asarray(cloud.sigma_3d_m, float), nan=0.05)
        seeds = seed_points(
            cam,
            sc,
            sr,
            tr.photo,
            tr.point,
            tr.px,
            tr.n_points,
            pts,
            sig,
            footprint_px=float(opts["footprint_px"]),
        )
        res.n_laser_found = int(seeds.found.sum())
        # a triangulated start far from its laser point, or none: the laser coordinates
        bad0 = ~np.isfinite(xyz0[:, 0]) | (
            np.linalg.norm(xyz0 - np.where(seeds.found[:, None], seeds.xyz, xyz0), axis=1) > 2.0
        )
        xyz0 = np.where((bad0 & seeds.found)[:, None], seeds.xyz, xyz0)
        if opts["laser_observations"]:
            lx = seeds.xyz
            lsd = np.maximum(seeds.sd_m, float(opts["laser_sd_m"]))
    say("adjustment", 0.0)
    inp = BundleInput(
        cam,
        sc,
        sr,
        scov,
        tr.photo,
        tr.point,
        tr.px,
        tr.n_points,
        xyz0,
        lx,
        lsd,
        t[use][strip],
        float(opts["correlation_time_s"]),
        _fractions(opts),
    )
    b = adjust_strip(
        inp, sigma_px=float(opts["sigma_px"]), reject_sigma=float(opts["reject_sigma"])
    )
    res.bundle = b
    adj = np.flatnonzero(b.adjusted)
    for kk in np.flatnonzero(~b.adjusted):
        skipped.append((names[strip[kk]], "no tie point kept: direct orientation only"))
    rows = _eo_rows(
        frame,
        [names[strip[k]] for k in adj],
        t[use][strip][adj],
        b.centre[adj],
        b.r_c_o[adj],
        b.cov6[adj],
        "adjusted",
    )
    res.eo = _concat([direct_rows, rows])
    # corrections of the navigation centre at the adjusted epochs
    lever = np.asarray(cal.camera_lever_arm_m, float)
    from mobilemap import frames as _fr

    r_cb = _fr.boresight2dcm(*cal.camera_boresight_rad)  # type: ignore[misc]
    nav = lambda c, r: c - (r @ r_cb.T) @ lever  # noqa: E731
    dp = nav(b.centre[adj], b.r_c_o[adj]) - nav(sc[adj], sr[adj])
    from scipy.spatial.transform import Rotation

    da = Rotation.from_matrix(b.r_c_o[adj] @ np.transpose(sr[adj], (0, 2, 1))).as_rotvec()
    idx = (6 * adj[:, None] + np.arange(6)[None, :]).ravel()
    sq = np.linalg.cholesky(scov[adj] + 1e-18 * np.eye(6))
    res.fused = fuse_trajectory(
        traj,
        t[use][strip][adj],
        np.column_stack([dp, da]),
        b.cov_full[np.ix_(idx, idx)],
        sq,
        float(opts["correlation_time_s"]),
        _fractions(opts),
    )
    return res
