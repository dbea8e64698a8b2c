"""Rauch-Tung-Striebel smoother over the forward error-state filter (thesis 13.1).

The forward pass (:func:`mobilemap.trajectory.ekf.ekf_forward`) corrects its nominal state at
every update (closed loop), so its a posteriori error estimate is zero at each epoch. Written
in errors (estimate minus truth) relative to the corrected nominal ``x_k^+``, the RTS
recursion is

    A_k = P_k^+ Phi_{k+1}^T (P_{k+1}^-)^-1
    ds_k = A_k (ds_{k+1} + dx_{k+1})          (error relative to the a priori nominal at k+1)
    P^s_k = P_k^+ + A_k (P^s_{k+1} - P_{k+1}^-) A_k^T

with ``dx_{k+1}`` the correction the forward filter applied at ``k+1``; the smoothed state is
``x_k^+`` corrected by ``ds_k``. Each inertial epoch is thus tied to the GNSS fixes before and
after it, which is what bounds the error growth inside an outage (the "double constraint" the
thesis expects from Kalman smoothing, 8.1.1). Epochs where the filter was re-initialised
(heading reset, restart after an outage) break the recursion.

The backward recursion is compiled (numba, :func:`_rts_backward`): it is a loop of 19 x 19
products over every filter epoch, some 10^4-10^5 on a drive.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.frames import WGS84_A, WGS84_E2
from mobilemap.trajectory.ekf_result import ForwardPass
from mobilemap.trajectory.ekf_state import MB
from mobilemap.trajectory.measurements.geometry import exp_so3_into, mul33_into
from mobilemap.trajectory.mechanization import ATT, BA, BG, VEL

__all__ = ["rts_smooth"]

# fast-math without the no-NaN / no-infinity assumptions (a NaN must stay visible): reassociation
# and contraction let the row operations of the 19 x 19 products vectorise
_FM = {"nsz", "arcp", "contract", "afn", "reassoc"}

# state indices as plain integers for the compiled loop
_VEL0, _ATT0, _BA0, _N_BIAS = VEL.start, ATT.start, BA.start, BG.stop - BA.start


def rts_smooth(fwd: ForwardPass) -> ForwardPass:
    """Smooth a forward pass.

    Parameters
    ----------
    fwd : ForwardPass

    Returns
    -------
    ForwardPass
        Same epochs; nominal states corrected by the smoothed errors, ``p_post`` the smoothed
        covariance, ``dx`` the smoothed error applied.
    """
    lat = np.array(fwd.lat_rad, dtype=np.float64)
    lon = np.array(fwd.lon_rad, dtype=np.float64)
    h = np.array(fwd.h_m, dtype=np.float64)
    vel = np.array(fwd.vel_ned_mps, dtype=np.float64)
    r = np.array(fwd.r_b_n, dtype=np.float64)
    bias = np.array(fwd.bias_est, dtype=np.float64)
    ps, ds_all = _rts_backward(
        np.ascontiguousarray(fwd.dx, dtype=np.float64),
        np.ascontiguousarray(fwd.p_prior, dtype=np.float64),
        np.ascontiguousarray(fwd.p_post, dtype=np.float64),
        np.ascontiguousarray(fwd.phi_ins, dtype=np.float64),
        np.ascontiguousarray(fwd.phi_diag, dtype=np.float64),
        np.ascontiguousarray(fwd.reset, dtype=np.bool_),
        lat,
        lon,
        h,
        vel,
        r,
        bias,
    )
    return ForwardPass(
        t_gps_s=fwd.t_gps_s,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        vel_ned_mps=vel,
        r_b_n=r,
        dx=ds_all,
        p_prior=fwd.p_prior,
        p_post=ps,
        phi_ins=fwd.phi_ins,
        phi_diag=fwd.phi_diag,
        reset=fwd.reset,
        is_output=fwd.is_output,
        n_updates=fwd.n_updates,
        bias_est=bias,
    )


@njit(cache=True, error_model="numpy")
def _cholesky(a: np.ndarray, low: np.ndarray) -> bool:
    """Lower Cholesky factor of the symmetric ``a`` (n, n) into ``low``; False when ``a`` is not
    positive definite (then ``low`` is undefined)."""
    n = a.shape[0]
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        low[j, j] = d
        for i in range(j + 1, n):
            acc = a[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / d
        for i in range(j):
            low[i, j] = 0.0
    return True


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _cho_solve_t(low: np.ndarray, x: np.ndarray, out_t: np.ndarray, w: np.ndarray) -> None:
    """``out_t = ((L L^T)^-1 x)^T`` for (n, n) right-hand sides ``x``; ``w`` (n, n) scratch.

    Row-oriented substitutions (each step an operation on a whole contiguous row of the
    right-hand sides)."""
    n = x.shape[0]
    m = x.shape[1]
    for i in range(n):  # L W = X
        for c in range(m):
            w[i, c] = x[i, c]
        for k in range(i):
            lik = low[i, k]
            for c in range(m):
                w[i, c] -= lik * w[k, c]
        d = 1.0 / low[i, i]
        for c in range(m):
            w[i, c] *= d
    for i in range(n - 1, -1, -1):  # L^T Z = W, in place
        for k in range(i + 1, n):
            lki = low[k, i]
            for c in range(m):
                w[i, c] -= lki * w[k, c]
        d = 1.0 / low[i, i]
        for c in range(m):
            w[i, c] *= d
    for i in range(n):
        for c in range(m):
            out_t[c, i] = w[i, c]


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _phi_times(phi_ins: np.ndarray, phi_d: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """``out = Phi p`` for the block structure of the forward pass's transition (INS block
    (15, 15), the other states diagonal); zeros of the INS block skipped."""
    n = p.shape[0]
    nb = phi_ins.shape[0]
    for i in range(nb):
        for j in range(n):
            out[i, j] = 0.0
        for k in range(nb):
            f = phi_ins[i, k]
            if f != 0.0:
                for j in range(n):
                    out[i, j] += f * p[k, j]
    for i in range(nb, n):
        d = phi_d[i - nb]
        for j in range(n):
            out[i, j] = d * p[i, j]


@njit(cache=True, fastmath=_FM, error_model="numpy")
def _smoothed_cov(
    p_post: np.ndarray,
    a: np.ndarray,
    ps_next: np.ndarray,
    p_pri: np.ndarray,
    out: np.ndarray,
    t: np.ndarray,
) -> None:
    """``out = P^+ + A (P^s_{k+1} - P^-_{k+1}) A^T``, symmetric; ``t`` (n, n) scratch."""
    n = p_post.shape[0]
    for i in range(n):  # out holds P^s - P^- until the last loop
        for j in range(n):
            out[i, j] = ps_next[i, j] - p_pri[i, j]
    for i in range(n):  # t = A (P^s - P^-), row by row
        for j in range(n):
            t[i, j] = 0.0
        for k in range(n):
            aik = a[i, k]
            for j in range(n):
                t[i, j] += aik * out[k, j]
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for k in range(n):
                acc += t[i, k] * a[j, k]
            v = p_post[i, j] + acc
            out[i, j] = v
            out[j, i] = v


@njit(cache=True, error_model="numpy")
def _rts_backward(
    dx: np.ndarray,
    p_prior: np.ndarray,
    p_post: np.ndarray,
    phi_ins: np.ndarray,
    phi_diag: np.ndarray,
    reset: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    vel: np.ndarray,
    r: np.ndarray,
    bias: np.ndarray,
) -> tuple:
    """Backward RTS pass (see the module docstring for the recursion).

    Parameters
    ----------
    dx : (K, N) forward corrections; p_prior, p_post : (K, N, N) forward covariances
    phi_ins, phi_diag : (K, 15, 15), (K, N - 15) transition from the previous epoch (its INS
        block and the diagonal of the other states); reset : (K,) bool
    lat, lon, h : (K,) rad, rad, m; vel : (K, 3) m/s; r : (K, 3, 3); bias : (K, 7)
        Forward nominal states on entry, smoothed on return.

    Returns
    -------
    ps : (K, N, N) smoothed covariances ``P^s_k``
    ds_all : (K, N) the smoothed errors ``ds_k`` (zero where not smoothed)
    """
    k_n, n = dx.shape
    ps = np.empty_like(p_post)
    ds_all = np.zeros((k_n, n))
    if k_n == 0:
        return ps, ds_all
    ps[k_n - 1] = p_post[k_n - 1]
    ds = np.zeros(n)
    x = np.empty((n, n))
    low = np.empty((n, n))
    a = np.empty((n, n))
    w = np.empty((n, n))
    rot = np.empty((3, 3))
    r3 = np.empty((3, 3))
    dn = np.empty(n)
    for k in range(k_n - 2, -1, -1):
        if reset[k + 1]:
            ds[:] = 0.0
            ps[k] = p_post[k]
            continue
        p_pri = p_prior[k + 1]
        # A_k = P_k^+ Phi^T (P^-)^-1, i.e. A_k^T solves P^- A_k^T = Phi P_k^+
        _phi_times(phi_ins[k + 1], phi_diag[k + 1], p_post[k], x)
        if _cholesky(p_pri, low):
            _cho_solve_t(low, x, a, w)
        else:  # singular prior: least-squares inverse
            a[:, :] = (np.linalg.pinv(p_pri) @ x).T
        for i in range(n):
            dn[i] = ds[i] + dx[k + 1, i]
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += a[i, j] * dn[j]
            ds[i] = acc
        _smoothed_cov(p_post[k], a, ps[k + 1], p_pri, ps[k], w)
        ds_all[k] = ds
        # nominal corrected by the error (estimate minus truth); the radii at the forward
        # latitude, the longitude scale at the corrected one, as the Python version did
        s = np.sin(lat[k])
        w2 = 1.0 - WGS84_E2 * s * s
        m_m = WGS84_A * (1.0 - WGS84_E2) / (w2 * np.sqrt(w2))
        n_m = WGS84_A / np.sqrt(w2)
        lat[k] -= ds[0] / (m_m + h[k])
        lon[k] -= ds[1] / ((n_m + h[k]) * np.cos(lat[k]))
        h[k] += ds[2]
        for j in range(3):
            vel[k, j] -= ds[_VEL0 + j]
        exp_so3_into(-ds[_ATT0], -ds[_ATT0 + 1], -ds[_ATT0 + 2], rot)
        mul33_into(rot, r[k], r3)
        r[k] = r3
        for j in range(_N_BIAS):  # accelerometer then gyro bias
            bias[k, j] -= ds[_BA0 + j]
        bias[k, 6] -= ds[MB]
    return ps, ds_all
