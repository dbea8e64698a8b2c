"""The fast pass of :mod:`.kernel`: per-interval polynomials in w, vectorised per-point loops.

Within one trajectory interval every smooth function of the time the shots need (the scanner
-> output rotation ``G``, the navigation-centre offset ``o``, ``R_b^n`` and ``R_n^e``) is a
polynomial of degree :data:`.kernel.DEG` in ``x = 2 w - 1`` through its exact values at the
Chebyshev nodes (:func:`.kernel._interval_coeffs`; error below 1e-11 m for rotations up to
:data:`.kernel.MAX_ROT` per interval). Where the terms of degree 4 and more add less than
:data:`LOW_BOUND_M` to the coordinates (and :data:`LOW_BOUND_ROT` to the rotations), which is
most intervals of a car's survey, the loops evaluate the cubics only (:func:`_low_degree`).
In the covariance, every error source that is a vector of the body frame (range, angles,
boresight, lever arm, attitude) is summed there and turned to NED by one product
``R K_b R^T``. Its coefficients are passed to the per-point loop as
tuples (registers, no aliasing with the outputs); the points are read and written in the
caller's (M, k) arrays, flattened (interleaved groups of stride k: no transposed copies), and the
covariance's intermediate rows in one flat scratch array, so that LLVM vectorises every loop (4
points per AVX2 instruction: a loop that needs too many runtime alias checks between separate
arrays is left scalar), with fused multiply-adds (``fastmath={"contract"}`` only: no
reassociation, NaN and inf kept).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from numba.extending import overload
from numba.np.unsafe.ndarray import to_fixed_tuple
from numpy.typing import NDArray

from mobilemap.georef.kernel import (
    BLOCK,
    MAX_ROT,
    MAX_STEP,
    _advance,
    _bsearch,
    _interval_coeffs,
    _sincos,
)

Float = NDArray[np.float64]
_FM = {"contract"}
_SUB = 512  # points per pass of the covariance (its scratch rows stay in the L2 cache)
#: rows of the covariance scratch, one flat array (row r at r * _SUB): 0 w, 1-3 the offset u,
#: 4-12 R_b^n, 13-21 R_n^e, 22-27 the NED covariance, 28-35 the traces
_NSC = 36


# Coefficients travel as tuples indexed by literals (a tuple indexed by a variable is spilled
# to the stack at every access; an array's loads are repeated at every point for fear of
# aliasing with the outputs): both made the loop 5-10 times slower.


@njit(cache=True, inline="always")
def _t7(a: Float, f: int) -> tuple[float, ...]:
    return (a[0, f], a[1, f], a[2, f], a[3, f], a[4, f], a[5, f], a[6, f])


@njit(cache=True, inline="always")
def _t10(a: Float, k: int, f: int) -> tuple[float, ...]:
    b = a[k, f]
    return (b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9])


@njit(cache=True, inline="always")
def _t20(a: Float, k: int, f: int) -> tuple[float, ...]:
    b = a[k, f]
    return (
        b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9],
        b[10], b[11], b[12], b[13], b[14], b[15], b[16], b[17], b[18], b[19],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _t4(a: Float, f: int) -> tuple[float, ...]:
    return (a[0, f], a[1, f], a[2, f], a[3, f])


def _h(c: tuple[float, ...], x: float) -> float:
    """Horner value at ``x`` of the coefficients ``c`` (7: degree :data:`.kernel.DEG`, or 4:
    the interval's cubic, :data:`LOW_BOUND_M`); compiled by the overload below."""
    acc = 0.0
    for v in reversed(c):
        acc = acc * x + v
    return acc


@overload(_h, inline="always", jit_options={"fastmath": _FM, "error_model": "numpy"})
def _h_ov(c, x):  # type: ignore[no-untyped-def]
    if len(c) == 7:

        def h7(c, x):  # type: ignore[no-untyped-def]
            return ((((((c[6] * x + c[5]) * x + c[4]) * x + c[3]) * x + c[2]) * x + c[1]) * x) + c[
                0
            ]

        return h7
    if len(c) == 4:

        def h4(c, x):  # type: ignore[no-untyped-def]
            return ((c[3] * x + c[2]) * x + c[1]) * x + c[0]

        return h4
    return None


@njit(cache=True, inline="always", fastmath=_FM, error_model="numpy")
def _p20(p: tuple[float, ...], base: float, mo: tuple[float, ...]) -> float:
    """``base`` plus the cubic with coefficients ``p`` of the monomials ``mo`` (1 implicit)."""
    acc = p[0] + p[1] * mo[0] + p[2] * mo[1] + p[3] * mo[2]
    acc += p[4] * mo[3] + p[5] * mo[4] + p[6] * mo[5] + p[7] * mo[6]
    acc += p[8] * mo[7] + p[9] * mo[8] + p[10] * mo[9] + p[11] * mo[10]
    acc += p[12] * mo[11] + p[13] * mo[12] + p[14] * mo[13] + p[15] * mo[14]
    acc += p[16] * mo[15] + p[17] * mo[16] + p[18] * mo[17] + p[19] * mo[18]
    return base + acc


@njit(cache=True, inline="always", fastmath=_FM, error_model="numpy")
def _coords(
    c: tuple[tuple[float, ...], ...], px: tuple[tuple[float, ...], ...], ob: tuple[float, ...],
    x: float, s0: float, s1: float, s2: float,
) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """Output coordinates and the scaled offset (u0, u1, u2) of one point."""
    u0 = _h(c[0], x) + _h(c[3], x) * s0 + _h(c[4], x) * s1 + _h(c[5], x) * s2
    u1 = _h(c[1], x) + _h(c[6], x) * s0 + _h(c[7], x) * s1 + _h(c[8], x) * s2
    u2 = _h(c[2], x) + _h(c[9], x) * s0 + _h(c[10], x) * s1 + _h(c[11], x) * s2
    m4, m5, m6 = u0 * u0, u0 * u1, u0 * u2
    m7, m8, m9 = u1 * u1, u1 * u2, u2 * u2
    m10, m11, m12 = m4 * u0, m4 * u1, m4 * u2
    m13, m14, m15 = m7 * u0, m5 * u2, m9 * u0
    m16, m17, m18, m19 = m7 * u1, m7 * u2, m9 * u1, m9 * u2
    mo = (u0, u1, u2, m4, m5, m6, m7, m8, m9, m10, m11, m12, m13, m14, m15, m16, m17, m18, m19)
    return (
        _p20(px[0], ob[0], mo), _p20(px[1], ob[1], mo), _p20(px[2], ob[2], mo), u0, u1, u2
    )  # fmt: skip


@njit(cache=True, inline="always", fastmath=_FM, error_model="numpy")
def _rank1(
    s00: float,
    s01: float,
    s02: float,
    s11: float,
    s12: float,
    s22: float,
    var: float,
    c0: float,
    c1: float,
    c2: float,
) -> tuple[float, float, float, float, float, float, float]:
    """``S + var c c^T`` (the six unique terms of a symmetric 3x3) and its trace's share
    ``var |c|^2``: one error source's rank-1 term of the covariance (written out, inlined)."""
    return (
        s00 + var * c0 * c0, s01 + var * c0 * c1, s02 + var * c0 * c2,
        s11 + var * c1 * c1, s12 + var * c1 * c2, s22 + var * c2 * c2,
        var * (c0 * c0 + c1 * c1 + c2 * c2),
    )  # fmt: skip


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _run_xyz(
    t: Float, t_lo: float, dti: float, xs: Float,
    c: tuple[tuple[float, ...], ...], px: tuple[tuple[float, ...], ...], ob: tuple[float, ...],
    o: Float,
) -> None:  # fmt: skip
    """Coordinates of one interval's run: ``t`` that run's slice, ``xs`` and ``o`` its rows of
    the (M, 3) arrays flattened, all 1-D and indexed from 0 (no negative-index handling), so
    that LLVM vectorises (the three coordinates of a point: an interleaved group of stride 3)."""
    idt = 1.0 / dti
    for q in range(t.size):
        x = 2.0 * ((t[q] - t_lo) * idt) - 1.0
        p0, p1, p2, _, _, _ = _coords(c, px, ob, x, xs[3 * q], xs[3 * q + 1], xs[3 * q + 2])
        o[3 * q] = p0
        o[3 * q + 1] = p1
        o[3 * q + 2] = p2


@njit(cache=True, inline="always", fastmath=_FM, error_model="numpy")
def _m10(p: tuple[float, ...], mo: tuple[float, ...]) -> float:
    acc = p[0] + p[1] * mo[0] + p[2] * mo[1] + p[3] * mo[2]
    acc += p[4] * mo[3] + p[5] * mo[4] + p[6] * mo[5]
    return acc + p[7] * mo[6] + p[8] * mo[7] + p[9] * mo[8]


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _run_cov(
    t: Float, t_lo: float, dti: float, xs: Float, rng: Float,
    hang: Float, vang: Float, sd_t: Float, c: tuple[tuple[float, ...], ...],
    px: tuple[tuple[float, ...], ...], ob: tuple[float, ...], pm: tuple[tuple[float, ...], ...],
    kc: tuple[float, ...], ca: tuple[float, ...],
    ox: Float, oc: Float, sc: Float,
) -> None:  # fmt: skip
    """Coordinates, covariance (model: :mod:`.uncertainty`) and shares of one interval's run
    (the arrays: the run's slices, indexed from 0; at most :data:`_SUB` points).

    Five passes through the scratch rows of ``sc`` (flat, :data:`_NSC` rows of :data:`_SUB`),
    each with few enough loop invariants to stay in registers: coordinates and offsets, the
    rotations (two), the NED covariance and the traces, the output axes. The rows of one flat
    array at constant offsets: LLVM sees their distances, and a loop needs runtime alias checks
    only against the other arrays (the NED pass through separate rows needed too many of them
    and was not vectorised). ``kc``: cov_pos (xx, xy, xz, yy, yz, zz) at both epochs (12), cov_rpy
    row-major at both (18), velocity at both (6), body rate (3). ``ca``: R_s^b (9), lever (3),
    boresight sigmas (3), cos/sin omega (2), lever variances (3), scanner error model (4).
    """
    n = t.size
    idt = 1.0 / dti
    for q in range(n):
        wm = (t[q] - t_lo) * idt
        x = 2.0 * wm - 1.0
        p0, p1, p2, u0, u1, u2 = _coords(c, px, ob, x, xs[3 * q], xs[3 * q + 1], xs[3 * q + 2])
        ox[3 * q] = p0
        ox[3 * q + 1] = p1
        ox[3 * q + 2] = p2
        sc[0 * _SUB + q] = wm
        sc[1 * _SUB + q] = u0
        sc[2 * _SUB + q] = u1
        sc[3 * _SUB + q] = u2
    for q in range(n):
        x = 2.0 * sc[0 * _SUB + q] - 1.0
        sc[4 * _SUB + q] = _h(c[12], x)
        sc[5 * _SUB + q] = _h(c[13], x)
        sc[6 * _SUB + q] = _h(c[14], x)
        sc[7 * _SUB + q] = _h(c[15], x)
        sc[8 * _SUB + q] = _h(c[16], x)
        sc[9 * _SUB + q] = _h(c[17], x)
        sc[10 * _SUB + q] = _h(c[18], x)
        sc[11 * _SUB + q] = _h(c[19], x)
        sc[12 * _SUB + q] = _h(c[20], x)
    for q in range(n):
        sc[13 * _SUB + q] = _h(c[21], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[14 * _SUB + q] = _h(c[22], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[15 * _SUB + q] = _h(c[23], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[16 * _SUB + q] = _h(c[24], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[17 * _SUB + q] = _h(c[25], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[18 * _SUB + q] = _h(c[26], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[19 * _SUB + q] = _h(c[27], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[20 * _SUB + q] = _h(c[28], 2.0 * sc[0 * _SUB + q] - 1.0)
        sc[21 * _SUB + q] = _h(c[29], 2.0 * sc[0 * _SUB + q] - 1.0)
    for q in range(n):
        wm = sc[0 * _SUB + q]
        w1 = 1.0 - wm
        r00, r01, r02 = sc[4 * _SUB + q], sc[5 * _SUB + q], sc[6 * _SUB + q]
        r10, r11, r12 = sc[7 * _SUB + q], sc[8 * _SUB + q], sc[9 * _SUB + q]
        r20, r21, r22 = sc[10 * _SUB + q], sc[11 * _SUB + q], sc[12 * _SUB + q]
        sh, ch = _sincos(hang[q])
        sg, cg = _sincos(vang[q])
        rho = rng[q]
        rc = rho * cg
        x0, x1, x2 = rc * ch, rc * sh, rho * sg
        b0 = ca[0] * x0 + ca[1] * x1 + ca[2] * x2
        b1 = ca[3] * x0 + ca[4] * x1 + ca[5] * x2
        b2 = ca[6] * x0 + ca[7] * x1 + ca[8] * x2
        l0, l1, l2 = b0 + ca[9], b1 + ca[10], b2 + ca[11]
        # --- every source that is a vector in the body frame, summed there (K_b, 6 terms),
        # then turned once to NED: R K_b R^T
        # scanner: range, angles and boresight kappa along the spherical basis of the shot
        # (kappa turns x about e3: (-x1, x0, 0) = rho cos(v) e_h, the direction of the
        # horizontal angle), in body axes: p = R_s^b e
        er0, er1, er2 = cg * ch, cg * sh, sg
        ev0, ev1, ev2 = -sg * ch, -sg * sh, cg
        pr0 = ca[0] * er0 + ca[1] * er1 + ca[2] * er2
        pr1 = ca[3] * er0 + ca[4] * er1 + ca[5] * er2
        pr2 = ca[6] * er0 + ca[7] * er1 + ca[8] * er2
        ph0 = ca[1] * ch - ca[0] * sh
        ph1 = ca[4] * ch - ca[3] * sh
        ph2 = ca[7] * ch - ca[6] * sh
        pv0 = ca[0] * ev0 + ca[1] * ev1 + ca[2] * ev2
        pv1 = ca[3] * ev0 + ca[4] * ev1 + ca[5] * ev2
        pv2 = ca[6] * ev0 + ca[7] * ev1 + ca[8] * ev2
        sd = ca[20] + ca[21] * rho
        wr = sd * sd
        rc2 = rc * rc
        wha = ca[22] * ca[22] * rc2
        whk = ca[14] * ca[14] * rc2
        wh = wha + whk
        wv = ca[23] * ca[23] * (rho * rho)
        fr0, fr1, fr2 = wr * pr0, wr * pr1, wr * pr2
        fh0, fh1, fh2 = wh * ph0, wh * ph1, wh * ph2
        fv0, fv1, fv2 = wv * pv0, wv * pv1, wv * pv2
        nr = pr0 * pr0 + pr1 * pr1 + pr2 * pr2
        nh = ph0 * ph0 + ph1 * ph1 + ph2 * ph2
        nv = pv0 * pv0 + pv1 * pv1 + pv2 * pv2
        # boresight omega: e1 x b; phi: (0, cos omega, sin omega) x b
        qo1, qo2 = -b2, b1
        qp0, qp1, qp2 = ca[15] * b2 - ca[16] * b1, ca[16] * b0, -ca[15] * b0
        vo, vp = ca[12] * ca[12], ca[13] * ca[13]
        go1, go2 = vo * qo1, vo * qo2
        gp0, gp1, gp2 = vp * qp0, vp * qp1, vp * qp2
        # attitude, body axes: e1 x l, (0, cos roll, -sin roll) x l, (R^T e3) x l
        # (the exact pass takes cos roll = 1 at pitch +/-90 deg exactly; here both are 0 there)
        ih = 1.0 / max(np.sqrt(r21 * r21 + r22 * r22), 1e-300)
        cr = r22 * ih
        sr = r21 * ih
        a10, a20 = -l2, l1
        a01, a11, a21 = cr * l2 + sr * l1, -sr * l0, -cr * l0
        a02, a12, a22 = r21 * l2 - r22 * l1, r22 * l0 - r20 * l2, r20 * l1 - r21 * l0
        g00 = w1 * kc[12] + wm * kc[21]
        g01 = w1 * kc[13] + wm * kc[22]
        g02 = w1 * kc[14] + wm * kc[23]
        g10 = w1 * kc[15] + wm * kc[24]
        g11 = w1 * kc[16] + wm * kc[25]
        g12 = w1 * kc[17] + wm * kc[26]
        g20 = w1 * kc[18] + wm * kc[27]
        g21 = w1 * kc[19] + wm * kc[28]
        g22 = w1 * kc[20] + wm * kc[29]
        # (J Sigma) rows (J's first column has a zero first entry), then (J Sigma) J^T
        h00 = a01 * g10 + a02 * g20
        h01 = a01 * g11 + a02 * g21
        h02 = a01 * g12 + a02 * g22
        h10 = a10 * g00 + a11 * g10 + a12 * g20
        h11 = a10 * g01 + a11 * g11 + a12 * g21
        h12 = a10 * g02 + a11 * g12 + a12 * g22
        h20 = a20 * g00 + a21 * g10 + a22 * g20
        h21 = a20 * g01 + a21 * g11 + a22 * g21
        h22 = a20 * g02 + a21 * g12 + a22 * g22
        k00 = (fr0 * pr0 + fh0 * ph0) + (fv0 * pv0 + gp0 * qp0) + (h01 * a01 + h02 * a02)
        k01 = (
            (fr0 * pr1 + fh0 * ph1) + (fv0 * pv1 + gp0 * qp1) + (h00 * a10 + h01 * a11 + h02 * a12)
        )
        k02 = (
            (fr0 * pr2 + fh0 * ph2) + (fv0 * pv2 + gp0 * qp2) + (h00 * a20 + h01 * a21 + h02 * a22)
        )
        k11 = (
            (fr1 * pr1 + fh1 * ph1)
            + (fv1 * pv1 + go1 * qo1 + gp1 * qp1)
            + (h10 * a10 + h11 * a11 + h12 * a12)
        )
        k12 = (
            (fr1 * pr2 + fh1 * ph2)
            + (fv1 * pv2 + go1 * qo2 + gp1 * qp2)
            + (h10 * a20 + h11 * a21 + h12 * a22)
        )
        k22 = (
            (fr2 * pr2 + fh2 * ph2)
            + (fv2 * pv2 + go2 * qo2 + gp2 * qp2)
            + (h20 * a20 + h21 * a21 + h22 * a22)
        )
        k00 += ca[17]
        k11 += ca[18]
        k22 += ca[19]
        # R K_b R^T (rows of R K_b, then the upper triangle)
        m00 = r00 * k00 + r01 * k01 + r02 * k02
        m01 = r00 * k01 + r01 * k11 + r02 * k12
        m02 = r00 * k02 + r01 * k12 + r02 * k22
        m10 = r10 * k00 + r11 * k01 + r12 * k02
        m11 = r10 * k01 + r11 * k11 + r12 * k12
        m12 = r10 * k02 + r11 * k12 + r12 * k22
        m20 = r20 * k00 + r21 * k01 + r22 * k02
        m21 = r20 * k01 + r21 * k11 + r22 * k12
        m22 = r20 * k02 + r21 * k12 + r22 * k22
        # position, interpolated linearly
        s00 = w1 * kc[0] + wm * kc[6]
        s01 = w1 * kc[1] + wm * kc[7]
        s02 = w1 * kc[2] + wm * kc[8]
        s11 = w1 * kc[3] + wm * kc[9]
        s12 = w1 * kc[4] + wm * kc[10]
        s22 = w1 * kc[5] + wm * kc[11]
        tr_pos = s00 + s11 + s22
        # time: dp/dt = v + R (omega x l)
        o0, o1, o2 = kc[36], kc[37], kc[38]
        e0, e1, e2 = o1 * l2 - o2 * l1, o2 * l0 - o0 * l2, o0 * l1 - o1 * l0
        c0 = w1 * kc[30] + wm * kc[33] + (r00 * e0 + r01 * e1 + r02 * e2)
        c1 = w1 * kc[31] + wm * kc[34] + (r10 * e0 + r11 * e1 + r12 * e2)
        c2 = w1 * kc[32] + wm * kc[35] + (r20 * e0 + r21 * e1 + r22 * e2)
        var = sd_t[q] * sd_t[q]
        d0, d1, d2 = var * c0, var * c1, var * c2
        sc[22 * _SUB + q] = s00 + (m00 * r00 + m01 * r01 + m02 * r02) + d0 * c0
        sc[23 * _SUB + q] = s01 + (m00 * r10 + m01 * r11 + m02 * r12) + d0 * c1
        sc[24 * _SUB + q] = s02 + (m00 * r20 + m01 * r21 + m02 * r22) + d0 * c2
        sc[25 * _SUB + q] = s11 + (m10 * r10 + m11 * r11 + m12 * r12) + d1 * c1
        sc[26 * _SUB + q] = s12 + (m10 * r20 + m11 * r21 + m12 * r22) + d1 * c2
        sc[27 * _SUB + q] = s22 + (m20 * r20 + m21 * r21 + m22 * r22) + d2 * c2
        # the traces (rotations keep them), always (a conditional store keeps LLVM from
        # vectorising)
        sc[28 * _SUB + q] = tr_pos
        sc[29 * _SUB + q] = g00 * (a10 * a10 + a20 * a20)
        sc[30 * _SUB + q] = g11 * (a01 * a01 + a11 * a11 + a21 * a21)
        sc[31 * _SUB + q] = g22 * (a02 * a02 + a12 * a12 + a22 * a22)
        sc[32 * _SUB + q] = wr * nr
        sc[33 * _SUB + q] = wha * nh + wv * nv
        sc[34 * _SUB + q] = (whk * nh + vo * (qo1 * qo1 + qo2 * qo2)) + (
            vp * (qp0 * qp0 + qp1 * qp1 + qp2 * qp2) + (ca[17] + ca[18] + ca[19])
        )
        sc[35 * _SUB + q] = var * (c0 * c0 + c1 * c1 + c2 * c2)
    for q in range(n):
        u0, u1, u2 = sc[1 * _SUB + q], sc[2 * _SUB + q], sc[3 * _SUB + q]
        s00, s01, s02 = sc[22 * _SUB + q], sc[23 * _SUB + q], sc[24 * _SUB + q]
        s11, s12, s22 = sc[25 * _SUB + q], sc[26 * _SUB + q], sc[27 * _SUB + q]
        k00, k01, k02 = sc[13 * _SUB + q], sc[14 * _SUB + q], sc[15 * _SUB + q]
        k10, k11, k12 = sc[16 * _SUB + q], sc[17 * _SUB + q], sc[18 * _SUB + q]
        k20, k21, k22 = sc[19 * _SUB + q], sc[20 * _SUB + q], sc[21 * _SUB + q]
        mo = (u0, u1, u2, u0 * u0, u0 * u1, u0 * u2, u1 * u1, u1 * u2, u2 * u2)
        m00, m01, m02 = _m10(pm[0], mo), _m10(pm[1], mo), _m10(pm[2], mo)
        m10, m11, m12 = _m10(pm[3], mo), _m10(pm[4], mo), _m10(pm[5], mo)
        m20, m21, m22 = _m10(pm[6], mo), _m10(pm[7], mo), _m10(pm[8], mo)
        t00 = m00 * k00 + m01 * k10 + m02 * k20
        t01 = m00 * k01 + m01 * k11 + m02 * k21
        t02 = m00 * k02 + m01 * k12 + m02 * k22
        t10 = m10 * k00 + m11 * k10 + m12 * k20
        t11 = m10 * k01 + m11 * k11 + m12 * k21
        t12 = m10 * k02 + m11 * k12 + m12 * k22
        t20 = m20 * k00 + m21 * k10 + m22 * k20
        t21 = m20 * k01 + m21 * k11 + m22 * k21
        t22 = m20 * k02 + m21 * k12 + m22 * k22
        # (T s) rows, then (T s) T^T
        f00 = t00 * s00 + t01 * s01 + t02 * s02
        f01 = t00 * s01 + t01 * s11 + t02 * s12
        f02 = t00 * s02 + t01 * s12 + t02 * s22
        f10 = t10 * s00 + t11 * s01 + t12 * s02
        f11 = t10 * s01 + t11 * s11 + t12 * s12
        f12 = t10 * s02 + t11 * s12 + t12 * s22
        f20 = t20 * s00 + t21 * s01 + t22 * s02
        f21 = t20 * s01 + t21 * s11 + t22 * s12
        f22 = t20 * s02 + t21 * s12 + t22 * s22
        oc[6 * q] = f00 * t00 + f01 * t01 + f02 * t02
        oc[6 * q + 1] = f10 * t10 + f11 * t11 + f12 * t12
        oc[6 * q + 2] = f20 * t20 + f21 * t21 + f22 * t22
        oc[6 * q + 3] = f00 * t10 + f01 * t11 + f02 * t12
        oc[6 * q + 4] = f00 * t20 + f01 * t21 + f02 * t22
        oc[6 * q + 5] = f10 * t20 + f11 * t21 + f12 * t22


#: largest error (m) the cubic of an interval may add to the coordinates (the sum of the
#: truncated coefficients' magnitudes bounds it on [-1, 1]): below it the interval's
#: functions are evaluated as cubics, else at degree :data:`.kernel.DEG`
LOW_BOUND_M = 1e-10
#: the same for the rotations of the covariance (relative: the covariance's error is about
#: twice it)
LOW_BOUND_ROT = 1e-14


@njit(cache=True, inline="always")
def _coefs7(coef: Float) -> tuple[tuple[float, ...], ...]:
    return (
        _t7(coef, 0), _t7(coef, 1), _t7(coef, 2), _t7(coef, 3), _t7(coef, 4),
        _t7(coef, 5), _t7(coef, 6), _t7(coef, 7), _t7(coef, 8), _t7(coef, 9),
        _t7(coef, 10), _t7(coef, 11), _t7(coef, 12), _t7(coef, 13), _t7(coef, 14),
        _t7(coef, 15), _t7(coef, 16), _t7(coef, 17), _t7(coef, 18), _t7(coef, 19),
        _t7(coef, 20), _t7(coef, 21), _t7(coef, 22), _t7(coef, 23), _t7(coef, 24),
        _t7(coef, 25), _t7(coef, 26), _t7(coef, 27), _t7(coef, 28), _t7(coef, 29),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _coefs4(coef: Float) -> tuple[tuple[float, ...], ...]:
    return (
        _t4(coef, 0), _t4(coef, 1), _t4(coef, 2), _t4(coef, 3), _t4(coef, 4),
        _t4(coef, 5), _t4(coef, 6), _t4(coef, 7), _t4(coef, 8), _t4(coef, 9),
        _t4(coef, 10), _t4(coef, 11), _t4(coef, 12), _t4(coef, 13), _t4(coef, 14),
        _t4(coef, 15), _t4(coef, 16), _t4(coef, 17), _t4(coef, 18), _t4(coef, 19),
        _t4(coef, 20), _t4(coef, 21), _t4(coef, 22), _t4(coef, 23), _t4(coef, 24),
        _t4(coef, 25), _t4(coef, 26), _t4(coef, 27), _t4(coef, 28), _t4(coef, 29),
    )  # fmt: skip


@njit(cache=True)
def _low_degree(coef: Float, nf: int, smax: float, half: float) -> bool:
    """Whether the interval's cubics are enough: the coefficients of degree 4 and more of
    every function add at most :data:`LOW_BOUND_M` to the coordinates (``u = o + G s``,
    ``|s_i| <= smax`` m, ``u`` in units of ``half`` m; twice for the output frame's Jacobian)
    and :data:`LOW_BOUND_ROT` to the rotations (when the covariance is asked: ``nf`` 30)."""
    e_o = 0.0
    e_g = 0.0
    e_r = 0.0
    for f in range(nf):
        e = 0.0
        for p in range(4, coef.shape[0]):
            e += abs(coef[p, f])
        if f < 3:
            e_o = max(e_o, e)
        elif f < 12:
            e_g = max(e_g, e)
        else:
            e_r = max(e_r, e)
    return 2.0 * half * (e_o + 3.0 * smax * e_g) <= LOW_BOUND_M and e_r <= LOW_BOUND_ROT


@njit(cache=True)
def _cov_runs(
    m: int, e: int, t: Float, t_lo: float, dti: float, xs: Float, rng: Float, hang: Float,
    vang: Float, sd_t: Float, c: tuple[tuple[float, ...], ...],
    px: tuple[tuple[float, ...], ...], ob: tuple[float, ...], pm: tuple[tuple[float, ...], ...],
    kc: tuple[float, ...], ca: tuple[float, ...], oxyz: Float, ocov: Float, osh: Float,
    scr: Float, want_share: bool,
) -> None:  # fmt: skip
    """:func:`_run_cov` of the shots ``m:e`` of one interval by runs of :data:`_SUB`, and
    their shares."""
    for j0 in range(m, e, _SUB):
        j1 = min(e, j0 + _SUB)
        _run_cov(
            t[j0:j1], t_lo, dti, xs[3 * j0 : 3 * j1], rng[j0:j1], hang[j0:j1],
            vang[j0:j1], sd_t[j0:j1], c, px, ob, pm, kc, ca, oxyz[3 * j0 : 3 * j1],
            ocov[6 * j0 : 6 * j1], scr,
        )  # fmt: skip
        if want_share:  # from the traces (scratch rows 28-35)
            for j in range(j1 - j0):
                q = j0 + j
                osh[9 * q + 0] = np.sqrt(scr[28 * _SUB + j])
                osh[9 * q + 1] = np.sqrt(scr[29 * _SUB + j])
                osh[9 * q + 2] = np.sqrt(scr[30 * _SUB + j])
                osh[9 * q + 3] = np.sqrt(scr[31 * _SUB + j])
                osh[9 * q + 4] = np.sqrt(scr[32 * _SUB + j] + scr[33 * _SUB + j])
                osh[9 * q + 5] = np.sqrt(scr[34 * _SUB + j])
                osh[9 * q + 6] = np.sqrt(scr[35 * _SUB + j])
                osh[9 * q + 7] = np.sqrt(scr[32 * _SUB + j])
                osh[9 * q + 8] = np.sqrt(scr[33 * _SUB + j])


@njit(cache=True, parallel=True)
def fast_kernel(
    t: Float,
    xs: Float,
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
    ca_arr: Float,
    seg: NDArray[np.int64],
    xb: Float,
    cenb: Float,
    outb: Float,
    cx: Float,
    cm: Float,
    inv_d: float,
    project: bool,
    want_cov: bool,
    want_share: bool,
    nan_as_zero: bool,
    vinv: Float,
    xn: Float,
    oxyz: Float,
    ocov: Float,
    osh: Float,
    done: NDArray[np.uint8],
) -> None:
    """:func:`.kernel.cloud_kernel` (coordinates from ``xs``) by interval runs.

    ``xs`` and the outputs are the (M, k) arrays flattened (C order, no copy): ``xs`` and
    ``oxyz`` (3 M,), ``ocov`` (6 M,), ``osh`` (9 M,) (or a row when not asked). Intervals that
    turn by more than :data:`.kernel.MAX_ROT`, step by more than :data:`.kernel.MAX_STEP` or
    (for the covariance) lack a velocity are left to :func:`.kernel.cloud_kernel`: ``done[m]``
    0.
    """
    n = t.size
    nb = (n + BLOCK - 1) // BLOCK
    last = tt.size - 2
    nf = 30 if want_cov else 12
    ca = to_fixed_tuple(ca_arr, 24)  # type: ignore[call-arg,var-annotated]
    for blk in prange(nb):
        a0 = blk * BLOCK
        a1 = min(n, a0 + BLOCK)
        val = np.empty((xn.size, 30))
        coef = np.zeros((xn.size, 30))
        kca = np.empty(39)
        scr = np.empty(_NSC * _SUB)
        i = _bsearch(tt, t[a0]) if a1 > a0 else 0
        smax = 0.0  # the largest scanner coordinate of the block
        for q in range(3 * a0, 3 * a1):
            smax = max(smax, abs(xs[q]))
        m = a0
        while m < a1:
            i = _advance(tt, i, t[m])
            t_lo, t_hi = tt[i], tt[i + 1]
            e = m + 1
            while e < a1 and t[e] >= t_lo and (t[e] < t_hi or (i == last and t[e] <= t_hi)):
                e += 1
            ok = phi[i, 0] ** 2 + phi[i, 1] ** 2 + phi[i, 2] ** 2 <= MAX_ROT * MAX_ROT
            ok &= abs(cpos[i, 0]) + abs(cpos[i, 3]) + abs(cpos[i, 6]) <= MAX_STEP
            ok &= abs(cpos[i, 1]) + abs(cpos[i, 4]) + abs(cpos[i, 7]) <= MAX_STEP
            if want_cov:
                for c in range(3):
                    ok &= np.isfinite(vel[i, c]) and np.isfinite(vel[i + 1, c])
            if not ok:
                for q in range(m, e):
                    done[q] = 0
                m = e
                continue
            for q in range(m, e):
                done[q] = 1
            k = seg[i] if project else 0
            _interval_coeffs(
                i, nf, tt, pos, cpos, trig, dcm, phi, rsb, lever, project, k, xb, cenb, inv_d,
                vinv, xn, val, coef,
            )  # fmt: skip
            # ECEF: cx, outb and cm are the identity maps (one branch-free loop for both)
            px = (_t20(cx, k, 0), _t20(cx, k, 1), _t20(cx, k, 2))
            ob = (outb[k, 0], outb[k, 1], outb[k, 2])
            dti = t_hi - t_lo
            low = _low_degree(coef, nf, smax, 1.0 / inv_d)
            if not want_cov:
                if low:
                    c4 = _coefs4(coef)
                    _run_xyz(t[m:e], t_lo, dti, xs[3 * m : 3 * e], c4, px, ob, oxyz[3 * m : 3 * e])
                else:
                    c7 = _coefs7(coef)
                    _run_xyz(t[m:e], t_lo, dti, xs[3 * m : 3 * e], c7, px, ob, oxyz[3 * m : 3 * e])
                m = e
                continue
            j = 0
            for ep in (i, i + 1):
                for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
                    kca[j] = cov_pos[ep, a, b]
                    j += 1
            for ep in (i, i + 1):
                for a in range(3):
                    for b in range(3):
                        kca[j] = cov_rpy[ep, a, b]
                        j += 1
            if nan_as_zero:  # an unknown (NaN) covariance counts as zero at both epochs
                for j in range(6):
                    if not (np.isfinite(kca[j]) and np.isfinite(kca[j + 6])):
                        kca[j] = 0.0
                        kca[j + 6] = 0.0
                for j in range(12, 21):
                    if not (np.isfinite(kca[j]) and np.isfinite(kca[j + 9])):
                        kca[j] = 0.0
                        kca[j + 9] = 0.0
            for a in range(3):
                kca[30 + a] = vel[i, a]
                kca[33 + a] = vel[i + 1, a]
                kca[36 + a] = phi[i, a] / dti
            kc = (
                kca[0], kca[1], kca[2], kca[3], kca[4], kca[5], kca[6], kca[7], kca[8], kca[9],
                kca[10], kca[11], kca[12], kca[13], kca[14], kca[15], kca[16], kca[17],
                kca[18], kca[19], kca[20], kca[21], kca[22], kca[23], kca[24], kca[25],
                kca[26], kca[27], kca[28], kca[29], kca[30], kca[31], kca[32], kca[33],
                kca[34], kca[35], kca[36], kca[37], kca[38],
            )  # fmt: skip
            pm = (
                _t10(cm, k, 0), _t10(cm, k, 1), _t10(cm, k, 2), _t10(cm, k, 3), _t10(cm, k, 4),
                _t10(cm, k, 5), _t10(cm, k, 6), _t10(cm, k, 7), _t10(cm, k, 8),
            )  # fmt: skip
            if low:
                _cov_runs(
                    m, e, t, t_lo, dti, xs, rng, hang, vang, sd_t, _coefs4(coef), px, ob, pm, kc,
                    ca, oxyz, ocov, osh, scr, want_share,
                )  # fmt: skip
            else:
                _cov_runs(
                    m, e, t, t_lo, dti, xs, rng, hang, vang, sd_t, _coefs7(coef), px, ob, pm, kc,
                    ca, oxyz, ocov, osh, scr, want_share,
                )  # fmt: skip
            m = e
