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

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples, Trajectory
from mobilemap.trajectory.ahrs import AhrsModel, _fix_var, ahrs_attitude_cov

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


def _clean_runs(mask: np.ndarray, min_true: int, min_false: int) -> np.ndarray:
    """``mask`` with its False runs shorter than ``min_false`` and then its True runs shorter
    than ``min_true`` flipped (a short pause is still motion, a blip is still rest)."""
    out = np.asarray(mask, dtype=bool).copy()
    for value, min_n in ((False, min_false), (True, min_true)):
        if out.size == 0:
            break
        cut = np.flatnonzero(np.diff(out.astype(np.int8)) != 0) + 1
        starts = np.concatenate([[0], cut])
        ends = np.concatenate([cut, [out.size]])
        for a, b in zip(starts, ends, strict=True):
            # the runs touching the record's ends are kept: the protocol's static periods
            if out[a] == value and b - a < min_n and a > 0 and b < out.size:
                out[a:b] = not value
    return out


def detect_motion(
    imu: ImuSamples,
    *,
    threshold_dps: float = 0.2,
    window_s: float = 1.0,
    noise_factor: float = 1.5,
    min_static_s: float = 3.0,
    min_moving_s: float = 1.0,
    turns_only: bool = False,
) -> np.ndarray:
    """Moving samples (N,) bool from the angular rates (8.1.1.1, fig. 8.3).

    Two tests on windows of ``window_s``: the mean rate about z departs from its level at rest
    by more than ``threshold_dps`` (the thesis' 0.2 deg/s: turns), or the rate noise of the
    three axes (their windowed sd, root mean square over the axes) exceeds ``noise_factor``
    times its level at rest (the vibration of a moving platform: straight stretches, where the
    turn rate alone sees nothing). The levels at rest are the medians over the first and last
    three windows, which the survey protocol keeps static. Static runs shorter than
    ``min_static_s`` (a wobble of the noise test) count as moving, then moving runs shorter than
    ``min_moving_s`` as static. ``turns_only`` keeps the first test alone (the platform
    turning, whether it moves or not).

    Parameters
    ----------
    imu : ImuSamples, rates in rad/s
    threshold_dps : deg/s
    window_s, min_static_s, min_moving_s : s

    Returns
    -------
    (N,) bool, True while moving
    """
    t = imu.t_gps_s
    n = t.size
    if n < 2:
        return np.zeros(n, dtype=bool)
    dt = float(np.median(np.diff(t)))
    w = max(int(round(window_s / dt)), 1)
    k = np.ones(w) / w
    g = imu.gyro_radps
    wz = np.convolve(g[:, 2], k, mode="same")
    n0 = min(n, w * 3)
    ends = np.concatenate([np.arange(n0), np.arange(n - n0, n)])
    dev = np.abs(wz - np.median(wz[ends]))
    var = np.zeros(n)
    for c in range(3):
        m = np.convolve(g[:, c], k, "same")
        var += np.maximum(np.convolve(g[:, c] ** 2, k, "same") - m**2, 0.0)
    sd = np.sqrt(var / 3.0)
    sd0 = float(np.median(sd[ends]))
    raw = dev > np.radians(threshold_dps)
    if not turns_only:
        raw |= sd > noise_factor * sd0
    return _clean_runs(
        raw, max(int(round(min_moving_s / dt)), 1), max(int(round(min_static_s / dt)), 1)
    )


def detect_motion_gnss(
    t_gps_s: np.ndarray,
    pos_ned_m: np.ndarray,
    var_ned_m2: np.ndarray,
    *,
    window_s: float = 2.0,
    k_sigma: float = 3.0,
    min_static_s: float = 3.0,
    min_moving_s: float = 1.0,
) -> np.ndarray:
    """Moving fixes (M,) bool when no angular rate is at hand: the horizontal chord over a
    centred ``window_s`` exceeds ``k_sigma`` times its sd (from the fixes' variances)."""
    t = np.asarray(t_gps_s, dtype=float)
    n = t.size
    if n < 2:
        return np.zeros(n, dtype=bool)
    ia = np.clip(np.searchsorted(t, t - 0.5 * window_s, side="left"), 0, n - 1)
    ib = np.clip(np.searchsorted(t, t + 0.5 * window_s, side="right") - 1, 0, n - 1)
    d = np.hypot(*(pos_ned_m[ib, :2] - pos_ned_m[ia, :2]).T)
    sd = np.sqrt(
        0.5 * (var_ned_m2[ia, 0] + var_ned_m2[ia, 1] + var_ned_m2[ib, 0] + var_ned_m2[ib, 1])
    )
    dt = float(np.median(np.diff(t)))
    return _clean_runs(
        d > k_sigma * sd,
        max(int(round(min_moving_s / dt)), 1),
        max(int(round(min_static_s / dt)), 1),
    )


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


def choose_degree(
    t: np.ndarray,
    x: np.ndarray,
    w: np.ndarray,
    max_degree: int = 7,
    *,
    min_degree: int = 1,
    t_breaks: np.ndarray | None = None,
    fixed_degrees: dict[int, int] | None = None,
    min_gain: float = 0.02,
) -> int:
    """Degree (``min_degree``..``max_degree``) with the smallest a posteriori sd of unit weight.

    The thesis chooses the degree "so that the residuals are smallest" (8.1.1.2); the sd of
    unit weight divides by the redundancy, so a higher degree must reduce the residuals more
    than it uses up degrees of freedom, and by at least ``min_gain`` (relative) to be taken.
    With ``t_breaks`` the fit is the C1 multi-polynomial (:func:`fit_multi_polynomial`) with
    that degree on every piece but those of ``fixed_degrees`` (piece index -> degree, e.g. 0
    for a static piece).
    """
    best, best_s = min_degree, np.inf
    for k in range(min_degree, max_degree + 1):
        try:
            if t_breaks is None:
                if t.size <= k + 1:
                    break
                s = fit_polynomial(t, x, w, k).sigma0
            else:
                deg = [k] * (len(t_breaks) - 1)
                for i, d in (fixed_degrees or {}).items():
                    deg[i] = d
                s = fit_multi_polynomial(t, x, w, t_breaks, deg)[2]
        except (EstimationError, np.linalg.LinAlgError):
            break
        if s < best_s * (1.0 - min_gain):
            best, best_s = k, s
    return best


def split_by_residuals(
    t: np.ndarray,
    xy: np.ndarray,
    sd: np.ndarray,
    *,
    degree: int = 3,
    threshold: float = 4.0,
    min_points: int = 10,
) -> list[int]:
    """Break indices of eq. 8.7's recursive splitting with the polynomial of time for the line.

    Eq. 8.7 splits at the point farthest from the piece's straight line, weighted by its
    precision, while that distance exceeds a threshold. A polynomial of time fits the positions
    only where the speed varies smoothly: a straight track with a stop or an acceleration
    needs breaks that no line in the plane shows. Here the piece's own model is fitted (degree
    ``degree`` in time on each horizontal axis) and the normalised distance
    ``|r_i| / sd_i`` of each point to it is the test: the piece is split at the largest one
    while it exceeds ``threshold`` (a sigma multiple), pieces keeping ``min_points`` points.

    Parameters
    ----------
    t : (N,) s
    xy : (N, 2) m, horizontal positions
    sd : (N,) m, horizontal one-sigma of each point

    Returns
    -------
    Sorted indices of the breaks (0 and N-1 included).
    """
    n = t.size
    breaks = {0, n - 1}
    stack = [(0, n - 1)]
    while stack:
        i0, i1 = stack.pop()
        if i1 - i0 + 1 <= 2 * min_points:
            continue
        tt = t[i0 : i1 + 1]
        ww = 1.0 / sd[i0 : i1 + 1] ** 2
        r2 = np.zeros(tt.size)
        for c in range(2):
            x = xy[i0 : i1 + 1, c]
            r2 += (x - fit_polynomial(tt, x, ww, degree)(tt)) ** 2
        d = np.sqrt(r2) / sd[i0 : i1 + 1]
        k = int(np.argmax(d[min_points:-min_points])) + min_points
        if d[k] > threshold:
            breaks.add(i0 + k)
            stack += [(i0, i0 + k), (i0 + k, i1)]
    return sorted(breaks)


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
    t: np.ndarray,
    x: np.ndarray,
    w: np.ndarray,
    t_breaks: np.ndarray,
    degree: int | Sequence[int] = 3,
) -> tuple[np.ndarray, np.ndarray, float]:
    """C1-continuous piecewise polynomial fit (eq. 8.8-8.12), all pieces solved jointly.

    Each piece ``p`` is ``x = sum_j a_pj (t - t_p)^j`` on ``[t_breaks[p], t_breaks[p+1]]``;
    value and first derivative are equal at every inner break. The weighted normal equations
    are solved in the null space of the constraints (exact continuity). ``degree`` is one
    degree for all pieces or one per piece; a piece of degree 0 is a constant (a static
    period), whose neighbours then start or end with a zero slope.

    Returns
    -------
    coef : (P, max degree + 1), zero beyond each piece's degree
    t_breaks : (P + 1,) s
    sigma0 : a posteriori sd of unit weight
    """
    tb = np.asarray(t_breaks, dtype=float)
    p_n = tb.size - 1
    deg = np.broadcast_to(np.asarray(degree, dtype=int), (p_n,))
    k1 = deg + 1
    off = np.concatenate([[0], np.cumsum(k1)])
    nc = int(off[-1])
    piece = np.clip(np.searchsorted(tb, t, side="right") - 1, 0, p_n - 1)
    span = np.diff(tb)
    x_c = float(np.average(x, weights=w))
    # basis in the piece's reduced time tau = (t - t_p) / L_p in [0, 1]: the normal matrix is
    # block diagonal and well conditioned; b_pj = a_pj L_p^j
    normal = np.zeros((nc, nc))
    rhs = np.zeros(nc)
    for p in range(p_n):
        sel = piece == p
        v = np.vander((t[sel] - tb[p]) / span[p], int(k1[p]), increasing=True)
        vw = v * w[sel, None]
        normal[off[p] : off[p + 1], off[p] : off[p + 1]] = vw.T @ v
        rhs[off[p] : off[p + 1]] = vw.T @ (x[sel] - x_c)
    c_rows = []
    for p in range(p_n - 1):
        j = np.arange(int(k1[p]))
        row0 = np.zeros(nc)
        row0[off[p] : off[p + 1]] = 1.0
        row0[off[p + 1]] = -1.0  # value continuity (8.8, 8.11)
        c_rows.append(row0)
        if k1[p] > 1 or k1[p + 1] > 1:
            row1 = np.zeros(nc)
            row1[off[p] + 1 : off[p + 1]] = j[1:] / span[p]
            if k1[p + 1] > 1:
                row1[off[p + 1] + 1] = -1.0 / span[p + 1]  # slope continuity (8.9, 8.12)
            c_rows.append(row1)
    if c_rows:
        # homogeneous equality constraints C b = 0: solve in their null space, exactly
        from scipy.linalg import null_space

        z = null_space(np.array(c_rows))
        y = np.linalg.solve(z.T @ normal @ z, z.T @ rhs)
        b_flat = z @ y
    else:
        b_flat = np.linalg.solve(normal, rhs)
    coef = np.zeros((p_n, int(k1.max())))
    for p in range(p_n):
        coef[p, : k1[p]] = b_flat[off[p] : off[p + 1]] / span[p] ** np.arange(int(k1[p]))
    coef[:, 0] += x_c
    r = x - _eval_multi(coef, tb, t)
    dof = max(t.size - nc + len(c_rows), 1)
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
    1.04 m with the bridge alone).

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
    report: dict[str, Any] = {}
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
        report["hs_filled"] = list(fill.gaps)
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
    moving |= ~ref  # no reference fix: nothing says the platform stands still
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
    moving = _clean_runs(moving, 1, min_n)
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
    hold_iv = _static_intervals(t, _clean_runs(turning, 1, min_n), st)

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
    mov_all = [moving[keep], *(np.ones(x.size, dtype=bool) for x in tb_)]
    t_all = np.concatenate([t[keep], *tb_])
    order = np.argsort(t_all, kind="stable")
    t_all = t_all[order]
    p_all = np.concatenate([ned[keep], *pb_])[order]
    v_all = np.concatenate([var[keep], *vb_])[order]
    sd_h = np.sqrt(0.5 * (v_all[:, 0] + v_all[:, 1]))
    del mov_all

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
        if st.max_piece_s is not None and st.max_piece_s > 0:
            pts = np.sort(np.asarray([e0, *inner, e1]))
            for b0, b1 in zip(pts[:-1], pts[1:], strict=True):
                n_k = int(np.ceil((b1 - b0) / st.max_piece_s))
                inner.extend(list(b0 + (b1 - b0) * np.arange(1, n_k) / n_k))
        cand += [(float(x), False) for x in sorted(set(inner)) if e0 < x < e1]
    # every piece keeps enough fixes for its coefficients (a static one: 3)
    tb = [t_all[0]]
    is_static_piece = [cand[0][1]]
    for b, st_next in cand[1:]:
        need = 3 if is_static_piece[-1] else 2 * (st.max_degree + 1)
        if np.sum((t_all > tb[-1]) & (t_all <= b)) > need:
            tb.append(b)
            is_static_piece.append(st_next)
        elif st_next:  # a too short moving piece before a static one joins the static one
            is_static_piece[-1] = is_static_piece[-1] and True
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
        pos[:, c] = _eval_multi(coef, tbb, a.t_gps_s)
        # position variance from the fit: the piece's a posteriori variance factor (at
        # least 1) times the interpolated a priori variance of the observations
        resid = p_all[:, c] - _eval_multi(coef, tbb, t_all)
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
        hs_filled=report.get("hs_filled", []),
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
