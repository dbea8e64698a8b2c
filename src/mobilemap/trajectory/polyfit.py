"""Polynomials of time for a GNSS track (thesis 8.1.1.2-8.1.1.3.3).

- :func:`fit_polynomial`: weighted least-squares polynomial of time per coordinate, with
  centroid reduction (eq. 8.1-8.6), weights ``1 / v_i`` from the receiver's quality;
- :func:`choose_degree`: the degree with the smallest a posteriori sd of unit weight;
- :func:`split_track`: recursive splitting at the farthest weighted point from the chord
  (eq. 8.7) while it exceeds the threshold (1 % of the track length);
- :func:`split_by_residuals`: the same recursion with the piece's polynomial of time for the
  line, which also splits a straight track where the speed changes;
- :func:`fit_multi_polynomial`: one polynomial per piece with C0 and C1 continuity at the
  breaks (eq. 8.8-8.12), solved jointly as an equality-constrained least squares;
- :func:`bridge_gap`: filling a long GNSS gap by integrating AHRS velocities (eq. 8.13), the
  closure error distributed in proportion to the accumulated velocity variance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobilemap.errors import EstimationError

__all__ = [
    "PolyFit",
    "bridge_gap",
    "choose_degree",
    "eval_multi",
    "fit_multi_polynomial",
    "fit_polynomial",
    "split_by_residuals",
    "split_track",
]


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
    r = x - eval_multi(coef, tb, t)
    dof = max(t.size - nc + len(c_rows), 1)
    return coef, tb, float(np.sqrt(np.sum(w * r * r) / dof))


def eval_multi(coef: np.ndarray, tb: np.ndarray, t: np.ndarray) -> np.ndarray:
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
