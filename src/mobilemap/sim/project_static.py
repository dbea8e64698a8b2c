"""Folder writer of the static calibration scenario (``calibration``) of ``simulate_project``.

:func:`_simulate_static`, called by :func:`mobilemap.sim.project.simulate_project`, writes the
station of thesis 7.4 (static GNSS logs, several static AHRS runs, the targets of
:func:`_targets`, the static validation scan of 7.4.1) and the latency bench of 7.5.4
(:func:`_latency_bench`), with the lever arms a tacheometer would give; the files are listed in
:mod:`mobilemap.sim.project`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.records import Calibration, Motion
from mobilemap.sim.clocks import LaptopClock
from mobilemap.sim.project_common import (
    SD_LOGGER_DELAY_S,
    ProgressFn,
    SimSummary,
    _project_config,
    _sensors_gnss,
    _toml,
    _write_common_truth,
    to_output_crs,
)
from mobilemap.sim.scenario import Scenario
from mobilemap.sim.scene import Scene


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


#: Photo targets of the calibration station: count, range from the camera (m), pixel sd of
#: their measurement in the photo (the thesis measured them by hand).
N_PHOTO_TARGETS = 10
PHOTO_TARGET_RANGE_M = (6.0, 25.0)
PHOTO_TARGET_SD_PX = 0.5


def _photo_targets(
    out: Path, sc: Scenario, motion: Motion, cal: Calibration, rng: np.random.Generator
) -> dict[str, Path]:
    """The camera at the station (thesis 11.3): ``raw/camera.toml``, ``truth/camera.toml`` and
    ``raw/photo_targets.csv``, one photo of targets spread over its field of view.

    The photo is not rendered: the targets' true image positions (true interior orientation,
    distortion included) plus Gaussian noise of :data:`PHOTO_TARGET_SD_PX` stand for their
    measurement in it; their object coordinates are exact (a tacheometer's mm neglected).
    """
    from mobilemap.sim.camera import camera_poses, draw_interior, project_points, write_camera_toml

    cfg = sc.camera
    assert cfg is not None
    r_io, r_tg = rng.spawn(2)
    io_true, io_known = draw_interior(cfg, r_io)
    t = np.array([0.5 * (float(motion.t_gps_s[0]) + float(motion.t_gps_s[-1]))])
    pose = camera_poses(motion, t, cal)
    n = N_PHOTO_TARGETS
    col = r_tg.uniform(0.05, 0.95, n) * (io_true.width_px - 1)
    row = r_tg.uniform(0.05, 0.95, n) * (io_true.height_px - 1)
    dist = r_tg.uniform(*PHOTO_TARGET_RANGE_M, n)
    ray_c = io_true.image2camera(*io_true.pixel2image(col, row))
    p_ned = pose.origin_ned_m[0] + (ray_c * dist[:, None]) @ pose.r_c_n0[0].T
    c, r, inside = project_points(p_ned, pose.origin_ned_m[0], pose.r_c_n0[0], io_true)
    assert inside.all()
    c = c + r_tg.normal(0.0, PHOTO_TARGET_SD_PX, n)
    r = r + r_tg.normal(0.0, PHOTO_TARGET_SD_PX, n)
    lat, lon, h = frames.ned2geodetic(
        p_ned[:, 0], p_ned[:, 1], p_ned[:, 2], motion.lat0_rad, motion.lon0_rad, motion.h0_m
    )
    x, y, z = to_output_crs(sc.output_crs, lat, lon, h)
    files = {
        "camera": out / "raw" / "camera.toml",
        "truth_camera": out / "truth" / "camera.toml",
        "photo_targets": out / "raw" / "photo_targets.csv",
    }
    sd = {
        "focal_mm": cfg.io_error_sd_mm,
        "x0_mm": cfg.io_error_sd_mm,
        "y0_mm": cfg.io_error_sd_mm,
        "k1_per_mm2": abs(cfg.distortion_rel_error * io_known.k1_per_mm2),
        "k2_per_mm4": abs(cfg.distortion_rel_error * io_known.k2_per_mm4),
    }
    write_camera_toml(
        files["camera"], io_known, sd=sd, comment="laboratory interior orientation (simulated)"
    )
    write_camera_toml(files["truth_camera"], io_true, comment="true interior orientation")
    lines = ["photo,target_id,x_m,y_m,z_m,col_px,row_px"]
    for i in range(n):
        lines.append(
            f"IMG_CAL_01.png,P{i + 1:02d},{x[i]:.4f},{y[i]:.4f},{z[i]:.4f},{c[i]:.3f},{r[i]:.3f}"
        )
    files["photo_targets"].write_text("\n".join(lines) + "\n", encoding="ascii")
    return files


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
    from mobilemap.io.ahrs440_writer import write_ahrs440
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
    if sc.camera is not None:
        files.update(_photo_targets(out, sc, motion, cal, rng["camera"]))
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
        **(
            {"camera": "raw/camera.toml", "photo_targets": "raw/photo_targets.csv"}
            if sc.camera is not None
            else {}
        ),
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
