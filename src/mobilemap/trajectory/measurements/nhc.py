"""Non-holonomic constraint: no lateral and vertical velocity of a wheeled body."""

from __future__ import annotations

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, N_STATES, V0, exp_so3, mm3, mv3, skew

__all__ = ["nhc"]


@njit(cache=True, error_model="numpy")
def nhc(
    vel_ned_mps: np.ndarray,
    r_b_n: np.ndarray,
    vib_b_rad: np.ndarray,
    sd_mps: float,
    sd_vertical_mps: float,
    p: np.ndarray,
) -> tuple:
    """Innovation (2,), H (2, N_STATES), R (2, 2) of ``v_y^b = v_z^b = 0``.

    ``sd_mps`` is the sd of the lateral row, ``sd_vertical_mps`` that of the vertical one.

    ``vib_b_rad`` is the body vibration angle (integrated rate minus its 1 s average): the
    constraint holds in the vibration-free body axes. Projecting on the vibrating axes would
    shorten the velocity by ``v (1 - cos(vibration))`` at every update, a systematic
    deceleration that builds up metres in an outage.

    ``p`` (N_STATES, N_STATES) is the prior covariance: each row gets the variance of its
    second-order term ``a_i . (psi x dv)`` (``a_i`` the body axis in n), ``tr(S_i^T P_vv S_i
    P_psipsi)`` with ``S_i = [a_i x]``. H uses the estimated velocity: when that is metres per
    second off (a free-inertial outage), the row would otherwise read the tilt and the heading
    with the sensitivity of the wrong speed, as if it knew them several times better than it
    does (boulevard seed 51, 40 s without any GNSS: pitch sd 0.6 deg for a 1.9 deg error).
    """
    r_nb = mm3(r_b_n, exp_so3(-vib_b_rad)).T.copy()
    v_b = mv3(r_nb, vel_ned_mps)
    hv = mm3(r_nb, skew(vel_ned_mps))
    h = np.zeros((2, N_STATES))
    for i in range(2):
        for j in range(3):
            h[i, V0 + j] = r_nb[i + 1, j]
            h[i, A0 + j] = hv[i + 1, j]
    r = np.zeros((2, 2))
    r[0, 0] = sd_mps**2
    r[1, 1] = sd_vertical_mps**2
    pvv = p[V0 : V0 + 3, V0 : V0 + 3]
    paa = p[A0 : A0 + 3, A0 : A0 + 3]
    for i in range(2):
        s = skew(r_nb[i + 1].copy())
        m1 = mm3(mm3(s.T, pvv), s)
        extra = 0.0
        for a in range(3):
            for b in range(3):
                extra += m1[a, b] * paa[b, a]
        r[i, i] += extra
    return v_b[1:].copy(), h, r
