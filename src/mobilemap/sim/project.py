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
    truth/trajectory.npz         the same, full precision (mobilemap.sim.motion.Motion.save)
    truth/calibration.toml       true boresight, lever arms, scanner latency
    truth/shots.csv.gz           shot_id, t_gps_s, x, y, z, is_zero: every shot, zero shots
                                 included, x y z in the output CRS (easting, northing, ellipsoidal
                                 height), written "nan" for zero shots (is_zero = 1)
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
``truth/latency_bench.toml``. The project carries what a surveyor would have measured: the
antenna and scanner lever arms by tacheometer (truth + 1 mm) and the declared logger delay.
"""

from __future__ import annotations

import dataclasses
import gzip
import io
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from mobilemap import frames
from mobilemap.errors import ConfigError
from mobilemap.records import Calibration, ScanShots
from mobilemap.sim.clocks import LaptopClock, draw_clock, quantise_us
from mobilemap.sim.motion import Motion
from mobilemap.sim.platform import build_motion, make_track, t0_gps_s
from mobilemap.sim.scanner import ScanFile, ScanSim, simulate_scanner
from mobilemap.sim.scenario import Scenario, get_scenario
from mobilemap.sim.scene import Scene, build_scene

__all__ = ["SimSummary", "draw_calibration", "simulate_project", "to_output_crs"]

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

ProgressFn = Callable[[str, float], None]


@dataclass(frozen=True)
class SimSummary:
    """What :func:`simulate_project` wrote.

    Attributes
    ----------
    out_dir : Path
    scenario, seed, duration_s : the inputs (duration as simulated).
    files : dict role -> Path of every file written (roles as in the module docstring: "project",
        "rtk", "hs", "ahrs", "ahrs_arrival", "scanner", "targets", "truth_trajectory", ...).
    counts : dict name -> int (shots, zero_shots, scan_files, pauses, rtk_fixes, hs_fixes,
        ahrs_packets, targets, masked_samples).
    outages_s : (K, 2) GPS start and end of the spans where the sky is masked.
    """

    out_dir: Path
    scenario: str
    seed: int
    duration_s: float
    files: dict[str, Path] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    outages_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (paths as strings relative to ``out_dir``)."""
        return {
            "out_dir": str(self.out_dir),
            "scenario": self.scenario,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "files": {k: str(v.relative_to(self.out_dir)) for k, v in self.files.items()},
            "counts": dict(self.counts),
            "outages_s": self.outages_s.tolist(),
        }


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


#: One-sigma error of the scanner latency measured on the bench (7.5.4), s.
SD_LATENCY_S = 0.001
#: One-sigma error of the AHRS logger delay the project declares, s.
SD_LOGGER_DELAY_S = 0.0005


def survey_calibration(
    truth: Calibration, latency_base_s: float, rng: np.random.Generator
) -> Calibration:
    """The calibration the surveyor brings to the survey: the truth plus errors at its sigmas.

    A real survey uses the calibration of a previous campaign (7.4), whose errors are those its
    sigmas state; drawing them here keeps the pipeline honest (it never sees the truth).
    """
    sd_b = np.asarray(truth.sd_boresight_rad)
    sd_l = np.asarray(truth.sd_lever_arm_m)
    sd_a = np.asarray(truth.sd_antenna_lever_arm_m)
    return Calibration(
        boresight_rad=tuple(np.asarray(truth.boresight_rad) + rng.normal(0.0, 1.0, 3) * sd_b),
        sd_boresight_rad=truth.sd_boresight_rad,
        lever_arm_m=tuple(np.asarray(truth.lever_arm_m) + rng.normal(0.0, 1.0, 3) * sd_l),
        sd_lever_arm_m=truth.sd_lever_arm_m,
        antenna_lever_arm_m=tuple(
            np.asarray(truth.antenna_lever_arm_m) + rng.normal(0.0, 1.0, 3) * sd_a
        ),
        sd_antenna_lever_arm_m=truth.sd_antenna_lever_arm_m,
        scanner_latency_s=float(latency_base_s + rng.normal(0.0, SD_LATENCY_S)),
        sd_scanner_latency_s=SD_LATENCY_S,
        camera_boresight_rad=truth.camera_boresight_rad,
        sd_camera_boresight_rad=truth.sd_camera_boresight_rad,
        camera_lever_arm_m=truth.camera_lever_arm_m,
        sd_camera_lever_arm_m=truth.sd_camera_lever_arm_m,
    )


def _stage_options(sc: Scenario) -> dict[str, Any]:
    """What the instruments' data sheets tell the pipeline: the simulated error models."""
    s = sc.scanner
    per_m = (s.range_noise_m_at_100 - s.range_noise_floor_m) / 100.0
    return {
        "sync": {
            "ahrs_logger_delay_s": sc.clock.ahrs_delay_s,
            "sd_ahrs_logger_delay_s": SD_LOGGER_DELAY_S,
        },
        "georeference": {
            "range_sd_const_m": s.range_noise_floor_m,
            "range_sd_per_m": per_m,
            "h_angle_sd_rad": s.angle_noise_rad,
            "v_angle_sd_rad": s.angle_noise_rad,
        },
    }


def to_output_crs(
    crs: str, lat_rad: np.ndarray, lon_rad: np.ndarray, h_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic WGS84 to the output CRS: (x, y, z), z the ellipsoidal height."""
    import pyproj

    tr = pyproj.Transformer.from_crs("EPSG:4979", crs, always_xy=True)
    x, y = tr.transform(np.rad2deg(lon_rad), np.rad2deg(lat_rad))
    return np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(h_m, dtype=float)


def _runs(mask: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, 2) start and end times of the runs of True in ``mask``."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    i0 = np.flatnonzero(d == 1)
    i1 = np.flatnonzero(d == -1) - 1
    return np.stack([t[i0], t[i1]], axis=-1).reshape(-1, 2)


def _sky(scene: Scene, motion: Motion, lever: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Masked (RTK) and masked_hs per motion sample, evaluated at 10 Hz at the antenna."""
    step = max(int(round(len(motion) / max((motion.t_gps_s[-1] - motion.t_gps_s[0]) * 10, 1))), 1)
    idx = np.arange(0, len(motion), step)
    r = frames.rpy2dcm(motion.rpy_rad[idx])
    ant = motion.pos_ned_m[idx] + r @ lever
    masked = scene.sky_masked(ant)
    hs = scene.arcade_overhead(ant)
    near = np.minimum(np.round(np.arange(len(motion)) / step).astype(int), idx.size - 1)
    return masked[near], hs[near]


def _trim_heap() -> None:
    """Give the heap's free memory back to the operating system (glibc only; else nothing).

    glibc keeps freed blocks of the heap (its mmap threshold grows after big numpy arrays are
    freed, so later arrays of that size land in the heap): without a trim between stages the
    resident size, hence the peak, holds every earlier stage's garbage.
    """
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _toml(path: Path, doc: dict[str, Any]) -> None:
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")


def _savez(path: Path, **arrays: np.ndarray) -> None:
    """Like ``numpy.savez_compressed`` but with fast deflate and fixed zip timestamps."""
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            a = np.ascontiguousarray(arr)
            with zf.open(info, "w", force_zip64=True) as f:
                # what np.lib.format.write_array writes, fed in 4 MB slices instead of its
                # 16 MB buffer plus a copy of it (the big truth arrays peak the memory)
                np.lib.format.write_array_header_1_0(f, np.lib.format.header_data_from_array_1_0(a))
                flat = a.reshape(-1).view(np.uint8) if a.size else np.zeros(0, np.uint8)
                for i in range(0, flat.size, 1 << 22):
                    f.write(flat[i : i + (1 << 22)].data)


def _gz_bytes(text: bytes) -> bytes:
    buf = io.BytesIO()
    # mtime=0 and no file name: identical bytes for identical content
    with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0, compresslevel=3) as gz:
        gz.write(text)
    return buf.getvalue()


def _fmt_cols(cols: list[tuple[str, np.ndarray]]) -> bytes:
    parts = []
    for fmt, c in cols:
        parts.append(np.char.mod(fmt, c))
    rows = parts[0]
    for p in parts[1:]:
        rows = np.char.add(np.char.add(rows, ","), p)
    return ("\n".join(rows.tolist()) + "\n").encode("ascii")


def _write_shots_csv(path: Path, scan: ScanSim, motion: Motion, crs: str) -> None:
    """truth/shots.csv.gz, streamed in blocks (bounded memory), byte-reproducible gzip."""
    zero = scan.is_zero
    n = len(scan)
    step = 20_000
    with (
        path.open("wb") as raw,
        gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0, compresslevel=3) as gz,
    ):
        gz.write(b"shot_id,t_gps_s,x,y,z,is_zero\n")
        for a in range(0, n, step):
            sl = slice(a, min(a + step, n))
            hit = scan.hit_ned_m[sl]
            lat, lon, h = frames.ned2geodetic(
                hit[:, 0], hit[:, 1], hit[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
            )
            x, y, z = to_output_crs(crs, lat, lon, h)
            gz.write(
                _fmt_cols(
                    [
                        ("%d", np.arange(sl.start, sl.stop)),
                        ("%.7f", scan.t_gps_s[sl]),
                        ("%.7f", x),
                        ("%.7f", y),
                        ("%.7f", z),
                        ("%d", zero[sl].astype(np.int8)),
                    ]
                )
            )


def _truth_trajectory(out: Path, motion: Motion) -> tuple[Path, Path]:
    from mobilemap.io.trajectory_csv import write_trajectory_csv

    traj = motion.to_trajectory()
    p_csv = out / "truth" / "trajectory.csv"
    write_trajectory_csv(p_csv, traj)
    p_npz = out / "truth" / "trajectory.npz"
    motion.save(p_npz)
    return p_csv, p_npz


def _write_arrival(
    path: Path,
    ahrs_bytes: bytes,
    t_gps: np.ndarray,
    clock: LaptopClock,
    scenario: Scenario,
    rng: np.random.Generator,
) -> np.ndarray:
    """raw/ahrs_arrival.csv; returns the laptop arrival times."""
    n = t_gps.size
    if n == 0:
        path.write_text("packet_index,byte_offset,t_pc_s\n", encoding="ascii")
        return np.zeros(0)
    size = len(ahrs_bytes) // n
    if size * n != len(ahrs_bytes):
        raise ConfigError(f"AHRS log of {len(ahrs_bytes)} bytes is not {n} equal packets")
    cc = scenario.clock
    wire = size * 10.0 / cc.ahrs_baud  # start + 8 data + stop bits per byte
    t_arr = t_gps + wire + cc.ahrs_delay_s + rng.exponential(0.0005, n)
    t_pc = clock.gps2pc(t_arr, rng)
    t_pc = np.maximum.accumulate(t_pc)  # a log is written in arrival order
    body = _fmt_cols([("%d", np.arange(n)), ("%d", np.arange(n) * size), ("%.6f", t_pc)])
    path.write_bytes(b"packet_index,byte_offset,t_pc_s\n" + body)
    return t_pc


@dataclass(frozen=True, eq=False)
class _ScanLink:
    """What the capture and clocks.toml need of a ScanSim (the big truth arrays dropped)."""

    recorded: ScanShots | None  # None once the capture is written
    files: list[ScanFile]
    col_start_gps_s: np.ndarray
    first_shot_gps_s: float
    latency_base_s: float
    shots_per_column: int
    pauses_gps_s: np.ndarray

    @classmethod
    def of(cls, scan: ScanSim) -> _ScanLink:
        return cls(
            recorded=scan.recorded,
            files=scan.files,
            col_start_gps_s=scan.t_gps_s[:: scan.shots_per_column].copy(),
            first_shot_gps_s=float(scan.t_gps_s[0]),
            latency_base_s=scan.latency_base_s,
            shots_per_column=scan.shots_per_column,
            pauses_gps_s=scan.pauses_gps_s,
        )


def _write_capture(
    path: Path,
    scan: _ScanLink,
    clock: LaptopClock,
    scenario: Scenario,
    rng: np.random.Generator,
    progress: ProgressFn | None,
) -> dict[str, Any]:
    """raw/scanner.pcap: login, then per file a PSH announcement and its FTP-DATA transfer."""
    from mobilemap.io.gx import write_gx
    from mobilemap.io.pcap import ScannerLinkWriter
    from mobilemap.timebase import gps2datetime

    cfg = scenario.scanner
    t_ann = np.array([f.t_announce_gps_s for f in scan.files])
    t_ann_pc = clock.gps2pc(t_ann, rng)
    # the transfer starts a few ms after the announcement (the laptop opens the data connection)
    t_xfer_pc = quantise_us(t_ann_pc + 0.002 + rng.exponential(0.001, t_ann.size))
    rec = scan.recorded
    if rec is None:
        raise ValueError("the recorded shots were already released")
    col_start = scan.col_start_gps_s
    link = ScannerLinkWriter(path, fmt="pcap", rng_seed=int(rng.integers(0, 2**31)))
    link.login(float(clock.gps2pc(np.array([scan.first_shot_gps_s - 2.0]))[0]))
    for j, f in enumerate(scan.files):
        sl = slice(f.first_shot, f.first_shot + f.n_shots)
        dts = [
            gps2datetime(float(t)).replace(microsecond=0, tzinfo=None)
            for t in col_start[2 * j : 2 * j + 2]
        ]
        data = write_gx(None, rec.select(sl), file_index=j, scan_datetime=dts)
        link.announce(float(t_ann_pc[j]), f.name)
        link.transfer(float(t_xfer_pc[j]), f.name, data, rate_bytes_per_s=cfg.link_rate_bytes_per_s)
        if progress is not None and j % 50 == 0:
            progress("scanner link", j / max(len(scan.files), 1))
    link.close(float(t_xfer_pc[-1]) + 1.0 if t_xfer_pc.size else 0.0)
    return {"t_announce_pc_s": t_ann_pc, "t_transfer_pc_s": t_xfer_pc}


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
    if sc.kind != "static" and sc.camera is not None:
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


def _sensors_gnss(
    sc: Scenario,
    motion: Motion,
    cal: Calibration,
    masked: np.ndarray,
    masked_hs: np.ndarray,
    rng: dict[str, np.random.Generator],
) -> tuple[Any, Any]:
    from mobilemap.sim.gnss import simulate_hs, simulate_rtk

    ant = np.asarray(cal.antenna_lever_arm_m)
    rtk = simulate_rtk(
        motion, rng["rtk"], rate_hz=sc.rtk_rate_hz, masked=masked, antenna_lever_arm_b_m=ant
    )
    hs = simulate_hs(
        motion, rng["hs"], rate_hz=sc.hs_rate_hz, masked_hs=masked_hs, antenna_lever_arm_b_m=ant
    )
    return rtk, hs


def _project_config(
    sc: Scenario,
    seed: int,
    raw: dict[str, Any],
    cal_path: str,
    n_v: int,
    reference: dict[str, str] | None = None,
    options: dict[str, Any] | None = None,
) -> Any:
    from mobilemap.project import (
        AhrsSensor,
        CalibrationSource,
        CameraSensor,
        CrsConfig,
        GnssSensor,
        ProjectConfig,
        RawFiles,
        ReferenceFiles,
        ScannerSensor,
        Sensors,
        SimulationInfo,
    )
    from mobilemap.timebase import leap_seconds_at

    t0 = t0_gps_s(sc)
    has = set(raw)
    sensors = Sensors(
        rtk=GnssSensor(model="Leica TP1200", format="nmea", rate_hz=sc.rtk_rate_hz),
        hs=GnssSensor(model="u-blox EVK-5", format="ubx", rate_hz=sc.hs_rate_hz)
        if "hs" in has
        else None,
        ahrs=AhrsSensor(
            packet="N1" if sc.ahrs_packet == "N1" else "A1",
            rate_hz=sc.ahrs_rate_hz,
            baud=sc.clock.ahrs_baud,
        ),
        scanner=ScannerSensor(
            shot_rate_hz=sc.scanner.shot_rate_hz,
            v_step_deg=sc.scanner.v_step_deg,
            h_step_deg=sc.scanner.h_step_deg,
            shots_per_column=n_v,
            columns_per_file=2,
        )
        if "scanner" in has
        else None,
        camera=CameraSensor(
            model=sc.camera.model,
            interval_s=sc.camera.interval_s,
            width_px=sc.camera.full_width_px // sc.camera.reduction,
            height_px=sc.camera.full_height_px // sc.camera.reduction,
        )
        if "photos" in has and sc.camera is not None
        else None,
    )
    return ProjectConfig(
        name=sc.name,
        gps_week=sc.gps_week,
        leap_seconds=int(leap_seconds_at(t0)),
        crs=CrsConfig(output=sc.output_crs, height="ellipsoidal"),
        raw=RawFiles(**raw),
        sensors=sensors,
        calibration=CalibrationSource(
            source="targets" if sc.kind == "static" else "file", path=cal_path
        ),
        options=options or {},
        reference=ReferenceFiles(**reference) if reference else None,
        simulation=SimulationInfo(scenario=sc.name, seed=int(seed)),
    )


def _write_common_truth(
    out: Path, sc: Scenario, motion: Motion, scene: Scene, cal: Calibration, files: dict[str, Path]
) -> None:
    from mobilemap.io.calibration_toml import write_calibration_toml

    p_cal = out / "truth" / "calibration.toml"
    write_calibration_toml(
        p_cal, cal, comment=f"true calibration of the simulated {sc.name} survey"
    )
    files["truth_calibration"] = p_cal
    files["truth_trajectory"], files["truth_trajectory_npz"] = _truth_trajectory(out, motion)
    p_scene = out / "truth" / "scene.npz"
    _savez(
        p_scene,
        p0=scene.p0,
        u=scene.u,
        v=scene.v,
        material=scene.material,
        sphere_center=scene.sphere_center,
        sphere_radius=scene.sphere_radius,
        mask_zones=scene.mask_zones,
        pos_ned_m=motion.pos_ned_m[::10],
    )
    files["truth_scene"] = p_scene


def _write_rtk_arrival(
    path: Path,
    rtk_path: Path,
    t_epoch_gps_s: np.ndarray,
    clock: LaptopClock,
    sc: Scenario,
    rng: dict[str, np.random.Generator],
) -> dict[str, Any]:
    """raw/rtk_arrival.csv (:mod:`mobilemap.sim.nmea_link`); returns truth/clocks.toml's
    ``[rtk_link]``.

    Its draws come from a child of the "arrival" stream: spawning does not advance the parent,
    so every other file keeps its bytes.
    """
    from mobilemap.sim.nmea_link import write_rtk_arrival

    (r_link,) = rng["arrival"].spawn(1)
    _, link = write_rtk_arrival(path, rtk_path.read_bytes(), t_epoch_gps_s, clock, sc.clock, r_link)
    return link.to_dict()


def _mobile_options(sc: Scenario) -> dict[str, Any]:
    """:func:`_stage_options` plus what the surveyor knows of the RTK link: its baud rate and
    the logger's delay (not the receiver's output delay, which the pipeline's default covers)."""
    opt = _stage_options(sc)
    opt["sync"].update(
        {
            "rtk_baud": sc.clock.rtk_baud,
            "rtk_logger_delay_s": sc.clock.rtk_delay_s,
            "sd_rtk_logger_delay_s": SD_LOGGER_DELAY_S,
        }
    )
    return opt


def _simulate_mobile(
    out: Path,
    sc: Scenario,
    seed: int,
    motion: Motion,
    scene: Scene,
    cal: Calibration,
    clock: LaptopClock,
    rng: dict[str, np.random.Generator],
    step: ProgressFn,
) -> SimSummary:
    from mobilemap.io.ahrs440 import write_ahrs440
    from mobilemap.io.nmea import write_nmea
    from mobilemap.io.ubx import write_ubx
    from mobilemap.sim.ahrs_filter import simulate_ahrs
    from mobilemap.sim.imu import simulate_imu

    files: dict[str, Path] = {}
    step("sky", 0.05)
    masked, masked_hs = _sky(scene, motion, np.asarray(cal.antenna_lever_arm_m))
    rtk, hs = _sensors_gnss(sc, motion, cal, masked, masked_hs, rng)
    step("inertial", 0.15)
    imu = simulate_imu(motion, rng["imu"], rate_hz=sc.imu_rate_hz)
    # the AHRS is fed by the high-sensitivity receiver, or by the RTK one when there is none (7.3)
    ahrs = simulate_ahrs(
        motion,
        imu,
        hs if sc.with_hs else rtk,
        rng["ahrs"],
        rate_hz=sc.ahrs_rate_hz,
        packet=sc.ahrs_packet,
    )
    files["rtk"] = out / "raw" / "rtk.nmea"
    write_nmea(files["rtk"], rtk.fixes)
    if sc.with_hs:
        files["hs"] = out / "raw" / "hs.ubx"
        write_ubx(files["hs"], hs.fixes)
    files["ahrs"] = out / "raw" / "ahrs.bin"
    ahrs_bytes = write_ahrs440(files["ahrs"], ahrs.solution, ahrs.imu, packet=sc.ahrs_packet)
    files["ahrs_arrival"] = out / "raw" / "ahrs_arrival.csv"
    _write_arrival(
        files["ahrs_arrival"], ahrs_bytes, ahrs.solution.t_gps_s, clock, sc, rng["arrival"]
    )
    files["rtk_arrival"] = out / "raw" / "rtk_arrival.csv"
    rtk_link = _write_rtk_arrival(
        files["rtk_arrival"], files["rtk"], rtk.fixes.t_gps_s, clock, sc, rng
    )
    step("scanner", 0.3)
    del imu
    _trim_heap()
    scan = simulate_scanner(sc, motion, scene, cal, rng["scanner"])
    # the truth of the shots first, then drop its big arrays before the capture is built
    step("truth", 0.5)
    files["truth_shots"] = out / "truth" / "shots.csv.gz"
    _write_shots_csv(files["truth_shots"], scan, motion, sc.output_crs)
    rec = scan.recorded
    files["truth_shots_scanner"] = out / "truth" / "shots_scanner.npz"
    _savez(
        files["truth_shots_scanner"],
        shot_id=rec.shot_id,
        t_gps_s=scan.t_gps_s,
        column_id=scan.column_id,
        file_index=rec.file_index,
        h_true_rad=scan.h_true_rad,
        v_true_rad=scan.v_true_rad,
        range_true_m=scan.range_true_m,
        xyz_true_s_m=scan.xyz_true_s_m,
        h_rec_rad=rec.h_angle_rad,
        v_rec_rad=rec.v_angle_rad,
        range_rec_m=rec.range_m,
        xyz_rec_s_m=rec.xyz_s_m,
        intensity=rec.intensity,
        material=scan.material,
        hit_ned_m=scan.hit_ned_m,
    )
    n_shots, n_zero = len(scan), int(scan.is_zero.sum())
    link = _ScanLink.of(scan)
    del scan, rec
    _trim_heap()
    step("scanner link", 0.6)
    files["scanner"] = out / "raw" / "scanner.pcap"
    cap = _write_capture(files["scanner"], link, clock, sc, rng["capture"], step)
    link = replace(link, recorded=None)  # free the recorded shots
    _trim_heap()
    step("truth", 0.8)
    _write_common_truth(out, sc, motion, scene, cal, files)
    files["truth_sky"] = out / "truth" / "sky.npz"
    _savez(files["truth_sky"], t_gps_s=motion.t_gps_s, masked=masked, masked_hs=masked_hs)
    cam_counts: dict[str, int] = {}
    if sc.camera is not None:
        from mobilemap.sim.camera import write_photos

        step("camera", 0.85)
        ph = write_photos(
            out, sc.camera, motion, scene, cal, clock, sc.output_crs, rng["camera"], step
        )
        files.update(ph["files"])
        cam_counts["photos"] = len(ph["names"])
        del ph
        _trim_heap()
    if sc.reference is not None:
        from mobilemap.sim.reference import write_reference

        step("reference", 0.95)
        ref = write_reference(
            out,
            sc.reference,
            scene,
            motion,
            sc.output_crs,
            rng["reference"],
            nav_height_m=sc.motion.nav_height_m,
        )
        files.update({f"reference_{k}": v for k, v in ref["files"].items()})
        cam_counts.update(ref["counts"])
    outages = _runs(masked, motion.t_gps_s)
    files["truth_clocks"] = out / "truth" / "clocks.toml"
    _toml(
        files["truth_clocks"],
        {
            "laptop": {
                **clock.to_dict(),
                "epoch": "unix",
                "model": "t_pc_s = gps2unix(t_gps_s) + offset_s"
                " + drift_ppm*1e-6*(t_gps_s - t0_gps_s)",
            },
            "rtk_link": rtk_link,
            "ahrs_link": {
                "baud": sc.clock.ahrs_baud,
                "delay_s": sc.clock.ahrs_delay_s,
                "packet_bytes": len((out / "raw" / "ahrs.bin").read_bytes())
                // max(len(ahrs.solution), 1),
            },
            "scanner": {
                "latency_base_s": link.latency_base_s,
                "shots_per_column": link.shots_per_column,
                "shot_rate_hz": sc.scanner.shot_rate_hz,
                "turn_time_s": sc.scanner.turn_time_s
                if sc.scanner.turn_time_s is not None
                else 1.0 / sc.scanner.shot_rate_hz,
                "first_shot_gps_s": link.first_shot_gps_s,
                "file_name": [f.name for f in link.files],
                "latency_s": [f.latency_s for f in link.files],
                "t_last_shot_gps_s": [f.t_last_shot_gps_s for f in link.files],
                "t_announce_pc_s": cap["t_announce_pc_s"].tolist(),
                "t_transfer_pc_s": cap["t_transfer_pc_s"].tolist(),
                "pauses_gps_s": link.pauses_gps_s.tolist(),
            },
            "gnss": {"outages_gps_s": outages.tolist()},
        },
    )
    raw: dict[str, Any] = {
        k: files[k].relative_to(out).as_posix()
        for k in (
            "rtk",
            "rtk_arrival",
            "hs",
            "ahrs",
            "ahrs_arrival",
            "scanner",
            "photos",
            "photo_times",
            "camera",
        )
        if k in files
    }
    reference = {
        k: files[f"reference_{k}"].relative_to(out).as_posix()
        for k in ("tls", "als", "plan", "plan_dxf")
        if f"reference_{k}" in files
    }
    from mobilemap.io.calibration_toml import write_calibration_toml
    from mobilemap.project import save_project

    files["calibration"] = out / "raw" / "calibration.toml"
    write_calibration_toml(
        files["calibration"],
        survey_calibration(cal, link.latency_base_s, rng["survey_calibration"]),
        comment="calibration measured before the survey (simulated: truth + errors at its sigmas)",
    )
    files["project"] = save_project(
        _project_config(
            sc,
            seed,
            dict(raw),
            "raw/calibration.toml",
            link.shots_per_column,
            reference,
            options=_mobile_options(sc),
        ),
        out / "project.toml",
    )
    counts = {
        "shots": n_shots,
        "zero_shots": n_zero,
        "scan_files": len(link.files),
        "pauses": int(link.pauses_gps_s.shape[0]),
        "rtk_fixes": len(rtk.fixes),
        "hs_fixes": len(hs.fixes) if sc.with_hs else 0,
        "ahrs_packets": len(ahrs.solution),
        "masked_samples": int(masked.sum()),
        **cam_counts,
    }
    return SimSummary(
        out_dir=out,
        scenario=sc.name,
        seed=int(seed),
        duration_s=sc.duration_s,
        files=files,
        counts=counts,
        outages_s=outages,
    )


def _targets(
    sc: Scenario, motion: Motion, cal: Calibration, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Targets around the static station: (T, 3) scanner-frame truth and (T, 3) scene points."""
    n = sc.n_targets
    az = np.linspace(-0.6, 0.6, n) + rng.normal(0, 0.05, n) + np.pi / 2  # to the right, spread
    dist = rng.uniform(8.0, 35.0, n)
    hgt = rng.uniform(0.5, 8.0, n)
    r_b_n0 = frames.rpy2dcm(motion.rpy_rad[0])  # static: the origin frame and the local one agree
    yaw = motion.rpy_rad[0, 2]
    p = motion.pos_ned_m[0] + np.stack(
        [dist * np.cos(yaw + az), dist * np.sin(yaw + az), -hgt - motion.pos_ned_m[0, 2]], axis=-1
    )
    r_s_b = frames.boresight2dcm(*cal.boresight_rad)
    o = motion.pos_ned_m[0] + r_b_n0 @ np.asarray(cal.lever_arm_m)
    # scanner frame: r_s = R_b^s (R_n^b (p - o))
    xyz_s = ((p - o) @ r_b_n0) @ r_s_b
    return xyz_s, p


def _latency_bench(
    out: Path, sc: Scenario, clock: LaptopClock, rng: dict[str, np.random.Generator]
) -> dict[str, Any]:
    """The latency bench of thesis 7.5.4 (:mod:`mobilemap.sim.latency_bench`) for the
    calibration scenario; adds ``scanner_sensor`` (the project's [sensors.scanner]) to its result.

    Its draws come from children of the "scanner" stream, which the static scenario does not use
    otherwise (spawning does not advance the parent). The bench logger's true delay misses the
    declared ``ahrs_delay_s`` by an error drawn at the declared sd, as a real one would.
    """
    from mobilemap.project import ScannerSensor
    from mobilemap.sim.latency_bench import simulate_latency_bench

    r_bench, r_delay = rng["scanner"].spawn(2)
    delay = sc.clock.ahrs_delay_s + float(r_delay.normal(0.0, SD_LOGGER_DELAY_S))
    bench = simulate_latency_bench(out, sc, clock, r_bench, logger_delay_s=delay)
    b = bench["scan"]
    bench["scanner_sensor"] = ScannerSensor(
        shot_rate_hz=b["shot_rate_hz"],
        v_step_deg=sc.scanner.v_step_deg,
        h_step_deg=b["h_step_deg"],
        shots_per_column=b["shots_per_column"],
        columns_per_file=b["columns_per_file"],
    )
    return bench


def _simulate_static(
    out: Path,
    sc: Scenario,
    seed: int,
    motion: Motion,
    scene: Scene,
    cal: Calibration,
    clock: LaptopClock,
    rng: dict[str, np.random.Generator],
    step: ProgressFn,
) -> SimSummary:
    from mobilemap.io.ahrs440 import write_ahrs440
    from mobilemap.io.nmea import write_nmea
    from mobilemap.io.ubx import write_ubx
    from mobilemap.sim.ahrs_filter import simulate_ahrs
    from mobilemap.sim.imu import simulate_imu

    files: dict[str, Path] = {}
    open_sky = np.zeros(len(motion), dtype=bool)
    rtk, hs = _sensors_gnss(sc, motion, cal, open_sky, open_sky, rng)
    files["rtk"] = out / "raw" / "rtk.nmea"
    write_nmea(files["rtk"], rtk.fixes)
    files["hs"] = out / "raw" / "hs.ubx"
    write_ubx(files["hs"], hs.fixes)
    step("ahrs runs", 0.3)
    # several static AHRS runs, the AHRS re-initialised between them (7.4, table 7.1)
    runs: list[str] = []
    n_runs = sc.n_ahrs_runs
    edges = np.linspace(0, len(motion) - 1, n_runs + 1).astype(int)
    run_rngs = rng["ahrs"].spawn(n_runs)
    for k in range(n_runs):
        m_k = motion.select(slice(edges[k], edges[k + 1]))
        r_imu, r_hs, r_ahrs = run_rngs[k].spawn(3)
        imu = simulate_imu(m_k, r_imu, rate_hz=sc.imu_rate_hz)
        from mobilemap.sim.gnss import simulate_hs

        hs_k = simulate_hs(
            m_k,
            r_hs,
            rate_hz=sc.hs_rate_hz,
            antenna_lever_arm_b_m=np.asarray(cal.antenna_lever_arm_m),
        )
        ahrs = simulate_ahrs(m_k, imu, hs_k, r_ahrs, rate_hz=sc.ahrs_rate_hz, packet=sc.ahrs_packet)
        p = out / "raw" / f"ahrs_static_{k + 1:02d}.bin"
        write_ahrs440(p, ahrs.solution, ahrs.imu, packet=sc.ahrs_packet)
        files[f"ahrs_run_{k + 1}"] = p
        runs.append(str(p.relative_to(out)))
    xyz_s, p_ned = _targets(sc, motion, cal, rng["targets"])
    obs = xyz_s + rng["targets"].normal(0.0, sc.target_noise_m, xyz_s.shape)
    lat, lon, h = frames.ned2geodetic(
        p_ned[:, 0], p_ned[:, 1], p_ned[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    x, y, z = to_output_crs(sc.output_crs, lat, lon, h)
    files["targets"] = out / "raw" / "targets.csv"
    lines = ["target_id,x_s_m,y_s_m,z_s_m,x_m,y_m,z_m"]
    for i in range(obs.shape[0]):
        lines.append(
            f"T{i + 1:02d},{obs[i, 0]:.4f},{obs[i, 1]:.4f},{obs[i, 2]:.4f},"
            f"{x[i]:.4f},{y[i]:.4f},{z[i]:.4f}"
        )
    files["targets"].write_text("\n".join(lines) + "\n", encoding="ascii")
    step("latency bench", 0.8)
    bench = _latency_bench(out, sc, clock, rng)
    files.update(bench["files"])
    # the scanner's true latency is the bench's
    cal = replace(cal, scanner_latency_s=float(bench["truth"]["latency_base_s"]))
    _write_common_truth(out, sc, motion, scene, cal, files)
    # the static validation scan (7.4.1, table 7.3), logged by the last AHRS run
    from mobilemap.sim.static_scan import simulate_static_scan

    t_run = float(motion.t_gps_s[edges[-2]])
    run_len = float(motion.t_gps_s[edges[-1]]) - t_run
    files["static_scan"] = out / "raw" / "static_scan.bin"
    static = simulate_static_scan(
        files["static_scan"],
        sc,
        motion,
        scene,
        cal,
        rng["scanner"].spawn(1)[0],
        t_start_gps_s=t_run + min(15.0, 0.25 * run_len),
        duration_s=min(20.0, 0.5 * run_len),
    )
    files["truth_clocks"] = out / "truth" / "clocks.toml"
    _toml(
        files["truth_clocks"],
        {"laptop": {**clock.to_dict(), "epoch": "unix"}, "latency_bench": bench["truth"]},
    )
    raw = {
        "rtk": "raw/rtk.nmea",
        "hs": "raw/hs.ubx",
        "targets": "raw/targets.csv",
        "ahrs": runs[0],
        "ahrs_runs": runs,
        "static_scan": "raw/static_scan.bin",
        "latency_bench": {
            k: files[f"latency_{k}"].relative_to(out).as_posix()
            for k in ("scanner", "ahrs", "ahrs_arrival")
        },
    }
    from mobilemap.project import save_project

    # the antenna and scanner lever arms measured by tacheometer (7.4, 7.7.1): truth + 1 mm; the
    # scanner's drawn after the antenna's so that the antenna's stays what it was
    r_ant = rng["survey_calibration"]
    sd_ant = 0.001
    ant = np.asarray(cal.antenna_lever_arm_m) + r_ant.normal(0.0, sd_ant, 3)
    lev = np.asarray(cal.lever_arm_m) + r_ant.normal(0.0, sd_ant, 3)
    options = {
        "calibration": {
            "antenna_lever_arm_m": [float(v) for v in ant],
            "sd_antenna_lever_arm_m": [sd_ant] * 3,
            "scanner_lever_arm_m": [float(v) for v in lev],
            "sd_scanner_lever_arm_m": [sd_ant] * 3,
        },
        # what the surveyor declares of the laptop's AHRS logger (used by the latency bench)
        "sync": {
            "ahrs_logger_delay_s": sc.clock.ahrs_delay_s,
            "sd_ahrs_logger_delay_s": SD_LOGGER_DELAY_S,
        },
    }
    pc = _project_config(sc, seed, raw, "raw/targets.csv", 1, options=options)
    # the scanner as the latency bench ran it (its window: shots per column, horizontal step)
    pc = pc.model_copy(
        update={"sensors": pc.sensors.model_copy(update={"scanner": bench["scanner_sensor"]})}
    )
    files["project"] = save_project(pc, out / "project.toml")
    counts = {
        "rtk_fixes": len(rtk.fixes),
        "hs_fixes": len(hs.fixes),
        "targets": int(obs.shape[0]),
        "ahrs_runs": n_runs,
        **{f"latency_bench_{k}": v for k, v in bench["counts"].items()},
        "static_scan_shots": int(static["shots"]),
    }
    return SimSummary(
        out_dir=out,
        scenario=sc.name,
        seed=int(seed),
        duration_s=sc.duration_s,
        files=files,
        counts=counts,
    )
