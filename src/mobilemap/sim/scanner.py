"""The Trimble GX scanning while the platform moves (thesis 7.1, 7.2, 7.5.2, 8.2).

The oscillating mirror sweeps vertical columns (profiles), alternately upwards and downwards;
between two columns the head turns by ``h_step_deg`` about its vertical axis, taking
``turn_time_s`` (one shot period by default, the assumption of 7.5.2). Columns go in pairs: the
scanner writes one ``.bin`` file per pair and announces it on the network link ``latency`` after
the pair's last shot (7.5.2: 0.01-0.02 s). Now and then the scanner stops between two pairs for
0.5-5 s (7.5.2's random pauses).

Every shot is cast from the true scanner pose: the navigation centre's pose interpolated from the
:class:`~mobilemap.records.Motion` samples at the shot's true time (:func:`true_pose`: linear
in latitude, longitude and height, spherical-linear in attitude), then the true lever arm and
boresight. Georeferencing the true scanner-frame measurement with that same interpolated pose
(eq. 7.14) gives the true point exactly.

The recorded measurement adds noise to the range (``sd = sd100 (r / 100 m) ** k``, floored) and
to both angles, then recomputes x, y, z from the noisy spherical values (eq. 6.3), as the GX's
record holds both. Zero shots (no return: sky, glass, beyond the maximum range, foliage let
through) keep their angles and have range and x, y, z zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mobilemap import frames
from mobilemap.records import Calibration, Motion, ScanShots
from mobilemap.sim.scenario import ScannerConfig, Scenario
from mobilemap.sim.scene import _KIND, GLASS, REFLECTIVITY, Scene

__all__ = [
    "ScanFile",
    "ScanSim",
    "draw_latencies",
    "range_sd_m",
    "scan_schedule",
    "simulate_scanner",
    "true_pose",
]

_CHUNK = 50_000  # shots per vectorised block (bounds the memory of the 3x3 arrays)


def true_pose(motion: Motion, t_gps_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """The navigation centre's true pose at arbitrary times, interpolated from ``motion``.

    This is the definition of the truth between motion samples: position linear in latitude,
    longitude and height, attitude by spherical-linear interpolation (:func:`frames.interp_dcm`).

    Parameters
    ----------
    motion : Motion
    t_gps_s : (N,) s, inside the motion's span.

    Returns
    -------
    lat_rad, lon_rad, h_m : (N,)
    r_b_n : (N, 3, 3), ``R_b^n`` against the local level at the interpolated position.
    """
    t = np.asarray(t_gps_s, dtype=float)
    # only the samples around the queried span (a block of shots needs a few seconds of the
    # motion); two more on each side keep every query in the same interval, with the same
    # interpolation, as over all the samples
    tm = motion.t_gps_s
    lo, hi = 0, tm.size
    if t.size:
        lo = max(int(np.searchsorted(tm, t.min(), "right")) - 2, 0)
        hi = min(int(np.searchsorted(tm, t.max(), "right")) + 2, tm.size)
    s = slice(lo, hi)
    lat = np.interp(t, tm[s], motion.lat_rad[s])
    lon = np.interp(t, tm[s], motion.lon_rad[s])
    h = np.interp(t, tm[s], motion.h_m[s])
    r_b_n = _slerp_dcm(t, tm[s], frames.rpy2dcm(motion.rpy_rad[s]))
    return lat, lon, h, r_b_n


def _slerp_dcm(t_query: np.ndarray, t: np.ndarray, dcm: np.ndarray) -> np.ndarray:
    """:func:`frames.interp_dcm` (scipy's ``Slerp``) to the last bit, the per-query part compiled.

    scipy gives the epochs' quaternions and the rotation vectors of the intervals (a few hundred
    epochs a block); :func:`_slerp_kernel` does per query what ``Slerp.__call__`` does, with the
    same operations in the same order (scipy's per-rotation Python-level composition made this
    a quarter of a simulation).
    """
    from scipy.spatial.transform import Rotation

    tq = np.ascontiguousarray(t_query, dtype=np.float64)
    tt = np.ascontiguousarray(t, dtype=np.float64)
    if tq.size and (tt.size < 2 or tq.min() < tt[0] or tq.max() > tt[-1] or np.isnan(tq).any()):
        return frames.interp_dcm(tq, tt, dcm)  # its checks and messages
    rot = Rotation.from_matrix(dcm)
    quat = np.ascontiguousarray(rot.as_quat()[:-1])
    rotvec = np.ascontiguousarray((rot[:-1].inv() * rot[1:]).as_rotvec())
    out = np.empty((tq.size, 3, 3))
    _slerp_kernel(tq.ravel(), tt, np.diff(tt), quat, rotvec, out)
    return out.reshape(tq.shape + (3, 3))


@numba.njit(cache=True, nogil=True)
def _slerp_kernel(tq, tt, dt, quat, rotvec, out):  # type: ignore[no-untyped-def]  # noqa: ANN001
    """Per query: ``rotations[i] * from_rotvec(alpha rotvec[i])``, normalised, as a matrix
    (scipy.spatial.transform's Cython formulas: the same bits; no FMA contraction here)."""
    idx = np.searchsorted(tt, tq) - 1  # side "left", as Slerp
    for k in range(tq.size):
        i = idx[k]
        if tq[k] == tt[0]:
            i = 0
        a = (tq[k] - tt[i]) / dt[i]
        r0 = rotvec[i, 0] * a
        r1 = rotvec[i, 1] * a
        r2 = rotvec[i, 2] * a
        # from_rotvec
        ang = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if ang <= 1e-3:
            a2 = ang * ang
            sc = 0.5 - a2 / 48 + a2 * a2 / 3840
        else:
            sc = np.sin(ang / 2) / ang
        q0 = sc * r0
        q1 = sc * r1
        q2 = sc * r2
        q3 = np.cos(ang / 2)
        # compose p * q
        p0, p1, p2, p3 = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        c0 = p1 * q2 - p2 * q1
        c1 = p2 * q0 - p0 * q2
        c2 = p0 * q1 - p1 * q0
        x = p3 * q0 + q3 * p0 + c0
        y = p3 * q1 + q3 * p1 + c1
        z = p3 * q2 + q3 * p2 + c2
        w = p3 * q3 - p0 * q0 - p1 * q1 - p2 * q2
        # normalise (Rotation(quat, normalize=True))
        nrm = np.sqrt(x * x + y * y + z * z + w * w)
        x /= nrm
        y /= nrm
        z /= nrm
        w /= nrm
        # as_matrix
        x2, y2, z2, w2 = x * x, y * y, z * z, w * w
        xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
        out[k, 0, 0] = x2 - y2 - z2 + w2
        out[k, 1, 0] = 2 * (xy + zw)
        out[k, 2, 0] = 2 * (xz - yw)
        out[k, 0, 1] = 2 * (xy - zw)
        out[k, 1, 1] = -x2 + y2 - z2 + w2
        out[k, 2, 1] = 2 * (yz + xw)
        out[k, 0, 2] = 2 * (xz + yw)
        out[k, 1, 2] = 2 * (yz - xw)
        out[k, 2, 2] = -x2 - y2 + z2 + w2


def range_sd_m(cfg: ScannerConfig, range_m: np.ndarray) -> np.ndarray:
    """Range noise (one sigma), m, of the configured model at ``range_m``."""
    # a + b * range (thesis 6.6), the form the georeferencing error model takes
    r = np.asarray(range_m, dtype=float)
    grow = cfg.range_noise_m_at_100 - cfg.range_noise_floor_m
    return cfg.range_noise_floor_m + grow * (np.maximum(r, 0.0) / 100.0) ** cfg.range_noise_exponent


@dataclass(frozen=True, eq=False)
class ScanFile:
    """One ``.bin`` file: a pair of columns and the time it is announced."""

    index: int
    name: str
    first_shot: int
    n_shots: int
    t_last_shot_gps_s: float
    latency_s: float

    @property
    def t_announce_gps_s(self) -> float:
        return self.t_last_shot_gps_s + self.latency_s


@dataclass(frozen=True, eq=False)
class ScanSim:
    """Every shot of a simulated scan, true and recorded.

    Attributes
    ----------
    t_gps_s : (S,) s, true time of each shot.
    column_id : (S,) column index (pairs of columns make files).
    h_true_rad, v_true_rad : (S,) rad, true angles of the beam.
    range_true_m : (S,) m, true range (0 for a zero shot).
    xyz_true_s_m : (S, 3) m, true scanner-frame measurement (0 for a zero shot).
    hit_ned_m : (S, 3) m, true point in the scene frame (NaN for a zero shot).
    material : (S,) material id hit (-1 for none).
    surface_id : (S,) index of the scene rectangle hit (-1 for none, the ground plane or a sphere).
    recorded : ScanShots, what the scanner records (noisy; t_gps_s NaN as in a real record).
    files : list of ScanFile.
    pauses_gps_s : (P, 2) s, start and end of each pause.
    latency_base_s : float, the survey's constant part of the announcement latency.
    """

    t_gps_s: np.ndarray
    column_id: np.ndarray
    h_true_rad: np.ndarray
    v_true_rad: np.ndarray
    range_true_m: np.ndarray
    xyz_true_s_m: np.ndarray
    hit_ned_m: np.ndarray
    material: np.ndarray
    surface_id: np.ndarray
    recorded: ScanShots
    files: list[ScanFile]
    pauses_gps_s: np.ndarray
    latency_base_s: float
    shots_per_column: int

    @property
    def is_zero(self) -> np.ndarray:
        return np.asarray(self.range_true_m == 0.0)

    def __len__(self) -> int:
        return int(self.t_gps_s.size)


def draw_latencies(
    cfg: ScannerConfig, n_files: int, rng: np.random.Generator
) -> tuple[float, np.ndarray]:
    """The scan's constant announcement latency and every file's (with its jitter), s.

    The constant is uniform in ``cfg.latency_s`` (7.5.2: 0.01-0.02 s); each file adds a normal
    jitter of sd ``cfg.latency_jitter_s``, floored at 2 ms (an announcement never precedes the
    file's last shot).
    """
    base = float(rng.uniform(*cfg.latency_s))
    per_file = np.clip(base + rng.standard_normal(n_files) * cfg.latency_jitter_s, 0.002, None)
    return base, per_file


def scan_schedule(
    cfg: ScannerConfig, t_start_gps_s: float, t_end_gps_s: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Column start times, column angles and pauses for a scan between two times.

    Returns
    -------
    col_start_gps_s : (C,) s, time of the first shot of every column (C even).
    col_h_rad : (C,) rad, horizontal angle of every column.
    pauses : (P, 2) s, start and end of each pause.
    n_v : int, shots per column.
    """
    n_v = int(round((cfg.v_max_deg - cfg.v_min_deg) / cfg.v_step_deg))
    dt = 1.0 / cfg.shot_rate_hz
    turn = dt if cfg.turn_time_s is None else cfg.turn_time_s
    col_dur = n_v * dt
    pair_dur = 2 * col_dur + 2 * turn
    span = t_end_gps_s - t_start_gps_s
    n_pairs_max = int(span // pair_dur)
    n_pause = int(rng.poisson(cfg.pauses_per_hour * span / 3600.0))
    n_pause = max(n_pause, 1) if n_pairs_max > 20 else n_pause
    p_dur = rng.uniform(cfg.pause_s[0], cfg.pause_s[1], n_pause)
    n_pairs = int((span - p_dur.sum()) // pair_dur)
    if n_pairs < 1:
        raise ValueError(f"scan window of {span:.1f} s too short for one pair of columns")
    # pauses after distinct pairs, away from the first and last few
    lo, hi = min(3, n_pairs - 1), max(n_pairs - 3, min(3, n_pairs - 1) + 1)
    after = np.sort(rng.choice(np.arange(lo, hi), size=min(n_pause, hi - lo), replace=False))
    p_dur = p_dur[: after.size]
    extra = np.zeros(n_pairs)
    extra[after] = p_dur
    pair_start = (
        t_start_gps_s
        + np.arange(n_pairs) * pair_dur
        + np.concatenate([[0.0], np.cumsum(extra)[:-1]])
    )
    col_start = np.empty(2 * n_pairs)
    col_start[0::2] = pair_start
    col_start[1::2] = pair_start + col_dur + turn
    pause_start = pair_start[after] + pair_dur
    pauses = np.stack([pause_start, pause_start + p_dur], axis=-1).reshape(-1, 2)
    col_h = np.deg2rad(cfg.h_start_deg + cfg.h_step_deg * np.arange(2 * n_pairs))
    return col_start, frames.wrap_angle(col_h), pauses, n_v


def simulate_scanner(
    scenario: Scenario,
    motion: Motion,
    scene: Scene,
    calibration: Calibration,
    rng: np.random.Generator,
    *,
    t_start_gps_s: float | None = None,
    t_end_gps_s: float | None = None,
) -> ScanSim:
    """Scan the scene from the moving platform.

    Parameters
    ----------
    scenario : Scenario
        Uses ``scenario.scanner``; the scan runs from ``lead_s`` before the platform moves to
        ``trail_s`` after it stops unless the times are given.
    motion : Motion
    scene : Scene
    calibration : Calibration
        True boresight and lever arm.
    rng : numpy Generator
    """
    cfg = scenario.scanner
    mv = np.flatnonzero(motion.moving)
    if t_start_gps_s is None:
        t_move = motion.t_gps_s[mv[0]] if mv.size else motion.t_gps_s[0]
        t_start_gps_s = max(float(t_move) - cfg.lead_s, float(motion.t_gps_s[0]) + 1.0)
    if t_end_gps_s is None:
        t_stop = motion.t_gps_s[mv[-1]] if mv.size else motion.t_gps_s[-1]
        t_end_gps_s = min(float(t_stop) + cfg.trail_s, float(motion.t_gps_s[-1]) - 1.0)
    col_start, col_h, pauses, n_v = scan_schedule(cfg, t_start_gps_s, t_end_gps_s, rng)
    n_col = col_start.size
    dt = 1.0 / cfg.shot_rate_hz
    v_up = np.deg2rad(cfg.v_min_deg + cfg.v_step_deg * np.arange(n_v))
    # mirror alternates: even columns sweep up, odd columns down
    v_tab = np.stack([v_up, v_up[::-1]])
    col_id = np.repeat(np.arange(n_col, dtype=np.uint32), n_v)
    i_in = np.tile(np.arange(n_v), n_col)
    t = col_start[col_id] + i_in * dt
    h_true = col_h[col_id]
    v_true = v_tab[col_id % 2, i_in]
    n = t.size
    r_s_b = frames.boresight2dcm(*calibration.boresight_rad)
    lever = np.asarray(calibration.lever_arm_m)
    lat0, lon0, h0 = motion.lat0_rad, motion.lon0_rad, motion.h0_m
    c_e_n0 = frames.dcm_ecef2ned(lat0, lon0)
    u_s = frames.spherical2scanner(1.0, h_true, v_true)
    uni = rng.random((n, 2))
    r_true = np.zeros(n)
    mat = np.full(n, -1, dtype=np.int64)
    rect = np.full(n, -1, dtype=np.int32)
    cos_inc = np.zeros(n)
    hit = np.full((n, 3), np.nan)
    for a in range(0, n, _CHUNK):
        sl = slice(a, min(a + _CHUNK, n))
        lat, lon, h, r_b_n = true_pose(motion, t[sl])
        # body -> origin NED: R_b^n0 = R_e^n0 R_n^e R_b^n
        r_b_n0 = c_e_n0 @ np.transpose(frames.dcm_ecef2ned(lat, lon), (0, 2, 1)) @ r_b_n
        pn, pe, pd = frames.geodetic2ned(lat, lon, h, lat0, lon0, h0)
        o = np.stack([pn, pe, pd], axis=-1) + r_b_n0 @ lever
        d = np.einsum("nij,nj->ni", r_b_n0, u_s[sl] @ r_s_b.T)
        hits = scene.cast(o, d, uni[sl], max_range_m=cfg.max_range_m)
        ok = np.isfinite(hits.range_m)
        rr = np.where(ok, hits.range_m, 0.0)
        r_true[sl] = rr
        mat[sl] = hits.material
        rect[sl] = hits.rect
        cos_inc[sl] = hits.cos_incidence
        hit[sl] = np.where(ok[:, None], o + rr[:, None] * d, np.nan)
    del uni, i_in  # bound the peak memory: the per-shot temporaries go as soon as unused
    # glass: mostly no return, sometimes a random echo from inside the room
    is_glass = (mat >= 0) & (_KIND[np.maximum(mat, 0)] == GLASS)
    u_g = rng.random(n)
    echo = is_glass & (u_g < 0.35)
    lost = is_glass & ~echo
    r_true[echo] += rng.uniform(0.2, 4.0, int(echo.sum()))
    # grazing incidence: the return is too weak
    lost |= (mat >= 0) & (cos_inc < 0.03)
    r_true[lost] = 0.0
    mat[lost] = -1
    rect[lost] = -1
    zero = r_true == 0.0
    # re-derive the hit points of the echoes (they moved along the ray) and zero shots
    if echo.any() or zero.any():
        sel = np.flatnonzero(echo)
        for a in range(0, sel.size, _CHUNK):
            ss = sel[a : a + _CHUNK]
            lat, lon, h, r_b_n = true_pose(motion, t[ss])
            r_b_n0 = c_e_n0 @ np.transpose(frames.dcm_ecef2ned(lat, lon), (0, 2, 1)) @ r_b_n
            pn, pe, pd = frames.geodetic2ned(lat, lon, h, lat0, lon0, h0)
            o = np.stack([pn, pe, pd], axis=-1) + r_b_n0 @ lever
            d = np.einsum("nij,nj->ni", r_b_n0, u_s[ss] @ r_s_b.T)
            hit[ss] = o + r_true[ss, None] * d
        hit[zero] = np.nan
    xyz_true = u_s * r_true[:, None]
    del u_s, is_glass, echo, lost, u_g
    # recorded measurement: noise on range and angles, x y z from the noisy spherical values
    r_rec = np.where(zero, 0.0, r_true + rng.standard_normal(n) * range_sd_m(cfg, r_true))
    r_rec = np.where(zero, 0.0, np.maximum(r_rec, 0.01))
    h_rec = frames.wrap_angle(h_true + rng.standard_normal(n) * cfg.angle_noise_rad)
    v_rec = v_true + rng.standard_normal(n) * cfg.angle_noise_rad
    xyz_rec = frames.spherical2scanner(r_rec, h_rec, v_rec)
    # the GX record holds float32: keep exactly what the file will hold (one array at a time)
    xyz_rec = xyz_rec.astype(np.float32).astype(np.float64)
    h_rec = np.asarray(h_rec, dtype=np.float32).astype(np.float64)
    v_rec = np.asarray(v_rec, dtype=np.float32).astype(np.float64)
    r_rec = np.asarray(r_rec, dtype=np.float32).astype(np.float64)
    refl = REFLECTIVITY[np.maximum(mat, 0)]
    inten = 255.0 * refl * (0.35 + 0.65 * cos_inc) / (1.0 + (r_true / 80.0) ** 2)
    inten = np.where(zero, 0, np.clip(np.round(inten), 1, 255)).astype(np.uint8)
    # files: one per pair of columns, announced after the last shot plus the latency
    n_pair = n_col // 2
    lat_base, lat_file = draw_latencies(cfg, n_pair, rng)
    file_index = (col_id // 2).astype(np.uint32)
    del cos_inc, refl
    files = [
        ScanFile(
            index=j,
            name=f"scan{j:05d}.bin",
            first_shot=2 * j * n_v,
            n_shots=2 * n_v,
            t_last_shot_gps_s=float(t[(2 * j + 2) * n_v - 1]),
            latency_s=float(lat_file[j]),
        )
        for j in range(n_pair)
    ]
    recorded = ScanShots(
        shot_id=np.arange(n, dtype=np.uint64),
        column_id=col_id,
        xyz_s_m=xyz_rec,
        h_angle_rad=h_rec,
        v_angle_rad=v_rec,
        range_m=r_rec,
        intensity=inten,
        file_index=file_index,
        source="sim",
    )
    return ScanSim(
        t_gps_s=t,
        column_id=col_id,
        h_true_rad=h_true,
        v_true_rad=v_true,
        range_true_m=r_true,
        xyz_true_s_m=xyz_true,
        hit_ned_m=hit,
        material=mat.astype(np.int8),
        surface_id=rect,
        recorded=recorded,
        files=files,
        pauses_gps_s=pauses,
        latency_base_s=lat_base,
        shots_per_column=n_v,
    )
