"""The scanner-latency bench of thesis 7.5.4: an AHRS on the scanner head, a static window scan.

In the lab the GX scans a rectangular window without moving, an AHRS440 fixed on the front face
of its head, the AHRS's y axis tangential to the head's horizontal rotation (figure 7.9). Every
horizontal turn between two columns accelerates then decelerates the AHRS along y; the scanner
announces a pair's ``.bin`` file (PSH) a constant latency after the pair's last shot, i.e. just
after every second turn (figure 7.10). The laptop records the network capture and the AHRS
packets with their arrival stamps, as in a survey.

Model (the documented choices of this bench):

- **Scan**: :func:`mobilemap.sim.scanner.scan_schedule` with the scenario's scanner but a bench
  window: vertical angles ``v_window_deg`` (default -10 to +20 deg at the scenario's vertical
  step: 300 shots per column at 0.1 deg) and a horizontal step ``h_step_deg`` (default 0.1 deg,
  the square grid of a static scan; the default 90 s bench makes about 590 columns, a 59 deg
  wide window), starting at ``h_start_deg``. The scanner stands still; the ranges are those of
  a plane wall ``wall_distance_m`` in front of the window's middle, with the scanner's range and
  angle noise. The random pauses of the scenario happen here too (between pairs). The scanner's
  oscillator runs off its nominal rate by a drawn error (``rate_error_ppm``) and the scan starts
  at a random phase of the AHRS epochs: with exact nominal rates the turns would fall on the same
  few phases of the AHRS sample grid over and over (2000 Hz and 100 Hz are commensurate), which
  no real bench does.
- **Turn**: the head turns by the horizontal step between every two successive columns with a
  triangular angular-velocity profile lasting the scenario's turn time (one shot period by
  default, 7.5.2), centred in the gap between the column's last shot and the next column's first
  (``slot`` convention of :mod:`mobilemap.sync.shots`: the gap lasts ``(1 + turn) dt``): the
  turn starts ``dt / 2`` after the last shot. After a pair's last column the head turns at once,
  even when a pause follows (the pause holds the next column, not the turn).
- **AHRS**: at ``radius_m`` (default 0.12 m) from the vertical rotation axis, x radial outwards,
  y tangential (positive along the rotation), mounted with a small tilt (roll and pitch drawn
  uniformly in +/-``tilt_max_deg``) so that its y accelerometer sees a part of gravity, as the
  thesis noted. The A1 packets at ``ahrs_rate_hz`` (100 Hz) hold **interval means** over the
  sample period, as every A1 sample of this simulator does (:func:`mobilemap.sim.ahrs_filter.
  simulate_ahrs` averages the raw samples over ``(t_{k-1}, t_k]``): the true motion given to
  :func:`mobilemap.sim.imu.simulate_imu` holds at every epoch ``t_k`` the exact mean over
  ``(t_k - T, t_k]`` of the specific force (``(v(t_k) - v(t_{k-1})) / T`` minus gravity) and of
  the angular rate (the angle turned over ``T``), on the same epoch grid, so that the sensor
  errors (biases, scale factors, cross-axis terms, noise) apply as in a survey. A turn much
  shorter than ``T`` therefore shows on the y accelerometer only when a sample boundary falls
  inside it, as a + / - pair of samples; otherwise its mean acceleration is zero. The A1
  attitude is the head's true attitude (the embedded filter plays no part on the bench).
- **Latency**: drawn as :func:`mobilemap.sim.scanner.simulate_scanner` draws it: a constant
  uniform in ``scenario.scanner.latency_s`` plus a per-file Gaussian jitter
  ``latency_jitter_s`` (floored at 2 ms).
- **Laptop**: the capture and the AHRS arrival stamps use ``clock``; the serial logger's delay
  after a packet's last byte is ``logger_delay_s`` (default the scenario's; the calibration
  scenario draws it around the declared value, see :mod:`mobilemap.sim.project`).

Files written under ``out_dir``: ``raw/latency/scanner.pcap``, ``raw/latency/ahrs.bin``,
``raw/latency/ahrs_arrival.csv`` (``packet_index, byte_offset, t_pc_s``) and
``truth/latency_bench.toml`` (the latency per file and its constant part, the turn times, the
set-up). The same generator state gives the same bytes.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from mobilemap import frames
from mobilemap.records import AhrsSolution, Motion, ScanShots
from mobilemap.sim.clocks import LaptopClock
from mobilemap.sim.scanner import ScanFile, draw_latencies, range_sd_m, scan_schedule
from mobilemap.sim.scenario import Scenario

__all__ = ["simulate_latency_bench", "triangular_turn"]


def triangular_turn(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle fraction and angular-rate factor of a triangular velocity profile.

    Parameters
    ----------
    u : ndarray
        Time since the turn's start over its duration (clipped to [0, 1]).

    Returns
    -------
    s : ndarray
        Fraction of the turn's angle done (0 -> 1).
    w : ndarray
        ``ds/du``: the angular rate over the mean rate (0 -> 2 at mid-turn -> 0).
    """
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    first = u < 0.5
    s = np.where(first, 2.0 * u * u, 1.0 - 2.0 * (1.0 - u) ** 2)
    w = np.where(first, 4.0 * u, 4.0 * (1.0 - u))
    return s, w


def _head_state(
    t: np.ndarray, turn_start: np.ndarray, turn_s: float, step_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Head angle (relative to the first column) and angular rate at times ``t``.

    Turns must not overlap (they are a column apart).
    """
    done = np.concatenate([[0.0], np.cumsum(step_rad)])
    k = np.searchsorted(turn_start, t, side="right") - 1  # last turn started at or before t
    angle = np.zeros_like(t)
    rate = np.zeros_like(t)
    inside = k >= 0
    kk = k[inside]
    u = (t[inside] - turn_start[kk]) / turn_s
    s, w = triangular_turn(u)
    angle[inside] = done[kk] + step_rad[kk] * s
    rate[inside] = np.where(u < 1.0, step_rad[kk] / turn_s * w, 0.0)
    return angle, rate


def simulate_latency_bench(
    out_dir: str | Path,
    scenario: Scenario,
    clock: LaptopClock,
    rng: np.random.Generator,
    *,
    duration_s: float = 90.0,
    t_start_gps_s: float | None = None,
    v_window_deg: tuple[float, float] = (-10.0, 20.0),
    h_step_deg: float = 0.1,
    h_start_deg: float = -20.0,
    wall_distance_m: float = 6.0,
    radius_m: float = 0.12,
    tilt_max_deg: float = 3.0,
    ahrs_rate_hz: float = 100.0,
    logger_delay_s: float | None = None,
    rate_error_ppm: tuple[float, float] = (20.0, 100.0),
) -> dict[str, Any]:
    """Simulate the latency bench of thesis 7.5.4 and write its three raw files and its truth.

    Parameters
    ----------
    out_dir : path
        Project folder; files go to ``raw/latency/`` and ``truth/latency_bench.toml``.
    scenario : Scenario
        Its scanner (shot rate, vertical step, turn time, latency and jitter, pauses, link rate)
        and clock config (AHRS baud, logger delay) are used.
    clock : LaptopClock
        The laptop clock stamping the capture and the AHRS arrivals.
    rng : numpy Generator
        Everything random is drawn from children spawned from it, in a fixed order.
    duration_s : float
        Length of the scan, s (the AHRS records from 3 s before to 2 s after it).
    t_start_gps_s : float, optional
        GPS time of the scan's start (default ``clock.t0_gps_s + 5 s``).
    v_window_deg : (2,) deg
        Vertical window (lowest, highest angle above the scanner horizontal).
    h_step_deg : float
        Horizontal step between columns, deg (sign: direction of the head's rotation).
    h_start_deg : float
        Horizontal angle of the first column, deg.
    wall_distance_m : float
        Distance of the scanned wall, m (perpendicular to the window's middle).
    radius_m : float
        Distance of the AHRS from the head's vertical axis, m.
    tilt_max_deg : float
        Half-range of the uniform roll and pitch of the AHRS mounting, deg.
    ahrs_rate_hz : float
        A1 packet rate, Hz.
    logger_delay_s : float, optional
        True delay of the laptop's serial logger after a packet's last byte, s (default
        ``scenario.clock.ahrs_delay_s``).
    rate_error_ppm : (2,) ppm
        Range of the magnitude of the scanner oscillator's rate error against GPS time (sign
        random): the true shot rate is the nominal one times ``1 + error``.

    Returns
    -------
    dict
        ``files``: role -> Path (``latency_scanner``, ``latency_ahrs``, ``latency_ahrs_arrival``,
        ``truth_latency_bench``); ``truth``: ``latency_base_s``, ``latency_mean_s`` (mean over
        the files), ``logger_delay_s``; ``scan``: ``shot_rate_hz`` (nominal), ``h_step_deg``,
        ``shots_per_column``, ``columns_per_file``, ``turn_time_s``; ``counts``: ``shots``,
        ``scan_files``, ``turns``, ``ahrs_packets``, ``pauses``.
    """
    from mobilemap.io.ahrs440_writer import write_ahrs440
    from mobilemap.sim.imu import epoch_grid, simulate_imu
    from mobilemap.sim.project_mobile import _ScanLink, _write_arrival, _write_capture

    out = Path(out_dir)
    (out / "raw" / "latency").mkdir(parents=True, exist_ok=True)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    r_sched, r_lat, r_scan, r_mount, r_imu, r_arr, r_cap, r_osc = rng.spawn(8)
    # the GX's oscillator against GPS time: |error| drawn in rate_error_ppm, random sign
    eps = float(r_osc.uniform(*rate_error_ppm)) * (1.0 if r_osc.random() < 0.5 else -1.0)
    nominal_hz = scenario.scanner.shot_rate_hz
    sc_cfg = replace(
        scenario.scanner,
        shot_rate_hz=nominal_hz * (1.0 + eps * 1e-6),
        v_min_deg=float(v_window_deg[0]),
        v_max_deg=float(v_window_deg[1]),
        h_step_deg=float(h_step_deg),
        h_start_deg=float(h_start_deg),
    )
    delay = scenario.clock.ahrs_delay_s if logger_delay_s is None else float(logger_delay_s)
    sc = replace(scenario, scanner=sc_cfg, clock=replace(scenario.clock, ahrs_delay_s=delay))
    t0 = clock.t0_gps_s + 5.0 if t_start_gps_s is None else float(t_start_gps_s)
    t0 += float(r_osc.uniform(0.0, 1.0 / ahrs_rate_hz))  # no phase lock to the AHRS epochs
    t1 = t0 + float(duration_s)
    col_start, col_h, pauses, n_v = scan_schedule(sc_cfg, t0, t1, r_sched)
    n_col = col_start.size
    dt = 1.0 / sc_cfg.shot_rate_hz
    turn = dt if sc_cfg.turn_time_s is None else float(sc_cfg.turn_time_s)

    # --- the shots: a plane wall in front of the window's middle ------------------------------
    v_up = np.deg2rad(sc_cfg.v_min_deg + sc_cfg.v_step_deg * np.arange(n_v))
    v_tab = np.stack([v_up, v_up[::-1]])  # the mirror alternates, as in sim/scanner.py
    col_id = np.repeat(np.arange(n_col, dtype=np.uint32), n_v)
    i_in = np.tile(np.arange(n_v), n_col)
    t_shot = col_start[col_id] + i_in * dt
    h_true = col_h[col_id]
    v_true = v_tab[col_id % 2, i_in]
    h_mid = float(frames.wrap_angle(0.5 * (col_h[0] + col_h[-1])))
    r_true = wall_distance_m / (np.cos(v_true) * np.cos(h_true - h_mid))
    n = t_shot.size
    r_rec = r_true + r_scan.standard_normal(n) * range_sd_m(sc_cfg, r_true)
    h_rec = frames.wrap_angle(h_true + r_scan.standard_normal(n) * sc_cfg.angle_noise_rad)
    v_rec = v_true + r_scan.standard_normal(n) * sc_cfg.angle_noise_rad
    f32 = np.float32
    xyz = frames.spherical2scanner(r_rec, h_rec, v_rec).astype(f32).astype(np.float64)
    inten = np.clip(np.round(200.0 / (1.0 + (r_true / 80.0) ** 2)), 1, 255).astype(np.uint8)
    recorded = ScanShots(
        shot_id=np.arange(n, dtype=np.uint64),
        column_id=col_id,
        xyz_s_m=xyz,
        h_angle_rad=np.asarray(h_rec, dtype=f32).astype(np.float64),
        v_angle_rad=np.asarray(v_rec, dtype=f32).astype(np.float64),
        range_m=np.asarray(r_rec, dtype=f32).astype(np.float64),
        intensity=inten,
        file_index=(col_id // 2).astype(np.uint32),
        source="sim:latency-bench",
    )
    # --- files and their latency, drawn as sim/scanner.py draws them ---------------------------
    n_pair = n_col // 2
    lat_base, lat_file = draw_latencies(sc_cfg, n_pair, r_lat)
    t_last_col = col_start + (n_v - 1) * dt  # last shot of every column
    files = [
        ScanFile(
            index=j,
            name=f"bench{j:05d}.bin",
            first_shot=2 * j * n_v,
            n_shots=2 * n_v,
            t_last_shot_gps_s=float(t_last_col[2 * j + 1]),
            latency_s=float(lat_file[j]),
        )
        for j in range(n_pair)
    ]
    link = _ScanLink(
        recorded=recorded,
        files=files,
        col_start_gps_s=col_start,
        first_shot_gps_s=float(t_shot[0]),
        latency_base_s=lat_base,
        shots_per_column=n_v,
        pauses_gps_s=pauses,
    )
    p_scan = out / "raw" / "latency" / "scanner.pcap"
    cap = _write_capture(p_scan, link, clock, sc, r_cap, None)
    del recorded, link, xyz, r_rec, h_rec, v_rec, t_shot, h_true, v_true, r_true

    # --- the head's turns and the AHRS on it ---------------------------------------------------
    turn_start = t_last_col[:-1] + 0.5 * dt  # centred in the (1 + turn) dt gap
    step = np.asarray(frames.wrap_angle(np.diff(col_h)), dtype=np.float64)
    t_k = epoch_grid(t0 - 3.0, t1 + 2.0, ahrs_rate_hz)
    big_t = 1.0 / ahrs_rate_hz
    ang_k, w_k = _head_state(t_k, turn_start, turn, step)
    ang_p, w_p = _head_state(t_k - big_t, turn_start, turn, step)
    roll0, pitch0 = np.deg2rad(r_mount.uniform(-tilt_max_deg, tilt_max_deg, 2))
    yaw = np.asarray(frames.wrap_angle(col_h[0] + ang_k), dtype=np.float64)
    m = t_k.size
    rpy = np.stack([np.full(m, roll0), np.full(m, pitch0), yaw], axis=-1)
    r_b_n = frames.rpy2dcm(rpy)

    def tangential_ned(angle: np.ndarray, rate: np.ndarray) -> np.ndarray:
        psi = col_h[0] + angle
        v = radius_m * rate
        return np.stack([-v * np.sin(psi), v * np.cos(psi), np.zeros_like(v)], axis=-1)

    vel_k = tangential_ned(ang_k, w_k)
    acc_mean = (vel_k - tangential_ned(ang_p, w_p)) / big_t  # exact interval mean
    lat0, lon0, h0 = (np.deg2rad(scenario.lat0_deg), np.deg2rad(scenario.lon0_deg), scenario.h0_m)
    g_n = np.array([0.0, 0.0, float(frames.gravity_ned(lat0, h0))])
    f_b = np.einsum("nji,nj->ni", r_b_n, acc_mean - g_n)
    w_n = np.asarray(frames.earth_rate_ned(lat0), dtype=np.float64)[None, :] + np.stack(
        [np.zeros(m), np.zeros(m), (ang_k - ang_p) / big_t], axis=-1
    )
    omega_b = np.einsum("nji,nj->ni", r_b_n, w_n)
    psi = col_h[0] + ang_k
    pos = np.stack([radius_m * np.cos(psi), radius_m * np.sin(psi), np.zeros(m)], axis=-1)
    lat, lon, h = frames.ned2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], lat0, lon0, h0)
    motion = Motion(
        t_gps_s=t_k,
        lat_rad=np.asarray(lat, dtype=np.float64),
        lon_rad=np.asarray(lon, dtype=np.float64),
        h_m=np.asarray(h, dtype=np.float64),
        pos_ned_m=pos,
        vel_ned_mps=vel_k,
        acc_ned_mps2=acc_mean,
        rpy_rad=rpy,
        omega_ib_b_radps=omega_b,
        f_b_mps2=f_b,
        moving=np.zeros(m, dtype=bool),
        lat0_rad=float(lat0),
        lon0_rad=float(lon0),
        h0_m=float(h0),
    )
    imu = simulate_imu(motion, r_imu, rate_hz=ahrs_rate_hz)
    if imu.samples.t_gps_s.size != m or not np.array_equal(imu.samples.t_gps_s, t_k):
        raise AssertionError("simulate_imu did not sample on the bench's epoch grid")
    solution = AhrsSolution(
        t_gps_s=t_k,
        rpy_rad=rpy,
        status=np.zeros(m, dtype=np.uint16),
        source="sim:AHRS440:A1:latency-bench",
    )
    p_ahrs = out / "raw" / "latency" / "ahrs.bin"
    ahrs_bytes = write_ahrs440(p_ahrs, solution, imu.samples, packet="A1")
    p_arr = out / "raw" / "latency" / "ahrs_arrival.csv"
    _write_arrival(p_arr, ahrs_bytes, t_k, clock, sc, r_arr)

    p_truth = out / "truth" / "latency_bench.toml"
    truth = {
        "latency_base_s": lat_base,
        "latency_mean_s": float(lat_file.mean()) if n_pair else lat_base,
        "logger_delay_s": delay,
    }
    doc = {
        "latency": {
            **truth,
            "definition": "PSH announcement minus the pair's last shot, GPS time",
            "file_name": [f.name for f in files],
            "latency_s": lat_file.tolist(),
            "t_last_shot_gps_s": [f.t_last_shot_gps_s for f in files],
            "t_announce_pc_s": cap["t_announce_pc_s"].tolist(),
        },
        "scan": {
            "shot_rate_hz": sc_cfg.shot_rate_hz,
            "nominal_shot_rate_hz": nominal_hz,
            "rate_error_ppm": eps,
            "shots_per_column": n_v,
            "columns_per_file": 2,
            "turn_time_s": turn,
            "h_step_deg": sc_cfg.h_step_deg,
            "v_window_deg": [sc_cfg.v_min_deg, sc_cfg.v_max_deg],
            "wall_distance_m": wall_distance_m,
            "pauses_gps_s": pauses.tolist(),
            "turn_centre_gps_s": (turn_start + 0.5 * turn).tolist(),
        },
        "ahrs": {
            "rate_hz": ahrs_rate_hz,
            "radius_m": radius_m,
            "roll_deg": float(np.rad2deg(roll0)),
            "pitch_deg": float(np.rad2deg(pitch0)),
            "samples": "A1 interval means over (t_k - 1/rate, t_k]",
        },
        "laptop": {**clock.to_dict(), "epoch": "unix"},
    }
    p_truth.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return {
        "files": {
            "latency_scanner": p_scan,
            "latency_ahrs": p_ahrs,
            "latency_ahrs_arrival": p_arr,
            "truth_latency_bench": p_truth,
        },
        "truth": truth,
        "scan": {
            "shot_rate_hz": nominal_hz,
            "h_step_deg": sc_cfg.h_step_deg,
            "shots_per_column": n_v,
            "columns_per_file": 2,
            "turn_time_s": turn,
        },
        "counts": {
            "shots": int(n),
            "scan_files": n_pair,
            "turns": int(turn_start.size),
            "ahrs_packets": int(m),
            "pauses": int(pauses.shape[0]),
        },
    }
