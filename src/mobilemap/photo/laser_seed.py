"""Approximate object coordinates of the tie points from the laser cloud (thesis 11.5).

Instead of searching the cloud along each ray (eq. 11.7-11.9), the cloud is projected into the
photo with its direct orientation: the laser points whose image falls within ``footprint_px`` of
the tie point are the points nearest the ray (eq. 11.9 at the point's range). When the ray meets
the cloud more than once, the points nearest the camera are kept (those within ``depth_tol_m``
of the nearest); their mean is the approximate coordinate and, with its uncertainty (the cloud's
sigma, the spread of the points and the footprint), a weighted observation of the adjustment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from mobilemap.photo.collinearity import image2pixel, project, ray_directions
from mobilemap.records import CameraInterior

__all__ = ["LaserSeeds", "seed_points", "triangulate"]


@dataclass(frozen=True, eq=False)
class LaserSeeds:
    """Per tie point: ``xyz`` (M, 3) the laser coordinate (NaN: none found), ``sd_m`` (M,);
    ``photo`` (M,) the photo it was looked up in (-1: none), ``spread_m`` (M,) the spread of the
    laser points along that photo's ray, ``t_s`` (M,) their mean shot time (NaN: unknown)."""

    xyz: np.ndarray
    sd_m: np.ndarray
    n_laser: np.ndarray
    photo: np.ndarray
    spread_m: np.ndarray
    t_s: np.ndarray

    @property
    def found(self) -> np.ndarray:
        return np.isfinite(self.xyz[:, 0])


def seed_points(
    cam: CameraInterior,
    centre: np.ndarray,
    r_c_o: np.ndarray,
    obs_photo: np.ndarray,
    obs_point: np.ndarray,
    obs_px: np.ndarray,
    n_points: int,
    cloud_xyz: np.ndarray,
    cloud_sigma_m: np.ndarray,
    *,
    cloud_t_s: np.ndarray | None = None,
    footprint_px: float = 4.0,
    depth_tol_m: float = 0.3,
    max_range_m: float = 80.0,
) -> LaserSeeds:
    """Laser coordinates of the tie points (see the module docstring), in the object frame of
    ``centre`` (K, 3) and ``r_c_o`` (K, 3, 3); each point looked up in the photo where it is
    nearest the image centre."""
    out = np.full((n_points, 3), np.nan)
    sd = np.full(n_points, np.nan)
    cnt = np.zeros(n_points, int)
    seed_photo = np.full(n_points, -1)
    spread_ray = np.full(n_points, np.nan)
    t_shot = np.full(n_points, np.nan)
    centre_px = np.array([(cam.width_px - 1) / 2.0, (cam.height_px - 1) / 2.0])
    dist = np.linalg.norm(obs_px - centre_px, axis=1)
    order = np.lexsort((dist, obs_point))
    first = order[np.r_[True, np.diff(obs_point[order]) != 0]]
    params = cam.params
    for k in np.unique(obs_photo[first]):
        sel = first[obs_photo[first] == k]
        v = cloud_xyz - centre[k]
        rng = np.linalg.norm(v, axis=1)
        near = rng < max_range_m
        if not near.any():
            continue
        idx = np.flatnonzero(near)
        n = len(idx)
        xy, front = project(
            params,
            np.broadcast_to(centre[k], (n, 3)),
            np.broadcast_to(r_c_o[k], (n, 3, 3)),
            cloud_xyz[idx],
        )
        px = image2pixel(cam, xy)
        inside = front & (px[:, 0] > -5) & (px[:, 0] < cam.width_px + 5)
        inside &= (px[:, 1] > -5) & (px[:, 1] < cam.height_px + 5)
        idx, px = idx[inside], px[inside]
        if len(idx) == 0:
            continue
        tree = cKDTree(px)
        for o, hits in zip(sel, tree.query_ball_point(obs_px[sel], footprint_px), strict=True):
            if not hits:
                continue
            h = idx[np.asarray(hits)]
            d = rng[h]
            h = h[d <= d.min() + depth_tol_m]
            p = cloud_xyz[h]
            j = obs_point[o]
            out[j] = p.mean(axis=0)
            spread = (
                float(np.sqrt(np.mean(np.sum((p - out[j]) ** 2, axis=1)))) if len(h) > 1 else 0.0
            )
            ray = (out[j] - centre[k]) / max(float(np.linalg.norm(out[j] - centre[k])), 1e-9)
            along = (p - out[j]) @ ray
            spread_ray[j] = float(np.sqrt(np.mean(along**2))) if len(h) > 1 else 0.0
            seed_photo[j] = k
            if cloud_t_s is not None:
                t_shot[j] = float(np.mean(cloud_t_s[h]))
            foot = footprint_px * cam.pixel_mm / cam.focal_mm * float(d.min())
            sd[j] = float(np.sqrt(np.mean(cloud_sigma_m[h] ** 2) + spread**2 + (foot / 2) ** 2))
            cnt[j] = len(h)
    return LaserSeeds(out, sd, cnt, seed_photo, spread_ray, t_shot)


def triangulate(
    cam: CameraInterior,
    centre: np.ndarray,
    r_c_o: np.ndarray,
    obs_photo: np.ndarray,
    obs_point: np.ndarray,
    obs_px: np.ndarray,
    n_points: int,
) -> np.ndarray:
    """(M, 3) least-squares intersection of each tie point's rays (NaN with fewer than 2)."""
    from mobilemap.photo.collinearity import pixel2image

    rays = ray_directions(cam.params, pixel2image(cam, obs_px[:, 0], obs_px[:, 1]))
    d = np.einsum("nij,nj->ni", r_c_o[obs_photo], rays)
    c = centre[obs_photo]
    # sum over rays of (I - d d^T) X = sum (I - d d^T) c
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    a = np.zeros((n_points, 3, 3))
    b = np.zeros((n_points, 3))
    np.add.at(a, obs_point, proj)
    np.add.at(b, obs_point, np.einsum("nij,nj->ni", proj, c))
    out = np.full((n_points, 3), np.nan)
    ok = np.abs(np.linalg.det(a)) > 1e-9
    out[ok] = np.linalg.solve(a[ok], b[ok][:, :, None])[:, :, 0]
    return out
