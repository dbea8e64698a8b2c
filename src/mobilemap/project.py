"""The project file ``project.toml``: what a survey folder holds and how to process it.

A survey is a folder (DESIGN.md section 7) with ``project.toml``, ``raw/`` (logs as recorded),
``products/`` (written by mobilemap) and, for simulated surveys, ``truth/``. Paths in the file
are relative to the folder. Layout::

    version = 1
    name = "boulevard"
    gps_week = 1580                 # GPS week of the survey start (full week number)
    leap_seconds = 15               # GPS - UTC during the survey, s

    [crs]
    output = "EPSG:2154"            # any CRS pyproj knows (here Lambert-93)
    height = "ellipsoidal"          # "ellipsoidal" (WGS84) or "orthometric"

    [raw]                           # every key optional; a missing sensor is simply absent
    rtk = "raw/rtk.nmea"
    hs = "raw/hs.ubx"
    ahrs = "raw/ahrs.bin"
    ahrs_arrival = "raw/ahrs_arrival.csv"
    rtk_arrival = "raw/rtk_arrival.csv"  # byte_offset, t_pc_s: laptop arrival of NMEA sentences
    scanner = "raw/scanner.pcap"
    targets = "raw/targets.csv"
    ahrs_runs = ["raw/ahrs_static_01.bin", ...]
    static_scan = "raw/static_scan.bin"  # calibration station: validation scan (table 7.3)
    photos = "raw/photos"           # folder of the photos (IMG_0001.png ...)
    photo_times = "raw/photos/times.csv"  # file, t_pc_s: laptop-clock file time of each photo
    camera = "raw/camera.toml"      # interior orientation ([interior], mobilemap.sim.camera)
    imu = "raw/imu.csv"             # optional IMU log replacing the A1 rates (trajectory stage),
                                    # read as [sensors.imu] says
    imu_tag = "raw/imu.csv.tag"     # its RTKLIB time tag

    [raw.latency_bench]             # optional: the scanner latency bench of thesis 7.5.4
    scanner = "raw/latency/scanner.pcap"    # capture of a static window scan
    ahrs = "raw/latency/ahrs.bin"           # AHRS fixed on the scanner head's front face
    ahrs_arrival = "raw/latency/ahrs_arrival.csv"

    [sensors.rtk]   model = "Leica TP1200", format = "nmea", rate_hz = 10.0,
                    lever_arm_m = [0.0, -0.05, 0.0]  # antenna from the IMU, body axes, m
                    (format "nmea", "ubx", "rtklib" or "csv" with columns = {...}, units = {...})
    [sensors.imu]   format = "rtklib-csv", mounting_rpy_deg = [180.0, 0.0, 0.0],
                    time_offset_s = "auto"   # or a number; noise figures optional
    [sensors.hs]    model = "u-blox EVK-5", format = "ubx", rate_hz = 4.0
    [sensors.ahrs]  model = "Crossbow AHRS440", format = "ahrs440", packet = "A1", rate_hz = 20.0,
                    baud = 38400
    [sensors.scanner] model = "Trimble GX", format = "pcap", shot_rate_hz = 2000.0,
                    v_step_deg = 0.1, h_step_deg = -0.005, shots_per_column = 600,
                    columns_per_file = 2
    [sensors.camera] model = "Canon EOS 5D, 28 mm", interval_s = 5.0, width_px = 546,
                    height_px = 364

    [calibration]
    source = "file"                 # "file" (a calibration TOML) or "targets" (compute, 7.4)
    path = "truth/calibration.toml"

    [options.sync]                  # each stage's options, validated at load (unknown keys,
    [options.calibration]           # types and ranges refused): SyncOptions,
    [options.georeference]          # CalibrationOptions, GeoreferenceOptions,
    [options.trajectory]            # TrajectoryOptions (method, platform, EKF settings)

    [reference]                     # optional reference data for assessment (9.2, 10)
    tls = "reference/tls.laz"       # static terrestrial laser cloud
    als = "reference/als.laz"       # airborne lidar cloud
    plan = "reference/plan.geojson" # 2D building footprints (GeoJSON Polygons, output CRS)
    plan_dxf = "reference/plan.dxf" # the same as R12 DXF

    [simulation]                    # only in simulated projects
    scenario = "boulevard"
    seed = 0
"""

from __future__ import annotations

import difflib
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from mobilemap.crs_text import crs_from_text
from mobilemap.errors import ConfigError
from mobilemap.records import DEFAULT_SCANNER_LATENCY_S, DEFAULT_SD_SCANNER_LATENCY_S

__all__ = [
    "STAGE_OPTIONS",
    "AhrsSensor",
    "AssessOptions",
    "CalibrationOptions",
    "CalibrationSource",
    "CameraSensor",
    "CrsConfig",
    "GeoreferenceOptions",
    "GnssSensor",
    "ImuSensor",
    "LatencyBenchFiles",
    "ModelOptions",
    "PhotoOptions",
    "ProjectConfig",
    "RawFiles",
    "ReferenceFiles",
    "RunOptions",
    "ScannerSensor",
    "Sensors",
    "SimulationInfo",
    "SyncOptions",
    "TrajectoryOptions",
    "load_project",
    "number_option",
    "resolve_scanner_latency",
    "save_project",
    "trajectory_options",
]

PROJECT_FILE = "project.toml"


class _Model(BaseModel):
    # strict: a TOML string is not a number ("1580" is refused where an int is expected); TOML
    # integers are still accepted where a float is
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class CrsConfig(_Model):
    """Output coordinate system: ``output`` any CRS string pyproj accepts."""

    output: str = "EPSG:2154"
    height: Literal["ellipsoidal", "orthometric"] = "ellipsoidal"

    @field_validator("output")
    @classmethod
    def _known_crs(cls, v: str) -> str:
        import pyproj

        try:
            crs = crs_from_text(v)
        except pyproj.exceptions.CRSError as exc:
            raise ValueError(f"CRS {v!r} unknown to pyproj ({exc})") from None
        if crs is None:  # neither a definition nor an exact name: no fuzzy database search
            raise ValueError(
                f"CRS {v!r}: expected AUTHORITY:CODE (EPSG:2154), a URN, WKT, PROJJSON, a PROJ"
                " string (+proj=...) or the exact name of a CRS of the PROJ database"
            )
        return v


class LatencyBenchFiles(_Model):
    """The latency bench of thesis 7.5.4: a static scan with the AHRS on the scanner head."""

    scanner: str
    ahrs: str
    ahrs_arrival: str


class RawFiles(_Model):
    """Raw logs, relative to the project folder; absent sensors are omitted."""

    rtk: str | None = None
    hs: str | None = None
    ahrs: str | None = None
    ahrs_arrival: str | None = None
    #: laptop arrival stamps of the RTK receiver's NMEA sentences (``byte_offset, t_pc_s``), for
    #: a clock fit on ZDA sentences
    rtk_arrival: str | None = None
    scanner: str | None = None
    targets: str | None = None
    ahrs_runs: list[str] = Field(default_factory=list)
    #: static validation scan of the calibration station (7.4.1, table 7.3): a GX file
    static_scan: str | None = None
    photos: str | None = None
    photo_times: str | None = None
    camera: str | None = None
    #: photo targets of the calibration station (11.3): photo, target_id, x_m, y_m, z_m
    #: (output CRS), col_px, row_px (measured in the photo)
    photo_targets: str | None = None
    #: IMU log used by the trajectory stage instead of the A1 rates (any IMU), read as
    #: ``[sensors.imu] format`` says: an RTKLIB ``str2str`` IMU CSV with its ``.tag``, a
    #: generic table with a column map, or an AHRS440 log
    imu: str | None = None
    imu_tag: str | None = None
    latency_bench: LatencyBenchFiles | None = None


def _finite3(v: Any, what: str) -> tuple[float, float, float] | None:
    if v is None:
        return None
    a = tuple(float(x) for x in v)
    if len(a) != 3 or not all(math.isfinite(x) for x in a):
        raise ValueError(f"{what}: expected 3 finite numbers, found {v!r}")
    return (a[0], a[1], a[2])


class GnssSensor(_Model):
    """A GNSS receiver: how its log is read and where its antenna is.

    ``lever_arm_m``: the antenna phase centre relative to the IMU (the navigation centre) in
    body axes (x forward, y right, z down), m. When absent the calibration file's
    ``[antenna_lever_arm]`` is used (``products/calibration.toml``, else ``[calibration]
    path``), else zero. ``columns``/``units``/``time`` describe a ``format = "csv"`` table
    (:func:`mobilemap.io.csvtable.read_gnss_csv`).
    """

    model: str = ""
    format: Literal["nmea", "ubx", "rtklib", "csv"] = "nmea"
    rate_hz: float = Field(10.0, gt=0)
    lever_arm_m: tuple[float, float, float] | None = None
    columns: dict[str, str | int] | None = None
    units: dict[str, str] | None = None
    time: Literal["gps", "week_tow", "tow", "unix"] = "gps"

    @field_validator("lever_arm_m", mode="before")
    @classmethod
    def _lever3(cls, v: Any) -> Any:
        return _finite3(v, "lever_arm_m")

    @model_validator(mode="after")
    def _csv_columns(self) -> GnssSensor:
        if self.format == "csv" and not self.columns:
            raise ValueError(
                "format = 'csv' needs columns = {t = ..., lat = ..., lon = ..., h = ...}"
            )
        if self.format != "csv" and (self.columns or self.units):
            raise ValueError(f"columns/units apply to format = 'csv' only, found {self.format!r}")
        return self


#: IMU noise keys of [sensors.imu], the same names and units as the fields of
#: :class:`mobilemap.trajectory.ekf_config.EkfConfig`
IMU_NOISE_KEYS: tuple[str, ...] = (
    "gyro_arw_dpsh",
    "accel_vrw_mpssqrth",
    "gyro_bias_sd_dps",
    "gyro_bias_tau_s",
    "accel_bias_sd_mg",
    "accel_bias_tau_s",
    "init_gyro_bias_sd_dps",
    "init_accel_bias_sd_mg",
)


class ImuSensor(_Model):
    """The inertial unit of the trajectory stage (``[sensors.imu]``).

    ``format``: "rtklib-csv" (``str2str`` CSV + ``[raw] imu_tag``), "csv" (``columns``,
    ``units``, ``time``: :func:`mobilemap.io.csvtable.read_imu_csv`) or "ahrs440" (the A1
    rates of ``[raw] imu``, else of ``[raw] ahrs``); default "rtklib-csv" when ``[raw] imu``
    is given, else "ahrs440". ``mounting_rpy_deg``: roll, pitch, yaw of the IMU axes in the
    body, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, ``v_body = R v_imu``
    (:func:`mobilemap.trajectory.mounting.imu2body`). ``time_offset_s``: added to the IMU
    times, or "auto" (:func:`mobilemap.trajectory.time_align.estimate_imu_time_offset`).
    Noise figures (optional): see :data:`IMU_NOISE_KEYS`.
    """

    model: str = ""
    format: Literal["rtklib-csv", "csv", "ahrs440"] | None = None
    mounting_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    time_offset_s: float | Literal["auto"] = 0.0
    columns: dict[str, str | int] | None = None
    units: dict[str, str] | None = None
    time: Literal["gps", "week_tow", "tow", "unix"] = "gps"
    gyro_arw_dpsh: float | None = Field(default=None, gt=0)
    accel_vrw_mpssqrth: float | None = Field(default=None, gt=0)
    gyro_bias_sd_dps: float | None = Field(default=None, ge=0)
    gyro_bias_tau_s: float | None = Field(default=None, gt=0)
    accel_bias_sd_mg: float | None = Field(default=None, ge=0)
    accel_bias_tau_s: float | None = Field(default=None, gt=0)
    init_gyro_bias_sd_dps: float | None = Field(default=None, ge=0)
    init_accel_bias_sd_mg: float | None = Field(default=None, ge=0)

    @field_validator("mounting_rpy_deg", mode="before")
    @classmethod
    def _mount3(cls, v: Any) -> Any:
        return _finite3(v, "mounting_rpy_deg")

    @field_validator("time_offset_s")
    @classmethod
    def _finite_offset(cls, v: float | str) -> float | str:
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"expected a finite number or 'auto', found {v!r}")
        return v

    @model_validator(mode="after")
    def _csv_columns(self) -> ImuSensor:
        if self.format == "csv" and not self.columns:
            raise ValueError(
                "format = 'csv' needs columns = {t = ..., ax = ..., ay = ..., az = ...,"
                " gx = ..., gy = ..., gz = ...}"
            )
        if self.format != "csv" and (self.columns or self.units):
            raise ValueError(f"columns/units apply to format = 'csv' only, found {self.format!r}")
        return self

    def noise(self) -> dict[str, float]:
        """The noise figures given, by :class:`EkfConfig` field name."""
        return {k: float(v) for k in IMU_NOISE_KEYS if (v := getattr(self, k)) is not None}


class AhrsSensor(_Model):
    model: str = "Crossbow AHRS440"
    format: Literal["ahrs440", "csv"] = "ahrs440"
    packet: Literal["A1", "N1"] = "A1"
    rate_hz: float = Field(20.0, gt=0)
    baud: int = Field(38400, gt=0)


class ScannerSensor(_Model):
    model: str = "Trimble GX"
    format: Literal["pcap", "pcapng", "gx"] = "pcap"
    shot_rate_hz: float = Field(2000.0, gt=0)
    v_step_deg: float = Field(0.1, gt=0)
    h_step_deg: float = -0.005
    shots_per_column: int = Field(600, gt=0)
    columns_per_file: int = Field(2, gt=0)


class CameraSensor(_Model):
    model: str = "Canon EOS 5D, 28 mm"
    interval_s: float = Field(5.0, gt=0)
    width_px: int = Field(546, gt=0)
    height_px: int = Field(364, gt=0)


class Sensors(_Model):
    rtk: GnssSensor | None = None
    hs: GnssSensor | None = None
    ahrs: AhrsSensor | None = None
    imu: ImuSensor | None = None
    scanner: ScannerSensor | None = None
    camera: CameraSensor | None = None


class ReferenceFiles(_Model):
    """Reference data for assessment, relative to the project folder; each key optional."""

    tls: str | None = None
    als: str | None = None
    plan: str | None = None
    plan_dxf: str | None = None


class CalibrationSource(_Model):
    """Where the calibration comes from: a calibration TOML, or computed from targets (7.4)."""

    source: Literal["file", "targets"] = "file"
    path: str | None = None


class SimulationInfo(_Model):
    scenario: str
    seed: int


# --- [options.<stage>] ----------------------------------------------------------------------
# Every stage table is a model: a key the code does not read is refused with the closest valid
# key, a value of the wrong type or out of its range is refused before any stage runs. A key
# whose absence means "take it from the next source" (see resolve_scanner_latency and the stage
# modules' docstrings) defaults to None and is left out of ProjectConfig.stage_options.

_NonNeg = Annotated[float, Field(ge=0.0)]
_Positive = Annotated[float, Field(gt=0.0)]
_Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
_Vec3NonNeg = Annotated[list[_NonNeg], Field(min_length=3, max_length=3)]
_SdDeg = Annotated[float, Field(gt=0.0, le=180.0)]
_Vec3SdDeg = Annotated[list[_SdDeg], Field(min_length=3, max_length=3)]
_SdRad = Annotated[float, Field(ge=0.0, le=math.pi)]


class SyncOptions(_Model):
    """``[options.sync]``: the laptop clock, the shot times and the photo times (thesis 7.5, 11.2).

    Delays are in seconds after the event, >= 0 (the shutter delay and the camera clock offset
    are signed); ``sd_*`` are one-sigma. Sources and defaults: :mod:`mobilemap.pipeline.clock_step`
    (clock), :func:`resolve_scanner_latency` (latency), :mod:`mobilemap.pipeline.photo_step`.
    """

    clock_source: Literal["auto", "ahrs", "zda"] = "auto"
    ahrs_logger_delay_s: _NonNeg | None = None
    sd_ahrs_logger_delay_s: _NonNeg | None = None
    rtk_output_delay_s: _NonNeg | None = None
    sd_rtk_output_delay_s: _NonNeg | None = None
    rtk_logger_delay_s: _NonNeg | None = None
    sd_rtk_logger_delay_s: _NonNeg | None = None
    rtk_baud: _Positive | None = None
    #: scanner latency: announcement after the pair's last shot
    latency_s: _NonNeg | None = None
    sd_latency_s: _NonNeg | None = None
    #: rotation of the head between two columns, in shot periods (7.5.2)
    turn_periods: _NonNeg = 1.0
    #: exposure -> photo stamp (negative: the stamp follows the exposure)
    shutter_delay_s: float = 0.0
    sd_shutter_delay_s: _NonNeg = 0.0
    file_time_resolution_s: _NonNeg | None = None
    #: camera clock - laptop clock (EXIF times)
    camera_clock_offset_s: float = 0.0
    sd_camera_clock_s: _NonNeg | None = None
    #: UTC offset of the EXIF times of photos without OffsetTimeOriginal, "+HH:MM"
    camera_utc_offset: Annotated[str, Field(pattern=r"^\s*[+-]\d\d:\d\d\s*$")] | None = None


class CalibrationOptions(_Model):
    """``[options.calibration]``: what the calibration station (thesis 7.4) does not measure.

    Lever arms are body-frame vectors, m (3 numbers, or one for all three components of an sd);
    their sds > 0 where the fit weights by them. Sources: :mod:`mobilemap.pipeline.calibrate_step`
    and :func:`resolve_scanner_latency`.
    """

    scanner_latency_s: _NonNeg | None = None
    sd_scanner_latency_s: _NonNeg | None = None
    scanner_lever_arm_m: _Vec3 | float | None = None
    sd_scanner_lever_arm_m: _Vec3NonNeg | _NonNeg | None = None
    antenna_lever_arm_m: _Vec3 | float | None = None
    sd_antenna_lever_arm_m: _Vec3NonNeg | _NonNeg | None = None
    #: sd of a target coordinate in the scanner frame, and of a known coordinate, m
    target_sd_m: _Positive | None = None
    known_sd_m: _NonNeg | None = None
    #: seconds dropped at the start of each static AHRS run
    ahrs_settle_s: _NonNeg | None = None
    #: a priori sd of one static run's mean attitude (roll, pitch, yaw), deg, and its weight in
    #: pseudo-runs
    ahrs_run_sd_deg: _Vec3SdDeg | _SdDeg | None = None
    ahrs_prior_runs: _NonNeg | None = None
    #: robust rejection of a static run's angle in the attitude average (false: table 7.1 as
    #: printed, every run kept)
    ahrs_reject_outliers: bool = True
    #: sd of a photo target's image coordinate ([raw] photo_targets, 11.3), pixels
    photo_target_sd_px: _Positive | None = None


class GeoreferenceOptions(_Model):
    """``[options.georeference]``: the scanner error model (thesis 9.3; defaults when absent)."""

    range_sd_const_m: _NonNeg | None = None
    #: range sd growing with the range, m per m
    range_sd_per_m: _NonNeg | None = None
    h_angle_sd_rad: _SdRad | None = None
    v_angle_sd_rad: _SdRad | None = None


class AssessOptions(_Model):
    """``[options.assess]``: settings of ``mobilemap assess`` (thesis 9.2, 10); lengths in m.

    Read by :mod:`mobilemap.qa.assess` (c2c, c2m, M3C2, ICP, plan, normalised distances) and
    :mod:`mobilemap.qa.planes` (``plane_*``, ``line_*``: planes and lines, tables 10.1-10.3).
    """

    #: c2c pairing distance
    max_distance_m: _Positive = 1.0
    #: reference points of each local plane of c2m, all within c2m_radius_m
    c2m_k: Annotated[int, Field(ge=3)] = 12
    c2m_radius_m: _Positive = 1.0
    #: a local plane is kept when l0 < c2m_planarity * l1 (eigenvalues, ascending)
    c2m_planarity: _Positive = 0.05
    #: farther points are not paired by c2m
    c2m_max_distance_m: _Positive = 0.3
    m3c2_normal_radius_m: _Positive = 0.5
    m3c2_cylinder_radius_m: _Positive = 0.25
    m3c2_half_length_m: _Positive = 1.0
    #: every n-th cloud point is an M3C2 core point
    m3c2_core_spacing: Annotated[int, Field(ge=1)] = 20
    #: assessed points used by ICP
    icp_max_points: Annotated[int, Field(ge=100)] = 40_000
    icp_max_distance_m: _Positive = 1.0
    #: RANSAC inlier distance and least inliers of a plane (in the sample of plane_max_sample)
    plane_distance_m: _Positive = 0.1
    plane_min_points: Annotated[int, Field(ge=10)] = 200
    plane_max_planes: Annotated[int, Field(ge=1)] = 40
    plane_max_sample: Annotated[int, Field(ge=1000)] = 200_000
    #: inliers farther apart than about this are separate patches
    plane_cell_m: _Positive = 1.0
    #: a pair of planes: normals within this angle, centroid within this offset
    plane_max_angle_deg: Annotated[float, Field(gt=0, le=90)] = 10.0
    plane_max_offset_m: _Positive = 0.5
    #: lines: planes meeting at this angle or more; points within line_reach_m of the line
    line_min_angle_deg: Annotated[float, Field(gt=0, le=90)] = 30.0
    line_reach_m: _Positive = 0.5
    #: the plan's digitising sd per axis, and the plan pairing distance
    plan_sd_m: _NonNeg = 0.05
    plan_max_distance_m: _Positive = 1.0
    #: facade points of the plan's normalised distances: at least this high above the ground
    plan_min_height_m: _NonNeg = 1.0
    #: yaw rate of a bend (straight / curved segments), deg/s
    curved_rate_deg_s: _Positive = 3.0
    #: points per query batch (bounded memory)
    chunk_points: Annotated[int, Field(ge=1000)] = 2_000_000


class ModelOptions(_Model):
    """``[options.model]``: settings of ``mobilemap model`` (thesis 12, 8.2); lengths in m.

    Read by :mod:`mobilemap.model` (RANSAC planes, contours, vegetation, profiles).
    """

    #: a point is an inlier within kappa times its propagated sd along the plane's normal ...
    kappa: _Positive = 1.0
    #: ... and at least this ...
    min_threshold_m: _Positive = 0.02
    #: ... and at most this share of the horizontal resolution (the thesis' threshold), at least
    #: max_threshold_floor_m, at most max_threshold_cap_m (under a curb's height)
    max_threshold_resolution: _Positive = 1.0
    max_threshold_floor_m: _Positive = 0.08
    max_threshold_cap_m: _Positive = 0.1
    #: a point's local normal within this angle of the candidate's
    normal_tolerance_deg: Annotated[float, Field(gt=0, le=90)] = 20.0
    #: least points and area of a plane
    min_points: Annotated[int, Field(ge=3)] = 200
    min_area_m2: _NonNeg = 0.5
    max_planes: Annotated[int, Field(ge=1)] = 400
    #: candidates per round, and the sample of free points that scores them
    candidates: Annotated[int, Field(ge=1)] = 64
    sample: Annotated[int, Field(ge=1000)] = 40_000
    #: a plane's patch grid cell, in horizontal resolutions
    patch_cell_resolution: _Positive = 3.0
    #: correlation time of the trajectory's errors (the plane sds' correlated share), s
    correlation_time_s: _Positive = 10.0
    #: contours: longest Delaunay edge, in horizontal resolutions (at least min_alpha_m); the
    #: simplification tolerance, in resolutions
    alpha_resolution: _Positive = 4.0
    min_alpha_m: _Positive = 0.5
    simplify_resolution: _Positive = 0.5
    #: vegetation: region growing step, least share of zero-point neighbours and scatter
    veg_grow_m: _Positive = 0.5
    veg_min_zero_share: _NonNeg = 0.02
    veg_min_scatter: _NonNeg = 0.04
    #: profiles for sections every this many metres along the track (0: none)
    profile_interval_m: _NonNeg = 10.0
    seed: Annotated[int, Field(ge=0)] = 0


class PhotoOptions(_Model):
    """``[options.photo]``: the photogrammetric aid to navigation (thesis 11; ``mobilemap photo``).

    Read by :mod:`mobilemap.pipeline.photo_adjust_step` for :mod:`mobilemap.photo`.
    """

    #: SIFT keypoints per photo, and photo i matched with photos i+1 .. i+max_gap
    n_features: Annotated[int, Field(ge=100)] = 3000
    max_gap: Annotated[int, Field(ge=1)] = 2
    #: ratio test of the matches, RANSAC threshold of the fundamental matrix (pixels)
    ratio: Annotated[float, Field(gt=0, lt=1)] = 0.75
    ransac_px: _Positive = 1.0
    #: a pair of photos with fewer RANSAC inliers does not overlap
    min_inliers: Annotated[int, Field(ge=8)] = 20
    #: tie points kept for the adjustment (the longest tracks first)
    max_points: Annotated[int, Field(ge=10)] = 1500
    #: a priori sd of an image measurement (re-estimated by the adjustment), pixels
    sigma_px: _Positive = 0.5
    #: normalised residual beyond which an observation is a blunder (data snooping)
    reject_sigma: _Positive = 4.0
    #: laser points within this many pixels of a tie point are its laser coordinates (11.5)
    footprint_px: _Positive = 4.0
    #: floor of a laser coordinate's sd (the thesis took the cloud's resolution, 15 cm), m
    laser_sd_m: _NonNeg = 0.15
    #: laser coordinates as weighted observations of the adjustment (else start values only)
    laser_observations: bool = False
    #: the distance of each tie point's laser coordinates from the photo they were found in as
    #: an observation (the facade's depth: it holds the strip's yaw drift, which the images
    #: alone cannot tell from the points' depth; the trajectory's errors mostly cancel in it),
    #: with this sd besides the laser points' spread and the trajectory's share
    #: (mobilemap.photo.laser_ranges); on simulated boulevard surveys 41-48 the yaw at the photo
    #: epochs came to 0.045 deg RMS from 0.063 without them. The 3 cm floor, tried later on 42-48
    #: (41 has no photo times): fused yaw 0.0320 deg RMS at 0.75 cm, 0.0326 at 1.5, 0.0307 at 3,
    #: 0.0336 at 6 (NEES/dof 1.25, 1.22, 1.19, 1.14): flat, 3 cm kept
    laser_ranges: bool = True
    laser_range_sd_m: _Positive = 0.03
    #: the trajectory's errors between photos (priors and fusion, mobilemap.photo.priors): a
    #: part that stays (this fraction of the smaller variance; attitude, position) plus a
    #: Gauss-Markov part of this correlation time (a GNSS outage's drift is not its ends' error);
    #: 0.3 tuned on simulated boulevard surveys 41-43 (0.8: roll 0.19, yaw 0.11 deg, NEES 1.9;
    #: 0.3: 0.16, 0.08 deg, 1.5)
    correlated_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.3
    position_correlated_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.0
    correlation_time_s: _Positive = 10.0
    #: the fusion's model of the position errors between photos (the adjustment's priors keep
    #: the one above): a Gauss-Markov part of this order (2: (1 + x) exp(-x), x = dt / tau, a
    #: smooth error) and correlation time (None: correlation_time_s). A smoother's position
    #: error is the integral of its velocity error: on simulated boulevard surveys 42-48 its
    #: change over 1 / 2.5 / 5 s came to 0.05-0.08 / 0.12-0.19 / 0.21-0.37 of its sd (0.5 at 5 s
    #: on the worst), the first-order model of 10 s says 0.44 / 0.67 / 0.89: between photos the
    #: fused position's sd grew to 11-15 cm north for errors of 2 cm (photo cloud Mahalanobis^2
    #: 1.89, pessimistic); order 2 of 10 s says 0.10 / 0.22 / 0.42. On 42-48, the same
    #: adjustment: photo cloud Mahalanobis^2 1.89 -> 2.57 (order 1 of 60 s: 2.27), fused yaw at
    #: the photo epochs (0.0295 deg RMS) and cloud RMSE (13.6 cm) unchanged; the fused position's
    #: normalised squared error flat between photos (north 0.98 at them, 1.52 1.5-2.5 s away;
    #: was 0.71, 0.45). In the adjustment's priors too it cost yaw (see photo/fusion.py's commit)
    fusion_position_order: Literal[1, 2] = 2
    fusion_position_correlation_time_s: _Positive | None = None
    #: keep the centre's error that an attitude error makes through the camera lever arm
    prior_cross_covariance: bool = True
    #: a manual tie list (point, file, col_px, row_px; relative to the project) used instead of
    #: the detected tie points
    ties: str | None = None
    #: products/cloud-photo.laz re-georeferenced from the photo-fused trajectory
    cloud: bool = True


class RunOptions(_Model):
    """``[options.run]``: what ``mobilemap run`` does beyond its four stages."""

    #: run the photo step (``mobilemap photo``) after georeferencing
    photo: bool = False
    #: model the cloud (``mobilemap model``: planes, contours, vegetation) after georeferencing
    model: bool = False


#: The model of each ``[options.<stage>]`` table; None: a table validated by its stage's own
#: model (``[options.trajectory]``, EkfConfig's fields).
STAGE_OPTIONS: dict[str, type[_Model] | None] = {
    "sync": SyncOptions,
    "calibration": CalibrationOptions,
    "georeference": GeoreferenceOptions,
    "assess": AssessOptions,
    "model": ModelOptions,
    "trajectory": None,  # TrajectoryOptions, registered below its definition
    "photo": PhotoOptions,
    "run": RunOptions,
}


def _closest(key: str, valid: typing.Iterable[str]) -> str:
    """`` (did you mean X?)`` for the valid key closest to ``key``, or ``""``."""
    near = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.6)
    return f" (did you mean {near[0]}?)" if near else ""


def _submodel(annotation: Any) -> type[BaseModel] | None:
    """The model class of a field's annotation (``X``, ``X | None``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        for a in typing.get_args(annotation):
            m = _submodel(a)
            if m is not None:
                return m
    return None


def _problems(exc: ValidationError, model: type[BaseModel], table: tuple[str, ...] = ()) -> str:
    """One ``[table] key: what is wrong`` per problem of ``exc``; unknown keys get the closest
    valid key of their table."""
    out: dict[str, list[str]] = {}
    for e in exc.errors():
        loc = [str(x) for x in e["loc"]]
        # walk the models down the location: the table is where the key's model is
        m: type[BaseModel] | None = model
        where = list(table)
        i = 0
        while m is not None and i < len(loc) - 1:
            f = m.model_fields.get(loc[i])
            sub = _submodel(f.annotation) if f is not None else None
            if sub is None:
                break
            where.append(loc[i])
            m, i = sub, i + 1
        key = loc[i] if i < len(loc) else ""
        head = f"[{'.'.join(where)}] " if where else ""
        if e["type"] == "extra_forbidden":
            valid = m.model_fields if m is not None else {}
            hint = f"; it is now {_MOVED_KEYS[key]}" if key in _MOVED_KEYS else ""
            what, msg = f"{head}{key}", f"unknown key{hint or _closest(key, valid)}"
        elif e["type"] == "missing":
            what, msg = f"{head}{key}", "missing"
        else:
            what, msg = f"{head}{key} = {e['input']!r}", e["msg"].removeprefix("Value error, ")
        # a union gives one message per member: "... or ..."
        out.setdefault(what, [])
        if msg not in out[what]:
            out[what].append(msg)
    return "; ".join(f"{what}: {' or '.join(msgs)}" for what, msgs in out.items())


def resolve_scanner_latency(
    cfg: ProjectConfig,
    files: typing.Sequence[tuple[str, typing.Callable[[], Any]]] = (),
    *,
    latency_s: float | None = None,
    sd_latency_s: float | None = None,
) -> tuple[float, float, str]:
    """The scanner latency and its sd, s, and where they came from: the one table of precedence.

    First found wins:

    1. the ``latency_s`` argument (a function call's override);
    2. ``[options.calibration] scanner_latency_s``;
    3. ``[options.sync] latency_s``;
    4. the ``[time]`` of the first calibration file found, in the stage's order: for the sync
       stage ``products/calibration.toml`` (the calibration stage's or the latency bench's
       result), then the project's ``[calibration] path`` (``source = "file"``); for the
       calibrate step that path (its prior), then ``products/calibration.toml``;
    5. :data:`DEFAULT_SCANNER_LATENCY_S` (15 ms) with :data:`DEFAULT_SD_SCANNER_LATENCY_S`
       (2.9 ms, a uniform over 10-20 ms, thesis 7.5.2).

    A latency given without its sd (argument or option) gets the default sd; the ``sd_latency_s``
    argument overrides every source's sd.

    Parameters
    ----------
    cfg : ProjectConfig
    files : sequence of (name, load)
        The calibration files in the stage's order, each a name for the source and a callable
        returning its Calibration (called only when that file is reached).
    latency_s, sd_latency_s : float, optional, s

    Returns
    -------
    (float, float, str)
        Latency, its sd, and its source (``"argument"``, ``"options.calibration"``,
        ``"options.sync"``, a file's name or ``"default"``).
    """
    cal = cfg.stage_options("calibration")
    sync = cfg.stage_options("sync")
    if latency_s is not None:
        v, sd, src = float(latency_s), None, "argument"
    elif "scanner_latency_s" in cal:
        v, sd, src = (
            cal["scanner_latency_s"],
            cal.get("sd_scanner_latency_s"),
            "options.calibration",
        )
    elif "latency_s" in sync:
        v, sd, src = sync["latency_s"], sync.get("sd_latency_s"), "options.sync"
    elif files:
        src, load = files[0]
        c = load()
        v, sd = c.scanner_latency_s, c.sd_scanner_latency_s
    else:
        v, sd, src = DEFAULT_SCANNER_LATENCY_S, None, "default"
    if sd_latency_s is not None:
        sd = sd_latency_s
    if not (math.isfinite(v) and v >= 0.0):
        raise ConfigError(f"scanner latency {v!r} ({src}): expected a number >= 0, s")
    sd = DEFAULT_SD_SCANNER_LATENCY_S if sd is None else float(sd)
    if not (math.isfinite(sd) and sd >= 0.0):
        raise ConfigError(f"scanner latency sd {sd!r} ({src}): expected a number >= 0, s")
    return float(v), sd, src


class PolynomialOptions(_Model):
    """``[options.trajectory.polynomial]``: the settings of the method "polynomial".

    One field per field of :class:`mobilemap.trajectory.polynomial.PolynomialSettings` (same
    names, same defaults, units in the names), validated here so that a wrong key or value
    stops the run with its key path. Example::

        [options.trajectory.polynomial]
        residual_split_sigma = 4.0      # split a piece while a fix is > 4 sigma off its fit
        max_degree = 5
        hs_window_s = 60.0
        fuse_dr_heading = true
    """

    motion_threshold_dps: float = Field(0.2, gt=0, le=10.0)
    motion_window_s: float = Field(1.0, gt=0, le=30.0)
    motion_noise_factor: float = Field(1.5, gt=1.0, le=100.0)
    min_static_s: float = Field(3.0, gt=0, le=3600.0)
    min_moving_s: float = Field(1.0, gt=0, le=3600.0)
    static_k_sigma: float = Field(5.0, gt=0, le=100.0)
    static_margin_s: float = Field(1.0, ge=0, le=60.0)
    use_yaw_segments: bool = True
    yaw_rate_threshold_dps: float = Field(0.5, gt=0, le=90.0)
    yaw_min_duration_s: float = Field(3.0, gt=0, le=600.0)
    #: eq. 8.7 threshold on the straight parts, m (None: 1 % of the part's length)
    split_threshold_m: float | None = Field(None, gt=0)
    residual_split_sigma: float = Field(4.0, gt=0)
    #: regular breaks at least this often, s (None: none; beyond the thesis)
    max_piece_s: float | None = Field(None, gt=0)
    min_piece_points: int = Field(10, ge=2, le=10_000)
    min_degree: int = Field(3, ge=1, le=9)
    max_degree: int = Field(5, ge=1, le=9)
    bridge_gap_s: float = Field(10.0, gt=0)
    vel_sd_mps: float = Field(0.1, gt=0, le=100.0)
    hs_min_gap_s: float = Field(1.0, gt=0)
    hs_window_s: float = Field(60.0, gt=0)
    hs_mode: Literal["2d", "3d"] = "2d"
    fuse_dr_heading: bool = True
    dr_window_s: float = Field(2.0, gt=0, le=60.0)
    dr_min_chord_m: float = Field(0.5, gt=0)
    dr_end_correlation: float = Field(0.0, ge=0, lt=1.0)
    #: correlation time of the AHRS heading error, s (0: eq. 8.17 epoch by epoch)
    heading_bias_tau_s: float = Field(30.0, ge=0, le=3600.0)
    static_yaw_hold: bool = True
    #: bridge the RTK gaps with the AHRS velocities also where HS fixes fill them (both fitted)
    bridge_hs_gaps: bool = True
    #: pieces inside a bridged or HS-filled gap, s (0: one piece per gap)
    gap_piece_s: float = Field(10.0, ge=0)

    @field_validator("max_degree")
    @classmethod
    def _degrees_ordered(cls, v: int, info: Any) -> int:
        lo = info.data.get("min_degree", 1)
        if v < lo:
            raise ValueError(f"max_degree {v} is below min_degree {lo}")
        return v


def polynomial_options(table: Any) -> PolynomialOptions:
    """Validate an ``[options.trajectory.polynomial]`` table (``{}`` when absent).

    Raises
    ------
    ConfigError
        Not a table, an unknown key, or a value of the wrong type or out of range (each problem
        with its key).
    """
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise ConfigError(
            f"project.toml: [options.trajectory.polynomial] must be a table, found {table!r}"
        )
    try:
        return PolynomialOptions.model_validate(table)
    except ValidationError as exc:
        problems = _problems(exc, PolynomialOptions, ("options", "trajectory", "polynomial"))
        raise ConfigError(f"project.toml: {problems}") from None


_Method = Literal["ahrs", "polynomial", "ekf", "ekf-rts"]


class TrajectoryOptions(_Model):
    """``[options.trajectory]``: the trajectory method and its settings.

    ``method``: default method of ``mobilemap run``. ``platform``: preset of the constraints
    and warnings (:mod:`mobilemap.trajectory.platform`: non-holonomic constraint on wheels,
    none in the hand, zero-velocity updates, the plausible tilt at rest). ``velocity_lag_s``:
    the receiver's velocities average the last ``2 velocity_lag_s`` (the drive's RTKLIB .pos:
    0.125 s), so each is observed at its epoch minus the lag; "auto" (default) estimates the lag
    from the fixes' own positions and uses it when it is significant. ``attitude_cov``:
    covariance source of method "ahrs".
    ``max_rest_tilt_deg``: tilt at rest above which a warning says the mounting is likely wrong
    (default: the platform's). The other keys override the filter settings of the same name of
    :class:`mobilemap.trajectory.ekf_config.EkfConfig` (``mag_declination_deg`` in degrees).
    ``polynomial``: settings of the polynomial method, passed to it unchanged.
    """

    method: _Method | None = None
    platform: Literal["cart", "trailer", "car", "handheld"] | None = None
    velocity_lag_s: Annotated[float, Field(ge=0, le=5.0)] | Literal["auto"] = "auto"
    attitude_cov: Literal["auto", "model", "embedded"] = "auto"
    max_rest_tilt_deg: float | None = Field(default=None, gt=0, le=180)
    # overrides of EkfConfig (None: the platform's preset, else the EkfConfig default)
    nhc: bool | None = None
    nhc_sd_mps: float | None = Field(default=None, gt=0)
    nhc_vertical_sd_mps: float | None = Field(default=None, gt=0)
    nhc_min_speed_mps: float | None = Field(default=None, ge=0)
    zupt: bool | None = None
    zupt_sd_mps: float | None = Field(default=None, gt=0)
    zupt_window_s: float | None = Field(default=None, gt=0)
    use_gnss_velocity: bool | None = None
    vel_sd_default_mps: float | None = Field(default=None, gt=0)
    gnss_sd_scale: float | None = Field(default=None, gt=0)
    gnss_correlated_fraction: float | None = Field(default=None, ge=0, le=1)
    gate_chi2: float | None = Field(default=None, gt=0)
    restart_after_s: float | None = Field(default=None, gt=0)
    static_max_s: float | None = Field(default=None, ge=0)
    heading_source: Literal["auto", "mag", "gnss"] | None = None
    course_min_speed_mps: float | None = Field(default=None, ge=0)
    mag_aid: bool | None = None
    mag_declination_deg: float | None = Field(default=None, ge=-180, le=180)
    hs_vel: bool | None = None
    use_ahrs_attitude: bool | None = None
    ahrs_imu: bool | None = None
    output_rate_hz: float | None = Field(default=None, gt=0)
    polynomial: PolynomialOptions = Field(
        default_factory=lambda: PolynomialOptions.model_validate({})
    )

    def ekf_overrides(self) -> dict[str, Any]:
        """The filter settings given, by :class:`EkfConfig` field name (SI units)."""
        out: dict[str, Any] = {}
        for key in EKF_OPTION_KEYS:
            v = getattr(self, key)
            if v is None:
                continue
            if key == "mag_declination_deg":
                out["mag_declination_rad"] = math.radians(float(v))
            else:
                out[key] = v
        return out


STAGE_OPTIONS["trajectory"] = TrajectoryOptions

#: keys of [options.trajectory] that override a field of EkfConfig
EKF_OPTION_KEYS: tuple[str, ...] = tuple(
    k
    for k in TrajectoryOptions.model_fields
    if k
    not in (
        "method",
        "platform",
        "velocity_lag_s",
        "attitude_cov",
        "max_rest_tilt_deg",
        "polynomial",
    )
)

# keys that moved, with where they live now (named in the error of an old project file)
_MOVED_KEYS = {
    "imu_format": "[sensors.imu] format",
    "imu_to_body_rpy_deg": "[sensors.imu] mounting_rpy_deg",
    "imu_time_offset_s": "[sensors.imu] time_offset_s",
    "imu_columns": "[sensors.imu] columns",
    "imu_units": "[sensors.imu] units",
    "antenna_lever_arm_b_m": "[sensors.rtk] lever_arm_m",
}


def trajectory_options(table: Any, *, source: str = "project.toml") -> TrajectoryOptions:
    """Validate an ``[options.trajectory]`` table.

    Raises
    ------
    ConfigError
        Not a table, an unknown key (naming the closest valid key) or a bad value.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [options.trajectory] must be a table, found {table!r}")
    try:
        return TrajectoryOptions.model_validate(table)
    except ValidationError as exc:
        problems = _problems(exc, TrajectoryOptions, ("options", "trajectory"))
        raise ConfigError(f"{source}: {problems}") from None


class ProjectConfig(_Model):
    """The content of ``project.toml`` (see the module docstring)."""

    version: Literal[1] = 1
    name: str = ""
    gps_week: int = Field(ge=0)
    leap_seconds: int = Field(18, ge=0)
    crs: CrsConfig = Field(default_factory=CrsConfig)
    raw: RawFiles = Field(default_factory=RawFiles)
    sensors: Sensors = Field(default_factory=Sensors)
    calibration: CalibrationSource = Field(default_factory=CalibrationSource)
    options: dict[str, Any] = Field(default_factory=dict)
    reference: ReferenceFiles | None = None
    simulation: SimulationInfo | None = None

    @model_validator(mode="after")
    def _check_options(self) -> ProjectConfig:
        """Validate every ``[options.<stage>]`` table against its model (ConfigError if bad)."""
        problems = [p for name in self.options if (p := self._table_problem(name))]
        if problems:
            # not a ValueError: pydantic lets it through as it is
            raise ConfigError("project.toml: " + "; ".join(problems))
        return self

    def _table_problem(self, name: str) -> str:
        if name not in STAGE_OPTIONS:
            return (
                f"[options.{name}]: unknown table{_closest(name, STAGE_OPTIONS)}; expected one"
                f" of {', '.join(f'[options.{k}]' for k in STAGE_OPTIONS)}"
            )
        table = self.options[name]
        if not isinstance(table, dict):
            return f"[options.{name}] must be a table, found {table!r}"
        model = STAGE_OPTIONS[name]
        if model is not None:
            try:
                model.model_validate(table)
            except ValidationError as exc:
                return _problems(exc, model, ("options", name))
        return ""

    def trajectory_options(self) -> TrajectoryOptions:
        """The validated ``[options.trajectory]`` table (defaults when absent)."""
        return trajectory_options(self.options.get("trajectory", {}))

    def stage_options(self, name: str) -> dict[str, Any]:
        """The validated ``[options.<name>]`` table as a dict, with its defaults filled.

        Keys whose absence means "the next source" (e.g. ``latency_s``) are absent when not
        set; ``[options.trajectory]`` is returned as written.

        Raises
        ------
        ConfigError
            ``name`` is not a stage table, or the table breaks its model (a copy made with
            ``model_copy(update=...)`` is not validated before).
        """
        if name not in STAGE_OPTIONS:
            raise ConfigError(
                f"project.toml: no [options.{name}] table{_closest(name, STAGE_OPTIONS)}"
            )
        if name in self.options and (problem := self._table_problem(name)):
            raise ConfigError(f"project.toml: {problem}")
        table = self.options.get(name, {})
        model = STAGE_OPTIONS[name]
        if model is None:
            return dict(table)
        return model.model_validate(table).model_dump(exclude_none=True)

    def resolve(
        self, relative: str, root: str | Path, *, key: str = "", confine: bool = False
    ) -> Path:
        """A path of the file resolved against the project folder ``root``.

        With ``confine`` the path, symlinks resolved, must lie inside ``root`` (``key``, the
        ``project.toml`` key naming it, goes into the message).

        Raises
        ------
        ConfigError
            ``confine`` and the path resolves outside the project folder.
        """
        p = Path(relative)
        out = p if p.is_absolute() else Path(root) / p
        if confine:
            base = Path(root).resolve()
            if not out.resolve().is_relative_to(base):
                raise ConfigError(
                    f"project.toml {key or 'path'} = {relative!r} resolves to {out.resolve()},"
                    f" outside the project folder {base}; move the file into the project or"
                    " pass --allow-outside-paths"
                )
        return out


def number_option(
    opt: dict[str, Any],
    key: str,
    default: float | None = None,
    *,
    section: str,
    nonneg: bool = False,
) -> float:
    """A finite number of an ``[options.<section>]`` table (``default`` when absent).

    Raises
    ------
    ConfigError
        Absent without a default, not a finite number (booleans refused), negative when
        ``nonneg``.
    """
    if key not in opt and default is None:
        raise ConfigError(f"project.toml: [options.{section}] {key} is missing")
    v = opt.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise ConfigError(
            f"project.toml: [options.{section}] {key} must be a finite number, found {v!r}"
        )
    if nonneg and v < 0:
        raise ConfigError(f"project.toml: [options.{section}] {key} must be >= 0, found {v!r}")
    return float(v)


def _drop_none(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_drop_none(v) for v in d]
    return d


def save_project(cfg: ProjectConfig, path: str | Path) -> Path:
    """Write ``cfg`` as TOML to ``path`` (a file, or a folder: then ``path/project.toml``)."""
    p = Path(path)
    if p.is_dir():
        p = p / PROJECT_FILE
    doc = _drop_none(cfg.model_dump(mode="python"))
    p.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return p


def load_project(path: str | Path) -> ProjectConfig:
    """Read and validate a project file (``path`` a file, or a folder holding ``project.toml``).

    Raises
    ------
    ConfigError
        Missing file, invalid TOML, or content that breaks the schema (each problem with its
        key path).
    """
    p = Path(path)
    if p.is_dir():
        p = p / PROJECT_FILE
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such project file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot be read ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    try:
        return ProjectConfig.model_validate(doc)
    except ValidationError as exc:
        raise ConfigError(f"{p}: invalid project file: {_problems(exc, ProjectConfig)}") from None
    except ConfigError as exc:  # the [options.<stage>] tables
        msg = str(exc).removeprefix("project.toml: ")
        raise ConfigError(f"{p}: invalid project file: {msg}") from None
