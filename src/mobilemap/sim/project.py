"""Simulate a whole survey folder: ``project.toml``, ``raw/`` logs and ``truth/``.

:func:`simulate_project` draws the scene, the motion, every sensor and the laptop clock from one
seed (one child generator per component, so adding a component does not change the others), and
writes the folder of DESIGN.md section 7. The same seed gives the same bytes in every file.

Files written (mobile scenarios ``boulevard`` and ``trailer``)::

    project.toml                 see mobilemap.project
    raw/rtk.nmea                 RTK receiver: GGA, GST, VTG, ZDA (talker GP), 10 Hz
    raw/hs.ubx                   high-sensitivity receiver: NAV-POSLLH, NAV-VELNED, NAV-STATUS, 4 Hz
                                 (boulevard only: the trailer survey had none, 10.3)
    raw/ahrs.bin                 AHRS440 packets (A1), 20 Hz, GPS time of week inside
    raw/ahrs_arrival.csv         packet_index, byte_offset, t_pc_s: laptop-clock arrival of each
                                 packet (Unix seconds, microseconds)
    raw/rtk_arrival.csv          sentence_index, byte_offset, t_pc_s: laptop-clock arrival of
                                 each sentence of raw/rtk.nmea (mobilemap.sim.nmea_link)
    raw/scanner.pcap             the scanner link: login, one PSH announcing every .bin file and
                                 its FTP-DATA transfer, laptop-clock timestamps
    truth/trajectory.csv         true navigation-centre trajectory at the motion rate (100 Hz)
    truth/trajectory.npz         the same, full precision (mobilemap.records.Motion.save)
    truth/calibration.toml       true boresight, lever arms, scanner latency
    truth/shots.csv.gz           shot_id, t_gps_s, x, y, z, is_zero: every shot, zero shots
                                 included, x y z in the output CRS (easting, northing, ellipsoidal
                                 height), written "nan" for zero shots (is_zero = 1);
                                 surface_id (scene rectangle hit, -1 for none, the ground plane
                                 or a sphere), surface_class (material name, "none" for no hit)
    truth/shots_scanner.npz      per shot: shot_id, t_gps_s, column_id, file_index, true
                                 h/v angle, range, xyz (scanner frame), recorded h/v/range/xyz as
                                 in the file, material id, hit_ned_m (scene frame)
    truth/clocks.toml            laptop clock (offset, drift), AHRS and RTK link delays, scanner
                                 latency per file, pauses, announcement times
    truth/sky.npz                t_gps_s, masked, masked_hs per motion sample
    truth/scene.npz              the scene's rectangles, spheres and mask zones (for plots)
    raw/photos/IMG_0001.png ...  photos every CameraConfig.interval_s while moving
                                 (mobilemap.sim.camera), raw/photos/times.csv: file, t_pc_s
                                 (laptop-clock file time, truncated to the ms)
    raw/camera.toml              the "known" interior orientation (with small errors)
    truth/camera.toml            the true interior orientation
    truth/photos.csv             file, t_gps_s, projection centre (output CRS and geodetic),
                                 attitude R_c^n (omega/phi/kappa and its 9 elements)
    reference/tls.laz            static TLS cloud of the facades (mobilemap.sim.reference)
    reference/als.laz            airborne-lidar cloud of the roofs and ground
    reference/plan.geojson       building footprints (GeoJSON Polygons in the output CRS)
    reference/plan.dxf           the same as R12 DXF

The true camera boresight and lever arm are in truth/calibration.toml's [camera_boresight]
and [camera_lever_arm]. The camera and the reference data are drawn from their own streams, so
the other files do not depend on whether they are simulated (``Scenario.camera`` and
``Scenario.reference`` set to None switch them off).

Calibration scenario: ``raw/rtk.nmea``, ``raw/hs.ubx``, ``raw/ahrs_static_NN.bin`` (one per
static AHRS run, the AHRS re-initialised between runs as in 7.4), ``raw/targets.csv``
(target_id, x_s_m, y_s_m, z_s_m: noisy scanner-frame observation; x_m, y_m, z_m: known
coordinates in the output CRS), ``raw/static_scan.bin`` (a GX window scan during the last AHRS
run, for table 7.3: :mod:`mobilemap.sim.static_scan`), ``raw/latency/`` (the latency bench of
7.5.4: :mod:`mobilemap.sim.latency_bench`), ``truth/calibration.toml`` (its scanner latency is
the bench's), ``truth/trajectory.csv`` and ``.npz``, ``truth/clocks.toml``,
``truth/latency_bench.toml``; with the camera (``Scenario.camera``), ``raw/camera.toml`` and
``truth/camera.toml`` as above and ``raw/photo_targets.csv`` (photo, target_id, x_m, y_m, z_m:
known coordinates of the photo targets in the output CRS; col_px, row_px: their image
positions measured in the photo, :func:`mobilemap.sim.project_static._photo_targets`), the true
camera mounting in ``truth/calibration.toml``. The project carries what a surveyor would have
measured: the antenna and scanner lever arms by tacheometer (truth + 1 mm) and the declared
logger delay.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from mobilemap import frames
from mobilemap.records import Calibration
from mobilemap.sim.clocks import draw_clock
from mobilemap.sim.platform import build_motion, make_track, t0_gps_s

# the writers' pieces live in project_common, project_mobile and project_static (import them
# from there: nothing is re-exported here)
from mobilemap.sim.project_common import ProgressFn, SimSummary
from mobilemap.sim.project_mobile import _simulate_mobile
from mobilemap.sim.project_static import _simulate_static
from mobilemap.sim.scenario import Scenario, get_scenario
from mobilemap.sim.scene import build_scene

__all__ = ["draw_calibration", "simulate_project"]

#: Component names, in the order their generators are spawned (append only: never reorder).
_STREAMS = (
    "track",
    "motion",
    "scene",
    "calibration",
    "clock",
    "scanner",
    "rtk",
    "hs",
    "imu",
    "ahrs",
    "arrival",
    "capture",
    "targets",
    "camera",
    "reference",
    "survey_calibration",
)


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence(seed).spawn(len(_STREAMS))
    return {name: np.random.default_rng(c) for name, c in zip(_STREAMS, children, strict=True)}


def draw_calibration(scenario: Scenario, rng: np.random.Generator) -> Calibration:
    """The true calibration: nominal mounting plus a drawn misalignment (a few tenths of a deg)."""
    c = scenario.calibration
    bore = np.deg2rad(
        np.asarray(c.boresight_nominal_deg) + rng.normal(0, c.boresight_misalign_sd_deg, 3)
    )
    lever = np.asarray(c.lever_arm_nominal_m) + rng.normal(0.0, c.lever_arm_sd_m, 3)
    ant = np.asarray(c.antenna_lever_arm_nominal_m) + rng.normal(0.0, 0.02, 3)
    sd_b = np.deg2rad(c.sd_boresight_deg)
    return Calibration(
        boresight_rad=tuple(frames.wrap_angle(bore)),
        sd_boresight_rad=(sd_b, sd_b, sd_b),
        lever_arm_m=tuple(lever),
        sd_lever_arm_m=(c.sd_lever_arm_m,) * 3,
        antenna_lever_arm_m=tuple(ant),
        sd_antenna_lever_arm_m=(c.sd_lever_arm_m,) * 3,
        scanner_latency_s=float(np.mean(scenario.scanner.latency_s)),
        sd_scanner_latency_s=0.0,
    )


def simulate_project(
    out_dir: str | Path,
    scenario: str = "boulevard",
    seed: int = 0,
    duration_s: float | None = None,
    plot: bool = False,
    progress: ProgressFn | None = None,
    camera: bool = True,
    reference: bool = True,
) -> SimSummary:
    """Simulate a survey and write its project folder.

    Parameters
    ----------
    out_dir : path
        Folder to create or fill (existing files of the same names are overwritten).
    scenario : {"boulevard", "trailer", "calibration"}
    seed : int
        Everything is drawn from ``numpy.random.SeedSequence(seed)``.
    duration_s : float, optional
        Total duration, static periods included (default: the scenario's).
    plot : bool
        Also write ``truth/overview.png`` (:func:`mobilemap.sim.plot.plot_simulation`).
    progress : callable(stage: str, fraction: float), optional
        Called as the simulation advances (for a progress bar).
    camera, reference : bool
        Simulate the photos and the reference data (TLS, ALS, plan); switching them off only
        drops those files (every other file keeps its bytes).

    Returns
    -------
    SimSummary

    Raises
    ------
    ConfigError
        Unknown scenario or a duration the scenario cannot hold.
    """
    sc = get_scenario(scenario, duration_s=duration_s)
    if not camera:
        sc = dataclasses.replace(sc, camera=None)
    if not reference:
        sc = dataclasses.replace(sc, reference=None)
    out = Path(out_dir)
    (out / "raw").mkdir(parents=True, exist_ok=True)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    rng = _rngs(int(seed))

    def step(name: str, frac: float) -> None:
        if progress is not None:
            progress(name, frac)

    step("motion", 0.0)
    track = make_track(sc, rng["track"])
    motion = build_motion(sc, rng["motion"], track=track)
    scene = build_scene(sc, track, rng["scene"])
    cal = draw_calibration(sc, rng["calibration"])
    if sc.camera is not None:
        from mobilemap.sim.camera import draw_camera_calibration

        # the camera's stream: one child for its mounting, one for the photos
        r_cam_cal, r_cam = rng["camera"].spawn(2)
        cal = draw_camera_calibration(cal, sc.camera, r_cam_cal)
        rng["camera"] = r_cam
    clock = draw_clock(sc.clock, t0_gps_s(sc), rng["clock"])
    if sc.kind == "static":
        summary = _simulate_static(out, sc, seed, motion, scene, cal, clock, rng, step)
    else:
        summary = _simulate_mobile(out, sc, seed, motion, scene, cal, clock, rng, step)
    if plot:
        from mobilemap.sim.plot import plot_simulation

        png = out / "truth" / "overview.png"
        plot_simulation(out, png)
        summary.files["plot"] = png
    step("done", 1.0)
    return summary
