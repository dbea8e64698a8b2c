"""The one compiled pass of eq. 7.14 and its covariance, parallel over blocks of shots.

Every shot does only what is its own; what the shots between two trajectory epochs share is
computed once per epoch or interval (:class:`~mobilemap.georef.interpolate.TrajTable`: the
Hermite cubic of the position, sin/cos of the epoch's latitude and longitude, the slerp
rotation vector) or once per track segment (:class:`~mobilemap.georef.frame_table.FrameTable`:
the output frame as a polynomial of the local offset). Per shot:

- the interval: shots are time-ordered, so each block of shots searches once and then walks
  forward (a binary search again only if a time goes backwards or jumps many epochs);
- sin/cos of the interpolated latitude/longitude from the epoch's by the angle-addition formula
  with the series of the small increment (exact to rounding for increments below 1e-3 rad);
- the slerp ``exp(w phi)`` with the series of sin(x)/x and (1 - cos x)/x^2 below 0.1 rad;
- no arctan2 for the roll of the attitude Jacobian (cos and sin of roll from the matrix);
- the output frame (projection, height, convergence-rotated covariance axes) as a polynomial
  of the offset from the segment's base point, no per-point pyproj call.

The scanner angles' sin/cos remain (they are the measurement: the covariance uses the recorded
angles, not the float32-rounded ``xyz_s_m``, exactly as :func:`.uncertainty.propagate_rows`).

Blocks are independent and every point is computed by the same instructions whatever its block,
so the result does not depend on the number of threads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from mobilemap import frames

if TYPE_CHECKING:
    pass

Float = NDArray[np.float64]
_A = frames.WGS84_A
_E2 = frames.WGS84_E2
#: shots per parallel block (and the smallest call that is split)
BLOCK = 4096


@njit(cache=True)
def _bsearch(tt: Float, tq: float) -> int:
    """``clip(searchsorted(tt, tq, 'right') - 1, 0, N - 2)``."""
    lo, hi = 0, tt.size
    while lo < hi:
        mid = (lo + hi) // 2
        if tt[mid] <= tq:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, 0), tt.size - 2)


@njit(cache=True, inline="always")
def _advance(tt: Float, i: int, tq: float) -> int:
    """The interval of ``tq`` from the previous shot's ``i`` (same result as :func:`_bsearch`)."""
    if tq < tt[i]:
        return _bsearch(tt, tq)
    last = tt.size - 2
    k = 0
    while i < last and tt[i + 1] <= tq:
        i += 1
        k += 1
        if k > 16:
            return _bsearch(tt, tq)
    return i


@njit(cache=True, inline="always")
def _sc_add(s0: float, c0: float, d: float) -> tuple[float, float]:
    """sin and cos of ``x0 + d`` from those of ``x0``: series of the increment below 1e-3 rad."""
    if abs(d) < 1e-3:
        d2 = d * d
        sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0))
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0)
    else:
        sd, cd = np.sin(d), np.cos(d)
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@njit(cache=True, inline="always")
def _exp_coeffs(th2: float) -> tuple[float, float]:
    """sin(t)/t and (1 - cos t)/t^2 from t^2: series below 0.1 rad (exact to rounding)."""
    if th2 < 1e-2:
        x = th2
        sa = 1.0 - x / 6.0 * (
            1.0 - x / 20.0 * (1.0 - x / 42.0 * (1.0 - x / 72.0 * (1.0 - x / 110.0)))
        )
        sb = 0.5 * (
            1.0
            - x / 12.0 * (1.0 - x / 30.0 * (1.0 - x / 56.0 * (1.0 - x / 90.0 * (1.0 - x / 132.0))))
        )
        return sa, sb
    th = np.sqrt(th2)
    return np.sin(th) / th, (1.0 - np.cos(th)) / th2


@njit(cache=True, inline="always")
def _monomials3(s0: float, s1: float, s2: float, mon: Float) -> None:
    """The 20 monomials of degree <= 3 in (s0, s1, s2), in the order of :func:`monomials`."""
    mon[0] = 1.0
    mon[1] = s0
    mon[2] = s1
    mon[3] = s2
    mon[4] = s0 * s0
    mon[5] = s0 * s1
    mon[6] = s0 * s2
    mon[7] = s1 * s1
    mon[8] = s1 * s2
    mon[9] = s2 * s2
    mon[10] = mon[4] * s0
    mon[11] = mon[4] * s1
    mon[12] = mon[4] * s2
    mon[13] = mon[7] * s0
    mon[14] = mon[5] * s2
    mon[15] = mon[9] * s0
    mon[16] = mon[7] * s1
    mon[17] = mon[7] * s2
    mon[18] = mon[9] * s1
    mon[19] = mon[9] * s2


def monomials(s: Float) -> Float:
    """(K, 3) scaled offsets -> (K, 20) monomials of degree <= 3 (degree <= 2: the first 10)."""
    s0, s1, s2 = s[:, 0], s[:, 1], s[:, 2]
    one = np.ones_like(s0)
    return np.stack(
        [
            one, s0, s1, s2,
            s0 * s0, s0 * s1, s0 * s2, s1 * s1, s1 * s2, s2 * s2,
            s0**3, s0 * s0 * s1, s0 * s0 * s2, s1 * s1 * s0, s0 * s1 * s2, s2 * s2 * s0,
            s1**3, s1 * s1 * s2, s2 * s2 * s1, s2**3,
        ],
        axis=-1,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _add_rank1(s: Float, var: float, c0: float, c1: float, c2: float) -> float:
    """``s += var c c^T`` on the upper triangle of the 3x3 ``s``; returns the trace's share
    ``var |c|^2``: one error source's rank-1 term of the covariance (written out, inlined)."""
    s[0, 0] += var * c0 * c0
    s[0, 1] += var * c0 * c1
    s[0, 2] += var * c0 * c2
    s[1, 1] += var * c1 * c1
    s[1, 2] += var * c1 * c2
    s[2, 2] += var * c2 * c2
    return var * (c0 * c0 + c1 * c1 + c2 * c2)


@njit(cache=True, inline="always")
def _cov_ned(
    i: int,
    wm: float,
    w1: float,
    rho: float,
    ch: float,
    sh: float,
    cg: float,
    sg: float,
    var_t: float,
    v0: float,
    v1: float,
    v2: float,
    dti: float,
    r: Float,
    cov_pos: Float,
    cov_rpy: Float,
    phi: Float,
    rsb: Float,
    lever: Float,
    sd_bore: Float,
    cw: float,
    sw: float,
    cov_lever: Float,
    scan_err: Float,
    nan_as_zero: bool,
    s: Float,
    ja: Float,
    sa: Float,
    mm: Float,
    trc: Float,
) -> None:
    """The NED covariance ``s`` (3, 3) of one point (model: :mod:`.uncertainty`) and the traces
    ``trc`` (8,) position, roll, pitch, yaw, range, angles, calibration, time."""  # fmt: skip

    x0, x1, x2 = rho * cg * ch, rho * cg * sh, rho * sg
    b0 = rsb[0, 0] * x0 + rsb[0, 1] * x1 + rsb[0, 2] * x2
    b1 = rsb[1, 0] * x0 + rsb[1, 1] * x1 + rsb[1, 2] * x2
    b2 = rsb[2, 0] * x0 + rsb[2, 1] * x1 + rsb[2, 2] * x2
    l0, l1, l2 = b0 + lever[0], b1 + lever[1], b2 + lever[2]
    tr_pos = 0.0
    for a in range(3):
        for b in range(a, 3):
            c = w1 * cov_pos[i, a, b] + wm * cov_pos[i + 1, a, b]
            if nan_as_zero and not np.isfinite(c):
                c = 0.0
            s[a, b] = c
            if a == b:
                tr_pos += c
    # attitude: columns R (e1 x l), R ((0, cos roll, -sin roll) x l), e3 x (R l)
    hyp = np.sqrt(r[2, 1] * r[2, 1] + r[2, 2] * r[2, 2])
    cr, sr = (r[2, 2] / hyp, r[2, 1] / hyp) if hyp > 0.0 else (1.0, 0.0)
    q0, q1, q2 = 0.0, -l2, l1
    ja[0, 0] = r[0, 0] * q0 + r[0, 1] * q1 + r[0, 2] * q2
    ja[1, 0] = r[1, 0] * q0 + r[1, 1] * q1 + r[1, 2] * q2
    ja[2, 0] = r[2, 0] * q0 + r[2, 1] * q1 + r[2, 2] * q2
    q0, q1, q2 = cr * l2 + sr * l1, -sr * l0, -cr * l0
    ja[0, 1] = r[0, 0] * q0 + r[0, 1] * q1 + r[0, 2] * q2
    ja[1, 1] = r[1, 0] * q0 + r[1, 1] * q1 + r[1, 2] * q2
    ja[2, 1] = r[2, 0] * q0 + r[2, 1] * q1 + r[2, 2] * q2
    n0 = r[0, 0] * l0 + r[0, 1] * l1 + r[0, 2] * l2
    n1 = r[1, 0] * l0 + r[1, 1] * l1 + r[1, 2] * l2
    ja[0, 2], ja[1, 2], ja[2, 2] = -n1, n0, 0.0
    for a in range(3):
        for b in range(3):
            c = w1 * cov_rpy[i, a, b] + wm * cov_rpy[i + 1, a, b]
            if nan_as_zero and not np.isfinite(c):
                c = 0.0
            sa[a, b] = c
    for a in range(3):
        for b in range(a, 3):
            acc = 0.0
            for u in range(3):
                for v in range(3):
                    acc += ja[a, u] * sa[u, v] * ja[b, v]
            s[a, b] += acc
    tr_att0 = sa[0, 0] * (ja[0, 0] ** 2 + ja[1, 0] ** 2 + ja[2, 0] ** 2)
    tr_att1 = sa[1, 1] * (ja[0, 1] ** 2 + ja[1, 1] ** 2 + ja[2, 1] ** 2)
    tr_att2 = sa[2, 2] * (ja[0, 2] ** 2 + ja[1, 2] ** 2 + ja[2, 2] ** 2)
    # scanner and boresight columns, each c c^T var (mm = R R_s^b)
    for a in range(3):
        for b in range(3):
            mm[a, b] = r[a, 0] * rsb[0, b] + r[a, 1] * rsb[1, b] + r[a, 2] * rsb[2, b]
    tr_rng = 0.0
    tr_ang = 0.0
    tr_cal = 0.0
    var = 0.0
    for src in range(6):
        if src == 0:  # range
            q0, q1, q2 = cg * ch, cg * sh, sg
            sd = scan_err[0] + scan_err[1] * rho
            var = sd * sd
        elif src == 1:  # horizontal angle
            q0, q1, q2 = -rho * cg * sh, rho * cg * ch, 0.0
            var = scan_err[2] * scan_err[2]
        elif src == 2:  # vertical angle
            q0, q1, q2 = -rho * sg * ch, -rho * sg * sh, rho * cg
            var = scan_err[3] * scan_err[3]
        elif src == 5:  # boresight kappa: R R_s^b (e3 x x)
            q0, q1, q2 = -x1, x0, 0.0
            var = sd_bore[2] * sd_bore[2]
        if src < 3 or src == 5:
            c0 = mm[0, 0] * q0 + mm[0, 1] * q1 + mm[0, 2] * q2
            c1 = mm[1, 0] * q0 + mm[1, 1] * q1 + mm[1, 2] * q2
            c2 = mm[2, 0] * q0 + mm[2, 1] * q1 + mm[2, 2] * q2
        else:  # boresight omega, phi: R (axis x b)
            if src == 3:
                q0, q1, q2 = 0.0, -b2, b1
                var = sd_bore[0] * sd_bore[0]
            else:
                q0, q1, q2 = cw * b2 - sw * b1, sw * b0, -cw * b0
                var = sd_bore[1] * sd_bore[1]
            c0 = r[0, 0] * q0 + r[0, 1] * q1 + r[0, 2] * q2
            c1 = r[1, 0] * q0 + r[1, 1] * q1 + r[1, 2] * q2
            c2 = r[2, 0] * q0 + r[2, 1] * q1 + r[2, 2] * q2
        tr = _add_rank1(s, var, c0, c1, c2)
        if src == 0:
            tr_rng += tr
        elif src < 3:
            tr_ang += tr
        else:
            tr_cal += tr
    # lever arm: R Sigma_a R^T
    for a in range(3):
        for b in range(a, 3):
            acc = 0.0
            for u in range(3):
                for v in range(3):
                    acc += r[a, u] * cov_lever[u, v] * r[b, v]
            s[a, b] += acc
            if a == b:
                tr_cal += acc
    o0, o1, o2 = phi[i, 0] / dti, phi[i, 1] / dti, phi[i, 2] / dti
    q0, q1, q2 = o1 * l2 - o2 * l1, o2 * l0 - o0 * l2, o0 * l1 - o1 * l0
    c0 = v0 + r[0, 0] * q0 + r[0, 1] * q1 + r[0, 2] * q2
    c1 = v1 + r[1, 0] * q0 + r[1, 1] * q1 + r[1, 2] * q2
    c2 = v2 + r[2, 0] * q0 + r[2, 1] * q1 + r[2, 2] * q2
    var = var_t
    tr_t = _add_rank1(s, var, c0, c1, c2)
    s[1, 0], s[2, 0], s[2, 1] = s[0, 1], s[0, 2], s[1, 2]
    trc[0], trc[1], trc[2], trc[3] = tr_pos, tr_att0, tr_att1, tr_att2
    trc[4], trc[5], trc[6], trc[7] = tr_rng, tr_ang, tr_cal, tr_t


@njit(cache=True, inline="always")
def _shares(tr: Float, out_share: Float, m: int) -> None:
    """The per-source shares (m) of :data:`.uncertainty.SHARE_NAMES` from the traces."""
    out_share[m, 0] = np.sqrt(tr[0])
    out_share[m, 1] = np.sqrt(tr[1])
    out_share[m, 2] = np.sqrt(tr[2])
    out_share[m, 3] = np.sqrt(tr[3])
    out_share[m, 4] = np.sqrt(tr[4] + tr[5])
    out_share[m, 5] = np.sqrt(tr[6])
    out_share[m, 6] = np.sqrt(tr[7])
    out_share[m, 7] = np.sqrt(tr[4])
    out_share[m, 8] = np.sqrt(tr[5])


@njit(cache=True, inline="always")
def _frame_cov(tm: Float, s: Float, out_cov: Float, m: int) -> None:
    """``out_cov[m]`` = the 6 entries of ``tm s tm^T``."""
    q = 0
    for a, b in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
        acc = 0.0
        for u in range(3):
            for v in range(3):
                acc += tm[a, u] * s[u, v] * tm[b, v]
        out_cov[m, q] = acc
        q += 1


@njit(cache=True, parallel=True)
def cloud_kernel(
    t: Float,
    xyz_s: Float,
    rng: Float,
    hang: Float,
    vang: Float,
    sd_t: Float,
    tt: Float,
    pos: Float,
    cpos: Float,
    trig: Float,
    vel: Float,
    dcm: Float,
    phi: Float,
    cov_pos: Float,
    cov_rpy: Float,
    rsb: Float,
    lever: Float,
    bore: Float,
    sd_bore: Float,
    cov_lever: Float,
    scan_err: Float,
    seg: NDArray[np.int64],
    xb: Float,
    cenb: Float,
    outb: Float,
    cx: Float,
    cm: Float,
    inv_d: float,
    project: bool,
    xyz_from_angles: bool,
    want_xyz: bool,
    want_cov: bool,
    want_share: bool,
    nan_as_zero: bool,
    out_xyz: Float,
    out_cov: Float,
    out_share: Float,
) -> None:
    """Eq. 7.14 (and its covariance) for M time-ordered shots; see the module docstring.

    ``project``: write the output frame of the :class:`FrameTable` arrays (``seg`` .. ``inv_d``),
    else ECEF. ``xyz_from_angles``: the scanner vector from ``rng``, ``hang``, ``vang`` (as the
    covariance), else ``xyz_s``.
    """
    n = t.size
    nb = (n + BLOCK - 1) // BLOCK
    for blk in prange(nb):
        a0 = blk * BLOCK
        a1 = min(n, a0 + BLOCK)
        mon = np.empty(20)
        s = np.empty((3, 3))
        ja = np.empty((3, 3))
        sa = np.empty((3, 3))
        tm = np.empty((3, 3))
        mm = np.empty((3, 3))
        cne = np.empty((3, 3))
        r = np.empty((3, 3))
        tr = np.empty(8)
        cw, sw = np.cos(bore[0]), np.sin(bore[0])
        i = _bsearch(tt, t[a0]) if a1 > a0 else 0
        for m in range(a0, a1):
            tq = t[m]
            i = _advance(tt, i, tq)
            wm = min(max((tq - tt[i]) / (tt[i + 1] - tt[i]), 0.0), 1.0)
            w1 = 1.0 - wm
            # --- position of the navigation centre: the interval's cubic from epoch i
            dla = ((cpos[i, 6] * wm + cpos[i, 3]) * wm + cpos[i, 0]) * wm
            dlo = ((cpos[i, 7] * wm + cpos[i, 4]) * wm + cpos[i, 1]) * wm
            dh = ((cpos[i, 8] * wm + cpos[i, 5]) * wm + cpos[i, 2]) * wm
            sl, cl = _sc_add(trig[i, 0], trig[i, 1], dla)
            so, co = _sc_add(trig[i, 2], trig[i, 3], dlo)
            h = pos[i, 2] + dh
            cne[0, 0], cne[0, 1], cne[0, 2] = -sl * co, -so, -cl * co
            cne[1, 0], cne[1, 1], cne[1, 2] = -sl * so, co, -cl * so
            cne[2, 0], cne[2, 1], cne[2, 2] = cl, 0.0, -sl
            # --- attitude: slerp R_i exp(w phi_i)
            if wm == 1.0:
                for a in range(3):
                    for b in range(3):
                        r[a, b] = dcm[i + 1, a, b]
            else:
                vx = wm * phi[i, 0]
                vy = wm * phi[i, 1]
                vz = wm * phi[i, 2]
                th2 = vx * vx + vy * vy + vz * vz
                ka, kb = _exp_coeffs(th2)
                e00 = 1.0 + kb * (vx * vx - th2)
                e11 = 1.0 + kb * (vy * vy - th2)
                e22 = 1.0 + kb * (vz * vz - th2)
                e01 = -ka * vz + kb * vx * vy
                e10 = ka * vz + kb * vx * vy
                e02 = ka * vy + kb * vx * vz
                e20 = -ka * vy + kb * vx * vz
                e12 = -ka * vx + kb * vy * vz
                e21 = ka * vx + kb * vy * vz
                for a in range(3):
                    q0 = dcm[i, a, 0]
                    q1 = dcm[i, a, 1]
                    q2 = dcm[i, a, 2]
                    r[a, 0] = q0 * e00 + q1 * e10 + q2 * e20
                    r[a, 1] = q0 * e01 + q1 * e11 + q2 * e21
                    r[a, 2] = q0 * e02 + q1 * e12 + q2 * e22
            # --- scanner vector (angles when asked or for the covariance)
            rho = rng[m]
            ch = sh = cg = sg = 0.0
            if want_cov or xyz_from_angles:
                ch, sh = np.cos(hang[m]), np.sin(hang[m])
                cg, sg = np.cos(vang[m]), np.sin(vang[m])
            if xyz_from_angles:
                x0, x1, x2 = rho * cg * ch, rho * cg * sh, rho * sg
            else:
                x0, x1, x2 = xyz_s[m, 0], xyz_s[m, 1], xyz_s[m, 2]
            if want_xyz:
                b0 = rsb[0, 0] * x0 + rsb[0, 1] * x1 + rsb[0, 2] * x2
                b1 = rsb[1, 0] * x0 + rsb[1, 1] * x1 + rsb[1, 2] * x2
                b2 = rsb[2, 0] * x0 + rsb[2, 1] * x1 + rsb[2, 2] * x2
                l0, l1, l2 = b0 + lever[0], b1 + lever[1], b2 + lever[2]
                ln = r[0, 0] * l0 + r[0, 1] * l1 + r[0, 2] * l2
                le = r[1, 0] * l0 + r[1, 1] * l1 + r[1, 2] * l2
                ld = r[2, 0] * l0 + r[2, 1] * l1 + r[2, 2] * l2
                nn = _A / np.sqrt(1.0 - _E2 * sl * sl)  # prime-vertical radius
                p0 = (nn + h) * cl * co - sl * co * ln - so * le - cl * co * ld
                p1 = (nn + h) * cl * so - sl * so * ln + co * le - cl * so * ld
                p2 = (nn * (1.0 - _E2) + h) * sl + cl * ln - sl * ld
                if project:
                    k = seg[i]
                    d0, d1, d2 = p0 - xb[k, 0], p1 - xb[k, 1], p2 - xb[k, 2]
                    u0 = (cenb[k, 0, 0] * d0 + cenb[k, 0, 1] * d1 + cenb[k, 0, 2] * d2) * inv_d
                    u1 = (cenb[k, 1, 0] * d0 + cenb[k, 1, 1] * d1 + cenb[k, 1, 2] * d2) * inv_d
                    u2 = (cenb[k, 2, 0] * d0 + cenb[k, 2, 1] * d1 + cenb[k, 2, 2] * d2) * inv_d
                    _monomials3(u0, u1, u2, mon)
                    for c in range(3):
                        acc = 0.0
                        for q in range(20):
                            acc += cx[k, c, q] * mon[q]
                        out_xyz[m, c] = outb[k, c] + acc
                else:
                    out_xyz[m, 0], out_xyz[m, 1], out_xyz[m, 2] = p0, p1, p2
            if not want_cov:
                continue
            v0 = w1 * vel[i, 0] + wm * vel[i + 1, 0]
            v1 = w1 * vel[i, 1] + wm * vel[i + 1, 1]
            v2 = w1 * vel[i, 2] + wm * vel[i + 1, 2]
            dti = tt[i + 1] - tt[i]
            if not (np.isfinite(v0) and np.isfinite(v1) and np.isfinite(v2)):
                # chord velocity of the position interpolant
                wq = 1.0 - _E2 * sl * sl
                nr = _A / np.sqrt(wq)
                mr = _A * (1.0 - _E2) / (wq * np.sqrt(wq))
                v0 = (pos[i + 1, 0] - pos[i, 0]) / dti * (mr + h)
                dl = pos[i + 1, 1] - pos[i, 1]
                dl = (dl + np.pi) % (2.0 * np.pi) - np.pi
                v1 = dl / dti * (nr + h) * cl
                v2 = -(pos[i + 1, 2] - pos[i, 2]) / dti
            var_t = sd_t[m] * sd_t[m]
            _cov_ned(
                i, wm, w1, rho, ch, sh, cg, sg, var_t, v0, v1, v2, dti,
                r, cov_pos, cov_rpy, phi, rsb, lever, sd_bore, cw, sw, cov_lever, scan_err,
                nan_as_zero, s, ja, sa, mm, tr,
            )  # fmt: skip
            # --- NED at the navigation centre -> output axes: tm = M(point) R_n^e
            if project:
                k = seg[i]
                for a in range(3):
                    for b in range(3):
                        acc = 0.0
                        for q in range(10):
                            acc += cm[k, 3 * a + b, q] * mon[q]
                        mm[a, b] = acc
                for a in range(3):
                    for b in range(3):
                        tm[a, b] = (
                            mm[a, 0] * cne[0, b] + mm[a, 1] * cne[1, b] + mm[a, 2] * cne[2, b]
                        )
            else:
                for a in range(3):
                    for b in range(3):
                        tm[a, b] = cne[a, b]
            _frame_cov(tm, s, out_cov, m)
            if want_share:
                _shares(tr, out_share, m)


# --- the fast pass: per-interval polynomials in w, branch-free per-point loops -----------------

_DP1 = 7.85398125648498535156e-1  # pi/4 in three parts (Cephes)
_DP2 = 3.77489470793079817668e-8
_DP3 = 2.69515142907905952645e-15
#: degree of the per-interval polynomials in x = 2 w - 1
DEG = 6
#: Chebyshev nodes of x in [-1, 1] (the middle one exactly 0) and the inverse Vandermonde matrix
_XN = np.cos((2.0 * np.arange(DEG + 1) + 1.0) * np.pi / (2 * DEG + 2))
_XN[DEG // 2] = 0.0
_VINV = np.linalg.inv(np.vander(_XN, DEG + 1, increasing=True))
#: largest rotation (rad) and position step (rad of latitude/longitude) of a fast interval
MAX_ROT = 0.1
MAX_STEP = 1e-4


@njit(cache=True, inline="always")
def _sincos(x: float) -> tuple[float, float]:
    """sin and cos of |x| < 1e3 to 1-2 ulp without a library call (Cephes' polynomials)."""
    y = 2.0 * np.floor(x * (2.0 / np.pi) + 0.5)  # nearest even multiple of pi/4
    r = ((x - y * _DP1) - y * _DP2) - y * _DP3
    z = r * r
    s = r + r * z * (
        ((((1.58962301576546568060e-10 * z - 2.50507477628578072866e-8) * z
           + 2.75573136213857245213e-6) * z - 1.98412698295895385996e-4) * z
         + 8.33333333332211858878e-3) * z - 1.66666666666666307295e-1
    )  # fmt: skip
    c = 1.0 - 0.5 * z + z * z * (
        ((((-1.13585365213876817300e-11 * z + 2.08757008419747316778e-9) * z
           - 2.75573141792967388112e-7) * z + 2.48015872888517045348e-5) * z
         - 1.38888888888730564116e-3) * z + 4.16666666666665929218e-2
    )  # fmt: skip
    # quadrant q = y / 2 mod 4 in floating point (AVX2 has no packed double -> int64)
    h = 0.5 * y
    qf = h - 4.0 * np.floor(0.25 * h)
    half = np.floor(0.5 * qf)
    swap = qf - 2.0 * half  # 0 or 1: blends below are exact (one term is an exact zero)
    q1 = qf + 1.0
    ss = 1.0 - 2.0 * half
    sc = 1.0 - 2.0 * np.floor(0.5 * (q1 - 4.0 * np.floor(0.25 * q1)))
    return ss * (swap * c + (1.0 - swap) * s), sc * (swap * s + (1.0 - swap) * c)


@njit(cache=True)
def _interval_coeffs(
    i: int,
    nf: int,
    tt: Float,
    pos: Float,
    cpos: Float,
    trig: Float,
    dcm: Float,
    phi: Float,
    rsb: Float,
    lever: Float,
    project: bool,
    k: int,
    xb: Float,
    cenb: Float,
    inv_d: float,
    vinv: Float,
    xn: Float,
    val: Float,
    coef: Float,
) -> None:
    """Polynomials in x = 2 w - 1 (degree :data:`DEG`) of the interval's smooth functions.

    ``coef[q, f]`` (the power q of function f) for f in: 0-2 ``o`` and 3-11 ``G`` with
    ``u = o + G x^s`` (``u`` the base NED offset over ``half_m`` when ``project``, else ECEF),
    12-20 ``R_b^n``, 21-29 ``R_n^e`` (only the first ``nf`` written). ``val`` (nodes, 30):
    scratch. The nodes' values in scalars (no scratch matrices to store and reload), the
    inverse Vandermonde product over the functions (contiguous, vectorised); every value is the
    same sequence of operations as before, so the same bits.
    """
    nk = xn.size
    r00, r01, r02 = rsb[0, 0], rsb[0, 1], rsb[0, 2]
    r10, r11, r12 = rsb[1, 0], rsb[1, 1], rsb[1, 2]
    r20, r21, r22 = rsb[2, 0], rsb[2, 1], rsb[2, 2]
    m00, m01, m02 = dcm[i, 0, 0], dcm[i, 0, 1], dcm[i, 0, 2]
    m10, m11, m12 = dcm[i, 1, 0], dcm[i, 1, 1], dcm[i, 1, 2]
    m20, m21, m22 = dcm[i, 2, 0], dcm[i, 2, 1], dcm[i, 2, 2]
    la0, la1, la2 = lever[0], lever[1], lever[2]
    for q in range(nk):
        wm = 0.5 * (xn[q] + 1.0)
        dla = ((cpos[i, 6] * wm + cpos[i, 3]) * wm + cpos[i, 0]) * wm
        dlo = ((cpos[i, 7] * wm + cpos[i, 4]) * wm + cpos[i, 1]) * wm
        dh = ((cpos[i, 8] * wm + cpos[i, 5]) * wm + cpos[i, 2]) * wm
        sl, cl = _sc_add(trig[i, 0], trig[i, 1], dla)
        so, co = _sc_add(trig[i, 2], trig[i, 3], dlo)
        h = pos[i, 2] + dh
        c00, c01, c02 = -sl * co, -so, -cl * co
        c10, c11, c12 = -sl * so, co, -cl * so
        c20, c21, c22 = cl, 0.0, -sl
        vx, vy, vz = wm * phi[i, 0], wm * phi[i, 1], wm * phi[i, 2]
        th2 = vx * vx + vy * vy + vz * vz
        ka, kb = _exp_coeffs(th2)
        e00 = 1.0 + kb * (vx * vx - th2)
        e11 = 1.0 + kb * (vy * vy - th2)
        e22 = 1.0 + kb * (vz * vz - th2)
        e01 = -ka * vz + kb * vx * vy
        e10 = ka * vz + kb * vx * vy
        e02 = ka * vy + kb * vx * vz
        e20 = -ka * vy + kb * vx * vz
        e12 = -ka * vx + kb * vy * vz
        e21 = ka * vx + kb * vy * vz
        # r = R_i exp(w phi): R_b^n at the node
        a00 = m00 * e00 + m01 * e10 + m02 * e20
        a01 = m00 * e01 + m01 * e11 + m02 * e21
        a02 = m00 * e02 + m01 * e12 + m02 * e22
        a10 = m10 * e00 + m11 * e10 + m12 * e20
        a11 = m10 * e01 + m11 * e11 + m12 * e21
        a12 = m10 * e02 + m11 * e12 + m12 * e22
        a20 = m20 * e00 + m21 * e10 + m22 * e20
        a21 = m20 * e01 + m21 * e11 + m22 * e21
        a22 = m20 * e02 + m21 * e12 + m22 * e22
        # rs = r R_s^b
        s00 = a00 * r00 + a01 * r10 + a02 * r20
        s01 = a00 * r01 + a01 * r11 + a02 * r21
        s02 = a00 * r02 + a01 * r12 + a02 * r22
        s10 = a10 * r00 + a11 * r10 + a12 * r20
        s11 = a10 * r01 + a11 * r11 + a12 * r21
        s12 = a10 * r02 + a11 * r12 + a12 * r22
        s20 = a20 * r00 + a21 * r10 + a22 * r20
        s21 = a20 * r01 + a21 * r11 + a22 * r21
        s22 = a20 * r02 + a21 * r12 + a22 * r22
        # g = R_n^e rs: scanner -> ECEF
        g00 = c00 * s00 + c01 * s10 + c02 * s20
        g01 = c00 * s01 + c01 * s11 + c02 * s21
        g02 = c00 * s02 + c01 * s12 + c02 * s22
        g10 = c10 * s00 + c11 * s10 + c12 * s20
        g11 = c10 * s01 + c11 * s11 + c12 * s21
        g12 = c10 * s02 + c11 * s12 + c12 * s22
        g20 = c20 * s00 + c21 * s10 + c22 * s20
        g21 = c20 * s01 + c21 * s11 + c22 * s21
        g22 = c20 * s02 + c21 * s12 + c22 * s22
        lb0 = a00 * la0 + a01 * la1 + a02 * la2
        lb1 = a10 * la0 + a11 * la1 + a12 * la2
        lb2 = a20 * la0 + a21 * la1 + a22 * la2
        nn = _A / np.sqrt(1.0 - _E2 * sl * sl)
        xe0 = (nn + h) * cl * co + (c00 * lb0 + c01 * lb1 + c02 * lb2)
        xe1 = (nn + h) * cl * so + (c10 * lb0 + c11 * lb1 + c12 * lb2)
        xe2 = (nn * (1.0 - _E2) + h) * sl + (c20 * lb0 + c21 * lb1 + c22 * lb2)
        if project:
            d0, d1, d2 = xe0 - xb[k, 0], xe1 - xb[k, 1], xe2 - xb[k, 2]
            for a in range(3):
                b0, b1, b2 = cenb[k, a, 0], cenb[k, a, 1], cenb[k, a, 2]
                val[q, a] = (b0 * d0 + b1 * d1 + b2 * d2) * inv_d
                val[q, 3 + 3 * a] = (b0 * g00 + b1 * g10 + b2 * g20) * inv_d
                val[q, 4 + 3 * a] = (b0 * g01 + b1 * g11 + b2 * g21) * inv_d
                val[q, 5 + 3 * a] = (b0 * g02 + b1 * g12 + b2 * g22) * inv_d
        else:
            val[q, 0], val[q, 1], val[q, 2] = xe0, xe1, xe2
            val[q, 3], val[q, 4], val[q, 5] = g00, g01, g02
            val[q, 6], val[q, 7], val[q, 8] = g10, g11, g12
            val[q, 9], val[q, 10], val[q, 11] = g20, g21, g22
        if nf > 12:
            val[q, 12], val[q, 13], val[q, 14] = a00, a01, a02
            val[q, 15], val[q, 16], val[q, 17] = a10, a11, a12
            val[q, 18], val[q, 19], val[q, 20] = a20, a21, a22
            val[q, 21], val[q, 22], val[q, 23] = c00, c01, c02
            val[q, 24], val[q, 25], val[q, 26] = c10, c11, c12
            val[q, 27], val[q, 28], val[q, 29] = c20, c21, c22
    mid = nk // 2
    for p in range(nk):
        for f in range(nf):
            coef[p, f] = 0.0
        for q in range(nk):
            vpq = vinv[p, q]
            for f in range(nf):
                coef[p, f] += vpq * (val[q, f] - val[mid, f])
    for f in range(nf):
        coef[0, f] = val[mid, f]
