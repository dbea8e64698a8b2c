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
from mobilemap.trajectory.mechanization import ATT, BA, BG, VEL

__all__ = ["rts_smooth"]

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
    ps = np.array(fwd.p_post, dtype=np.float64)
    ds_all = np.zeros(np.shape(fwd.dx), dtype=np.float64)
    bias = np.array(fwd.bias_est, dtype=np.float64)
    _rts_backward(
        np.ascontiguousarray(fwd.dx, dtype=np.float64),
        np.ascontiguousarray(fwd.p_prior, dtype=np.float64),
        np.ascontiguousarray(fwd.phi, dtype=np.float64),
        np.ascontiguousarray(fwd.reset, dtype=np.bool_),
        lat,
        lon,
        h,
        vel,
        r,
        ps,
        ds_all,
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
        phi=fwd.phi,
        reset=fwd.reset,
        is_output=fwd.is_output,
        n_updates=fwd.n_updates,
        bias_est=bias,
    )


@njit(cache=True)
def _exp_so3(x: float, y: float, z: float) -> np.ndarray:
    """Rotation matrix of the rotation vector (x, y, z) rad (Rodrigues, as ``exp_so3``)."""
    a2 = x * x + y * y + z * z
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    if a2 < 1e-18:
        s, c = 1.0, 0.5
    else:
        a = np.sqrt(a2)
        s, c = np.sin(a) / a, (1.0 - np.cos(a)) / a2
    return np.eye(3) + s * k + c * (k @ k)


@njit(cache=True)
def _rts_backward(
    dx: np.ndarray,
    p_prior: np.ndarray,
    phi: np.ndarray,
    reset: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    h: np.ndarray,
    vel: np.ndarray,
    r: np.ndarray,
    ps: np.ndarray,
    ds_all: np.ndarray,
    bias: np.ndarray,
) -> None:
    """Backward RTS pass in place (see the module docstring for the recursion).

    Parameters
    ----------
    dx : (K, N) forward corrections; p_prior, phi : (K, N, N); reset : (K,) bool
    lat, lon, h : (K,) rad, rad, m; vel : (K, 3) m/s; r : (K, 3, 3); bias : (K, 7)
        Forward nominal states on entry, smoothed on return.
    ps : (K, N, N)
        ``P_k^+`` on entry, ``P^s_k`` on return.
    ds_all : (K, N)
        Zeros on entry, the smoothed errors ``ds_k`` on return (zero where not smoothed).
    """
    k_n, n = dx.shape
    ds = np.zeros(n)
    for k in range(k_n - 2, -1, -1):
        if reset[k + 1]:
            ds = np.zeros(n)
            continue
        p_post = ps[k].copy()  # still P_k^+: only ps[k + 1:] has been smoothed
        p_pri = p_prior[k + 1]
        # A_k = P_k^+ Phi^T (P^-)^-1, i.e. A_k^T solves P^- A_k^T = Phi P_k^+
        try:
            a = np.linalg.solve(p_pri, phi[k + 1] @ p_post).T.copy()
        except Exception:  # singular prior (LinAlgError): least-squares inverse
            a = (np.linalg.pinv(p_pri) @ phi[k + 1] @ p_post).T.copy()
        ds = a @ (ds + dx[k + 1])
        pk = p_post + a @ (ps[k + 1] - p_pri) @ a.T
        ps[k] = 0.5 * (pk + pk.T)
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
        r[k] = _exp_so3(-ds[_ATT0], -ds[_ATT0 + 1], -ds[_ATT0 + 2]) @ r[k]
        for j in range(_N_BIAS):  # accelerometer then gyro bias
            bias[k, j] -= ds[_BA0 + j]
        bias[k, 6] -= ds[MB]
