"""The strip's object frame: a local NED at a reference point, and the output CRS.

The adjustment works in one Cartesian frame, the NED at the first photo (over a strip of a few
hundred metres the local verticals differ by less than 0.002 deg, carried exactly by the
rotations between the frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames

__all__ = ["StripFrame"]


@dataclass(frozen=True)
class StripFrame:
    """Local NED frame ``o`` at (lat0, lon0, h0) and the project's output CRS."""

    lat0_rad: float
    lon0_rad: float
    h0_m: float
    crs: str

    def from_geodetic(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
        """(N, 3) coordinates in the frame."""
        n, e, d = frames.geodetic2ned(lat, lon, h, self.lat0_rad, self.lon0_rad, self.h0_m)
        return np.column_stack([np.ravel(n), np.ravel(e), np.ravel(d)])

    def to_geodetic(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.atleast_2d(xyz)
        lat, lon, h = frames.ned2geodetic(
            p[:, 0], p[:, 1], p[:, 2], self.lat0_rad, self.lon0_rad, self.h0_m
        )
        return tuple(np.atleast_1d(np.asarray(a, float)) for a in (lat, lon, h))  # type: ignore[return-value]

    def turn(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(N, 3, 3) rotation from the local NED at (lat, lon) to the frame."""
        c0 = frames.dcm_ecef2ned(self.lat0_rad, self.lon0_rad)
        return np.asarray(
            c0
            @ np.transpose(frames.dcm_ecef2ned(np.atleast_1d(lat), np.atleast_1d(lon)), (0, 2, 1))
        )

    def _transformer(self, inverse: bool):  # noqa: ANN202
        import pyproj

        if inverse:
            return pyproj.Transformer.from_crs(self.crs, "EPSG:4979", always_xy=True)
        return pyproj.Transformer.from_crs("EPSG:4979", self.crs, always_xy=True)

    def crs2frame(self, xyz_crs: np.ndarray) -> np.ndarray:
        """(N, 3) output-CRS coordinates (ellipsoidal height) to the frame."""
        p = np.asarray(xyz_crs, float)
        lon, lat = self._transformer(True).transform(p[:, 0], p[:, 1])
        return self.from_geodetic(np.deg2rad(lat), np.deg2rad(lon), p[:, 2])

    def geodetic2crs(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
        x, y = self._transformer(False).transform(np.rad2deg(lon), np.rad2deg(lat))
        return np.column_stack([np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(h)])

    def ne2crs_jacobian(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
        """(N, 2, 2) d(x, y)/d(north, east) of the output CRS at the points (1 m differences)."""
        base = self.geodetic2crs(lat, lon, h)
        j = np.zeros((len(base), 2, 2))
        for c in range(2):
            d = np.zeros((len(base), 3))
            d[:, c] = 1.0
            la, lo, hh = frames.ned2geodetic(d[:, 0], d[:, 1], d[:, 2], lat, lon, h)
            j[:, :, c] = (
                self.geodetic2crs(np.atleast_1d(la), np.atleast_1d(lo), np.atleast_1d(hh)) - base
            )[:, :2]
        return j
