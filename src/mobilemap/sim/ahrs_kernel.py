"""Compiled per-epoch loop of the simulated AHRS440 filter (numba, ``cache=True``, no fastmath).

:func:`run_filter` is the loop of :func:`mobilemap.sim.ahrs_filter.simulate_ahrs`: attitude and
gyro-bias prediction, levelling, magnetic heading, GNSS course, and the per-axis velocity and
position filter, at the output rate. The caller prepares in numpy everything that does not
depend on the running state (interval increments, calibrated field, the fixes as the AHRS sees
them, the tuning) and draws every random number; the loop draws none. The products are written
out as loops (3 x 3 and 6 x 6), so the results may differ from the former numpy loop in the last
bits only (summation order).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import exp_so3_into

__all__ = ["CFG_NAMES", "run_filter"]

#: The scalar settings of :func:`run_filter`, in the order of its ``cfg`` vector.
CFG_NAMES = (
    "dt",
    "g",
    "phi_b",
    "q_arw",
    "q_b",
    "r_lev_gnss",
    "r_lev_coast",
    "level_dyn_gain",
    "r_mag",
    "mag_norm_gate",
    "dip_gate",
    "f_ref",
    "dip_ref",
    "decl_est",
    "course_min_speed",
    "course_extra_var",
    "gnss_timeout",
)


@njit(cache=True)
def _matmul_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for 2-D arrays (``out`` distinct from ``a`` and ``b``)."""
    n, m = a.shape
    q = b.shape[1]
    for i in range(n):
        for j in range(q):
            acc = 0.0
            for k in range(m):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc


@njit(cache=True)
def _rotate_left(e: np.ndarray, r: np.ndarray, tmp: np.ndarray) -> None:
    """``r = e @ r`` in place (3, 3), ``tmp`` (3, 3) scratch."""
    _matmul_into(e, r, tmp)
    r[:, :] = tmp


@njit(cache=True)
def _wrap(a: float) -> float:
    """Wrap a scalar angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _yaw_update(
    r: np.ndarray, b: np.ndarray, p: np.ndarray, z: float, var: float, wk: np.ndarray
) -> None:
    """Scalar Kalman update of the heading error (state 2, the navigation-frame z rotation).

    ``z`` observes ``yaw_true - yaw_est``; ``r`` (3, 3), ``b`` (3,), ``p`` (6, 6) are updated in
    place; ``wk`` (2, 3, 3) is scratch.
    """
    s = p[2, 2] + var
    k = p[:, 2] / s
    row = p[2, :].copy()
    for i in range(6):
        for j in range(6):
            p[i, j] -= k[i] * row[j]
    exp_so3_into(k[0] * z, k[1] * z, k[2] * z, wk[0])
    _rotate_left(wk[0], r, wk[1])
    for i in range(3):
        b[i] = b[i] + k[3 + i] * z


@njit(cache=True)
def _kf_scalar(x: np.ndarray, p: np.ndarray, i: int, z: float, var: float) -> None:
    """Scalar Kalman update of state ``i`` of ``x`` (3,), ``p`` (3, 3) (in place)."""
    k = p[:, i] / (p[i, i] + var)
    innov = z - x[i]
    row = p[i, :].copy()
    n = x.size
    for a in range(n):
        x[a] += k[a] * innov
    for a in range(n):
        for c in range(n):
            p[a, c] -= k[a] * row[c]


@njit(cache=True)
def run_filter(
    t_out: np.ndarray,
    dtheta: np.ndarray,
    f_avg: np.ndarray,
    m_cal: np.ndarray,
    fix_at: np.ndarray,
    fix_t: np.ndarray,
    fix_pos: np.ndarray,
    fix_vel: np.ndarray,
    fix_acc: np.ndarray,
    fix_sd_pos: np.ndarray,
    fix_sd_vel: np.ndarray,
    r0: np.ndarray,
    p_att0: np.ndarray,
    w_ie: np.ndarray,
    lever: np.ndarray,
    f_v: np.ndarray,
    q_v: np.ndarray,
    pv0: np.ndarray,
    cfg: np.ndarray,
    out_r: np.ndarray,
    out_b: np.ndarray,
    out_vel: np.ndarray,
    out_pos: np.ndarray,
    out_bn: np.ndarray,
    out_sd: np.ndarray,
    valid: np.ndarray,
) -> None:
    """Run the embedded-filter model over the ``N`` output epochs, writing the ``out_*`` arrays.

    Parameters
    ----------
    t_out : (N,) s, output epochs.
    dtheta : (N, 3) rad, gyro increments over ``(t_{j-1}, t_j]`` (row 0 unused).
    f_avg : (N, 3) m/s^2, mean specific force over the interval.
    m_cal : (N, 3) gauss, mean magnetic field with the AHRS's iron calibration applied.
    fix_at : (N,) int64, index of the latest fix at or before ``t_j`` (-1: none).
    fix_t : (M,) s; fix_pos : (M, 3) m NED; fix_vel : (M, 3) m/s NED; fix_acc : (M, 3) m/s^2
        (NaN where undefined); fix_sd_pos : (M, 3) m; fix_sd_vel : (M,) m/s.
    r0 : (3, 3) initial ``R_b^n``; p_att0 : (6, 6) initial attitude-error and gyro-bias
        covariance.
    w_ie : (3,) rad/s Earth rate in NED; lever : (3,) m antenna lever arm in the body frame.
    f_v : (3, 3) velocity filter transition; q_v : (3, 3) its process noise; pv0 : (3, 3) its
        initial covariance (same for the three axes).
    cfg : (len(CFG_NAMES),) the scalar settings, in the order of :data:`CFG_NAMES`.
    out_r : (N, 3, 3) ``R_b^n``; out_b : (N, 3) rad/s gyro bias; out_vel, out_pos, out_bn :
        (N, 3) velocity m/s, NED position m, accelerometer bias m/s^2 (navigation frame);
        out_sd : (N, 3) rad attitude one-sigma; valid : (N,) bool GNSS valid and positioned.
    """
    dt, g, phi_b, q_arw, q_b = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4]
    r_lev_gnss, r_lev_coast, level_dyn_gain, r_mag = cfg[5], cfg[6], cfg[7], cfg[8]
    mag_norm_gate, dip_gate, f_ref, dip_ref, decl_est = cfg[9], cfg[10], cfg[11], cfg[12], cfg[13]
    course_min_speed, course_extra_var, gnss_timeout = cfg[14], cfg[15], cfg[16]
    n_out = t_out.size

    r = r0.copy()
    b = np.zeros(3)
    p_att = p_att0.copy()
    xv = np.zeros((3, 3))  # rows: axes n, e, d; columns: p, v, b
    pv = np.empty((3, 3, 3))
    for ax in range(3):
        pv[ax] = pv0
    have_pos = False
    last_fix = -1
    t_last_fix = -np.inf
    a_gnss = np.zeros(3)

    phi = np.zeros((6, 6))
    tmp6 = np.empty((6, 6))
    tmp6b = np.empty((6, 6))
    tmp3 = np.empty((3, 3))
    tmp3b = np.empty((3, 3))
    wk = np.empty((2, 3, 3))
    hl = np.empty((3, 6))
    hp = np.empty((3, 6))
    s_m = np.empty((3, 3))
    a_n = np.empty(3)
    v_n = np.empty(3)
    y = np.empty(3)
    mn = np.empty(3)
    dx = np.empty(6)
    p_meas = np.empty(3)

    for j in range(n_out):
        tj = t_out[j]
        if j > 0:
            # --- prediction: attitude with the compensated increment, then covariance --------
            inc0 = (
                dtheta[j, 0]
                - (b[0] + (r[0, 0] * w_ie[0] + r[1, 0] * w_ie[1] + r[2, 0] * w_ie[2])) * dt
            )
            inc1 = (
                dtheta[j, 1]
                - (b[1] + (r[0, 1] * w_ie[0] + r[1, 1] * w_ie[1] + r[2, 1] * w_ie[2])) * dt
            )
            inc2 = (
                dtheta[j, 2]
                - (b[2] + (r[0, 2] * w_ie[0] + r[1, 2] * w_ie[1] + r[2, 2] * w_ie[2])) * dt
            )
            exp_so3_into(inc0, inc1, inc2, wk[0])
            _matmul_into(r, wk[0], tmp3)
            r[:, :] = tmp3
            phi[:, :] = 0.0
            for i in range(6):
                phi[i, i] = 1.0
            for i in range(3):
                phi[3 + i, 3 + i] = phi_b
                for c in range(3):
                    phi[i, 3 + c] = -r[i, c] * dt
            _matmul_into(phi, p_att, tmp6)
            _matmul_into(tmp6, phi.T, tmp6b)
            p_att[:, :] = tmp6b
            for i in range(3):
                p_att[i, i] += q_arw
                p_att[3 + i, 3 + i] += q_b
            # velocity filter
            for i in range(3):
                a_n[i] = (r[i, 0] * f_avg[j, 0] + r[i, 1] * f_avg[j, 1] + r[i, 2] * f_avg[j, 2]) + (
                    g if i == 2 else 0.0
                )
            for i in range(3):
                xv[i, 0] += xv[i, 1] * dt + 0.5 * (a_n[i] - xv[i, 2]) * dt * dt
            for i in range(3):
                xv[i, 1] += (a_n[i] - xv[i, 2]) * dt
            for ax in range(3):
                _matmul_into(f_v, pv[ax], tmp3)
                _matmul_into(tmp3, f_v.T, tmp3b)
                for i in range(3):
                    for c in range(3):
                        pv[ax, i, c] = tmp3b[i, c] + q_v[i, c]
        # --- GNSS fix arrival -----------------------------------------------------------------
        k = fix_at[j]
        new_fix = k >= 0 and k != last_fix and fix_t[k] > tj - dt - 1e-7
        if new_fix:
            last_fix = k
            t_last_fix = fix_t[k]
            if (
                np.isfinite(fix_acc[k, 0])
                and np.isfinite(fix_acc[k, 1])
                and np.isfinite(fix_acc[k, 2])
            ):
                a_gnss[:] = fix_acc[k]
        gnss_ok = (tj - t_last_fix) <= gnss_timeout

        # --- levelling ------------------------------------------------------------------------
        for i in range(3):
            v_n[i] = (a_gnss[i] if gnss_ok else 0.0) - (g if i == 2 else 0.0)
        f0, f1, f2 = f_avg[j, 0], f_avg[j, 1], f_avg[j, 2]
        dyn = abs(math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) - g)
        rl = (r_lev_gnss if gnss_ok else r_lev_coast) + (level_dyn_gain * dyn) ** 2
        # hl[:, 0:3] = R^T skew(v_n); its bias columns are zero
        tmp3[0, 0], tmp3[0, 1], tmp3[0, 2] = 0.0, -v_n[2], v_n[1]
        tmp3[1, 0], tmp3[1, 1], tmp3[1, 2] = v_n[2], 0.0, -v_n[0]
        tmp3[2, 0], tmp3[2, 1], tmp3[2, 2] = -v_n[1], v_n[0], 0.0
        _matmul_into(r.T, tmp3, tmp3b)
        hl[:, :] = 0.0
        hl[:, 0:3] = tmp3b
        for i in range(3):
            y[i] = f_avg[j, i] - (r[0, i] * v_n[0] + r[1, i] * v_n[1] + r[2, i] * v_n[2])
        _matmul_into(hl, p_att, hp)
        _matmul_into(hp, hl.T, s_m)
        for i in range(3):
            s_m[i, i] += rl
        kg = np.linalg.solve(s_m, hp).T  # (6, 3)
        for i in range(6):
            dx[i] = kg[i, 0] * y[0] + kg[i, 1] * y[1] + kg[i, 2] * y[2]
        _matmul_into(kg, hp, tmp6)
        for i in range(6):
            for c in range(6):
                p_att[i, c] = p_att[i, c] - tmp6[i, c]
        exp_so3_into(dx[0], dx[1], dx[2], wk[0])
        _rotate_left(wk[0], r, wk[1])
        for i in range(3):
            b[i] = b[i] + dx[3 + i]

        # --- magnetic heading (tilt-compensated with the filter's attitude) -------------------
        for i in range(3):
            mn[i] = r[i, 0] * m_cal[j, 0] + r[i, 1] * m_cal[j, 1] + r[i, 2] * m_cal[j, 2]
        mh_norm = math.hypot(mn[0], mn[1])
        dip = math.atan2(mn[2], mh_norm)
        mnorm = math.sqrt(mn[0] * mn[0] + mn[1] * mn[1] + mn[2] * mn[2])
        if abs(mnorm / f_ref - 1.0) < mag_norm_gate and abs(dip - dip_ref) < dip_gate:
            z = _wrap(decl_est - math.atan2(mn[1], mn[0]))
            _yaw_update(r, b, p_att, z, r_mag, wk)

        if new_fix:
            # --- GNSS course over ground ----------------------------------------------------
            vx, vy = fix_vel[k, 0], fix_vel[k, 1]
            speed = math.hypot(vx, vy)
            if speed > course_min_speed:
                yaw = math.atan2(r[1, 0], r[0, 0])
                z = _wrap(math.atan2(vy, vx) - yaw)
                rc = (fix_sd_vel[k] / speed) ** 2 + course_extra_var
                _yaw_update(r, b, p_att, z, rc, wk)
            # --- velocity filter: position and horizontal velocity ----------------------------
            for i in range(3):
                p_meas[i] = fix_pos[k, i] - (
                    r[i, 0] * lever[0] + r[i, 1] * lever[1] + r[i, 2] * lever[2]
                )
            if not have_pos:
                xv[:, 0] = p_meas
                have_pos = True
            for ax in range(3):
                _kf_scalar(xv[ax], pv[ax], 0, p_meas[ax], fix_sd_pos[k, ax] ** 2)
            for ax in range(2):
                _kf_scalar(xv[ax], pv[ax], 1, fix_vel[k, ax], fix_sd_vel[k] ** 2)
        if j % 200 == 0:
            u, _, vt = np.linalg.svd(r)
            _matmul_into(u, vt, r)
        out_r[j] = r
        for i in range(3):
            out_b[j, i] = b[i]
            out_vel[j, i] = xv[i, 1]
            out_pos[j, i] = xv[i, 0]
            out_bn[j, i] = xv[i, 2]
            out_sd[j, i] = math.sqrt(p_att[i, i])
        valid[j] = gnss_ok and have_pos
