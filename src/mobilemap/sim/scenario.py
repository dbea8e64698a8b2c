"""Scenario configurations of the simulator: what is surveyed, how, and with which set-up.

Three scenarios reproduce the thesis' field work:

- ``boulevard``: the hand-pushed cart of case studies 1 and 2 (chapter 10.1-10.2), 0.5-0.7 m/s
  along a street of facades 15-25 m away with set-back facades at 40-60 m, GNSS outages under
  tree canopies and arcades, the scanner looking to the right of the track.
- ``trailer``: case study 3 (10.3), a trailer towed at about 12 km/h (3.3 m/s) on straight and
  curved stretches, without the high-sensitivity receiver in the thesis (kept here, it is cheap).
- ``calibration``: the static set-up of 7.4: targets with known coordinates seen from one
  station, static GNSS and several static AHRS runs.

A scenario is plain data (frozen dataclasses); :func:`get_scenario` returns one by name, and
``dataclasses.replace`` derives variants. Angles are in degrees here because these are user-facing
settings (named ``*_deg``); every consumer converts them once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from mobilemap.errors import ConfigError

__all__ = [
    "CalibrationTruth",
    "CameraConfig",
    "ClockConfig",
    "MotionConfig",
    "ReferenceConfig",
    "Scenario",
    "ScannerConfig",
    "SceneConfig",
    "SCENARIO_NAMES",
    "get_scenario",
]


@dataclass(frozen=True, kw_only=True)
class MotionConfig:
    """How the platform moves (see :func:`mobilemap.sim.platform.build_motion`).

    The track is a sequence of straight stretches joined by smooth curves (heading changes with a
    quintic profile so that curvature, hence acceleration, is continuous). Speed rises and falls
    with quintic ramps between static periods at both ends.
    """

    #: Static alignment period at the start and at the end, s (thesis 7.2: "a few minutes").
    static_start_s: float = 60.0
    static_end_s: float = 60.0
    #: Mean cruising speed, m/s, and the amplitude of its slow variations, m/s.
    speed_mps: float = 0.6
    speed_variation_mps: float = 0.08
    #: Duration of the speed ramps, s.
    ramp_s: float = 5.0
    #: Length range of straight stretches, m, and heading change range of curves, deg.
    straight_length_m: tuple[float, float] = (80.0, 160.0)
    curve_angle_deg: tuple[float, float] = (15.0, 40.0)
    #: Curve radius, m.
    curve_radius_m: float = 25.0
    #: Initial heading of the track, deg from north.
    heading0_deg: float = 20.0
    #: Road profile: longitudinal grade amplitude (fraction), crossfall (fraction).
    grade: float = 0.015
    crossfall: float = 0.02
    #: Vibration while moving: roll/pitch/yaw amplitude, deg, frequency band, Hz.
    vibration_deg: tuple[float, float, float] = (0.25, 0.2, 0.1)
    vibration_hz: tuple[float, float] = (1.0, 4.0)
    #: Height of the navigation centre above the road, m.
    nav_height_m: float = 1.2


@dataclass(frozen=True, kw_only=True)
class ScannerConfig:
    """The Trimble GX driven kinematically (thesis 7.1, 7.2, 7.5.2, 8.2).

    Reconciling the thesis figures: "about 2000 shots/s" and "3-4 profiles/s" give 500-670 shots
    per column. The default is a 60 deg vertical window at 0.1 deg (600 shots per column, 3.33
    columns/s at 2000 shots/s); the thesis' 0.05 deg step with the full 60 deg field would give
    1200 shots per column and 1.67 columns/s, and 0.05 deg over a 30 deg useful window gives
    600 shots again. All three are this config with other values.
    """

    shot_rate_hz: float = 2000.0
    #: Vertical window: lowest and highest vertical angle (above the scanner horizontal), deg.
    v_min_deg: float = -20.0
    v_max_deg: float = 40.0
    v_step_deg: float = 0.1
    #: Horizontal rotation between successive columns, deg (sign: direction of rotation).
    h_step_deg: float = -0.005
    #: Horizontal angle of the first column, deg (-90: to the right of the body, see platform).
    h_start_deg: float = -90.0
    #: Time of the horizontal rotation between two columns, s (None: one shot period, the
    #: assumption of thesis 7.5.2).
    turn_time_s: float | None = None
    #: Range noise: sd = floor + (at_100 - floor) * (range / 100 m) ** exponent, i.e. a + b * range
    #: for exponent 1 (2 mm + 0.1 mm/m: 12 mm at 100 m, thesis 7.1).
    range_noise_m_at_100: float = 0.012
    range_noise_exponent: float = 1.0
    range_noise_floor_m: float = 0.002
    #: Angular noise of the recorded angles, rad (one sigma).
    angle_noise_rad: float = 1.2e-5
    max_range_m: float = 200.0
    #: Random pauses between column pairs (7.5.2): expected count per hour, duration range, s.
    pauses_per_hour: float = 30.0
    pause_s: tuple[float, float] = (0.5, 5.0)
    #: Delay between the last shot of a pair and its PSH announcement, s (7.5.2: 0.01-0.02 s):
    #: a constant drawn once per survey in this range plus a per-file jitter.
    latency_s: tuple[float, float] = (0.01, 0.02)
    latency_jitter_s: float = 0.0005
    #: FTP-DATA transfer rate on the link, bytes/s.
    link_rate_bytes_per_s: float = 2.0e6
    #: Scanning starts this long before the platform moves and ends this long after it stops, s.
    lead_s: float = 10.0
    trail_s: float = 10.0


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """Street geometry (see :mod:`mobilemap.sim.scene`)."""

    #: Distance of the near facades from the track, m (case studies 1-2: 14-25 m).
    facade_distance_m: tuple[float, float] = (15.0, 25.0)
    #: Distance of set-back facades, m (case study 1: 40-60 m), and the fraction of blocks set back.
    setback_distance_m: tuple[float, float] = (40.0, 60.0)
    setback_fraction: float = 0.25
    #: Facade height range, m, and block length range, m.
    facade_height_m: tuple[float, float] = (10.0, 22.0)
    block_length_m: tuple[float, float] = (12.0, 35.0)
    #: Distance of the left-hand facades (the other side of the street), m.
    left_distance_m: tuple[float, float] = (12.0, 18.0)
    #: Sidewalk width, m, and curb height, m; the track runs this far from the curb, m.
    sidewalk_width_m: float = 4.0
    curb_height_m: float = 0.14
    curb_offset_m: float = 2.0
    #: Trees along the curb: spacing, m, crown radius, m, porosity (return probability per metre).
    tree_spacing_m: float = 9.0
    tree_fraction: float = 0.6
    tree_crown_radius_m: float = 2.5
    tree_density_per_m: float = 0.5
    #: Sky-masking zones (tree canopies over the street, arcades): count per km and length, m.
    canopy_per_km: float = 6.0
    canopy_length_m: tuple[float, float] = (8.0, 45.0)


@dataclass(frozen=True, kw_only=True)
class ClockConfig:
    """The laptop clock (see :mod:`mobilemap.sim.clocks`)."""

    #: Laptop clock minus true UTC at the start, s: a whole number of hours (time zone set wrong)
    #: plus seconds drawn uniformly in offset_s_range.
    offset_hours: int = 1
    offset_s_range: tuple[float, float] = (-40.0, 40.0)
    #: Drift range, ppm (drawn uniformly, sign random).
    drift_ppm_range: tuple[float, float] = (10.0, 60.0)
    #: Timestamping jitter of the capture, s (one sigma, before microsecond quantisation).
    jitter_s: float = 20e-6
    #: AHRS serial link: baud rate (10 bits per byte) and the logger's extra delay, s.
    ahrs_baud: int = 38400
    ahrs_delay_s: float = 0.002
    #: RTK receiver's NMEA link logged by the laptop (``raw/rtk_arrival.csv``): the receiver
    #: sends an epoch's sentences this long after the epoch (drawn uniformly once per survey, s)
    #: plus a one-sided jitter per epoch (exponential of this mean, s); each byte takes 10 bits
    #: at ``rtk_baud``; the logger adds ``rtk_delay_s`` and the AHRS logger's jitter.
    rtk_output_delay_s_range: tuple[float, float] = (0.020, 0.060)
    rtk_output_jitter_s: float = 0.002
    rtk_baud: int = 115200
    rtk_delay_s: float = 0.002


@dataclass(frozen=True, kw_only=True)
class CalibrationTruth:
    """True calibration of the platform (drawn around these nominal values, 7.4).

    The GX's scanner frame has z up (vertical angle above the horizontal) while the body z axis
    points down, so the nominal mounting is a half turn about x: ``omega = 180 deg``. The
    misalignment drawn on top is a few tenths of a degree per angle.
    """

    boresight_nominal_deg: tuple[float, float, float] = (180.0, 0.0, 0.0)
    boresight_misalign_sd_deg: float = 0.3
    lever_arm_nominal_m: tuple[float, float, float] = (0.35, 0.2, -0.6)
    lever_arm_sd_m: float = 0.05
    antenna_lever_arm_nominal_m: tuple[float, float, float] = (-0.2, 0.0, -1.1)
    #: Uncertainties written with the truth (what a good calibration would report).
    sd_boresight_deg: float = 0.01
    sd_lever_arm_m: float = 0.001


@dataclass(frozen=True, kw_only=True)
class CameraConfig:
    """The camera (thesis 11.1): a Canon EOS 5D with a 28 mm lens (see :mod:`mobilemap.sim.camera`).

    Images are rendered at the full sensor resolution divided by ``reduction`` (8: 546 x 364
    pixels; the thesis used 2496 x 1664, ``reduction`` 1.75 is not an integer, use 2 for a
    close size). The nominal mounting looks to the right of the body (like the scanner),
    tilted up by 15 deg: ``R_c^b = Rx(75 deg) Rz(180 deg)`` (eq. 7.5 convention, camera frame of
    eq. 11.4), with a drawn misalignment of a few tenths of a degree.
    """

    model: str = "Canon EOS 5D, 28 mm"
    sensor_width_mm: float = 35.8
    sensor_height_mm: float = 23.9
    full_width_px: int = 4368
    full_height_px: int = 2912
    reduction: int = 8
    focal_mm: float = 28.0
    #: Radial distortion of the true lens (k1 mm^-2, k2 mm^-4: about -1 % at the corners).
    k1_per_mm2: float = -3.0e-5
    k2_per_mm4: float = 2.0e-8
    #: True principal point offset from the image centre, one sigma per axis, mm.
    principal_point_sd_mm: float = 0.05
    #: Error of the "known" interior orientation: focal and principal point (mm, one sigma) and
    #: relative error of k1, k2.
    io_error_sd_mm: float = 0.01
    distortion_rel_error: float = 0.05
    #: A photo every interval_s while the platform moves, s.
    interval_s: float = 5.0
    #: Delay from the exposure to the file's creation time, s (11.2: none measurable).
    file_delay_s: float = 0.0
    boresight_nominal_deg: tuple[float, float, float] = (75.0, 0.0, 180.0)
    misalign_sd_deg: float = 0.3
    lever_arm_nominal_m: tuple[float, float, float] = (0.30, 0.25, -0.80)
    lever_arm_sd_m: float = 0.05
    #: Uncertainties written with the truth.
    sd_boresight_deg: float = 0.01
    sd_lever_arm_m: float = 0.001


@dataclass(frozen=True, kw_only=True)
class ReferenceConfig:
    """Reference data for assessment (thesis 9.2, 10.1.3, 10.2.2; :mod:`mobilemap.sim.reference`).

    - Static TLS cloud of the facades (10.2.2: "precision a priori of the order of a
      centimetre"): the facade, gable, balcony, roof, arcade, curb and trunk surfaces near the
      travelled track sampled on a grid of ``tls_spacing_m``, kept where a station on the street
      (every ``tls_station_spacing_m``, ``tls_station_height_m`` above the road) sees them,
      Gaussian noise ``tls_sd_m`` per axis.
    - Airborne lidar (10.1.3: about 1.3 pts/m^2): first returns of near-vertical rays (off-nadir
      up to ``als_half_angle_deg``) at random positions over the track's surroundings (within
      ``als_margin_m`` of the travelled track); noise ``als_sd_z_m`` vertical and ``als_sd_xy_m``
      horizontal. Typical ALS noise is 3-15 cm vertical; 5 cm keeps a plane fit on a roof
      near the thesis' 1.9-3.1 cm residuals (table 10.1) while staying clearly noisier than
      the TLS.
    - Building footprints (9.2.1: a 1/1000 CAD plan): one polygon per building, each vertex
      displaced by ``plan_sd_m`` per axis.
    """

    tls_spacing_m: float = 0.10
    tls_sd_m: float = 0.01
    tls_station_spacing_m: float = 15.0
    tls_station_height_m: float = 1.8
    tls_max_range_m: float = 80.0
    als_density_per_m2: float = 1.3
    als_sd_z_m: float = 0.05
    als_sd_xy_m: float = 0.03
    als_altitude_m: float = 800.0
    als_half_angle_deg: float = 20.0
    als_margin_m: float = 50.0
    plan_sd_m: float = 0.02


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Everything that defines a simulated survey except the seed."""

    name: str
    kind: str  # "mobile" or "static"
    duration_s: float
    #: Origin of the local frame: Strasbourg, boulevard de la Victoire (thesis chapter 10).
    lat0_deg: float = 48.5800
    lon0_deg: float = 7.7650
    h0_m: float = 190.0
    #: Start of the survey: GPS week and time of week, s (2010: leap seconds 15).
    gps_week: int = 1580
    start_tow_s: float = 295200.0
    motion: MotionConfig = field(default_factory=MotionConfig)
    scanner: ScannerConfig = field(default_factory=ScannerConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    calibration: CalibrationTruth = field(default_factory=CalibrationTruth)
    #: The camera and the reference data (mobile scenarios; None: not simulated).
    camera: CameraConfig | None = field(default_factory=CameraConfig)
    reference: ReferenceConfig | None = field(default_factory=ReferenceConfig)
    #: Sensor rates, Hz.
    motion_rate_hz: float = 100.0
    rtk_rate_hz: float = 10.0
    hs_rate_hz: float = 4.0
    imu_rate_hz: float = 100.0
    ahrs_rate_hz: float = 20.0
    ahrs_packet: str = "A1"
    with_hs: bool = True
    #: Output CRS of the project (pyproj string); heights are ellipsoidal WGS84.
    output_crs: str = "EPSG:2154"
    #: Calibration scenario: number of targets, static AHRS runs.
    n_targets: int = 6
    n_ahrs_runs: int = 4
    target_noise_m: float = 0.002


def _boulevard() -> Scenario:
    return Scenario(name="boulevard", kind="mobile", duration_s=600.0)


def _trailer() -> Scenario:
    return Scenario(
        name="trailer",
        kind="mobile",
        duration_s=400.0,
        gps_week=2310,  # 2024 (leap seconds 18)
        start_tow_s=216000.0,
        motion=MotionConfig(
            static_start_s=60.0,
            static_end_s=60.0,
            speed_mps=3.3,
            speed_variation_mps=0.3,
            ramp_s=8.0,
            straight_length_m=(150.0, 300.0),
            curve_angle_deg=(30.0, 90.0),
            curve_radius_m=30.0,
            vibration_deg=(0.4, 0.3, 0.15),
            vibration_hz=(2.0, 8.0),
            nav_height_m=1.0,
        ),
        scanner=ScannerConfig(h_step_deg=-0.002, pauses_per_hour=20.0),
        scene=SceneConfig(canopy_per_km=3.0, canopy_length_m=(30.0, 200.0)),
        with_hs=False,
        output_crs="EPSG:2154",
    )


def _calibration() -> Scenario:
    return Scenario(
        name="calibration",
        kind="static",
        duration_s=600.0,
        motion=MotionConfig(static_start_s=600.0, static_end_s=0.0, speed_mps=0.0),
    )


_FACTORIES = {"boulevard": _boulevard, "trailer": _trailer, "calibration": _calibration}
SCENARIO_NAMES: tuple[str, ...] = tuple(_FACTORIES)


def get_scenario(name: str, *, duration_s: float | None = None) -> Scenario:
    """The scenario called ``name`` ("boulevard", "trailer" or "calibration").

    Parameters
    ----------
    name : str
    duration_s : float, optional
        Total duration, s, static periods included. For mobile scenarios the static periods are
        shortened (to at most a quarter of the duration each) when the duration is short.

    Raises
    ------
    ConfigError
        Unknown name or a duration too short for the scenario.
    """
    try:
        sc = _FACTORIES[name]()
    except KeyError:
        raise ConfigError(
            f"unknown scenario {name!r}, expected one of {', '.join(SCENARIO_NAMES)}"
        ) from None
    if duration_s is None:
        return sc
    duration_s = float(duration_s)
    if sc.kind == "static":
        if duration_s < 20.0:
            raise ConfigError(f"scenario {name}: duration {duration_s} s, expected >= 20 s")
        return replace(
            sc, duration_s=duration_s, motion=replace(sc.motion, static_start_s=duration_s)
        )
    m = sc.motion
    static = min(m.static_start_s, duration_s / 4.0)
    if duration_s - 2.0 * static < 2.0 * m.ramp_s + 5.0:
        raise ConfigError(
            f"scenario {name}: duration {duration_s} s leaves no time to move; expected at least"
            f" {2.0 * m.ramp_s + 5.0 + 2.0 * static:.0f} s"
        )
    sc_lead = min(sc.scanner.lead_s, static / 2.0)
    return replace(
        sc,
        duration_s=duration_s,
        motion=replace(m, static_start_s=static, static_end_s=static),
        scanner=replace(sc.scanner, lead_s=sc_lead, trail_s=sc_lead),
    )
