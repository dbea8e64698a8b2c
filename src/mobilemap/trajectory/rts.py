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
"""

from __future__ import annotations

import numpy as np

from mobilemap.trajectory.ekf_result import ForwardPass
from mobilemap.trajectory.ekf_state import MB
from mobilemap.trajectory.mechanization import ATT, BA, BG, VEL, NavState, earth_terms, exp_so3

__all__ = ["rts_smooth"]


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
    k_n = fwd.t_gps_s.size
    lat = fwd.lat_rad.copy()
    lon = fwd.lon_rad.copy()
    h = fwd.h_m.copy()
    vel = fwd.vel_ned_mps.copy()
    r = fwd.r_b_n.copy()
    ps = fwd.p_post.copy()
    ds_all = np.zeros_like(fwd.dx)
    bias = fwd.bias_est.copy()
    n = fwd.dx.shape[1]
    ds = np.zeros(n)
    for k in range(k_n - 2, -1, -1):
        if fwd.reset[k + 1]:
            ds = np.zeros(n)
            continue
        p_post = fwd.p_post[k]
        p_prior = fwd.p_prior[k + 1]
        phi = fwd.phi[k + 1]
        try:
            a = np.linalg.solve(p_prior, phi @ p_post).T
        except np.linalg.LinAlgError:
            a = (np.linalg.pinv(p_prior) @ phi @ p_post).T
        ds = a @ (ds + fwd.dx[k + 1])
        pk = p_post + a @ (ps[k + 1] - p_prior) @ a.T
        ps[k] = 0.5 * (pk + pk.T)
        ds_all[k] = ds
        terms = earth_terms(NavState(lat[k], lon[k], h[k], vel[k], r[k]))
        lat[k] -= ds[0] / (terms.m_m + h[k])
        lon[k] -= ds[1] / ((terms.n_m + h[k]) * np.cos(lat[k]))
        h[k] += ds[2]
        vel[k] = vel[k] - ds[VEL]
        r[k] = exp_so3(-ds[ATT]) @ r[k]
        bias[k, :6] -= ds[BA.start : BG.stop]
        bias[k, 6] -= ds[MB]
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
