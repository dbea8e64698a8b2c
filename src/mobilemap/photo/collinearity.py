"""Collinearity (thesis eq. 11.4, 11.10) with the radial distortion of ``camera.toml``.

Camera frame ``c``: x right of the image, y up, z backwards (the camera looks along -z). A point
``X`` seen from the projection centre ``C`` with attitude ``R`` (camera to object frame) is
``p = R^T (X - C)``; its ideal image point is ``x_u = x0 - f p_x / p_z``, ``y_u = y0 - f p_y /
p_z`` (mm) and the observed one ``x_d = x0 + (x_u - x0) s``, ``s = 1 + k1 r^2 + k2 r^4``.
Attitude corrections are small rotations on the left, ``R = exp([d]x) R_0`` (object frame).
"""

from __future__ import annotations

import numpy as np

from mobilemap.records import CameraInterior

__all__ = [
    "image2pixel",
    "pixel2image",
    "project",
    "project_jacobian",
    "ray_directions",
    "undistort",
]


def pixel2image(cam: CameraInterior, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """(N, 2) image coordinates (mm, from the image centre) of pixel positions."""
    x = (np.asarray(col, float) - (cam.width_px - 1) / 2.0) * cam.pixel_mm
    y = ((cam.height_px - 1) / 2.0 - np.asarray(row, float)) * cam.pixel_mm
    return np.stack([x, y], axis=-1)


def image2pixel(cam: CameraInterior, xy_mm: np.ndarray) -> np.ndarray:
    """(N, 2) pixel (col, row) of image coordinates (mm)."""
    xy = np.asarray(xy_mm, float)
    col = xy[..., 0] / cam.pixel_mm + (cam.width_px - 1) / 2.0
    row = (cam.height_px - 1) / 2.0 - xy[..., 1] / cam.pixel_mm
    return np.stack([col, row], axis=-1)


def undistort(params: np.ndarray, xy_mm: np.ndarray, iterations: int = 10) -> np.ndarray:
    """Ideal image coordinates (N, 2) of observed ones; ``params`` = (f, x0, y0, k1, k2)."""
    _, x0, y0, k1, k2 = params
    d0 = np.asarray(xy_mm, float) - (x0, y0)
    d = d0
    for _ in range(iterations):
        r2 = np.sum(d * d, axis=-1, keepdims=True)
        d = d0 / (1.0 + k1 * r2 + k2 * r2 * r2)
    return np.asarray(d + (x0, y0))


def ray_directions(params: np.ndarray, xy_mm: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) in the camera frame of observed image points (eq. 11.5)."""
    f, x0, y0 = params[:3]
    u = undistort(params, xy_mm) - (x0, y0)
    r = np.column_stack([u, np.full(len(u), -f)])
    return np.asarray(r / np.linalg.norm(r, axis=1, keepdims=True))


def project(
    params: np.ndarray, centre: np.ndarray, r_c_o: np.ndarray, xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Observed image coordinates (N, 2) mm of points ``xyz`` (N, 3), each seen from its own
    ``centre`` (N, 3) with attitude ``r_c_o`` (N, 3, 3); and whether it is in front (p_z < 0)."""
    f, x0, y0, k1, k2 = params
    p = np.einsum("nji,nj->ni", r_c_o, np.asarray(xyz) - centre)
    front = p[:, 2] < 0.0
    z = np.where(front, p[:, 2], -1.0)
    u = np.column_stack([-f * p[:, 0] / z, -f * p[:, 1] / z])
    r2 = np.sum(u * u, axis=1, keepdims=True)
    return u * (1.0 + k1 * r2 + k2 * r2 * r2) + (x0, y0), front


def project_jacobian(
    params: np.ndarray, centre: np.ndarray, r_c_o: np.ndarray, xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Derivatives of :func:`project` (eq. 11.13, 11.14).

    Returns
    -------
    d_centre, d_att, d_point : ndarray of shape (N, 2, 3)
        With respect to the projection centre, the left small rotation ``d`` of the attitude and
        the object point.
    d_io : ndarray of shape (N, 2, 5)
        With respect to (f, x0, y0, k1, k2).
    """
    f, _, _, k1, k2 = params
    v = np.asarray(xyz) - centre
    p = np.einsum("nji,nj->ni", r_c_o, v)
    z = p[:, 2]
    u = np.column_stack([-f * p[:, 0] / z, -f * p[:, 1] / z])
    r2 = np.sum(u * u, axis=1)
    s = 1.0 + k1 * r2 + k2 * r2 * r2
    ds = k1 + 2.0 * k2 * r2  # d s / d r2
    # d x_d / d u (2x2): s I + 2 ds u u^T
    dd = s[:, None, None] * np.eye(2) + 2.0 * ds[:, None, None] * u[:, :, None] * u[:, None, :]
    du_dp = np.zeros((len(z), 2, 3))
    du_dp[:, 0, 0] = -f / z
    du_dp[:, 1, 1] = -f / z
    du_dp[:, 0, 2] = f * p[:, 0] / z**2
    du_dp[:, 1, 2] = f * p[:, 1] / z**2
    d_p = dd @ du_dp  # d x_d / d p
    rt = np.transpose(r_c_o, (0, 2, 1))
    d_point = d_p @ rt
    vx = np.zeros((len(z), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    vx[:, 1, 0], vx[:, 2, 0], vx[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    # p(d) = R0^T exp(-[d]x) v = R0^T (v + [v]x d)
    d_att = d_p @ rt @ vx
    d_io = np.zeros((len(z), 2, 5))
    d_io[:, :, 0] = np.einsum("nij,nj->ni", dd, u / f)
    d_io[:, 0, 1] = 1.0
    d_io[:, 1, 2] = 1.0
    d_io[:, :, 3] = u * r2[:, None]
    d_io[:, :, 4] = u * (r2 * r2)[:, None]
    return -d_point, d_att, d_point, d_io
