"""The tie points of a strip: detected in the images or listed by hand, and their approximate
object coordinates (triangulated, else from the laser cloud; thesis 11.5).

A manual list (``[options.photo] ties``: point, file, col_px, row_px) replaces the detection:
its points are tracks as they are, observations of photos outside the strip (no time, no image)
are left out and counted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mobilemap.photo.laser_seed import seed_points, triangulate
from mobilemap.photo.matching import Tracks, detect, match_strip, select_tracks
from mobilemap.records import CameraInterior

__all__ = ["ApproxPoints", "approximate_points", "detected_tracks", "manual_tracks"]


def detected_tracks(images: list[np.ndarray], opts: dict[str, Any]) -> Tracks:
    """SIFT tracks of the strip's images (in time order), at most ``max_points`` of them."""
    kps = [detect(im, int(opts["n_features"])) for im in images]
    tr = match_strip(
        kps,
        max_gap=int(opts["max_gap"]),
        ratio=float(opts["ratio"]),
        ransac_px=float(opts["ransac_px"]),
        min_inliers=int(opts["min_inliers"]),
    )
    return select_tracks(tr, int(opts["max_points"])) if tr.n_points else tr


def manual_tracks(
    strip_names: list[str], files: tuple[str, ...], labels: tuple[str, ...], px: np.ndarray
) -> tuple[Tracks, int]:
    """Tracks of a manual tie list: observation ``i`` of point ``labels[i]`` in photo
    ``files[i]`` at pixel ``px[i]`` (col, row). Returns the tracks (points seen in at least two
    photos of the strip) and the number of observations left out (their photo is not in the
    strip, or their point is seen once)."""
    where = {n: k for k, n in enumerate(strip_names)}
    inside = np.array([f in where for f in files], bool)
    photo = np.array([where.get(f, -1) for f in files], int)[inside]
    _, point = np.unique(np.asarray(labels, object)[inside], return_inverse=True)
    point = np.asarray(point, int).reshape(-1)
    n_ph = np.array([len(set(photo[point == p])) for p in range(int(point.max(initial=-1)) + 1)])
    keep = n_ph[point] >= 2 if len(point) else np.zeros(0, bool)
    new = np.cumsum(n_ph >= 2) - 1
    tr = Tracks(
        point=new[point[keep]],
        photo=photo[keep],
        px=np.asarray(px, float)[inside][keep].reshape(-1, 2),
        n_points=int((n_ph >= 2).sum()),
    )
    return tr, int(len(files) - len(tr))


@dataclass(frozen=True, eq=False)
class ApproxPoints:
    """Per tie point (M,): starting coordinates ``xyz0`` (M, 3), laser observations
    ``laser_xyz`` (M, 3) and ``laser_sd`` (M,) m (NaN: none), ``n_laser`` of them found; laser
    ranges: ``range_m`` (M,) from the centre of photo ``range_photo`` (M,; -1: none) with
    ``range_sd`` (M,) m (the laser's own part: see :func:`range_sd`), ``range_t_s`` (M,) the
    laser points' shot time; ``seed_xyz`` (M, 3) the laser coordinates (NaN: none)."""

    xyz0: np.ndarray
    laser_xyz: np.ndarray
    laser_sd: np.ndarray
    n_laser: int
    range_photo: np.ndarray
    range_m: np.ndarray
    range_sd: np.ndarray
    range_t_s: np.ndarray
    seed_xyz: np.ndarray


def approximate_points(
    cam: CameraInterior,
    centre: np.ndarray,
    r_c_o: np.ndarray,
    tracks: Tracks,
    cloud_xyz: np.ndarray | None,
    cloud_sigma_m: np.ndarray | None,
    opts: dict[str, Any],
    cloud_t_s: np.ndarray | None = None,
) -> ApproxPoints:
    """Starting coordinates: the rays' intersection, replaced by the laser point when none or
    when they are more than 2 m apart (a ray grazing the facade); the laser coordinates are
    observations of the adjustment only with ``laser_observations`` (their errors are the
    trajectory's, already in the priors).

    With ``laser_ranges``, the distance of each laser point from the direct centre of the photo
    it was found in is an observation (sd: ``laser_range_sd_m`` and the points' spread along the
    ray). The trajectory's errors move that photo and the laser points it scanned about the same
    time together, so the distance keeps little of them (unlike the coordinates), while it holds
    the depth of the facade: the only measure of the strip's yaw drift, which the images alone
    cannot tell from a uniform change of the points' inverse depth (:mod:`.bundle`)."""
    m = tracks.n_points
    xyz0 = triangulate(cam, centre, r_c_o, tracks.photo, tracks.point, tracks.px, m)
    lx, lsd = np.full((m, 3), np.nan), np.full(m, np.nan)
    rp, rm, rsd = np.full(m, -1), np.full(m, np.nan), np.full(m, np.nan)
    if cloud_xyz is None or not len(cloud_xyz):
        return ApproxPoints(xyz0, lx, lsd, 0, rp, rm, rsd, np.full(m, np.nan), lx.copy())
    sig = np.nan_to_num(np.asarray(cloud_sigma_m, float), nan=0.05)
    seeds = seed_points(
        cam,
        centre,
        r_c_o,
        tracks.photo,
        tracks.point,
        tracks.px,
        m,
        cloud_xyz,
        sig,
        cloud_t_s=cloud_t_s,
        footprint_px=float(opts["footprint_px"]),
    )
    far = np.linalg.norm(xyz0 - np.where(seeds.found[:, None], seeds.xyz, xyz0), axis=1) > 2.0
    bad0 = ~np.isfinite(xyz0[:, 0]) | far
    xyz0 = np.where((bad0 & seeds.found)[:, None], seeds.xyz, xyz0)
    if opts["laser_observations"]:
        lx = seeds.xyz
        lsd = np.maximum(seeds.sd_m, float(opts["laser_sd_m"]))
    if opts["laser_ranges"]:
        ok = seeds.found & (seeds.photo >= 0)
        k = np.where(ok, seeds.photo, 0)
        rp = np.where(ok, seeds.photo, -1)
        rm = np.where(ok, np.linalg.norm(seeds.xyz - centre[k], axis=1), np.nan)
        floor = float(opts["laser_range_sd_m"])
        rsd = np.where(ok, np.sqrt(floor**2 + np.nan_to_num(seeds.spread_m) ** 2), np.nan)
    return ApproxPoints(xyz0, lx, lsd, int(seeds.found.sum()), rp, rm, rsd, seeds.t_s, seeds.xyz)
