"""Exterior orientations of the strip frame as rows of ``products/photo-eo.csv`` (output CRS).

The adjustment works in the strip's local NED (:class:`.frame.StripFrame`); a row holds the
projection centre in the output CRS, ``R_c^n`` to the local NED at the centre and the sds of
x, y, z and of omega, phi, kappa (their covariance turned and propagated).
"""

from __future__ import annotations

import numpy as np

from mobilemap.photo.direct import opk_sd
from mobilemap.photo.frame import StripFrame
from mobilemap.records import PhotoOrientations

__all__ = ["concat_orientations", "no_orientations", "orientation_rows"]


def orientation_rows(
    frame: StripFrame,
    names: list[str],
    t: np.ndarray,
    centre: np.ndarray,
    r_c_o: np.ndarray,
    cov6: np.ndarray,
    source: str,
) -> PhotoOrientations:
    """Rows of K orientations: ``centre`` (K, 3) m and ``r_c_o`` (K, 3, 3) in the strip frame,
    ``cov6`` (K, 6, 6) their covariance (centre; left attitude error), ``source`` of every row."""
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


def concat_orientations(parts: list[PhotoOrientations]) -> PhotoOrientations:
    """The rows of several tables, in order."""
    return PhotoOrientations(
        tuple(n for p in parts for n in p.names),
        np.concatenate([p.t_gps_s for p in parts]),
        np.concatenate([p.xyz_m for p in parts]).reshape(-1, 3),
        np.concatenate([p.r_c_n for p in parts]).reshape(-1, 3, 3),
        np.concatenate([p.sd for p in parts]).reshape(-1, 6),
        tuple(s for p in parts for s in p.source),
    )


def no_orientations() -> PhotoOrientations:
    """A table without rows."""
    return PhotoOrientations(
        (), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 6)), ()
    )
