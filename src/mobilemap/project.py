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
    imu = "raw/imu.csv"             # optional IMU log replacing the A1 rates (trajectory stage)
    imu_tag = "raw/imu.csv.tag"     # its RTKLIB time tag
    imu_format = "rtklib-csv"       # or "csv" with [options.trajectory] imu_columns = {...}
                                    # its axes -> body: [options.trajectory] imu_to_body_rpy_deg

    [raw.latency_bench]             # optional: the scanner latency bench of thesis 7.5.4
    scanner = "raw/latency/scanner.pcap"    # capture of a static window scan
    ahrs = "raw/latency/ahrs.bin"           # AHRS fixed on the scanner head's front face
    ahrs_arrival = "raw/latency/ahrs_arrival.csv"

    [sensors.rtk]   model = "Leica TP1200", format = "nmea", rate_hz = 10.0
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

    [options]                       # free table for the pipeline's stage options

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

import math
import tomllib
from pathlib import Path
from typing import Any, Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mobilemap.errors import ConfigError

__all__ = [
    "AhrsSensor",
    "CalibrationSource",
    "CameraSensor",
    "CrsConfig",
    "GnssSensor",
    "LatencyBenchFiles",
    "ProjectConfig",
    "RawFiles",
    "ReferenceFiles",
    "ScannerSensor",
    "Sensors",
    "SimulationInfo",
    "load_project",
    "number_option",
    "save_project",
]

PROJECT_FILE = "project.toml"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CrsConfig(_Model):
    """Output coordinate system: ``output`` any CRS string pyproj accepts."""

    output: str = "EPSG:2154"
    height: Literal["ellipsoidal", "orthometric"] = "ellipsoidal"

    @field_validator("output")
    @classmethod
    def _known_crs(cls, v: str) -> str:
        import pyproj

        try:
            pyproj.CRS.from_user_input(v)
        except pyproj.exceptions.CRSError as exc:
            raise ValueError(f"CRS {v!r} unknown to pyproj ({exc})") from None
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
    #: IMU log used by the trajectory stage instead of the A1 rates (any IMU): an RTKLIB
    #: ``str2str`` IMU CSV with its ``.tag`` (``imu_format = "rtklib-csv"``) or a generic table
    #: read with the column map of ``[options.trajectory] imu_columns`` (``"csv"``)
    imu: str | None = None
    imu_tag: str | None = None
    imu_format: Literal["rtklib-csv", "csv"] | None = None  # None: "rtklib-csv"
    latency_bench: LatencyBenchFiles | None = None


class GnssSensor(_Model):
    model: str = ""
    format: Literal["nmea", "ubx", "rtklib", "csv"] = "nmea"
    rate_hz: float = Field(10.0, gt=0)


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

    def stage_options(self, name: str) -> dict[str, Any]:
        """The ``[options.<name>]`` table (empty when absent).

        Raises
        ------
        ConfigError
            The entry is not a table.
        """
        opt = self.options.get(name, {})
        if not isinstance(opt, dict):
            raise ConfigError(f"project.toml: [options.{name}] must be a table, found {opt!r}")
        return opt

    def resolve(self, relative: str, root: str | Path) -> Path:
        """A path of the file resolved against the project folder ``root``."""
        p = Path(relative)
        return p if p.is_absolute() else Path(root) / p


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
        problems = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or '(top)'}: {e['msg']}" for e in exc.errors()
        )
        raise ConfigError(f"{p}: invalid project file: {problems}") from None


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
        problems = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or '(top)'}: {e['msg']}" for e in exc.errors()
        )
        raise ConfigError(f"project.toml: [options.trajectory.polynomial] {problems}") from None
