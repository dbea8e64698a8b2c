"""Typed containers passed between stages, with their array layouts declared once.

Each container is a frozen dataclass of numpy arrays sharing a first axis of length N. The
layout of every array (trailing shape, dtype, unit, whether NaN is allowed) is declared in the
field's metadata with :func:`column`, and checked on construction. Every container saves to and
loads from ``.npz`` with :meth:`ArrayContainer.save` / :meth:`ArrayContainer.load`.

Conventions (DESIGN.md section 2): SI units and radians; times are GPS seconds since the GPS
epoch (1980-01-06) unless a name says otherwise; positions geodetic WGS84 (lat/lon in radians,
ellipsoidal height in metres); attitude roll/pitch/yaw with ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np

from mobilemap.errors import ConfigError, DamagedProductError, ValidationError


def column(
    dtype: Any,
    shape: tuple[int, ...] = (),
    unit: str = "",
    *,
    nan_ok: bool = False,
    optional: bool = False,
    doc: str = "",
) -> Any:
    """Declare one array of a container.

    Parameters
    ----------
    dtype : numpy dtype
        Element type the array is cast to.
    shape : tuple of int
        Trailing shape after the first (N) axis, e.g. ``(3,)`` or ``(3, 3)``.
    unit : str
        Unit, for documentation and reports.
    nan_ok : bool
        Whether NaN marks a missing value (otherwise values must be finite).
    optional : bool
        Whether the array may be omitted; it is then filled with NaN (floats) or zeros.
    """
    meta = {
        "dtype": np.dtype(dtype),
        "shape": shape,
        "unit": unit,
        "nan_ok": nan_ok,
        "optional": optional,
        "doc": doc,
    }
    if optional:
        return field(default=None, metadata=meta)
    return field(metadata=meta)


@dataclass(frozen=True, kw_only=True)
class ArrayContainer:
    """Base of the array containers: validation, length, slicing, save and load."""

    #: Name of the time array that must be non-decreasing (None: no time check).
    time_field: ClassVar[str | None] = "t_gps_s"
    #: Whether the time must be strictly increasing.
    strictly_increasing: ClassVar[bool] = False

    def __post_init__(self) -> None:
        n: int | None = None
        name = type(self).__name__
        for f in self._array_fields():
            val = getattr(self, f.name)
            meta = f.metadata
            if val is None:
                continue
            arr = np.asarray(val)
            if arr.dtype.kind in "fc" and meta["dtype"].kind in "iub":
                if arr.size and not np.all(np.isfinite(arr)):
                    raise ValidationError(f"{name}.{f.name}: non-finite values in integer column")
            try:
                arr = arr.astype(meta["dtype"], copy=False)
            except (TypeError, ValueError) as exc:
                raise ValidationError(f"{name}.{f.name}: cannot cast to {meta['dtype']}") from exc
            if arr.ndim == 0:
                raise ValidationError(f"{name}.{f.name}: expected an array, got a scalar")
            if arr.shape[1:] != tuple(meta["shape"]):
                raise ValidationError(
                    f"{name}.{f.name}: expected shape (N, {', '.join(map(str, meta['shape']))})"
                    f" found {arr.shape}".replace("(N, )", "(N,)")
                )
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ValidationError(
                    f"{name}.{f.name}: length {arr.shape[0]} differs from the others ({n})"
                )
            if arr.dtype.kind == "f" and not meta["nan_ok"] and arr.size:
                bad = ~np.isfinite(arr)
                if bad.any():
                    i = int(np.argwhere(bad)[0][0])
                    raise ValidationError(
                        f"{name}.{f.name}: non-finite value at row {i}, expected finite values"
                    )
            object.__setattr__(self, f.name, arr)
        n = 0 if n is None else n
        # fill omitted optional arrays so consumers never meet None
        for f in self._array_fields():
            if getattr(self, f.name) is None:
                meta = f.metadata
                if not meta["optional"]:
                    raise ValidationError(f"{name}.{f.name}: required array missing")
                fill = np.nan if meta["dtype"].kind == "f" else 0
                object.__setattr__(
                    self, f.name, np.full((n, *meta["shape"]), fill, dtype=meta["dtype"])
                )
        if self.time_field is not None and n > 1:
            t = getattr(self, self.time_field)
            d = np.diff(t)
            bad = (d <= 0) if self.strictly_increasing else (d < 0)
            bad &= np.isfinite(d)
            if bad.any():
                i = int(np.argmax(bad))
                order = "increasing" if self.strictly_increasing else "non-decreasing"
                raise ValidationError(
                    f"{name}.{self.time_field}: time goes from {float(t[i])!r} to"
                    f" {float(t[i + 1])!r} at row {i + 1}; expected {order} time"
                )
        self._validate_extra()

    def _validate_extra(self) -> None:
        """Hook for container-specific checks."""

    @classmethod
    def _array_fields(cls) -> list[dataclasses.Field[Any]]:
        return [f for f in dataclasses.fields(cls) if "dtype" in f.metadata]

    @classmethod
    def _attr_fields(cls) -> list[dataclasses.Field[Any]]:
        return [f for f in dataclasses.fields(cls) if "dtype" not in f.metadata]

    def __len__(self) -> int:
        return int(getattr(self, self._array_fields()[0].name).shape[0])

    def select(self, index: Any) -> Self:
        """A new container with the rows ``index`` (slice, boolean mask or integer array)."""
        kw = {f.name: getattr(self, f.name)[index] for f in self._array_fields()}
        kw.update({f.name: getattr(self, f.name) for f in self._attr_fields()})
        return type(self)(**kw)

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)

    def save(self, path: str | Path, *, compress: bool = True) -> None:
        """Save to an ``.npz`` file (arrays plus a JSON header of the scalar attributes).

        The file is written under a temporary name in the same folder and renamed, so an
        interrupted save leaves the previous file or none, never a truncated one. ``compress``
        False stores the arrays as they are (the pipeline's products: zlib costs seconds per
        million shots, :meth:`load` reads both).
        """
        from mobilemap.io.atomic import atomic_path

        arrays = {f.name: getattr(self, f.name) for f in self._array_fields()}
        attrs = {f.name: getattr(self, f.name) for f in self._attr_fields()}
        header = json.dumps({"container": type(self).__name__, "attrs": attrs})
        path = Path(path)
        if path.suffix != ".npz":  # what numpy does with a name
            path = path.with_name(path.name + ".npz")
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            save = np.savez_compressed if compress else np.savez
            save(fh, __header__=np.array(header), **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path) -> Self:
        """Load a container saved by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            No such file.
        DamagedProductError
            A file cut short or corrupted (an interrupted write by an older version, a disk
            error): named, with what to do.
        ValidationError
            A readable ``.npz`` that is not a saved container of this class.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                try:
                    header = json.loads(str(z["__header__"]))
                except KeyError as exc:
                    raise ValidationError(
                        f"{path}: an .npz without the mobilemap header, expected a saved"
                        f" {cls.__name__}"
                    ) from exc
                if not isinstance(header, dict) or header.get("container") != cls.__name__:
                    got = header.get("container") if isinstance(header, dict) else header
                    raise ValidationError(f"{path}: holds a {got}, expected a {cls.__name__}")
                kw: dict[str, Any] = {f.name: z[f.name] for f in cls._array_fields() if f.name in z}
        except (FileNotFoundError, IsADirectoryError, PermissionError, ValidationError):
            raise
        except Exception as exc:  # noqa: BLE001 - zipfile, zlib, numpy and json all raise here
            raise DamagedProductError(path, f"{type(exc).__name__}: {exc}") from exc
        kw.update(header.get("attrs", {}))
        return cls(**kw)

    @classmethod
    def empty(cls, **attrs: Any) -> Self:
        kw: dict[str, Any] = {
            f.name: np.zeros((0, *f.metadata["shape"]), dtype=f.metadata["dtype"])
            for f in cls._array_fields()
        }
        kw.update(attrs)
        return cls(**kw)

    @classmethod
    def concatenate(cls, parts: list[Self]) -> Self:
        """Join containers end to end (attributes taken from the first)."""
        if not parts:
            return cls.empty()
        kw: dict[str, Any] = {
            f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in cls._array_fields()
        }
        kw.update({f.name: getattr(parts[0], f.name) for f in cls._attr_fields()})
        return cls(**kw)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in self._array_fields():
            if not np.array_equal(getattr(self, f.name), getattr(other, f.name), equal_nan=True):
                return False
        return all(getattr(self, f.name) == getattr(other, f.name) for f in self._attr_fields())

    __hash__ = None  # type: ignore[assignment]


class FixQuality(IntEnum):
    """GNSS solution quality, on the NMEA GGA scale (thesis annex A); every reader maps to it."""

    INVALID = 0
    SINGLE = 1
    DGPS = 2
    PPS = 3
    RTK_FIXED = 4
    RTK_FLOAT = 5
    DEAD_RECKONING = 6
    MANUAL = 7
    SIMULATION = 8


@dataclass(frozen=True, eq=False, kw_only=True)
class GnssFixes(ArrayContainer):
    """GNSS position (and, when the receiver gives it, velocity) solutions.

    Missing values are NaN: an NMEA GGA without a GST has no sigmas; a position-only message no
    velocity. ``sd_*`` are one-sigma standard deviations.
    """

    t_gps_s: np.ndarray = column(np.float64, unit="s")
    lat_rad: np.ndarray = column(np.float64, unit="rad", nan_ok=True)
    lon_rad: np.ndarray = column(np.float64, unit="rad", nan_ok=True)
    h_m: np.ndarray = column(np.float64, unit="m", nan_ok=True, doc="ellipsoidal height")
    quality: np.ndarray = column(np.int8, doc="FixQuality", optional=True)
    n_sats: np.ndarray = column(np.int16, optional=True)
    hdop: np.ndarray = column(np.float32, nan_ok=True, optional=True)
    sd_n_m: np.ndarray = column(np.float64, unit="m", nan_ok=True, optional=True)
    sd_e_m: np.ndarray = column(np.float64, unit="m", nan_ok=True, optional=True)
    sd_d_m: np.ndarray = column(np.float64, unit="m", nan_ok=True, optional=True)
    vel_ned_mps: np.ndarray = column(np.float64, (3,), "m/s", nan_ok=True, optional=True)
    sd_vel_mps: np.ndarray = column(np.float64, unit="m/s", nan_ok=True, optional=True)
    undulation_m: np.ndarray = column(
        np.float64, unit="m", nan_ok=True, optional=True, doc="geoid height above ellipsoid"
    )
    source: str = ""


@dataclass(frozen=True, eq=False, kw_only=True)
class ImuSamples(ArrayContainer):
    """Raw inertial (and magnetic) samples in the sensor's body frame (x fwd, y right, z down)."""

    t_gps_s: np.ndarray = column(np.float64, unit="s")
    gyro_radps: np.ndarray = column(np.float64, (3,), "rad/s")
    accel_mps2: np.ndarray = column(np.float64, (3,), "m/s^2", doc="specific force")
    mag_gauss: np.ndarray = column(np.float64, (3,), "gauss", nan_ok=True, optional=True)
    temp_c: np.ndarray = column(np.float64, unit="degC", nan_ok=True, optional=True)
    source: str = ""


@dataclass(frozen=True, eq=False, kw_only=True)
class AhrsSolution(ArrayContainer):
    """Attitude (and, for NAV packets, velocity and position) from an AHRS's embedded filter."""

    t_gps_s: np.ndarray = column(np.float64, unit="s")
    rpy_rad: np.ndarray = column(np.float64, (3,), "rad", doc="roll, pitch, yaw")
    vel_ned_mps: np.ndarray = column(np.float64, (3,), "m/s", nan_ok=True, optional=True)
    lat_rad: np.ndarray = column(np.float64, unit="rad", nan_ok=True, optional=True)
    lon_rad: np.ndarray = column(np.float64, unit="rad", nan_ok=True, optional=True)
    h_m: np.ndarray = column(np.float64, unit="m", nan_ok=True, optional=True)
    status: np.ndarray = column(np.uint16, optional=True, doc="built-in test word")
    yaw_is_true: bool = False
    source: str = ""


@dataclass(frozen=True, eq=False, kw_only=True)
class ScanShots(ArrayContainer):
    """Laser shots in the scanner frame (eq. 6.3), zero shots (no return) included.

    ``shot_id`` is the 0-based index of the shot in the scanner's stream. ``t_gps_s`` is NaN until
    the synchronisation stage has time-stamped the shot.
    """

    time_field: ClassVar[str | None] = None

    shot_id: np.ndarray = column(np.uint64)
    column_id: np.ndarray = column(np.uint32)
    xyz_s_m: np.ndarray = column(np.float64, (3,), "m")
    h_angle_rad: np.ndarray = column(np.float64, unit="rad", doc="phi, horizontal angle")
    v_angle_rad: np.ndarray = column(np.float64, unit="rad", doc="gamma, above the horizontal")
    range_m: np.ndarray = column(np.float64, unit="m", doc="slope range, 0 for a zero shot")
    intensity: np.ndarray = column(np.uint8)
    rgb: np.ndarray = column(np.uint8, (3,), optional=True)
    flag: np.ndarray = column(np.int32, optional=True, doc="the record's int32 field")
    file_index: np.ndarray = column(np.uint32, optional=True, doc="index of the .bin file")
    t_gps_s: np.ndarray = column(np.float64, unit="s", nan_ok=True, optional=True)
    sd_t_s: np.ndarray = column(np.float64, unit="s", nan_ok=True, optional=True)
    source: str = ""

    @property
    def is_zero(self) -> np.ndarray:
        return np.asarray(self.range_m == 0.0)


@dataclass(frozen=True, eq=False, kw_only=True)
class Trajectory(ArrayContainer):
    """Pose of the navigation centre with its covariance, at every epoch.

    ``cov_pos_ned_m2`` is the position covariance in the local NED frame; ``cov_rpy_rad2`` the
    covariance of (roll, pitch, yaw). Unknown covariances are NaN.
    """

    strictly_increasing: ClassVar[bool] = True

    t_gps_s: np.ndarray = column(np.float64, unit="s")
    lat_rad: np.ndarray = column(np.float64, unit="rad")
    lon_rad: np.ndarray = column(np.float64, unit="rad")
    h_m: np.ndarray = column(np.float64, unit="m")
    vel_ned_mps: np.ndarray = column(np.float64, (3,), "m/s", nan_ok=True, optional=True)
    rpy_rad: np.ndarray = column(np.float64, (3,), "rad")
    cov_pos_ned_m2: np.ndarray = column(np.float64, (3, 3), "m^2", nan_ok=True, optional=True)
    cov_vel_ned_m2ps2: np.ndarray = column(
        np.float64, (3, 3), "m^2/s^2", nan_ok=True, optional=True
    )
    cov_rpy_rad2: np.ndarray = column(np.float64, (3, 3), "rad^2", nan_ok=True, optional=True)
    method: str = ""


@dataclass(frozen=True, eq=False, kw_only=True)
class Cloud(ArrayContainer):
    """A georeferenced cloud in the output CRS ``crs_wkt``, with per-point covariance.

    ``cov6_m2`` holds (xx, yy, zz, xy, xz, yz); ``sigma_3d_m`` is eq. 9.21.
    """

    time_field: ClassVar[str | None] = None

    xyz_m: np.ndarray = column(np.float64, (3,), "m")
    t_gps_s: np.ndarray = column(np.float64, unit="s", nan_ok=True, optional=True)
    shot_id: np.ndarray = column(np.uint32, optional=True)
    column_id: np.ndarray = column(np.uint32, optional=True)
    intensity: np.ndarray = column(np.uint16, optional=True)
    cov6_m2: np.ndarray = column(np.float64, (6,), "m^2", nan_ok=True, optional=True)
    sigma_3d_m: np.ndarray = column(np.float64, unit="m", nan_ok=True, optional=True)
    zero_neighbour: np.ndarray = column(np.uint8, optional=True)
    classification: np.ndarray = column(np.uint8, optional=True)
    crs_wkt: str = ""


#: Scanner latency (the file announcement after the pair's last shot) when nothing gives it, s:
#: the middle of the 0.01-0.02 s of thesis 7.5.2, with the sd of a uniform over that range. The
#: one default: :func:`mobilemap.project.resolve_scanner_latency` says when it applies.
DEFAULT_SCANNER_LATENCY_S = 0.015
DEFAULT_SD_SCANNER_LATENCY_S = 0.01 / 12.0**0.5


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """Boresight, lever arms and latency with their uncertainties (DESIGN.md section 7).

    Angles in radians, lengths in metres; ``sd_*`` are one-sigma. ``boresight_rad`` is
    (omega, phi, kappa) of eq. 7.5; ``lever_arm_m`` the scanner centre in the body frame;
    ``antenna_lever_arm_m`` the GNSS antenna phase centre in the body frame.
    """

    boresight_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sd_boresight_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sd_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    antenna_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sd_antenna_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scanner_latency_s: float = DEFAULT_SCANNER_LATENCY_S
    sd_scanner_latency_s: float = DEFAULT_SD_SCANNER_LATENCY_S
    camera_boresight_rad: tuple[float, float, float] | None = None
    sd_camera_boresight_rad: tuple[float, float, float] | None = None
    camera_lever_arm_m: tuple[float, float, float] | None = None
    sd_camera_lever_arm_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            arr = np.atleast_1d(np.asarray(v, dtype=float))
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f"calibration {f.name}: non-finite value {v!r}")
            if f.name.startswith("sd_") and np.any(arr < 0):
                raise ConfigError(f"calibration {f.name}: negative standard deviation {v!r}")
            if isinstance(v, list | tuple | np.ndarray):
                if len(v) != 3:
                    raise ConfigError(f"calibration {f.name}: expected 3 values, found {len(v)}")
                object.__setattr__(self, f.name, tuple(float(x) for x in v))
            else:
                object.__setattr__(self, f.name, float(v))


@dataclass(frozen=True, kw_only=True)
class Footprints:
    """Building footprints of a 2D plan (thesis 9.2.1): closed rings in ``crs_wkt``.

    ``rings`` holds one (K, 2) array of x, y vertices (m, the closing vertex not repeated) per
    ring (exteriors and holes alike: every edge is a wall); ``ids`` the feature of each ring.
    """

    rings: list[np.ndarray]
    ids: list[str]
    crs_wkt: str = ""

    def __len__(self) -> int:
        return len(self.rings)


@dataclass(frozen=True, eq=False, kw_only=True)
class Motion(ArrayContainer):
    """True kinematics of the navigation centre (the AHRS/IMU), on a uniform time grid.

    The simulator's spine (every sensor model samples it) and the format of a simulated
    project's ``truth/trajectory.npz``.

    Attributes
    ----------
    t_gps_s : (N,) s, GPS time.
    lat_rad, lon_rad, h_m : (N,) geodetic WGS84 position, ellipsoidal height.
    pos_ned_m : (N, 3) m, position in the local NED frame at (lat0, lon0, h0).
    vel_ned_mps : (N, 3) m/s, velocity in the local navigation frame at the current position.
    acc_ned_mps2 : (N, 3) m/s^2, kinematic acceleration in NED.
    rpy_rad : (N, 3) rad, roll, pitch, yaw; ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)``.
    omega_ib_b_radps : (N, 3) rad/s, angular rate of the body w.r.t. inertial space, body axes
        (what an ideal gyro reads; includes Earth rate and transport rate).
    f_b_mps2 : (N, 3) m/s^2, specific force in body axes (what an ideal accelerometer reads).
    moving : (N,) bool, whether the platform is in motion (False in static periods).
    """

    t_gps_s: np.ndarray = column(np.float64, unit="s")
    lat_rad: np.ndarray = column(np.float64, unit="rad")
    lon_rad: np.ndarray = column(np.float64, unit="rad")
    h_m: np.ndarray = column(np.float64, unit="m")
    pos_ned_m: np.ndarray = column(np.float64, (3,), "m")
    vel_ned_mps: np.ndarray = column(np.float64, (3,), "m/s")
    acc_ned_mps2: np.ndarray = column(np.float64, (3,), "m/s^2")
    rpy_rad: np.ndarray = column(np.float64, (3,), "rad")
    omega_ib_b_radps: np.ndarray = column(np.float64, (3,), "rad/s")
    f_b_mps2: np.ndarray = column(np.float64, (3,), "m/s^2")
    moving: np.ndarray = column(np.bool_)
    lat0_rad: float = 0.0
    lon0_rad: float = 0.0
    h0_m: float = 0.0

    def to_trajectory(self, method: str = "truth") -> Trajectory:
        """The motion as a :class:`~mobilemap.records.Trajectory` (no covariance: it is exact)."""
        return Trajectory(
            t_gps_s=self.t_gps_s,
            lat_rad=self.lat_rad,
            lon_rad=self.lon_rad,
            h_m=self.h_m,
            vel_ned_mps=self.vel_ned_mps,
            rpy_rad=self.rpy_rad,
            method=method,
        )


@dataclass(frozen=True, eq=False)
class TargetObservations:
    """Targets of a calibration station (``raw/targets.csv``, thesis 7.4).

    Attributes
    ----------
    target_id : list of str
    xyz_s_m : ndarray of shape (N, 3), m
        Observed in the scanner frame.
    xyz_crs_m : ndarray of shape (N, 3), m
        Known coordinates in the output CRS (easting, northing, height).
    sd_s_m, sd_known_m : ndarray of shape (N,), m
        Per-target sd from the optional ``sd_s_m`` / ``sd_m`` columns (NaN when absent).
    line : ndarray of shape (N,), int
        1-based line number of every target in the file.
    source : str
    """

    target_id: list[str]
    xyz_s_m: np.ndarray
    xyz_crs_m: np.ndarray
    sd_s_m: np.ndarray
    sd_known_m: np.ndarray
    line: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return len(self.target_id)


@dataclass(frozen=True, eq=False)
class PhotoTimes:
    """GPS exposure time of N photos (``products/photos.csv``, thesis 11.2).

    Attributes
    ----------
    names : tuple of str
        Photo file names (no folder).
    t_gps_s, sd_t_s : ndarray of shape (N,), s
    source : tuple of str
        ``"file_time"`` or ``"exif"`` per photo.
    resolution_s : ndarray of shape (N,), s
        Resolution of each photo's stamp (NaN when unknown).
    """

    names: tuple[str, ...]
    t_gps_s: np.ndarray
    sd_t_s: np.ndarray
    source: tuple[str, ...]
    resolution_s: np.ndarray

    def __len__(self) -> int:
        return len(self.names)


@dataclass(frozen=True, kw_only=True)
class CameraInterior:
    """Interior orientation of a digital camera (``raw/camera.toml`` ``[interior]``, thesis 11.3).

    Image coordinates (mm) are measured from the image centre, x right, y up; pixel
    ``(col, row)`` has ``x = (col - (W - 1) / 2) pixel_mm``, ``y = ((H - 1) / 2 - row) pixel_mm``.
    Radial distortion about the principal point: ``x_d - x0 = (x_u - x0)(1 + k1 r^2 + k2 r^4)``.
    ``sd`` holds one-sigma values of ``focal_mm, x0_mm, y0_mm, k1_per_mm2, k2_per_mm4`` (0: fixed).
    """

    focal_mm: float
    x0_mm: float = 0.0
    y0_mm: float = 0.0
    k1_per_mm2: float = 0.0
    k2_per_mm4: float = 0.0
    width_px: int
    height_px: int
    pixel_mm: float
    model: str = ""
    sd: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def params(self) -> np.ndarray:
        """(5,) focal_mm, x0_mm, y0_mm, k1_per_mm2, k2_per_mm4."""
        return np.array([self.focal_mm, self.x0_mm, self.y0_mm, self.k1_per_mm2, self.k2_per_mm4])


@dataclass(frozen=True, eq=False)
class PhotoOrientations:
    """Exterior orientation of K photos with its covariance (``products/photo-eo.csv``, 11.4-11.6).

    Attributes
    ----------
    names : tuple of str
    t_gps_s : ndarray of shape (K,), s
    xyz_m : ndarray of shape (K, 3), m
        Projection centre in the output CRS (easting, northing, height).
    r_c_n : ndarray of shape (K, 3, 3)
        Camera to the local NED at the projection centre (``truth/photos.csv`` convention).
    sd : ndarray of shape (K, 6)
        sd of x, y, z (m) and of omega, phi, kappa (rad) of ``R_c^n = Rx(w) Ry(p) Rz(k)``.
    source : tuple of str
        ``"adjusted"`` or ``"direct"`` per row.
    """

    names: tuple[str, ...]
    t_gps_s: np.ndarray
    xyz_m: np.ndarray
    r_c_n: np.ndarray
    sd: np.ndarray
    source: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)


@dataclass(frozen=True, eq=False)
class TieObservations:
    """A manual tie list (``[options.photo] ties``): N image observations of tie points.

    Attributes
    ----------
    points : tuple of str
        The tie point of each observation (a label: the same label in several photos is one
        object point).
    files : tuple of str
        The photo (file name, no folder) of each observation.
    px : ndarray of shape (N, 2)
        Pixel (col, row) of each observation, from the upper left pixel's centre.
    """

    points: tuple[str, ...]
    files: tuple[str, ...]
    px: np.ndarray

    def __len__(self) -> int:
        return len(self.files)
