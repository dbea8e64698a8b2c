"""The method "polynomial": the thesis' trajectory chain (8.1.1-8.1.3).

:func:`polynomial_trajectory` (and :func:`polynomial_fit`, which also returns a
:class:`PolynomialReport`) chains the motion/static separation (:mod:`.motion`, 8.1.1.1), the
HS-to-RTK registration (:mod:`.registration`, 8.1.2), the velocity bridges, the splitting and
the C1 multi-polynomial fit (:mod:`.polyfit`, 8.1.1.2-8.1.1.3.3) and the dead-reckoning heading
(:mod:`.heading`, 8.1.3); every setting is in :class:`PolynomialSettings`. The attitude and its
covariance come from the AHRS model (:mod:`mobilemap.trajectory.ahrs`), the position covariance
from the fit residuals. The building blocks are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples, Trajectory
from mobilemap.trajectory.ahrs import AhrsModel, _fix_var, ahrs_attitude_cov
from mobilemap.trajectory.motion import clean_runs, detect_motion, detect_motion_gnss
from mobilemap.trajectory.polyfit import (
    PolyFit,
    bridge_gap,
    choose_degree,
    eval_multi,
    fit_multi_polynomial,
    fit_polynomial,
    split_by_residuals,
    split_track,
)

__all__ = [
    "PolyFit",
    "PolynomialReport",
    "PolynomialSettings",
    "bridge_gap",
    "choose_degree",
    "detect_motion",
    "detect_motion_gnss",
    "fit_multi_polynomial",
    "fit_polynomial",
    "polynomial_fit",
    "polynomial_trajectory",
    "split_by_residuals",
    "split_track",
]


@dataclass(frozen=True, kw_only=True)
class PolynomialSettings:
    """Every setting of the method "polynomial" (``[options.trajectory.polynomial]``).

    Motion/static separation (8.1.1.1, :func:`detect_motion`): ``motion_threshold_dps``,
    ``motion_window_s``, ``motion_noise_factor``, ``min_static_s``, ``min_moving_s``; a period
    is static when the angular rates and the GNSS track (:func:`detect_motion_gnss`, chord over
    ``motion_window_s`` under ``static_k_sigma`` sigmas) both say so; ``static_margin_s`` is
    cut from each end of a static period (the detected ends lag the true ones).

    Splitting (8.1.1.3.1, 10.3): the moving periods are cut at the ends of their straight and
    curve segments (:func:`mobilemap.trajectory.segments.segment_by_yaw_rate` with
    ``yaw_rate_threshold_dps``, ``yaw_min_duration_s``) when ``use_yaw_segments``; the straight
    ones by eq. 8.7 (:func:`split_track`, ``split_threshold_m``, default 1 % of the segment's
    length); then every piece by eq. 8.7 with its polynomial of time for the line
    (:func:`split_by_residuals`, ``residual_split_sigma``); ``max_piece_s`` adds regular
    breaks (off by default); pieces keep at least ``min_piece_points`` fixes.

    Fit (8.1.1.2-8.1.1.3.2): the degree of each coordinate from ``min_degree`` to
    ``max_degree`` by :func:`choose_degree` (3 is the thesis' minimum for two tangents).

    Gaps: with an HS log, RTK gaps longer than ``hs_min_gap_s`` are filled with HS fixes
    registered by eq. 8.14 on the pairs within ``hs_window_s`` (``hs_mode``, 8.1.2); remaining
    gaps longer than ``bridge_gap_s`` are bridged with the AHRS velocities (eq. 8.13, velocity
    sd ``vel_sd_mps``). With ``bridge_hs_gaps`` (beyond the thesis, which fills a gap with one
    or the other) the RTK gaps are bridged even where HS fixes fill them, and the fit weighs
    both: the bridge is tight near the gap's ends, the registered HS in its middle (measured on
    the benchmark's seeds 0-5: 0.94 m inside the outages against 1.30 m with HS alone and
    1.04 m with the bridge alone). The ends of a bridged or filled gap are breaks, and the
    track inside is cut every ``gap_piece_s`` (0: only the ends).

    Heading (8.1.3): ``fuse_dr_heading`` fuses the dead-reckoning heading of the fitted track
    (chord over ``dr_window_s``, at least ``dr_min_chord_m``, end correlation
    ``dr_end_correlation``) with the AHRS yaw: by eq. 8.17 epoch by epoch when
    ``heading_bias_tau_s`` is 0, else with the AHRS heading error as a bias of that
    correlation time, smoothed (:func:`mobilemap.trajectory.heading.smooth_heading_bias`);
    ``static_yaw_hold`` keeps the heading of the adjacent motion through a static period.
    """

    motion_threshold_dps: float = 0.2
    motion_window_s: float = 1.0
    motion_noise_factor: float = 1.5
    min_static_s: float = 3.0
    min_moving_s: float = 1.0
    static_k_sigma: float = 5.0
    static_margin_s: float = 1.0
    use_yaw_segments: bool = True
    yaw_rate_threshold_dps: float = 0.5
    yaw_min_duration_s: float = 3.0
    split_threshold_m: float | None = None
    residual_split_sigma: float = 4.0
    max_piece_s: float | None = None
    min_piece_points: int = 10
    min_degree: int = 3
    max_degree: int = 5
    bridge_gap_s: float = 10.0
    vel_sd_mps: float = 0.1
    hs_min_gap_s: float = 1.0
    hs_window_s: float = 60.0
    hs_mode: Literal["2d", "3d"] = "2d"
    fuse_dr_heading: bool = True
    dr_window_s: float = 2.0
    dr_min_chord_m: float = 0.5
    dr_end_correlation: float = 0.0
    heading_bias_tau_s: float = 30.0
    static_yaw_hold: bool = True
    bridge_hs_gaps: bool = True
    gap_piece_s: float = 10.0


@dataclass(frozen=True, kw_only=True)
class PolynomialReport:
    """What the method "polynomial" did (for ``run.log`` and tests).

    Attributes
    ----------
    static_intervals : (start, end) s of the static pieces
    t_breaks : (P + 1,) s, the ends of the pieces
    degrees : (P, 3) int, the degree of each piece per coordinate (0 for a static piece)
    n_fixes : fixes used (after the HS fill, before the bridges)
    n_duplicates : fixes dropped for repeating the time of the previous one
    hs_filled : (start, end) s of the RTK gaps filled with registered HS fixes
    bridged : (start, end) s of the gaps bridged with the AHRS velocities
    unbridged : (start, end) s of gaps longer than ``bridge_gap_s`` left to the polynomial
    motion_source : "imu" (rates and GNSS) or "gnss"
    """

    static_intervals: list[tuple[float, float]]
    t_breaks: np.ndarray
    degrees: np.ndarray
    n_fixes: int
    n_duplicates: int
    hs_filled: list[tuple[float, float]] = field(default_factory=list)
    bridged: list[tuple[float, float]] = field(default_factory=list)
    unbridged: list[tuple[float, float]] = field(default_factory=list)
    motion_source: str = "gnss"

    def summary_lines(self) -> list[str]:
        """Human-readable lines for the run log."""
        n_static = len(self.static_intervals)
        return [
            f"polynomial: {self.n_fixes} fixes, {self.degrees.shape[0]} pieces "
            f"({n_static} static), degrees n/e/d up to {self.degrees.max(axis=0).tolist()}",
            f"polynomial: motion from {self.motion_source}; {len(self.hs_filled)} gaps filled "
            f"with HS fixes, {len(self.bridged)} bridged by AHRS velocities, "
            f"{len(self.unbridged)} left to the fit; {self.n_duplicates} duplicate fixes dropped",
        ]


def _intervals(mask: np.ndarray, t: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of the True runs of ``mask``."""
    if mask.size == 0:
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def _moving_breaks(
    t: np.ndarray,
    ne: np.ndarray,
    sd_h: np.ndarray,
    t0: float,
    t1: float,
    ahrs: AhrsSolution,
    st: PolynomialSettings,
) -> list[float]:
    """Inner break times of one moving period ``[t0, t1]`` (fix times ``t``, all inside)."""
    from mobilemap.trajectory.segments import segment_by_yaw_rate

    cuts = [t0, t1]
    kinds = ["straight"]
    sel_a = (ahrs.t_gps_s >= t0) & (ahrs.t_gps_s <= t1)
    if st.use_yaw_segments and sel_a.sum() >= 5:
        seg = segment_by_yaw_rate(
            ahrs.t_gps_s[sel_a],
            ahrs.rpy_rad[sel_a, 2],
            threshold_dps=st.yaw_rate_threshold_dps,
            min_duration_s=st.yaw_min_duration_s,
        )
        cuts = [t0] + [sg.t0 for sg in seg.segments[1:]] + [t1]
        kinds = [sg.kind for sg in seg.segments]
    out: list[float] = []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        if k > 0:
            out.append(a)
        idx = np.flatnonzero((t >= a) & (t <= b))
        if idx.size < 2 * st.min_piece_points:
            continue
        sub = [int(idx[0]), int(idx[-1])]
        if kinds[k] == "straight":  # eq. 8.7 on the straight parts (10.3)
            thr = st.split_threshold_m
            brk = split_track(ne[idx], sd_h[idx], thr, min_points=st.min_piece_points)
            sub = sorted({*sub, *(int(idx[i]) for i in brk)})
        for i0, i1 in zip(sub[:-1], sub[1:], strict=True):
            r = split_by_residuals(
                t[i0 : i1 + 1],
                ne[i0 : i1 + 1],
                sd_h[i0 : i1 + 1],
                degree=st.min_degree,
                threshold=st.residual_split_sigma,
                min_points=st.min_piece_points,
            )
            out += [float(t[i0 + j]) for j in r]
    return out


def _static_intervals(
    t: np.ndarray, moving: np.ndarray, st: PolynomialSettings
) -> list[tuple[float, float]]:
    """(start, end) s of the runs of rest, ``static_margin_s`` cut at each inner end."""
    out: list[tuple[float, float]] = []
    for i0, i1 in _intervals(~moving, t):
        s0 = t[i0] + (st.static_margin_s if i0 > 0 else 0.0)
        s1 = t[i1] - (st.static_margin_s if i1 < t.size - 1 else 0.0)
        if s1 - s0 >= st.min_static_s and np.sum((t >= s0) & (t <= s1)) >= 3:
            out.append((float(s0), float(s1)))
    return out


def _hold_static_yaw(
    t: np.ndarray, yaw: np.ndarray, sd: np.ndarray, static_iv: list[tuple[float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Yaw (and sd) inside each static period: the platform does not turn (its rates said so),
    so the heading is the one at the moving epochs next to it (their inverse-variance mean,
    on the circle, when it has moving epochs on both sides)."""
    yaw, sd = yaw.copy(), sd.copy()
    for s0, s1 in static_iv:
        inside = np.flatnonzero((t >= s0) & (t <= s1))
        if inside.size == 0:
            continue
        nb = [i for i in (inside[0] - 1, inside[-1] + 1) if 0 <= i < t.size]
        if not nb:
            continue
        w = 1.0 / sd[nb] ** 2
        ref = yaw[nb[0]]
        d = frames.wrap_angle(yaw[nb] - ref)
        yaw[inside] = frames.wrap_angle(ref + float(np.sum(w * d) / np.sum(w)))
        sd[inside] = float(np.sqrt(1.0 / np.sum(w)))
    return yaw, sd


def polynomial_fit(
    gnss: GnssFixes,
    ahrs: AhrsSolution,
    *,
    antenna_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    hs: GnssFixes | None = None,
    imu: ImuSamples | None = None,
    settings: PolynomialSettings | None = None,
    model: AhrsModel | None = None,
) -> tuple[Trajectory, PolynomialReport]:
    """Method "polynomial" (:func:`polynomial_trajectory`) with the report of what it did."""
    st = settings or PolynomialSettings()
    mdl = model or AhrsModel()
    hs_filled: list[tuple[float, float]] = []
    n_dup = 0
    if len(gnss) > 1:
        dup = np.concatenate([[False], np.diff(gnss.t_gps_s) <= 0])
        n_dup = int(dup.sum())
        gnss = gnss.select(~dup)
    if hs is not None and len(hs):
        from mobilemap.trajectory.registration import fill_rtk_gaps

        hs = hs.select(np.concatenate([[True], np.diff(hs.t_gps_s) > 0]))
        fill = fill_rtk_gaps(
            gnss, hs, mode=st.hs_mode, min_gap_s=st.hs_min_gap_s, window_s=st.hs_window_s
        )
        gnss, filled = fill.fixes, fill.filled
        hs_filled = list(fill.gaps)
    else:
        filled = np.zeros(len(gnss), dtype=bool)
    ok = np.isfinite(gnss.lat_rad) & np.isfinite(gnss.h_m) & (gnss.quality != 0)
    g = gnss.select(ok)
    filled = filled[ok]
    n_min = 2 * (st.min_degree + 1)
    if len(g) < n_min:
        raise EstimationError(
            f"polynomial method: {len(g)} valid GNSS fixes, expected at least {n_min}"
        )
    if len(ahrs) < 2:
        raise EstimationError(f"polynomial method: {len(ahrs)} AHRS epochs, expected >= 2")
    inside = (ahrs.t_gps_s >= g.t_gps_s[0]) & (ahrs.t_gps_s <= g.t_gps_s[-1])
    if not inside.any():
        raise EstimationError(
            f"polynomial method: the AHRS epochs [{ahrs.t_gps_s[0]:.3f}, "
            f"{ahrs.t_gps_s[-1]:.3f}] s do not overlap the GNSS fixes "
            f"[{g.t_gps_s[0]:.3f}, {g.t_gps_s[-1]:.3f}] s"
        )
    a = ahrs.select(inside)
    lat0, lon0, h0 = g.lat_rad[0], g.lon_rad[0], g.h_m[0]
    ned = np.stack(frames.geodetic2ned(g.lat_rad, g.lon_rad, g.h_m, lat0, lon0, h0), axis=-1)
    var = _fix_var(g)
    t = g.t_gps_s
    # fixes that can pin a velocity bridge: RTK fixed/float and registered HS fixes
    ref = np.isin(g.quality, [int(FixQuality.RTK_FIXED), int(FixQuality.RTK_FLOAT)]) | filled
    if ref.sum() < 2:
        ref = np.ones(len(g), dtype=bool)

    # 1. motion/static separation (8.1.1.1): rates and GNSS track must both say "at rest"
    moving = detect_motion_gnss(
        t,
        ned,
        var,
        window_s=2.0 * st.motion_window_s,
        k_sigma=st.static_k_sigma,
        min_static_s=st.min_static_s,
        min_moving_s=st.min_moving_s,
    )
    # no RTK reference fix (a registered HS fix is metres off): nothing says the platform rests
    moving |= ~ref | filled
    moving_gnss = moving.copy()
    source = "gnss"
    if imu is not None and len(imu) > 1:
        m_imu = detect_motion(
            imu,
            threshold_dps=st.motion_threshold_dps,
            window_s=st.motion_window_s,
            noise_factor=st.motion_noise_factor,
            min_static_s=st.min_static_s,
            min_moving_s=st.min_moving_s,
        )
        j = np.clip(np.searchsorted(imu.t_gps_s, t), 0, len(imu) - 1)
        in_imu = (t >= imu.t_gps_s[0]) & (t <= imu.t_gps_s[-1])
        moving |= np.where(in_imu, m_imu[j], False)
        source = "imu"
    dt_fix = float(np.median(np.diff(t)))
    min_n = max(int(round(st.min_static_s / dt_fix)), 1)
    moving = clean_runs(moving, 1, min_n)
    static_iv = _static_intervals(t, moving, st)
    # the heading holds where the track is at rest and the rates show no turn (a vibration
    # blip of the motion test does not end it)
    turning = moving_gnss.copy()
    if imu is not None and len(imu) > 1:
        m_turn = detect_motion(
            imu,
            threshold_dps=st.motion_threshold_dps,
            window_s=st.motion_window_s,
            min_static_s=st.min_static_s,
            min_moving_s=st.min_moving_s,
            turns_only=True,
        )
        turning |= np.where(in_imu, m_turn[j], False)
    hold_iv = _static_intervals(t, clean_runs(turning, 1, min_n), st)

    # 2. long gaps between reference fixes: bridged with the AHRS velocities (8.1.1.3.3)
    has_vel = bool(np.all(np.isfinite(a.vel_ned_mps)))
    keep = np.ones(t.size, dtype=bool)
    tb_, pb_, vb_ = [], [], []
    bridged, unbridged = [], []
    # with ``bridge_hs_gaps`` the gaps of the RTK itself are bridged and the registered HS
    # fixes inside are kept beside the bridge (the fit weighs both)
    ir = np.flatnonzero(ref & ~filled) if st.bridge_hs_gaps else np.flatnonzero(ref)
    if ir.size < 2:
        ir = np.flatnonzero(ref)
    for jg in np.flatnonzero(np.diff(t[ir]) > st.bridge_gap_s):
        k0, k1 = ir[jg], ir[jg + 1]
        sel = (a.t_gps_s > t[k0]) & (a.t_gps_s < t[k1])
        if not has_vel or sel.sum() < 2:
            unbridged.append((float(t[k0]), float(t[k1])))
            continue
        tq = np.concatenate([[t[k0]], a.t_gps_s[sel], [t[k1]]])
        vq = np.vstack([np.interp(tq, a.t_gps_s, a.vel_ned_mps[:, c]) for c in range(3)]).T
        pb, _ = bridge_gap(tq, vq, np.full(tq.size, st.vel_sd_mps**2), ned[k0], ned[k1])
        # the AHRS velocity error is correlated over the gap (it is a filter output):
        # sd of the closed bridge ~ vel_sd * 2 tau (T - tau) / T, zero at the ends
        tau = tq - tq[0]
        span = tq[-1] - tq[0]
        vb = (st.vel_sd_mps * 2.0 * tau * (span - tau) / span) ** 2
        # the low-precision fixes inside (which delimit the outage) give way to the bridge
        keep[k0 + 1 : k1] = filled[k0 + 1 : k1]
        tb_.append(tq[1:-1])
        pb_.append(pb[1:-1])
        vb_.append(vb[1:-1, None] + 0.5 * (var[k0] + var[k1])[None, :])
        bridged.append((float(t[k0]), float(t[k1])))
    gap_iv = bridged + [iv for iv in hs_filled if not any(b[0] <= iv[0] < b[1] for b in bridged)]
    t_all = np.concatenate([t[keep], *tb_])
    order = np.argsort(t_all, kind="stable")
    t_all = t_all[order]
    p_all = np.concatenate([ned[keep], *pb_])[order]
    v_all = np.concatenate([var[keep], *vb_])[order]
    sd_h = np.sqrt(0.5 * (v_all[:, 0] + v_all[:, 1]))

    # 3. pieces: static periods, then the moving ones cut by segments and eq. 8.7
    edges = [float(t_all[0])]
    static_flags: list[bool] = []
    for s0, s1 in static_iv:
        if s0 > edges[-1]:
            static_flags.append(False)
            edges.append(s0)
        static_flags.append(True)
        edges.append(s1)
    if edges[-1] < t_all[-1]:
        static_flags.append(False)
        edges.append(float(t_all[-1]))
    cand: list[tuple[float, bool]] = []
    for k, is_static in enumerate(static_flags):
        e0, e1 = edges[k], edges[k + 1]
        cand.append((e0, is_static))
        if is_static:
            continue
        inner = _moving_breaks(t_all, p_all[:, :2], sd_h, e0, e1, a, st)
        # a gap's ends are breaks (8.1.1.3.3: the intervals between fixes), and the filled
        # track inside is cut every gap_piece_s: one cubic cannot follow a long bridge
        for g0, g1 in gap_iv:
            n_k = max(int(np.ceil((g1 - g0) / st.gap_piece_s)), 1) if st.gap_piece_s > 0 else 1
            inner += [x for x in g0 + (g1 - g0) * np.arange(n_k + 1) / n_k if e0 < x < e1]
        if st.max_piece_s is not None and st.max_piece_s > 0:
            pts = np.sort(np.asarray([e0, *inner, e1]))
            for b0, b1 in zip(pts[:-1], pts[1:], strict=True):
                n_k = int(np.ceil((b1 - b0) / st.max_piece_s))
                inner.extend(list(b0 + (b1 - b0) * np.arange(1, n_k) / n_k))
        cand += [(float(x), False) for x in sorted(set(inner)) if e0 < x < e1]

    # every piece keeps enough fixes for its coefficients (a static one: 3); a break that
    # leaves fewer is dropped and the piece runs on (a static period then joins the moving
    # piece before it)
    def need(is_static: bool) -> int:
        return 3 if is_static else 2 * (st.max_degree + 1)

    tb = [t_all[0]]
    is_static_piece = [cand[0][1]]
    for b, st_next in cand[1:]:
        if np.sum((t_all > tb[-1]) & (t_all <= b)) > need(is_static_piece[-1]):
            tb.append(b)
            is_static_piece.append(st_next)
    while len(tb) > 1 and np.sum(t_all > tb[-1]) <= need(is_static_piece[-1]):
        tb.pop()  # the last piece too short: it joins the one before
        is_static_piece.pop()
    tb.append(t_all[-1] + 1e-9)
    tb_arr = np.asarray(tb)
    fixed = {i: 0 for i, f in enumerate(is_static_piece) if f}

    # 4. C1 multi-polynomial per coordinate, degree from the residuals
    pos = np.zeros((a.t_gps_s.size, 3))
    var_out = np.zeros((a.t_gps_s.size, 3))
    degrees = np.zeros((len(is_static_piece), 3), dtype=int)
    for c in range(3):
        w = 1.0 / v_all[:, c]
        k_c = choose_degree(
            t_all,
            p_all[:, c],
            w,
            st.max_degree,
            min_degree=st.min_degree,
            t_breaks=tb_arr,
            fixed_degrees=fixed,
        )
        deg = [0 if f else k_c for f in is_static_piece]
        degrees[:, c] = deg
        coef, tbb, s0 = fit_multi_polynomial(t_all, p_all[:, c], w, tb_arr, deg)
        pos[:, c] = eval_multi(coef, tbb, a.t_gps_s)
        # position variance from the fit: the piece's a posteriori variance factor (at
        # least 1) times the interpolated a priori variance of the observations
        resid = p_all[:, c] - eval_multi(coef, tbb, t_all)
        pc = np.clip(np.searchsorted(tbb, t_all, side="right") - 1, 0, tbb.size - 2)
        num = np.bincount(pc, weights=w * resid**2, minlength=tbb.size - 1)
        cnt = np.bincount(pc, minlength=tbb.size - 1)
        dof_p = np.maximum(cnt - (np.asarray(deg) + 1) + 2.0, 1.0)  # C0+C1 give back 2
        s0_p = np.sqrt(np.where(cnt > 0, num / dof_p, s0**2))
        pq = np.clip(np.searchsorted(tbb, a.t_gps_s, side="right") - 1, 0, tbb.size - 2)
        local = np.interp(a.t_gps_s, t_all, v_all[:, c])
        var_out[:, c] = np.maximum(s0_p[pq], 1.0) ** 2 * local
    r = frames.rpy2dcm(a.rpy_rad)
    pos = pos - r @ np.asarray(antenna_lever_arm_b_m, dtype=float)
    lat, lon, h = frames.ned2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], lat0, lon0, h0)
    cov_pos = np.zeros((pos.shape[0], 3, 3))
    idx = np.arange(3)
    cov_pos[:, idx, idx] = var_out
    rpy = a.rpy_rad.copy()
    cov_rpy = ahrs_attitude_cov(a.t_gps_s, g.t_gps_s, mdl)
    if st.fuse_dr_heading:
        from mobilemap.trajectory.heading import dr_heading, fuse_heading, smooth_heading_bias

        dr = dr_heading(
            a.t_gps_s,
            pos[:, :2],
            cov_pos[:, :2, :2],
            window_s=st.dr_window_s,
            min_chord_m=st.dr_min_chord_m,
            end_correlation=st.dr_end_correlation,
        )
        sd_a = np.sqrt(cov_rpy[:, 2, 2])
        if st.heading_bias_tau_s > 0:
            yaw, sd_yaw, _ = smooth_heading_bias(rpy[:, 2], sd_a, dr, tau_s=st.heading_bias_tau_s)
        else:
            yaw, sd_yaw, _ = fuse_heading(rpy[:, 2], sd_a, dr)
        if st.static_yaw_hold:
            yaw, sd_yaw = _hold_static_yaw(a.t_gps_s, yaw, sd_yaw, hold_iv)
        rpy[:, 2] = yaw
        cov_rpy[:, 2, 2] = sd_yaw**2
    traj = Trajectory(
        t_gps_s=a.t_gps_s,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        rpy_rad=rpy,
        vel_ned_mps=a.vel_ned_mps if has_vel else None,  # type: ignore[arg-type]
        cov_pos_ned_m2=cov_pos,
        cov_rpy_rad2=cov_rpy,
        method="polynomial",
    )
    rep = PolynomialReport(
        static_intervals=[(float(tb_arr[i]), float(tb_arr[i + 1])) for i in fixed],
        t_breaks=tb_arr,
        degrees=degrees,
        n_fixes=len(g),
        n_duplicates=n_dup,
        hs_filled=hs_filled,
        bridged=bridged,
        unbridged=unbridged,
        motion_source=source,
    )
    return traj, rep


def polynomial_trajectory(
    gnss: GnssFixes,
    ahrs_solution: AhrsSolution,
    *,
    antenna_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    hs: GnssFixes | None = None,
    settings: PolynomialSettings | None = None,
    imu: ImuSamples | None = None,
    model: AhrsModel | None = None,
) -> Trajectory:
    """Method "polynomial": the thesis' chain (8.1) at the AHRS epochs.

    1. with a high-sensitivity track ``hs``, every gap of the RTK fixed/float fixes longer than
       ``hs_min_gap_s`` is filled with HS fixes registered onto the RTK track by a rigid
       transform fitted on the pairs near the gap (8.1.2, eq. 8.14,
       :func:`mobilemap.trajectory.registration.fill_rtk_gaps`), weighted by the
       registration's covariance;
    2. the static periods are separated from the motion (8.1.1.1): the angular rates of
       ``imu`` (:func:`detect_motion`; the A1 rates of the AHRS in the pipeline) and the GNSS
       track (:func:`detect_motion_gnss`) must both show rest; each static period is one
       constant piece, whose moving neighbours start or end at zero velocity;
    3. the gaps longer than ``bridge_gap_s`` are bridged with positions integrated from the
       AHRS velocities (eq. 8.13) when the AHRS solution carries them (the RTK gaps, beside
       the HS fixes, with ``bridge_hs_gaps``; else those the HS left);
    4. each moving period is cut at its straight/curve transitions (10.3), the straight parts
       by eq. 8.7, then every piece by eq. 8.7 with its polynomial of time as the line
       (:func:`split_by_residuals`: a polynomial of time needs breaks where the speed changes,
       which a straight track's geometry does not show);
    5. C1-continuous polynomials (eq. 8.8-8.12) are fitted per coordinate, the degree chosen
       from the residuals (:func:`choose_degree`);
    6. the AHRS heading is fused with the dead-reckoning heading of the fitted track
       (eq. 8.15-8.17, :mod:`mobilemap.trajectory.heading`) when ``fuse_dr_heading``, so the
       yaw is observed whenever the platform moves; roll and pitch are the AHRS's.

    Position covariance: the a priori variance of the observations, interpolated to the
    epoch, scaled by the a posteriori variance factor of the piece the epoch is in (at least 1).
    The settings are :class:`PolynomialSettings`; :func:`polynomial_fit` also returns the
    :class:`PolynomialReport`.

    Raises
    ------
    EstimationError
        Too few valid fixes, or AHRS epochs that do not overlap the fixes.
    """
    return polynomial_fit(
        gnss,
        ahrs_solution,
        antenna_lever_arm_b_m=antenna_lever_arm_b_m,
        hs=hs,
        imu=imu,
        settings=settings,
        model=model,
    )[0]
