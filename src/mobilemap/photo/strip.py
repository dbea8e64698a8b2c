"""The photo stage: direct orientations, tie points, laser seeds, adjustment, fusion (thesis 11).

:func:`photo_strip` takes the containers the pipeline read (trajectory, photo times,
calibration, interior orientation, the grey images, the laser cloud, optionally a manual tie
list) and returns the exterior orientations (direct and adjusted), the adjustment and the
photo-fused trajectory. Photos it cannot use are listed in ``skipped`` with the reason (no time,
outside the trajectory, no image), never dropped silently: a photo without an image keeps its
direct orientation only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mobilemap.photo.bundle import BundleInput, BundleResult, adjust_strip
from mobilemap.photo.bundle_solve import attitude_difference
from mobilemap.photo.direct import DirectEO, direct_orientations
from mobilemap.photo.frame import StripFrame
from mobilemap.photo.fusion import fuse_trajectory
from mobilemap.photo.laser_ranges import range_sd
from mobilemap.photo.matching import Tracks
from mobilemap.photo.orientations import (
    concat_orientations,
    no_orientations,
    orientation_rows,
)
from mobilemap.photo.priors import ErrorModel
from mobilemap.photo.ties import approximate_points, detected_tracks, manual_tracks
from mobilemap.records import (
    Calibration,
    CameraInterior,
    Cloud,
    PhotoOrientations,
    PhotoTimes,
    TieObservations,
    Trajectory,
)

__all__ = ["StripResult", "error_model", "photo_strip"]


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
    manual_ties: bool = False


def error_model(opts: dict[str, Any], *, fusion: bool = False) -> ErrorModel:
    """The trajectory's error correlation of ``[options.photo]``: position (3), attitude (3);
    ``fusion``: with the fusion's model of the position between photos."""
    fp, fa = float(opts["position_correlated_fraction"]), float(opts["correlated_fraction"])
    m = ErrorModel(float(opts["correlation_time_s"]), (fp, fp, fp, fa, fa, fa))
    if not fusion:
        return m
    tau_p = opts.get("fusion_position_correlation_time_s")
    order = int(opts.get("fusion_position_order", 1))
    return replace(m, position_tau_s=None if tau_p is None else float(tau_p), position_order=order)


def _usable(times: PhotoTimes, traj: Trajectory, skipped: list[tuple[str, str]]) -> np.ndarray:
    t = np.asarray(times.t_gps_s, float)
    timed = np.isfinite(t)
    inside = timed & (t >= traj.t_gps_s[0]) & (t <= traj.t_gps_s[-1])
    for n, ok_t, ok_in in zip(times.names, timed, inside, strict=True):
        if not ok_t:
            skipped.append((n, "no GPS time"))
        elif not ok_in:
            skipped.append((n, "time outside the trajectory"))
    return np.flatnonzero(inside)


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
    ties: TieObservations | None = None,
    image_errors: dict[str, str] | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> StripResult:
    """Orient the photos and fuse them with the trajectory (see the module docstring).

    ``images`` maps a photo name to its grey image (None: unreadable, the reason in
    ``image_errors``); ``opts`` is ``[options.photo]`` with its defaults; ``ties`` a manual tie
    list used instead of the detected tie points.
    """
    say = progress or (lambda s, f: None)
    skipped: list[tuple[str, str]] = []
    use = _usable(times, traj, skipped)
    if use.size == 0:
        return StripResult(
            no_orientations(), None, (), None, skipped=skipped, warnings=["no photo to orient"]
        )
    t = np.asarray(times.t_gps_s, float)[use]
    names = [times.names[i] for i in use]
    d = direct_orientations(
        traj,
        t,
        np.nan_to_num(times.sd_t_s[use]),
        cal,
        error_model(opts),
        lever_arm_attitude=bool(opts["prior_cross_covariance"]),
    )
    frame = StripFrame(float(d.lat_rad[0]), float(d.lon_rad[0]), float(d.h_m[0]), crs)
    centre = frame.from_geodetic(d.lat_rad, d.lon_rad, d.h_m)
    turn = frame.turn(d.lat_rad, d.lon_rad)
    r_c_o = turn @ d.r_c_n
    t6 = np.zeros((len(use), 6, 6))
    t6[:, :3, :3], t6[:, 3:, 3:] = turn, turn
    priors = d.priors.rotated(t6)
    cov6 = t6 @ d.cov6 @ np.transpose(t6, (0, 2, 1))
    direct_rows = orientation_rows(frame, names, t, centre, r_c_o, cov6, "direct")
    res = StripResult(direct_rows, d, tuple(names), frame, skipped=skipped)
    errs = image_errors or {}
    # a manual tie list needs no image
    strip = [k for k, n in enumerate(names) if ties is not None or images.get(n) is not None]
    for n in names:
        if ties is None and images.get(n) is None:
            why = errs.get(n, "not given")
            skipped.append((n, f"image missing or unreadable ({why}): direct orientation only"))
    if len(strip) < 2:
        res.warnings.append(
            f"{len(strip)} photos with an image: nothing to adjust, direct orientations only"
        )
        return res
    strip_names = [names[k] for k in strip]
    if ties is not None:
        tr, n_out = manual_tracks(strip_names, ties.files, ties.points, ties.px)
        res.manual_ties = True
        if n_out:
            res.warnings.append(
                f"manual tie list: {n_out} of {len(ties.files)} observations left out (their"
                " photo is not adjusted, or their point is seen in one photo only)"
            )
    else:
        say("features", 0.0)
        tr = detected_tracks([images[n] for n in strip_names], opts)  # type: ignore[misc]
        lonely = [
            f"{strip_names[p.i]}/{strip_names[p.j]}"
            for p in tr.pairs
            if p.j == p.i + 1 and p.inliers == 0
        ]
        if lonely:
            res.warnings.append(
                f"{len(lonely)} consecutive pairs without overlap (first: {lonely[0]})"
            )
    if tr.n_points == 0:
        res.warnings.append(
            "no overlap between the photos (no tie point in two photos): direct orientations only"
        )
        return res
    res.tracks, res.strip_index = tr, np.asarray(strip, int)
    sc, sr = centre[strip], r_c_o[strip]
    sp = priors.select(np.asarray(strip))
    pts = sig = ts = None
    if cloud is not None and len(cloud):
        pts, sig, ts = frame.crs2frame(cloud.xyz_m), cloud.sigma_3d_m, cloud.t_gps_s
    ap = approximate_points(cam, sc, sr, tr, pts, sig, opts, ts)
    r_sd = range_sd(ap, traj, t[strip], sc, frame, sp.model)
    res.n_laser_found = ap.n_laser
    say("adjustment", 0.0)
    inp = BundleInput(
        cam, sc, sr, sp.cov(), tr.photo, tr.point, tr.px, tr.n_points, ap.xyz0, ap.laser_xyz,
        ap.laser_sd, ap.range_photo, ap.range_m, r_sd,
    )  # fmt: skip
    b = adjust_strip(
        inp, sigma_px=float(opts["sigma_px"]), reject_sigma=float(opts["reject_sigma"])
    )
    res.bundle = b
    res.warnings += [f"strip adjustment: {w}" for w in b.warnings]
    adj = np.flatnonzero(b.adjusted)
    for kk in np.flatnonzero(~b.adjusted):
        skipped.append((strip_names[kk], "no tie point kept: direct orientation only"))
    rows = orientation_rows(
        frame,
        [strip_names[k] for k in adj],
        t[strip][adj],
        b.centre[adj],
        b.r_c_o[adj],
        b.cov6[adj],
        "adjusted",
    )
    res.eo = concat_orientations([direct_rows, rows])
    if adj.size:
        # every photo of the strip: those without ties moved with their neighbours' errors
        corr = np.column_stack([b.centre - sc, attitude_difference(b.r_c_o, sr)])
        # the fusion's own model of the position between photos (see PhotoOptions)
        sf = replace(sp, model=error_model(opts, fusion=True))
        res.fused = fuse_trajectory(traj, sf, corr, b.cov_full)
    return res
