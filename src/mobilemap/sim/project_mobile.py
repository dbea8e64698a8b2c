"""Folder writer of the mobile scenarios (``boulevard``, ``trailer``) of ``simulate_project``.

:func:`_simulate_mobile`, called by :func:`mobilemap.sim.project.simulate_project`, runs the
sensors along the drawn motion and writes the raw logs and the truth listed in
:mod:`mobilemap.sim.project`; its helpers write the scanner link capture (:func:`_write_capture`
from a :class:`_ScanLink`), the laptop-clock arrival stamps of the AHRS packets and RTK sentences
(:func:`_write_arrival`, :func:`_write_rtk_arrival`), the shots truth (:func:`_write_shots_csv`),
the sky mask, and the calibration the surveyor brings (:func:`survey_calibration`) with the stage
options a data sheet gives.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.errors import ConfigError
from mobilemap.io.csvfast import Column, format_csv
from mobilemap.records import Calibration, Motion, ScanShots
from mobilemap.sim.clocks import LaptopClock, quantise_us
from mobilemap.sim.project_common import (
    SD_LATENCY_S,
    SD_LOGGER_DELAY_S,
    ProgressFn,
    SimSummary,
    _project_config,
    _savez,
    _sensors_gnss,
    _toml,
    _write_common_truth,
    to_output_crs,
)
from mobilemap.sim.scanner import ScanFile, ScanSim, simulate_scanner
from mobilemap.sim.scenario import Scenario
from mobilemap.sim.scene import MATERIALS, Scene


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


#: zlib level of the gzip truth tables: fast (they are read once, by the tests and checks)
_GZIP_LEVEL = 1
_SURFACE_CLASS = np.array([m.name for m in MATERIALS] + ["none"])


def _shot_columns(
    scan: ScanSim, motion: Motion, crs: str, is_zero: np.ndarray, sl: slice
) -> dict[str, Column]:
    """The columns of truth/shots.csv.gz for the shots ``sl``: name -> (values, format)."""
    hit = scan.hit_ned_m[sl]
    lat, lon, h = frames.ned2geodetic(
        hit[:, 0], hit[:, 1], hit[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    x, y, z = to_output_crs(crs, lat, lon, h)
    return {
        "shot_id": (np.arange(sl.start, sl.stop), "%d"),
        "t_gps_s": (scan.t_gps_s[sl], "%.7f"),
        "x": (x, "%.7f"),
        "y": (y, "%.7f"),
        "z": (z, "%.7f"),
        "is_zero": (is_zero[sl], "%d"),
        "surface_id": (scan.surface_id[sl], "%d"),
        "surface_class": (_SURFACE_CLASS[scan.material[sl]], "%s"),  # material -1: "none"
    }


def _write_shots_csv(path: Path, scan: ScanSim, motion: Motion, crs: str) -> None:
    """truth/shots.csv.gz (:func:`_shot_columns`), in blocks formatted and compressed in a
    thread pool (bounded memory), byte-reproducible gzip."""
    from functools import partial

    from mobilemap.io.csvfast import write_csv_gz

    zero = scan.is_zero
    n = len(scan)
    step = 100_000
    header = ",".join(_shot_columns(scan, motion, crs, zero, slice(0, 0)))
    blocks = (
        partial(_shot_columns, scan, motion, crs, zero, slice(a, min(a + step, n)))
        for a in range(0, n, step)
    )
    write_csv_gz(path, header, blocks, level=_GZIP_LEVEL)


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
    body = format_csv(
        {
            "packet_index": (np.arange(n), "%d"),
            "byte_offset": (np.arange(n) * size, "%d"),
            "t_pc_s": (t_pc, "%.6f"),
        }
    )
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
    from mobilemap.io.gx import encode_gx_records, write_gx
    from mobilemap.io.scannerlink_writer import ScannerLinkWriter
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
    records = encode_gx_records(rec)  # once for every file (the per-file encoding cost seconds)
    link = ScannerLinkWriter(path, fmt="pcap", rng_seed=int(rng.integers(0, 2**31)))
    link.login(float(clock.gps2pc(np.array([scan.first_shot_gps_s - 2.0]))[0]))
    for j, f in enumerate(scan.files):
        sl = slice(f.first_shot, f.first_shot + f.n_shots)
        dts = [
            gps2datetime(float(t)).replace(microsecond=0, tzinfo=None)
            for t in col_start[2 * j : 2 * j + 2]
        ]
        data = write_gx(None, rec.select(sl), file_index=j, scan_datetime=dts, records=records[sl])
        link.announce(float(t_ann_pc[j]), f.name)
        link.transfer(float(t_xfer_pc[j]), f.name, data, rate_bytes_per_s=cfg.link_rate_bytes_per_s)
        if progress is not None and j % 50 == 0:
            progress("scanner link", j / max(len(scan.files), 1))
    link.close(float(t_xfer_pc[-1]) + 1.0 if t_xfer_pc.size else 0.0)
    return {"t_announce_pc_s": t_ann_pc, "t_transfer_pc_s": t_xfer_pc}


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


def _write_views(
    part: str,
    out: Path,
    sc: Scenario,
    motion: Motion,
    scene: Scene,
    cal: Calibration,
    clock: LaptopClock,
    rng: dict[str, np.random.Generator],
    step: ProgressFn,
) -> tuple[dict[str, Path], dict[str, int]]:
    """The photos (``part`` "camera": :func:`mobilemap.sim.camera.write_photos`) or the
    reference data ("reference": :func:`mobilemap.sim.reference.write_reference`): their files
    and counts (none when the scenario has no such part)."""
    files: dict[str, Path] = {}
    counts: dict[str, int] = {}
    if part == "camera" and sc.camera is not None:
        from mobilemap.sim.camera import write_photos

        step("camera", 0.85)
        ph = write_photos(
            out, sc.camera, motion, scene, cal, clock, sc.output_crs, rng["camera"], step
        )
        files.update(ph["files"])
        counts["photos"] = len(ph["names"])
        del ph
    if part == "reference" and sc.reference is not None:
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
        counts.update(ref["counts"])
    step(f"{part} done", 0.95)
    return files, counts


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
    # The photos and the reference data (:func:`_write_views`) need only the motion, scene and
    # calibration: they are written in two threads of their own while this one simulates and
    # writes the sensors (the same bytes as one after the other: every part has its own random
    # stream, and the parallel kernels take turns, scene.PARALLEL_LOCK)
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="sim-views") as views:
        f_views = [
            views.submit(_write_views, part, out, sc, motion, scene, cal, clock, rng, step)
            for part in ("camera", "reference")
        ]
        return _simulate_sensors(out, sc, seed, motion, scene, cal, clock, rng, step, f_views)


def _simulate_sensors(
    out: Path,
    sc: Scenario,
    seed: int,
    motion: Motion,
    scene: Scene,
    cal: Calibration,
    clock: LaptopClock,
    rng: dict[str, np.random.Generator],
    step: ProgressFn,
    f_views: list[Future[tuple[dict[str, Path], dict[str, int]]]],
) -> SimSummary:
    from mobilemap.io.ahrs440_writer import write_ahrs440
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
    files["rtk_arrival"] = out / "raw" / "rtk_arrival.csv"
    rtk_link = _write_rtk_arrival(
        files["rtk_arrival"], files["rtk"], rtk.fixes.t_gps_s, clock, sc, rng
    )
    # the AHRS logger's true delay misses the declared one ([options.sync]) by an error drawn at
    # the declared sd, as a real logger's would (a child of "arrival", after the RTK link's)
    (r_delay,) = rng["arrival"].spawn(1)
    ahrs_delay = sc.clock.ahrs_delay_s + float(r_delay.normal(0.0, SD_LOGGER_DELAY_S))
    sc_link = replace(sc, clock=replace(sc.clock, ahrs_delay_s=ahrs_delay))
    files["ahrs_arrival"] = out / "raw" / "ahrs_arrival.csv"
    _write_arrival(
        files["ahrs_arrival"], ahrs_bytes, ahrs.solution.t_gps_s, clock, sc_link, rng["arrival"]
    )
    step("scanner", 0.3)
    del imu
    _trim_heap()
    scan = simulate_scanner(sc, motion, scene, cal, rng["scanner"])
    # the shots truth (compiled formatting, zlib: they release the GIL) in a pool, while this
    # thread builds the scanner capture (Python)
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="sim-truth") as pool:
        step("truth shots", 0.5)
        files["truth_shots"] = out / "truth" / "shots.csv.gz"
        f_shots = pool.submit(_write_shots_csv, files["truth_shots"], scan, motion, sc.output_crs)
        rec = scan.recorded
        files["truth_shots_scanner"] = out / "truth" / "shots_scanner.npz"
        f_npz = pool.submit(
            _savez,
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
        del scan, rec  # the writers hold what they need until they are done
        step("scanner link", 0.6)
        files["scanner"] = out / "raw" / "scanner.pcap"
        cap = _write_capture(files["scanner"], link, clock, sc, rng["capture"], step)
        link = replace(link, recorded=None)  # free the recorded shots
        step("truth", 0.8)
        _write_common_truth(out, sc, motion, scene, cal, files)
        files["truth_sky"] = out / "truth" / "sky.npz"
        _savez(files["truth_sky"], t_gps_s=motion.t_gps_s, masked=masked, masked_hs=masked_hs)
        f_shots.result()
        f_npz.result()
        _trim_heap()
        cam_counts: dict[str, int] = {}
        for f in f_views:
            view_files, view_counts = f.result()
            files.update(view_files)
            cam_counts.update(view_counts)
    _trim_heap()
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
                "delay_s": ahrs_delay,
                "declared_delay_s": sc.clock.ahrs_delay_s,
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
