"""The thesis' polynomial trajectory methods (8.1.1.1-8.1.1.3).

- :func:`detect_motion`: static/moving separation from the angular rate (8.1.1.1, 0.2 deg/s);
- :func:`fit_polynomial`: weighted least-squares polynomial of time per coordinate, with
  centroid reduction (eq. 8.1-8.6), weights ``1 / v_i`` from the receiver's quality;
- :func:`choose_degree`: the degree with the smallest a posteriori variance of unit weight;
- :func:`split_track`: recursive splitting at the farthest weighted point from the chord
  (eq. 8.7) while it exceeds the threshold (1 % of the track length);
- :func:`fit_multi_polynomial`: one polynomial per piece with C0 and C1 continuity at the
  breaks (eq. 8.8-8.12), solved jointly as an equality-constrained least squares;
- :func:`bridge_gap`: filling a long GNSS gap by integrating AHRS velocities (eq. 8.13), the
  closure error distributed in proportion to the accumulated velocity variance;
- :func:`polynomial_trajectory`: the method "polynomial": positions of the multi-polynomial fit
  at the AHRS epochs, attitude and its covariance from the AHRS model
  (:mod:`mobilemap.trajectory.ahrs`), position covariance from the fit residuals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples, Trajectory
from mobilemap.trajectory.ahrs import AhrsModel, _fix_var, ahrs_attitude_cov

__all__ = [
    "PolyFit",
    "bridge_gap",
    "choose_degree",
    "detect_motion",
    "fit_multi_polynomial",
    "fit_polynomial",
    "polynomial_trajectory",
    "split_track",
]


def detect_motion(
    imu: ImuSamples, *, threshold_dps: float = 0.2, window_s: float = 1.0
) -> np.ndarray:
    """Moving samples (N,) bool: the smoothed vertical angular rate departs from its static level.

    The rate about z is averaged over ``window_s``; its level at rest (median of the first and
    last seconds, which the survey protocol keeps static) is removed, then thresholded (fig. 8.3).
    """
    t = imu.t_gps_s
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    w = max(int(round(window_s / dt)), 1)
    wz = np.convolve(imu.gyro_radps[:, 2], np.ones(w) / w, mode="same")
    n0 = min(len(t), w * 3)
    level = np.median(np.concatenate([wz[:n0], wz[-n0:]]))
    dev = np.abs(wz - level)
    # the turn rate alone misses straight stretches: also use the rate noise (vibration)
    sd = np.sqrt(
        np.maximum(np.convolve(imu.gyro_radps[:, 2] ** 2, np.ones(w) / w, "same") - wz**2, 0.0)
    )
    sd0 = np.median(np.concatenate([sd[:n0], sd[-n0:]]))
    return np.asarray((dev > np.radians(threshold_dps)) | (sd > 1.5 * sd0))


@dataclass(frozen=True)
class PolyFit:
    """A polynomial of time with centroid reduction: ``x = x_c + sum a_j (t - t_c)^j``."""

    coef: np.ndarray  # (k+1,) low order first
    t_c: float
    x_c: float
    sigma0: float  # a posteriori sd of unit weight

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return self.x_c + np.polynomial.polynomial.polyval(np.asarray(t) - self.t_c, self.coef)


def fit_polynomial(t: np.ndarray, x: np.ndarray, w: np.ndarray, degree: int) -> PolyFit:
    """Weighted least-squares polynomial (eq. 8.4), ``w = 1 / v_i`` (eq. 8.5), centroid reduced.

    Raises
    ------
    EstimationError
        Fewer points than coefficients.
    """
    if t.size <= degree:
        raise EstimationError(
            f"polynomial of degree {degree} needs > {degree} points, got {t.size}"
        )
    t_c = float(np.average(t, weights=w))
    x_c = float(np.average(x, weights=w))
    v = np.vander(t - t_c, degree + 1, increasing=True)
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(v * sw[:, None], (x - x_c) * sw, rcond=None)
    r = x - x_c - v @ coef  # eq. 8.6
    dof = max(t.size - degree - 1, 1)
    return PolyFit(coef, t_c, x_c, float(np.sqrt(np.sum(w * r * r) / dof)))


def choose_degree(t: np.ndarray, x: np.ndarray, w: np.ndarray, max_degree: int = 7) -> int:
    """Degree (1..max) minimising the a posteriori variance of unit weight of the fit."""
    best, best_s = 1, np.inf
    for k in range(1, min(max_degree, t.size - 2) + 1):
        s = fit_polynomial(t, x, w, k).sigma0
        if s < best_s * 0.98:  # a higher degree must improve clearly
            best, best_s = k, s
    return best


def split_track(
    xy: np.ndarray, v: np.ndarray, threshold_m: float | None = None, *, min_points: int = 10
) -> list[int]:
    """Break indices of the recursive splitting of eq. 8.7.

    A line ``y = a1 x + a0`` (here as the chord in any orientation) is fitted to each piece;
    the point of largest weighted distance ``d_i / v_i`` splits it while the distance exceeds
    ``threshold_m`` (default 1 % of the track length).

    Parameters
    ----------
    xy : (N, 2) m, planar track
    v : (N,) positional precision of each point (m; its inverse weights the distance)

    Returns
    -------
    Sorted indices of the breaks (0 and N-1 included).
    """
    n = xy.shape[0]
    if threshold_m is None:
        threshold_m = 0.01 * float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    vn = v / np.median(v)
    breaks = {0, n - 1}

    def rec(i0: int, i1: int) -> None:
        if i1 - i0 < 2 * min_points:
            return
        seg = xy[i0 : i1 + 1]
        w = 1.0 / vn[i0 : i1 + 1]
        c = np.average(seg, axis=0, weights=w)
        # weighted total-least-squares line: direction of largest spread
        cov = np.cov((seg - c).T, aweights=w)
        _, vecs = np.linalg.eigh(cov)
        nrm = vecs[:, 0]
        d = np.abs((seg - c) @ nrm) * w  # eq. 8.7: distance to the line over the precision
        k = int(np.argmax(d[min_points:-min_points])) + min_points
        if d[k] > threshold_m:
            breaks.add(i0 + k)
            rec(i0, i0 + k)
            rec(i0 + k, i1)

    rec(0, n - 1)
    return sorted(breaks)


def fit_multi_polynomial(
    t: np.ndarray, x: np.ndarray, w: np.ndarray, t_breaks: np.ndarray, degree: int = 3
) -> tuple[np.ndarray, np.ndarray, float]:
    """C1-continuous piecewise polynomial fit (eq. 8.8-8.12), all pieces solved jointly.

    Each piece ``p`` is ``x = sum_j a_pj (t - t_p)^j`` on ``[t_breaks[p], t_breaks[p+1]]``;
    value and first derivative are equal at every inner break. The weighted normal equations
    are solved in the null space of the constraints (exact continuity).

    Returns
    -------
    coef : (P, degree + 1)
    t_breaks : (P + 1,) s
    sigma0 : a posteriori sd of unit weight
    """
    tb = np.asarray(t_breaks, dtype=float)
    p_n = tb.size - 1
    k1 = degree + 1
    nc = p_n * k1
    piece = np.clip(np.searchsorted(tb, t, side="right") - 1, 0, p_n - 1)
    a = np.zeros((t.size, nc))
    x_c = float(np.average(x, weights=w))
    for p in range(p_n):
        sel = piece == p
        a[sel, p * k1 : (p + 1) * k1] = np.vander(t[sel] - tb[p], k1, increasing=True)
    c_rows = []
    for p in range(p_n - 1):
        d = tb[p + 1] - tb[p]
        pw = d ** np.arange(k1)
        row0 = np.zeros(nc)
        row0[p * k1 : (p + 1) * k1] = pw
        row0[(p + 1) * k1] = -1.0  # value continuity (8.8, 8.11)
        row1 = np.zeros(nc)
        row1[p * k1 + 1 : (p + 1) * k1] = np.arange(1, k1) * d ** np.arange(k1 - 1)
        row1[(p + 1) * k1 + 1] = -1.0  # slope continuity (8.9, 8.12)
        c_rows += [row0, row1]
    sw = np.sqrt(w)
    if c_rows:
        # homogeneous equality constraints C a = 0: solve in their null space, exactly
        from scipy.linalg import null_space

        z = null_space(np.array(c_rows))
        y = np.linalg.lstsq((a @ z) * sw[:, None], (x - x_c) * sw, rcond=None)[0]
        coef = z @ y
    else:
        coef = np.linalg.lstsq(a * sw[:, None], (x - x_c) * sw, rcond=None)[0]
    r = x - x_c - a @ coef
    dof = max(t.size - nc + len(c_rows), 1)
    coef = coef.reshape(p_n, k1)
    coef[:, 0] += x_c
    return coef, tb, float(np.sqrt(np.sum(w * r * r) / dof))


def _eval_multi(coef: np.ndarray, tb: np.ndarray, t: np.ndarray) -> np.ndarray:
    p = np.clip(np.searchsorted(tb, t, side="right") - 1, 0, coef.shape[0] - 1)
    dt = t - tb[p]
    out = np.zeros(t.size)
    for j in range(coef.shape[1] - 1, -1, -1):
        out = out * dt + coef[p, j]
    return out


def bridge_gap(
    t: np.ndarray,
    vel_ned_mps: np.ndarray,
    var_vel: np.ndarray,
    p_start: np.ndarray,
    p_end: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions across a GNSS gap from velocities (eq. 8.13), closed on the next fix.

    Parameters
    ----------
    t : (M,) s, epochs from the fix before the gap (t[0]) to the fix after (t[-1])
    vel_ned_mps : (M, 3) velocities (AHRS), var_vel : (M,) their variance, (m/s)^2
    p_start, p_end : (3,) NED positions of the bracketing fixes

    Returns
    -------
    pos : (M, 3), var : (M,) m^2 variance of the bridged positions
    """
    dt = np.diff(t)
    step = 0.5 * (vel_ned_mps[1:] + vel_ned_mps[:-1]) * dt[:, None]
    pos = p_start + np.vstack([np.zeros((1, 3)), np.cumsum(step, axis=0)])
    step_var = 0.5 * (var_vel[1:] + var_vel[:-1]) * dt**2
    acc_var = np.concatenate([[0.0], np.cumsum(step_var)])
    total = acc_var[-1] if acc_var[-1] > 0 else 1.0
    share = acc_var / total  # closure error distributed by the velocity uncertainty
    closure = pos[-1] - p_end
    pos = pos - share[:, None] * closure[None, :]
    var = acc_var * (1.0 - share)  # bridge variance: random walk pinned at both ends
    return pos, var


def polynomial_trajectory(
    gnss: GnssFixes,
    ahrs: AhrsSolution,
    *,
    antenna_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    degree: int = 3,
    split_threshold_m: float | None = None,
    bridge_gap_s: float = 10.0,
    model: AhrsModel | None = None,
    vel_sd_mps: float = 0.1,
    hs: GnssFixes | None = None,
    hs_min_gap_s: float = 1.0,
    hs_window_s: float = 60.0,
    max_piece_s: float | None = None,
    fuse_dr_heading: bool = True,
    dr_window_s: float = 1.0,
) -> Trajectory:
    """Method "polynomial": C1 multi-polynomial fit of the GNSS track at the AHRS epochs.

    The thesis' chain (8.1):

    1. with a high-sensitivity track ``hs``, every gap of the RTK fixed/float fixes longer than
       ``hs_min_gap_s`` is filled with HS fixes registered onto the RTK track by a rigid
       transform fitted on the pairs within ``hs_window_s`` of the gap (8.1.2, eq. 8.14,
       :func:`mobilemap.trajectory.registration.fill_rtk_gaps`); their weights come from the
       registration's covariance;
    2. the remaining gaps longer than ``bridge_gap_s`` are bridged with positions integrated
       from the AHRS velocities (eq. 8.13) when the AHRS solution carries them;
    3. the track is cut by eq. 8.7 (and, when ``max_piece_s`` is given, at least that often,
       so a cubic can follow the curves: an option beyond the thesis) and fitted by
       C1-continuous polynomials (eq. 8.8-8.12);
    4. the AHRS heading is fused with the dead-reckoning heading of the fitted track
       (eq. 8.15-8.17, :mod:`mobilemap.trajectory.heading`) when ``fuse_dr_heading``; roll and
       pitch are the AHRS's.

    Position covariance: the a priori variance of the observations, interpolated to the
    epoch, scaled by the a posteriori variance factor of the piece the epoch is in (at least 1).

    Raises
    ------
    EstimationError
        Too few valid fixes.
    """
    mdl = model or AhrsModel()
    if hs is not None and len(hs):
        from mobilemap.trajectory.registration import fill_rtk_gaps

        fill = fill_rtk_gaps(gnss, hs, min_gap_s=hs_min_gap_s, window_s=hs_window_s)
        gnss, filled = fill.fixes, fill.filled
    else:
        filled = np.zeros(len(gnss), dtype=bool)
    ok = np.isfinite(gnss.lat_rad) & np.isfinite(gnss.h_m) & (gnss.quality != 0)
    g = gnss.select(ok)
    # fixes that can pin a velocity bridge: RTK fixed/float and registered HS fixes
    ref = np.isin(g.quality, [int(FixQuality.RTK_FIXED), int(FixQuality.RTK_FLOAT)]) | filled[ok]
    if ref.sum() < 2:
        ref = np.ones(len(g), dtype=bool)
    if len(g) < 2 * (degree + 1):
        raise EstimationError(f"polynomial method: {len(g)} valid fixes, too few")
    inside = (ahrs.t_gps_s >= g.t_gps_s[0]) & (ahrs.t_gps_s <= g.t_gps_s[-1])
    a = ahrs.select(inside)
    lat0, lon0, h0 = g.lat_rad[0], g.lon_rad[0], g.h_m[0]
    ned = np.stack(frames.geodetic2ned(g.lat_rad, g.lon_rad, g.h_m, lat0, lon0, h0), axis=-1)
    var = _fix_var(g)
    t = g.t_gps_s
    # bridge long gaps with AHRS velocities (8.1.1.3.3)
    has_vel = bool(np.all(np.isfinite(a.vel_ned_mps)))
    keep = np.ones(t.size, dtype=bool)
    tb_, pb_, vb_ = [], [], []
    if has_vel:
        # gaps between pinning fixes; the low-precision fixes inside (RTK single, which
        # delimit the outage, 8.1.1.3.3) are replaced by the bridge
        ir = np.flatnonzero(ref)
        for j in np.flatnonzero(np.diff(t[ir]) > bridge_gap_s):
            k0, k1 = ir[j], ir[j + 1]
            sel = (a.t_gps_s > t[k0]) & (a.t_gps_s < t[k1])
            if sel.sum() < 2:
                continue
            tq = np.concatenate([[t[k0]], a.t_gps_s[sel], [t[k1]]])
            vq = np.vstack([np.interp(tq, a.t_gps_s, a.vel_ned_mps[:, c]) for c in range(3)]).T
            pb, _ = bridge_gap(tq, vq, np.full(tq.size, vel_sd_mps**2), ned[k0], ned[k1])
            # the AHRS velocity error is correlated over the gap (it is a filter output):
            # sd of the closed bridge ~ vel_sd * 2 tau (T - tau) / T, zero at the ends
            tau = tq - tq[0]
            span = tq[-1] - tq[0]
            vb = (vel_sd_mps * 2.0 * tau * (span - tau) / span) ** 2
            keep[k0 + 1 : k1] = False
            tb_.append(tq[1:-1])
            pb_.append(pb[1:-1])
            vb_.append(vb[1:-1, None] + 0.5 * (var[k0] + var[k1])[None, :])
    tt, pp, vv = [t[keep], *tb_], [ned[keep], *pb_], [var[keep], *vb_]
    t_all = np.concatenate(tt)
    order = np.argsort(t_all, kind="stable")
    t_all = t_all[order]
    p_all = np.concatenate(pp)[order]
    v_all = np.concatenate(vv)[order]
    v_h = np.sqrt(0.5 * (v_all[:, 0] + v_all[:, 1]))
    brk = split_track(p_all[:, :2], v_h, split_threshold_m)
    # pieces need enough points for their coefficients
    cand = [t_all[b] for b in brk[1:-1]]
    if max_piece_s is not None and max_piece_s > 0:
        # a cubic follows a curve only over a short span: add regular breaks
        edges = np.concatenate([[t_all[0]], np.sort(cand), [t_all[-1]]])
        for e0, e1 in zip(edges[:-1], edges[1:], strict=True):
            k = int(np.ceil((e1 - e0) / max_piece_s))
            cand.extend(list(e0 + (e1 - e0) * np.arange(1, k) / k))
    tb = [t_all[0]]
    for b in np.sort(np.asarray(cand, dtype=float)):
        # pieces need enough points for their coefficients
        if np.sum((t_all > tb[-1]) & (t_all <= b)) > 2 * (degree + 1):
            tb.append(float(b))
    tb.append(t_all[-1] + 1e-9)
    tb_arr = np.asarray(tb)
    pos = np.zeros((a.t_gps_s.size, 3))
    var_out = np.zeros((a.t_gps_s.size, 3))
    for c in range(3):
        w = 1.0 / v_all[:, c]
        coef, tbb, s0 = fit_multi_polynomial(t_all, p_all[:, c], w, tb_arr, degree)
        pos[:, c] = _eval_multi(coef, tbb, a.t_gps_s)
        # position variance from the fit: the piece's a posteriori variance factor (at
        # least 1) times the interpolated a priori variance of the observations
        resid = p_all[:, c] - _eval_multi(coef, tbb, t_all)
        pc = np.clip(np.searchsorted(tbb, t_all, side="right") - 1, 0, tbb.size - 2)
        num = np.bincount(pc, weights=w * resid**2, minlength=tbb.size - 1)
        cnt = np.bincount(pc, minlength=tbb.size - 1)
        dof_p = np.maximum(cnt - (degree + 1) + 2.0, 1.0)  # C0+C1 give back 2 per break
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
    if fuse_dr_heading:
        from mobilemap.trajectory.heading import dr_heading, fuse_heading

        # the fit's errors 1 s apart are strongly correlated (pieces of up to max_piece_s)
        dr = dr_heading(
            a.t_gps_s, pos[:, :2], cov_pos[:, :2, :2], window_s=dr_window_s, end_correlation=0.95
        )
        yaw, sd_yaw, _ = fuse_heading(rpy[:, 2], np.sqrt(cov_rpy[:, 2, 2]), dr)
        rpy[:, 2] = yaw
        cov_rpy[:, 2, 2] = sd_yaw**2
    return Trajectory(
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
