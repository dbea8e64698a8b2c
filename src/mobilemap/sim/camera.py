"""The camera: a Canon EOS 5D photographing the street while the platform moves (thesis 11.1-11.4).

Camera frame ``c`` (eq. 11.4): origin at the projection centre, x to the right of the image, y up
the image, z backwards (the camera looks along -z). An image point ``(x_p, y_p)`` (mm, from the
image centre) is the ray ``r^c = (x_p - x0, y_p - y0, -f)`` once undistorted.

Pixels: ``col`` 0..W-1 left to right, ``row`` 0..H-1 top to bottom, pixel centres at integers,
so ``x = (col - (W - 1) / 2) * pixel_mm`` and ``y = ((H - 1) / 2 - row) * pixel_mm``.

Lens distortion is radial about the principal point, applied to ideal image coordinates::

    x_d - x0 = (x_u - x0) (1 + k1 r^2 + k2 r^4),  r^2 = (x_u - x0)^2 + (y_u - y0)^2  (mm)

Exterior orientation: ``R_c^b`` from the camera boresight (omega, phi, kappa) with the
convention of eq. 7.5 (:func:`mobilemap.frames.boresight2dcm`), ``a_c^b`` the camera lever arm
(navigation centre to projection centre, body frame). At exposure time ``t`` the projection
centre is ``r_nav(t) + R_b^n(t) a_c^b`` and the attitude ``R_c^n(t) = R_b^n(t) R_c^b``, the
navigation pose being :func:`mobilemap.sim.scanner.true_pose` (the simulator's truth between
motion samples).

Photos are rendered by casting one ray per pixel into the scene (:meth:`Scene.cast`, foliage
opaque) and colouring the hit with a procedural texture per material anchored to the scene
coordinates (a hash of the 3D lattice cell of the hit point at three scales, plus dark dots), so
a point of a facade looks the same in every photo and the images are rich in corners; the colour
is shaded by the incidence (``0.35 + 0.65 cos``). Rays that hit nothing see a sky gradient.

Times (11.2): the driving software keeps the camera clock on the laptop's and the operating
system creates each file when the shot is ordered, with a time to the millisecond. The
simulator writes that laptop-clock stamp, truncated to the millisecond, in
``raw/photos/times.csv``; the exposure's true GPS time and pose go to ``truth/photos.csv``.
Both stamps are taken ``CameraConfig.file_delay_s`` after the exposure (the shutter delay: 0 by
default, 11.2 found none measurable). Each PNG also carries an EXIF block (``eXIf`` chunk,
:mod:`mobilemap.io.exif`) written by the camera from its own clock: the laptop clock (without
the laptop's timestamping jitter) plus a residual offset left by the driving software's
synchronisation, drawn once per survey with sd :attr:`ExifSettings.clock_offset_sd_s`, shown as
local civil time (``DateTimeOriginal``, ``OffsetTimeOriginal``) with the fraction of the second
truncated to :attr:`ExifSettings.subsec_digits` digits (``SubSecTimeOriginal``), and ``Make`` /
``Model`` from ``CameraConfig.model``. The residual offset and the EXIF settings go to
``truth/camera.toml`` ``[time]``.
"""

from __future__ import annotations

import datetime as _dt
import struct
import tomllib
import zlib
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numba
import numpy as np
import tomli_w

from mobilemap import frames
from mobilemap.errors import ConfigError
from mobilemap.io.exif import build_exif, parse_offset_time
from mobilemap.records import Calibration, CameraInterior, Motion
from mobilemap.sim.clocks import LaptopClock
from mobilemap.sim.scanner import true_pose
from mobilemap.sim.scenario import CameraConfig
from mobilemap.sim.scene import MATERIALS, Scene

__all__ = [
    "ExifSettings",
    "FacadeTexture",
    "InteriorOrientation",
    "PhotoPoses",
    "PhotoRenderer",
    "camera_poses",
    "draw_camera_calibration",
    "draw_interior",
    "exif_time_tags",
    "photo_times",
    "project_points",
    "read_camera_toml",
    "render_photo",
    "write_camera_toml",
    "write_photos",
    "write_png",
]


@dataclass(frozen=True, kw_only=True)
class InteriorOrientation(CameraInterior):
    """Interior orientation of a (reduced-resolution) digital camera, as the simulator sees it.

    The fields are :class:`mobilemap.records.CameraInterior`'s (``sd`` unused here); the
    projection methods below are the simulator's own, written apart from
    :mod:`mobilemap.photo.collinearity` so that the tests compare two implementations.
    """

    def pixel2image(self, col: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (col, row) to image coordinates (x, y), mm from the image centre."""
        x = (np.asarray(col, dtype=float) - (self.width_px - 1) / 2.0) * self.pixel_mm
        y = ((self.height_px - 1) / 2.0 - np.asarray(row, dtype=float)) * self.pixel_mm
        return x, y

    def image2pixel(self, x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`pixel2image`."""
        col = np.asarray(x_mm, dtype=float) / self.pixel_mm + (self.width_px - 1) / 2.0
        row = (self.height_px - 1) / 2.0 - np.asarray(y_mm, dtype=float) / self.pixel_mm
        return col, row

    def distort(self, x_u: np.ndarray, y_u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal to observed (distorted) image coordinates, mm."""
        dx = np.asarray(x_u, dtype=float) - self.x0_mm
        dy = np.asarray(y_u, dtype=float) - self.y0_mm
        r2 = dx * dx + dy * dy
        s = 1.0 + self.k1_per_mm2 * r2 + self.k2_per_mm4 * r2 * r2
        return self.x0_mm + dx * s, self.y0_mm + dy * s

    def undistort(
        self, x_d: np.ndarray, y_d: np.ndarray, iterations: int = 10
    ) -> tuple[np.ndarray, np.ndarray]:
        """Observed to ideal image coordinates, mm (fixed-point iteration, converges for the
        small distortions of a photographic lens: a few % at the corners)."""
        dx0 = np.asarray(x_d, dtype=float) - self.x0_mm
        dy0 = np.asarray(y_d, dtype=float) - self.y0_mm
        dx, dy = dx0, dy0
        for _ in range(iterations):
            r2 = dx * dx + dy * dy
            s = 1.0 + self.k1_per_mm2 * r2 + self.k2_per_mm4 * r2 * r2
            dx, dy = dx0 / s, dy0 / s
        return self.x0_mm + dx, self.y0_mm + dy

    def image2camera(self, x_d: np.ndarray, y_d: np.ndarray) -> np.ndarray:
        """Unit ray directions in the camera frame, (N, 3), of observed image points (mm)."""
        xu, yu = self.undistort(x_d, y_d)
        r = np.stack(
            [
                np.ravel(xu - self.x0_mm),
                np.ravel(yu - self.y0_mm),
                np.full(np.size(xu), -self.focal_mm),
            ],
            axis=-1,
        )
        return np.asarray(r / np.linalg.norm(r, axis=1, keepdims=True))

    def camera2image(self, p_c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observed image coordinates (mm) of camera-frame points (N, 3), and whether each
        point is in front of the camera (z < 0)."""
        p = np.asarray(p_c, dtype=float).reshape(-1, 3)
        front = p[:, 2] < 0.0
        z = np.where(front, p[:, 2], -1.0)
        xu = self.x0_mm - self.focal_mm * p[:, 0] / z
        yu = self.y0_mm - self.focal_mm * p[:, 1] / z
        xd, yd = self.distort(xu, yu)
        return xd, yd, front

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "width_px": int(self.width_px),
            "height_px": int(self.height_px),
            "pixel_mm": float(self.pixel_mm),
            "focal_mm": float(self.focal_mm),
            "x0_mm": float(self.x0_mm),
            "y0_mm": float(self.y0_mm),
            "k1_per_mm2": float(self.k1_per_mm2),
            "k2_per_mm4": float(self.k2_per_mm4),
        }


_IO_KEYS = ("width_px", "height_px", "pixel_mm", "focal_mm", "x0_mm", "y0_mm")


def write_camera_toml(
    path: str | Path,
    io: InteriorOrientation,
    *,
    sd: dict[str, float] | None = None,
    comment: str | None = None,
    extra: dict[str, dict[str, Any]] | None = None,
) -> None:
    """Write an interior orientation as TOML: table ``[interior]`` with the keys of
    :meth:`InteriorOrientation.to_dict` (plus ``sd_<key>`` one-sigma values from ``sd``), and the
    tables of ``extra`` after it (``truth/camera.toml`` ``[time]``)."""
    table: dict[str, Any] = io.to_dict()
    for k, v in (sd or {}).items():
        table[f"sd_{k}"] = float(v)
    doc: dict[str, Any] = {"interior": table, **(extra or {})}
    text = tomli_w.dumps(doc)
    if comment:
        text = "".join(f"# {line}\n" for line in comment.splitlines()) + text
    Path(path).write_text(text, encoding="utf-8")


def read_camera_toml(path: str | Path) -> InteriorOrientation:
    """Read :func:`write_camera_toml`'s file.

    Raises
    ------
    ConfigError
        Missing file, invalid TOML, or a missing or invalid key (named).
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such camera file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    t = doc.get("interior")
    if not isinstance(t, dict):
        raise ConfigError(f"{p}: expected a table [interior], found keys {sorted(doc)}")
    missing = [k for k in _IO_KEYS if k not in t]
    if missing:
        raise ConfigError(f"{p}: [interior] lacks {', '.join(missing)}")
    try:
        io = InteriorOrientation(
            model=str(t.get("model", "")),
            width_px=int(t["width_px"]),
            height_px=int(t["height_px"]),
            pixel_mm=float(t["pixel_mm"]),
            focal_mm=float(t["focal_mm"]),
            x0_mm=float(t["x0_mm"]),
            y0_mm=float(t["y0_mm"]),
            k1_per_mm2=float(t.get("k1_per_mm2", 0.0)),
            k2_per_mm4=float(t.get("k2_per_mm4", 0.0)),
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{p}: [interior] has a value of the wrong type ({exc})") from None
    if io.width_px <= 0 or io.height_px <= 0 or io.pixel_mm <= 0 or io.focal_mm <= 0:
        raise ConfigError(
            f"{p}: [interior] expected positive width_px, height_px, pixel_mm, focal_mm;"
            f" found {io.width_px}, {io.height_px}, {io.pixel_mm}, {io.focal_mm}"
        )
    return io


def draw_interior(
    cfg: CameraConfig, rng: np.random.Generator
) -> tuple[InteriorOrientation, InteriorOrientation]:
    """The true interior orientation and the "known" one (a laboratory calibration's result).

    The true principal point is off the centre by ``principal_point_sd_mm``; the known values
    differ from the truth by ``io_error_sd`` (focal, principal point, mm) and a relative error
    ``distortion_rel_error`` on k1 and k2.
    """
    scale = int(cfg.reduction)
    w, h = cfg.full_width_px // scale, cfg.full_height_px // scale
    pix = cfg.sensor_width_mm / cfg.full_width_px * scale
    pp = rng.normal(0.0, cfg.principal_point_sd_mm, 2)
    true = InteriorOrientation(
        model=cfg.model,
        width_px=w,
        height_px=h,
        pixel_mm=pix,
        focal_mm=cfg.focal_mm,
        x0_mm=float(pp[0]),
        y0_mm=float(pp[1]),
        k1_per_mm2=cfg.k1_per_mm2,
        k2_per_mm4=cfg.k2_per_mm4,
    )
    e = rng.normal(0.0, 1.0, 5)
    known = replace(
        true,
        focal_mm=true.focal_mm + cfg.io_error_sd_mm * float(e[0]),
        x0_mm=true.x0_mm + cfg.io_error_sd_mm * float(e[1]),
        y0_mm=true.y0_mm + cfg.io_error_sd_mm * float(e[2]),
        k1_per_mm2=true.k1_per_mm2 * (1.0 + cfg.distortion_rel_error * float(e[3])),
        k2_per_mm4=true.k2_per_mm4 * (1.0 + cfg.distortion_rel_error * float(e[4])),
    )
    return true, known


def draw_camera_calibration(
    cal: Calibration, cfg: CameraConfig, rng: np.random.Generator
) -> Calibration:
    """``cal`` with the true camera boresight and lever arm (nominal plus a drawn mounting error,
    as for the scanner)."""
    bore = np.deg2rad(np.asarray(cfg.boresight_nominal_deg) + rng.normal(0, cfg.misalign_sd_deg, 3))
    lever = np.asarray(cfg.lever_arm_nominal_m) + rng.normal(0.0, cfg.lever_arm_sd_m, 3)
    sd_b = float(np.deg2rad(cfg.sd_boresight_deg))
    w = np.asarray(frames.wrap_angle(bore), dtype=float)
    return replace(
        cal,
        camera_boresight_rad=(float(w[0]), float(w[1]), float(w[2])),
        sd_camera_boresight_rad=(sd_b, sd_b, sd_b),
        camera_lever_arm_m=(float(lever[0]), float(lever[1]), float(lever[2])),
        sd_camera_lever_arm_m=(cfg.sd_lever_arm_m,) * 3,
    )


def photo_times(motion: Motion, interval_s: float, first_offset_s: float = 1.0) -> np.ndarray:
    """Exposure GPS times: every ``interval_s`` while the platform moves, s, shape (K,).

    The first photo is ``first_offset_s`` after the platform starts moving; a time is kept only
    where the nearest motion sample is moving.
    """
    if interval_s <= 0:
        raise ConfigError(f"photo interval must be > 0 s, got {interval_s}")
    mv = np.flatnonzero(motion.moving)
    if mv.size == 0:
        return np.zeros(0)
    t0, t1 = float(motion.t_gps_s[mv[0]]) + first_offset_s, float(motion.t_gps_s[mv[-1]])
    t = t0 + interval_s * np.arange(max(int(np.floor((t1 - t0) / interval_s)) + 1, 0))
    idx = np.clip(np.searchsorted(motion.t_gps_s, t), 0, len(motion) - 1)
    return np.asarray(t[motion.moving[idx]])


@dataclass(frozen=True, eq=False)
class PhotoPoses:
    """True exterior orientation of K photos.

    Attributes
    ----------
    t_gps_s : (K,) s, exposure times.
    origin_ned_m : (K, 3) m, projection centre in the scene frame (NED at the origin).
    r_c_n0 : (K, 3, 3), camera to scene frame.
    lat_rad, lon_rad, h_m : (K,), projection centre, geodetic WGS84.
    r_c_n : (K, 3, 3), camera to the local NED at the projection centre.
    """

    t_gps_s: np.ndarray
    origin_ned_m: np.ndarray
    r_c_n0: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    r_c_n: np.ndarray


def camera_poses(motion: Motion, t_gps_s: np.ndarray, calibration: Calibration) -> PhotoPoses:
    """True camera poses at exposure times (see the module docstring).

    Raises
    ------
    ConfigError
        The calibration holds no camera boresight or lever arm.
    """
    if calibration.camera_boresight_rad is None or calibration.camera_lever_arm_m is None:
        raise ConfigError("calibration has no camera boresight or camera lever arm")
    t = np.asarray(t_gps_s, dtype=float)
    lat, lon, h, r_b_n = true_pose(motion, t)
    c_e_n0 = frames.dcm_ecef2ned(motion.lat0_rad, motion.lon0_rad)
    c_n_e = np.transpose(frames.dcm_ecef2ned(lat, lon), (0, 2, 1))
    r_b_n0 = c_e_n0 @ c_n_e @ r_b_n
    pn, pe, pd = frames.geodetic2ned(lat, lon, h, motion.lat0_rad, motion.lon0_rad, motion.h0_m)
    lever = np.asarray(calibration.camera_lever_arm_m)
    r_c_b = frames.boresight2dcm(*calibration.camera_boresight_rad)
    o = np.stack([pn, pe, pd], axis=-1) + r_b_n0 @ lever
    # the projection centre's geodetic position (the lever arm moves it off the nav centre)
    cl, cn, ch = frames.ned2geodetic(
        o[:, 0], o[:, 1], o[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    r_c_n0 = r_b_n0 @ r_c_b
    r_c_n = frames.dcm_ecef2ned(cl, cn) @ np.transpose(c_e_n0) @ r_c_n0
    return PhotoPoses(
        t_gps_s=t,
        origin_ned_m=o,
        r_c_n0=r_c_n0,
        lat_rad=np.asarray(cl),
        lon_rad=np.asarray(cn),
        h_m=np.asarray(ch),
        r_c_n=r_c_n,
    )


def project_points(
    p_ned_m: np.ndarray, origin_ned_m: np.ndarray, r_c_n0: np.ndarray, io: InteriorOrientation
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates (col, row) of scene points (N, 3) in one photo, and whether each is in
    front of the camera and inside the image."""
    p_c = (np.asarray(p_ned_m, dtype=float).reshape(-1, 3) - origin_ned_m) @ r_c_n0
    xd, yd, front = io.camera2image(p_c)
    col, row = io.image2pixel(xd, yd)
    inside = (
        front & (col > -0.5) & (col < io.width_px - 0.5) & (row > -0.5) & (row < io.height_px - 0.5)
    )
    return col, row, inside


# base colours (linear 0-1 RGB) per material id, in the order of scene.MATERIALS
_BASE_RGB = {
    "ground": (0.33, 0.33, 0.35),
    "sidewalk": (0.62, 0.60, 0.57),
    "curb": (0.75, 0.74, 0.70),
    "facade": (0.86, 0.78, 0.64),
    "glass": (0.16, 0.20, 0.26),
    "balcony": (0.90, 0.90, 0.88),
    "roof": (0.55, 0.24, 0.18),
    "trunk": (0.36, 0.26, 0.17),
    "crown": (0.22, 0.42, 0.16),
    "canopy": (0.25, 0.45, 0.18),
    "arcade": (0.68, 0.66, 0.62),
    "gable": (0.80, 0.70, 0.58),
}
_BASE = np.array([_BASE_RGB[m.name] for m in MATERIALS])
_SKY_ZENITH = np.array([0.45, 0.62, 0.88])
_SKY_HORIZON = np.array([0.80, 0.86, 0.94])

#: zlib level of the photos: fast (the texture's flat cells compress about as well as at 6)
_PNG_LEVEL = 1
_WEIGHTS = (0.35, 0.25, 0.15)  # of the texture's three lattice scales
_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, salt: int) -> np.ndarray:
    """Uniform [0, 1) value per integer lattice cell (splitmix64 of the packed indices)."""
    h = (
        ix.astype(np.uint64) * _M1
        ^ (iy.astype(np.uint64) * _M2)
        ^ (iz.astype(np.uint64) * _M3)
        ^ np.uint64(salt)
    )
    h = (h ^ (h >> np.uint64(30))) * _M2
    h = (h ^ (h >> np.uint64(27))) * _M3
    h = h ^ (h >> np.uint64(31))
    return np.asarray((h >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0**53))


@numba.njit(cache=True, inline="always")
def _hash01_one(ix, iy, iz, salt):  # noqa: ANN001, ANN202
    """:func:`_hash01` of one cell (the same splitmix64, bit for bit)."""
    h = (
        np.uint64(ix) * np.uint64(0x9E3779B97F4A7C15)
        ^ (np.uint64(iy) * np.uint64(0xBF58476D1CE4E5B9))
        ^ (np.uint64(iz) * np.uint64(0x94D049BB133111EB))
        ^ np.uint64(salt)
    )
    h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    h = h ^ (h >> np.uint64(31))
    return float(h >> np.uint64(11)) * (1.0 / 2.0**53)


# serial and without the GIL: a photo's shading is a few ms, and a parallel kernel would take
# the cores from the ray casting (and cost seconds more to compile on a first run)
@numba.njit(cache=True, nogil=True)
def _shade_kernel(  # noqa: ANN001
    o3, d, rng_m, mat, cos_i, base, sky_h, sky_dzh,
    off, cells, weights, salts, dot_cell, dot_salt, dot_fraction,
    img,
):  # fmt: skip
    """The colour (N, 3), 0-1, of every pixel ray: :meth:`FacadeTexture.rgb` at the hit, the
    sky gradient where nothing was hit; the arithmetic of the numpy forms, in their order."""
    n = d.shape[0]
    for i in range(n):
        r = rng_m[i]
        if not np.isfinite(r):
            el = min(max(-d[i, 2], 0.0), 1.0)
            se = np.sqrt(el)
            for c in range(3):
                img[i, c] = sky_h[c] + sky_dzh[c] * se
            continue
        p0 = o3[0] + r * d[i, 0]
        p1 = o3[1] + r * d[i, 1]
        p2 = o3[2] + r * d[i, 2]
        v = 1.0
        for k in range(3):
            cell = cells[k]
            q0 = np.int64(np.floor(p0 / cell + off[k, 0]))
            q1 = np.int64(np.floor(p1 / cell + off[k, 1]))
            q2 = np.int64(np.floor(p2 / cell + off[k, 2]))
            w = weights[k]
            v *= 1.0 - w + w * _hash01_one(q0, q1, q2, salts[k])
        q0 = np.int64(np.floor(p0 / dot_cell + off[3, 0]))
        q1 = np.int64(np.floor(p1 / dot_cell + off[3, 1]))
        q2 = np.int64(np.floor(p2 / dot_cell + off[3, 2]))
        if _hash01_one(q0, q1, q2, dot_salt) < dot_fraction:
            v *= 0.3
        shade = 0.35 + 0.65 * min(max(cos_i[i], 0.0), 1.0)
        vs = v * shade
        m = mat[i]
        for c in range(3):
            img[i, c] = base[m, c] * vs


@dataclass(frozen=True)
class FacadeTexture:
    """A procedural texture anchored to scene coordinates (deterministic from ``seed``).

    The value at a point is a product of piecewise-constant random cells of a 3D lattice at
    three scales (``cells_m``), shifted by a random offset so that no surface of the scene lies
    on a lattice plane, and dark dots (cells of ``dot_cell_m`` drawn with probability
    ``dot_fraction``). On a plane the lattice cells cut polygons with sharp corners.
    """

    seed: int
    cells_m: tuple[float, float, float] = (1.1, 0.37, 0.13)
    dot_cell_m: float = 0.23
    dot_fraction: float = 0.12

    def value(self, p_ned_m: np.ndarray) -> np.ndarray:
        """Texture brightness factor in (0, 1] at scene points (N, 3)."""
        p = np.asarray(p_ned_m, dtype=float).reshape(-1, 3)
        off = np.random.default_rng(self.seed).random((4, 3))
        v = np.ones(p.shape[0])
        for k, (cell, w) in enumerate(zip(self.cells_m, _WEIGHTS, strict=True)):
            q = np.floor(p / cell + off[k]).astype(np.int64)
            v *= 1.0 - w + w * _hash01(q[:, 0], q[:, 1], q[:, 2], self.seed * 8 + k)
        q = np.floor(p / self.dot_cell_m + off[3]).astype(np.int64)
        dots = _hash01(q[:, 0], q[:, 1], q[:, 2], self.seed * 8 + 7) < self.dot_fraction
        v[dots] *= 0.3
        return v

    def rgb(
        self, p_ned_m: np.ndarray, material: np.ndarray, cos_incidence: np.ndarray
    ) -> np.ndarray:
        """Shaded colour (N, 3), 0-1, of hits on ``material`` with the given incidence."""
        m = np.asarray(material)
        shade = 0.35 + 0.65 * np.clip(np.asarray(cos_incidence, dtype=float), 0.0, 1.0)
        return np.asarray(_BASE[m] * (self.value(p_ned_m) * shade)[:, None])

    def shade_rays(
        self, origin_ned_m: np.ndarray, d: np.ndarray, range_m: np.ndarray, material: np.ndarray,
        cos_incidence: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        """Colour (N, 3), 0-1, of rays from ``origin_ned_m`` (3,) m along ``d`` (N, 3): the
        shaded texture (:meth:`rgb`) at their hits (``range_m`` finite), the sky gradient
        elsewhere; one compiled pass, equal to the numpy forms."""
        n = d.shape[0]
        img = np.empty((n, 3))
        k = len(self.cells_m)
        if k != 3:
            raise ValueError(f"FacadeTexture holds 3 cell sizes, got {k}")
        _shade_kernel(
            np.ascontiguousarray(origin_ned_m, dtype=np.float64),
            np.ascontiguousarray(d, dtype=np.float64),
            np.ascontiguousarray(range_m, dtype=np.float64),
            np.ascontiguousarray(material, dtype=np.int64),
            np.ascontiguousarray(cos_incidence, dtype=np.float64),
            _BASE, _SKY_HORIZON, _SKY_ZENITH - _SKY_HORIZON,
            np.random.default_rng(self.seed).random((4, 3)),
            np.asarray(self.cells_m, dtype=np.float64),
            np.asarray(_WEIGHTS, dtype=np.float64),
            np.array([self.seed * 8 + j for j in range(3)], dtype=np.int64),
            float(self.dot_cell_m), int(self.seed * 8 + 7), float(self.dot_fraction),
            img,
        )  # fmt: skip
        return img


class PhotoRenderer:
    """Renders photos of ``scene`` with one interior orientation (the pixel rays cached).

    Parameters
    ----------
    scene : Scene
    io : InteriorOrientation
        The true interior orientation (distortion included).
    texture : FacadeTexture
    max_range_m : float
        Rays that hit nothing closer see the sky.
    """

    def __init__(
        self,
        scene: Scene,
        io: InteriorOrientation,
        texture: FacadeTexture,
        *,
        max_range_m: float = 300.0,
    ) -> None:
        self.scene = scene
        self.io = io
        self.texture = texture
        self.max_range_m = float(max_range_m)
        col, row = np.meshgrid(
            np.arange(io.width_px, dtype=float), np.arange(io.height_px, dtype=float)
        )
        x, y = io.pixel2image(col.ravel(), row.ravel())
        self.rays_c = io.image2camera(x, y)

    def render(self, origin_ned_m: np.ndarray, r_c_n0: np.ndarray) -> np.ndarray:
        """The photo taken from ``origin_ned_m`` (3,) m with attitude ``r_c_n0`` (3, 3), camera
        to scene frame: (H, W, 3) uint8 RGB."""
        io = self.io
        r = np.asarray(r_c_n0, dtype=float)
        rc = self.rays_c
        # d = R r_c written out: a (N, 3) x (3, 3) product through BLAS is slow to start
        d = rc[:, 0:1] * r[:, 0] + rc[:, 1:2] * r[:, 1] + rc[:, 2:3] * r[:, 2]
        o3 = np.asarray(origin_ned_m, dtype=float)
        n = d.shape[0]
        hits = self.scene.cast(
            np.broadcast_to(o3, (n, 3)), d, opaque=True, max_range_m=self.max_range_m
        )
        # the texture where a ray hits, else the sky: from the horizon colour to the zenith
        # colour with the elevation (z is down)
        img = self.texture.shade_rays(o3, d, hits.range_m, hits.material, hits.cos_incidence)
        out = np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
        return out.reshape(io.height_px, io.width_px, 3)


def render_photo(
    scene: Scene,
    origin_ned_m: np.ndarray,
    r_c_n0: np.ndarray,
    io: InteriorOrientation,
    texture: FacadeTexture,
    *,
    max_range_m: float = 300.0,
) -> np.ndarray:
    """Render one photo by casting a ray through every pixel centre (see :class:`PhotoRenderer`).

    Parameters
    ----------
    scene : Scene
    origin_ned_m : (3,) m, projection centre in the scene frame.
    r_c_n0 : (3, 3), camera to scene frame.
    io : InteriorOrientation
        The true interior orientation (distortion included).
    texture : FacadeTexture
    max_range_m : float
        Rays that hit nothing closer see the sky.

    Returns
    -------
    (H, W, 3) uint8 RGB image.
    """
    return PhotoRenderer(scene, io, texture, max_range_m=max_range_m).render(origin_ned_m, r_c_n0)


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + tag
        + data
        + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    )


def write_png(
    path: str | Path | None, image: np.ndarray, *, level: int = 6, exif: bytes | None = None
) -> bytes:
    """Encode an 8-bit RGB (H, W, 3) or grey (H, W) image as PNG; write it when ``path`` is given.

    Every row uses the "Sub" filter (difference to the left pixel): cheap and good on the
    piecewise-constant textures. No time or software chunk: same image, same bytes. ``exif`` (a
    TIFF structure, :func:`mobilemap.io.exif.build_exif`) goes in an ``eXIf`` chunk after IHDR.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError(f"expected uint8 (H, W) or (H, W, 3), got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    ch = 1 if img.ndim == 2 else 3
    px = img.reshape(h, w * ch)
    sub = px.copy()
    sub[:, ch:] = px[:, ch:] - px[:, :-ch]  # uint8 arithmetic wraps modulo 256, as PNG wants
    raw = np.empty((h, w * ch + 1), dtype=np.uint8)
    raw[:, 0] = 1
    raw[:, 1:] = sub
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2 if ch == 3 else 0, 0, 0, 0)
    data = (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + (_png_chunk(b"eXIf", exif) if exif is not None else b"")
        + _png_chunk(b"IDAT", zlib.compress(raw.tobytes(), level))
        + _png_chunk(b"IEND", b"")
    )
    if path is not None:
        Path(path).write_bytes(data)
    return data


@dataclass(frozen=True, kw_only=True)
class ExifSettings:
    """What the simulated camera writes in each photo's EXIF block (see the module docstring).

    Attributes
    ----------
    subsec_digits : int
        Digits of ``SubSecTimeOriginal`` (truncated, as cameras do: 2 gives 10 ms steps).
    utc_offset : str
        The camera's time zone, ``OffsetTimeOriginal`` (``"+01:00"``): the local civil time it
        shows is its clock plus this offset.
    clock_offset_sd_s : float
        One sigma of the camera clock's residual offset from the laptop clock, s, drawn once per
        survey (11.2: the driving software keeps them synchronised; the camera's clock ticks in
        milliseconds).
    """

    subsec_digits: int = 2
    utc_offset: str = "+01:00"
    clock_offset_sd_s: float = 0.001

    def __post_init__(self) -> None:
        if not 1 <= self.subsec_digits <= 6:
            raise ConfigError(f"subsec_digits must be 1 to 6, got {self.subsec_digits}")
        try:
            parse_offset_time(self.utc_offset)
        except ValueError as exc:
            raise ConfigError(f"utc_offset: {exc}") from None
        if self.clock_offset_sd_s < 0:
            raise ConfigError(f"clock_offset_sd_s must be >= 0, got {self.clock_offset_sd_s}")


def exif_time_tags(t_cam_s: np.ndarray, settings: ExifSettings) -> list[dict[str, str]]:
    """``DateTimeOriginal``, ``SubSecTimeOriginal``, ``OffsetTimeOriginal`` of camera-clock times.

    Parameters
    ----------
    t_cam_s : ndarray of shape (K,), s
        Camera clock readings on the Unix scale (the laptop's scale).
    settings : ExifSettings

    Returns
    -------
    list of K dicts of tag name -> str. The local time is ``t_cam_s`` plus the UTC offset, its
    fraction of a second truncated to ``subsec_digits`` digits (integer arithmetic on
    microseconds, so that a stamp on a tick boundary is not moved by float rounding).
    """
    off_us = int(round(parse_offset_time(settings.utc_offset) * 1e6))
    d = settings.subsec_digits
    out = []
    for t in np.asarray(t_cam_s, dtype=np.float64).tolist():
        us = int(round(t * 1e6)) + off_us
        sec, frac_us = divmod(us, 1_000_000)
        local = _dt.datetime.fromtimestamp(sec, _dt.UTC)
        out.append(
            {
                "DateTimeOriginal": local.strftime("%Y:%m:%d %H:%M:%S"),
                "SubSecTimeOriginal": f"{frac_us // 10 ** (6 - d):0{d}d}",
                "OffsetTimeOriginal": settings.utc_offset,
            }
        )
    return out


def _make_model(model: str) -> tuple[str, str]:
    """EXIF Make and Model from a camera description ("Canon EOS 5D, 28 mm" -> Canon, Canon EOS
    5D): the body is what precedes the first comma, the make its first word."""
    body = model.split(",")[0].strip() or "unknown"
    return body.split()[0], body


def _floor_ms(t_s: np.ndarray) -> np.ndarray:
    """Truncate to the millisecond (a file time's resolution, 11.2)."""
    return np.floor(np.round(np.asarray(t_s, dtype=float) * 1e6) / 1e3) / 1e3


def write_photos(
    out_dir: str | Path,
    cfg: CameraConfig,
    motion: Motion,
    scene: Scene,
    calibration: Calibration,
    clock: LaptopClock,
    crs: str,
    rng: np.random.Generator,
    progress: Callable[[str, float], None] | None = None,
    *,
    exif: ExifSettings | None = None,
) -> dict[str, Any]:
    """Simulate the camera and write its files into the project folder ``out_dir``.

    Writes ``raw/photos/IMG_0001.png`` ... (with their EXIF time tags, see the module
    docstring), ``raw/photos/times.csv`` (file, t_pc_s: the file
    time on the laptop clock, Unix seconds truncated to the ms), ``raw/camera.toml`` (the known
    interior orientation, with its one-sigma values), ``truth/camera.toml`` (the true one) and
    ``truth/photos.csv`` (file, t_gps_s, x_m, y_m, z_m: projection centre in ``crs`` with the
    ellipsoidal height; lat_deg, lon_deg, h_m; omega_deg, phi_deg, kappa_deg of ``R_c^n`` (camera
    to the local NED at the projection centre, eq. 7.5 convention) and its nine elements r11 ...
    r33 by rows).

    Parameters
    ----------
    calibration : Calibration
        Holds the true camera boresight and lever arm (:func:`draw_camera_calibration`).
    rng : numpy Generator
        The camera's own stream (interior orientation, texture seed, time-stamp jitter, and a
        fourth child for the camera clock's residual offset).
    exif : ExifSettings, optional
        The EXIF time tags written in every PNG (default :class:`ExifSettings`).

    Returns
    -------
    dict with "files" (role -> Path), "poses" (PhotoPoses), "t_pc_s", "names",
    "interior_true", "interior_known", "texture" (FacadeTexture), "exif" (list of the tag dicts
    written), "camera_clock_offset_s" (camera minus laptop clock, s).
    """
    from mobilemap.sim.project_common import to_output_crs

    out = Path(out_dir)
    r_io, r_tex, r_clk = rng.spawn(3)
    # a later child: the earlier draws (and every file but the photos' EXIF) stay as they were
    (r_cam_clock,) = rng.spawn(1)
    ex = exif if exif is not None else ExifSettings()
    cam_offset_s = float(r_cam_clock.normal(0.0, ex.clock_offset_sd_s))
    io_true, io_known = draw_interior(cfg, r_io)
    texture = FacadeTexture(seed=int(r_tex.integers(0, 2**31)))
    t = photo_times(motion, cfg.interval_s)
    poses = camera_poses(motion, t, calibration)
    names = [f"IMG_{k + 1:04d}.png" for k in range(t.size)]
    pdir = out / "raw" / "photos"
    pdir.mkdir(parents=True, exist_ok=True)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    renderer = PhotoRenderer(scene, io_true, texture)
    # the camera stamps the same instant as the file time, on its own clock
    t_cam = clock.gps2pc(t + cfg.file_delay_s) + cam_offset_s
    make, model = _make_model(cfg.model)
    tags = [{"Make": make, "Model": model, **tt} for tt in exif_time_tags(t_cam, ex)]
    # PNG encoding (zlib, which releases the GIL) in a thread while the next photo renders;
    # a few photos in flight at most (bounded memory)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="png") as pool:
        pending: list[Future[bytes]] = []
        for k in range(t.size):
            img = renderer.render(poses.origin_ned_m[k], poses.r_c_n0[k])
            pending.append(
                pool.submit(
                    write_png, pdir / names[k], img, level=_PNG_LEVEL, exif=build_exif(tags[k])
                )
            )
            while len(pending) > 2:
                pending.pop(0).result()
            if progress is not None and k % 10 == 0:
                progress("camera", k / max(t.size, 1))
        for f in pending:
            f.result()
    t_pc = _floor_ms(clock.gps2pc(t + cfg.file_delay_s, r_clk))
    files: dict[str, Path] = {"photos": pdir, "photo_times": pdir / "times.csv"}
    lines = ["file,t_pc_s"] + [f"{n},{tp:.3f}" for n, tp in zip(names, t_pc, strict=True)]
    files["photo_times"].write_text("\n".join(lines) + "\n", encoding="ascii")
    files["camera"] = out / "raw" / "camera.toml"
    sd = {
        "focal_mm": cfg.io_error_sd_mm,
        "x0_mm": cfg.io_error_sd_mm,
        "y0_mm": cfg.io_error_sd_mm,
        "k1_per_mm2": abs(cfg.distortion_rel_error * io_known.k1_per_mm2),
        "k2_per_mm4": abs(cfg.distortion_rel_error * io_known.k2_per_mm4),
    }
    write_camera_toml(
        files["camera"],
        io_known,
        sd=sd,
        comment="interior orientation from a laboratory calibration (simulated, with errors)",
    )
    files["truth_camera"] = out / "truth" / "camera.toml"
    time_truth = {
        "time": {
            "camera_clock_offset_s": cam_offset_s,
            "camera_clock_offset_sd_s": ex.clock_offset_sd_s,
            "file_delay_s": float(cfg.file_delay_s),
            "exif_subsec_digits": ex.subsec_digits,
            "exif_utc_offset": ex.utc_offset,
            "model": "EXIF local time = laptop clock(t_exposure + file_delay_s)"
            " + camera_clock_offset_s + utc offset, truncated",
        }
    }
    write_camera_toml(
        files["truth_camera"],
        io_true,
        comment="true interior orientation and camera clock",
        extra=time_truth,
    )
    x, y, z = to_output_crs(crs, poses.lat_rad, poses.lon_rad, poses.h_m)
    om, ph, ka = frames.dcm2boresight(poses.r_c_n)
    head = "file,t_gps_s,x_m,y_m,z_m,lat_deg,lon_deg,h_m,omega_deg,phi_deg,kappa_deg," + ",".join(
        f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)
    )
    rows = [head]
    for k in range(t.size):
        r = poses.r_c_n[k].ravel()
        rows.append(
            f"{names[k]},{t[k]:.6f},{x[k]:.4f},{y[k]:.4f},{z[k]:.4f},"
            f"{np.rad2deg(poses.lat_rad[k]):.10f},{np.rad2deg(poses.lon_rad[k]):.10f},"
            f"{poses.h_m[k]:.4f},{np.rad2deg(om[k]):.8f},{np.rad2deg(ph[k]):.8f},"
            f"{np.rad2deg(ka[k]):.8f}," + ",".join(f"{v:.10f}" for v in r)
        )
    files["truth_photos"] = out / "truth" / "photos.csv"
    files["truth_photos"].write_text("\n".join(rows) + "\n", encoding="ascii")
    return {
        "files": files,
        "poses": poses,
        "t_pc_s": t_pc,
        "names": names,
        "interior_true": io_true,
        "interior_known": io_known,
        "texture": texture,
        "exif": tags,
        "camera_clock_offset_s": cam_offset_s,
    }
