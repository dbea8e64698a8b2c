"""Compiled forward pass of the GNSS/INS error-state filter (numba, ``cache=True``).

:func:`run_forward` is the hot loop of :func:`mobilemap.trajectory.ekf.ekf_forward`: strapdown
mechanization at the inertial rate (:func:`mechanize`), covariance propagation at every filter
epoch (:func:`transition`, :func:`process_noise`), and the measurement updates of
:mod:`mobilemap.trajectory.measurements` (gated Kalman update, :func:`kalman_update`,
closed-loop feedback, :func:`apply_correction`). Everything that does not depend on the running
state (event times, stationarity, low-passed signals, the fixes' sigmas) is prepared in numpy
by the caller; the loop takes plain arrays and the settings as one float vector
(:data:`CFG_NAMES`, :func:`config_vector`).

The ``.py_func`` of :func:`run_forward` runs the same code in Python (tested to agree).

Caching: numba's on-disk cache of :func:`run_forward` is keyed on this file only; a change to a
measurement module alone can leave the cached loop running the former code (seen while
developing). After such an edit delete ``src/mobilemap/trajectory/**/__pycache__/*.nb[ic]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.attitude import attitude
from mobilemap.trajectory.measurements.geometry import (
    A0,
    BA0,
    BG0,
    GE0,
    MB,
    N_STATES,
    P0,
    V0,
    earth_terms,
    exp_so3,
    exp_so3_into,
    mm3,
    mtv3,
    mul33_into,
    mv3,
    skew,
)
from mobilemap.trajectory.measurements.gnss_course import gnss_course
from mobilemap.trajectory.measurements.gnss_position import gnss_position
from mobilemap.trajectory.measurements.gnss_velocity import (
    gnss_velocity,
    gnss_velocity_horizontal,
)
from mobilemap.trajectory.measurements.mag_heading import mag_heading_measurement
from mobilemap.trajectory.measurements.mag_imu import mag_imu, mag_imu_conditions
from mobilemap.trajectory.measurements.nhc import nhc
from mobilemap.trajectory.measurements.zaru import zaru
from mobilemap.trajectory.measurements.zupt import zupt

__all__ = [
    "CFG_NAMES",
    "COUNT_NAMES",
    "apply_correction",
    "kalman_update",
    "mechanize",
    "process_noise",
    "propagate",
    "run_forward",
    "transition",
]

# fast-math without the no-NaN / no-infinity assumptions (a NaN must stay visible)
_FM = {"nsz", "arcp", "contract", "afn", "reassoc"}

#: settings of the loop, in the order of the float vector it takes (radians, SI units)
CFG_NAMES = (
    "vrw",  # accelerometer white noise, (m/s) / sqrt(s)
    "arw",  # gyro white noise, rad / sqrt(s)
    "ba_q",  # accelerometer bias driving noise, (m/s^2)^2 / s
    "bg_q",  # gyro bias driving noise, (rad/s)^2 / s
    "tau_a",  # accelerometer bias correlation time (inf: random constant + walk), s
    "tau_g",  # gyro bias correlation time, s
    "scale_q",  # gyro scale factor variance times its correlation time, s
    "mb_rw",  # magnetic bias random walk, rad^2 / s
    "mb_turn",  # magnetic bias variance per radian turned, rad
    "ba_extra",  # extra accelerometer bias random walk (AHRS output), (m/s^2)^2 / s
    "frac",  # correlated share of the GNSS position variance
    "gate",  # chi-square gate of a 3-dof innovation
    "restart_s",  # outage after which a fix failing the gate is taken with widened covariance
    "reject_max",  # consecutive rejected fixes after which the same happens
    "vel_vf",  # vertical / horizontal velocity sd ratio
    "sd_rate",  # sd of one gyro sample, rad/s (lever-arm velocity)
    "hs_after",  # RTK age after which the high-sensitivity velocities are used, s
    "hs_scale",  # factor on their sigmas
    "zupt",  # 1: zero-velocity updates
    "zupt_sd",  # m/s
    "nhc",  # 1: non-holonomic constraint
    "nhc_sd",  # m/s
    "nhc_min",  # minimum speed of the NHC, m/s
    "nhc_dt",  # interval of the NHC, s
    "ahrs_imu",  # 1: samples are interval means (AHRS output)
    "course_min",  # speed above which a course resets the heading, m/s
    "heading_from_course",  # 1: reset the heading from the first course
    "yaw_known",  # 1: the start heading (compass or course) only needs checking
    "use_mag",  # 1: magnetic heading aid
    "mag_ref_norm",  # reference field norm
    "mag_ref_dip",  # reference dip, rad
    "mag_norm_gate",  # relative gate on the norm
    "mag_dip_gate",  # rad
    "mag_after",  # GNSS gap after which the compass is used, s
    "mag_dt",  # interval of the compass updates, s
    "mag_sd",  # sd of one compass heading, rad
    "mag_decl",  # declination, rad
    "course_meas",  # 1: the GNSS course is a measurement of the yaw (heading from motion)
    "course_speed",  # minimum speed of that measurement, m/s
    "course_crab",  # sd of the crab angle, rad
    "course_dt",  # interval of the course measurements, s
    "zupt_speed",  # GNSS speed above which no ZUPT is applied, m/s
    "hold",  # 1: attitude held at rest (zero rate), gyro bias observed (ZARU)
    "zaru_sd",  # sd of the window-mean rate at rest, rad/s
    "zaru_dt",  # interval of the zero-rate updates, s
    "mi_on",  # 1: Mag/IMU attitude observation of 9.4.1.2 (magimu)
    "mi_dt",  # its interval, s
    "mi_absent",  # condition 1: GNSS absent for more than this, s
    "mi_bias_min",  # condition 2: vertical gyro bias above this, rad/s (0: dropped)
    "mi_norm_gate",  # condition 3: relative field norm gate
    "mi_dip_gate",  # condition 3: field dip gate, rad
    "mi_sf_gate",  # condition 3: | |f| - g | gate, m/s^2
    "mi_decl",  # declination, rad
    "mi_sdf",  # sd of one specific-force component, m/s^2
    "mi_sdm",  # sd of one field component, gauss
    "mi_diag",  # 1: diagonal R (annex F)
    "mi_ref_norm",  # reference field norm (iron-corrected), gauss
    "mi_ref_dip",  # reference dip, rad
    "nhc_sd_v",  # sd of the vertical row of the non-holonomic constraint, m/s
    "ba_nav",  # 1: the accelerometer bias state is fixed in the navigation frame (AHRS output)
    "yaw_q",  # extra heading noise (the AHRS output's gyro correction), rad^2 / s
    "tilt_q",  # extra roll/pitch noise (the same), rad^2 / s
    "rw_gap",  # RTK age above which yaw_q and tilt_q apply, s
    "nhc_v_aid",  # age of the last velocity aiding above which the vertical NHC row is off, s
)
_C = {name: k for k, name in enumerate(CFG_NAMES)}
(
    _VRW,
    _ARW,
    _BAQ,
    _BGQ,
    _TAUA,
    _TAUG,
    _SCALEQ,
    _MBRW,
    _MBTURN,
    _BAEXTRA,
    _FRAC,
    _GATE,
    _RESTART,
    _REJMAX,
    _VELVF,
    _SDRATE,
    _HSAFTER,
    _HSSCALE,
    _ZUPT,
    _ZUPTSD,
    _NHC,
    _NHCSD,
    _NHCMIN,
    _NHCDT,
    _AHRSIMU,
    _COURSEMIN,
    _HCOURSE,
    _YAWKNOWN,
    _USEMAG,
    _MREFN,
    _MREFD,
    _MNGATE,
    _MDGATE,
    _MAFTER,
    _MDT,
    _MSD,
    _MDECL,
    _CMEAS,
    _CSPEED,
    _CCRAB,
    _CDT,
    _ZSPEED,
    _HOLD,
    _ZARUSD,
    _ZARUDT,
    _MION,
    _MIDT,
    _MIABS,
    _MIBMIN,
    _MINGATE,
    _MIDGATE,
    _MISFGATE,
    _MIDECL,
    _MISDF,
    _MISDM,
    _MIDIAG,
    _MIREFN,
    _MIREFD,
    _NHCSDV,
    _BANAV,
    _YAWQ,
    _TILTQ,
    _RWGAP,
    _NHCVAID,
) = range(len(CFG_NAMES))

#: update counters returned by :func:`run_forward`, in this order
COUNT_NAMES = (
    "gnss_pos",
    "gnss_vel",
    "zupt",
    "mag",
    "ahrs",
    "rejected",
    "restarts",
    "heading_resets",
    "nhc",
    "hs_vel",
    "magimu",
    "course",
    "zaru",
)
(
    _N_GP,
    _N_GV,
    _N_ZU,
    _N_MAG,
    _N_AH,
    _N_REJ,
    _N_RST,
    _N_HR,
    _N_NHC,
    _N_HS,
    _N_MI,
    _N_CRS,
    _N_ZARU,
) = range(len(COUNT_NAMES))


@njit(cache=True, error_model="numpy")
def mechanize(
    pos: np.ndarray,
    v: np.ndarray,
    r: np.ndarray,
    w_b: np.ndarray,
    f_b: np.ndarray,
    dt: float,
    w_ie: np.ndarray,
    w_en: np.ndarray,
    g: float,
    m: float,
    n: float,
    hold: bool,
    wk: np.ndarray,
) -> None:
    """One strapdown step in place (:func:`mobilemap.trajectory.mechanization.mechanize_step`).

    ``pos`` is (lat, lon, h), updated with ``v`` (3,) and ``r`` (3, 3); ``wk`` (3, 3, 3) is
    scratch. ``hold``: the platform is at rest, its heading does not change (the vertical gyro
    noise is not integrated; roll and pitch still follow the gyros, corrected by the ZUPT
    through the specific force).
    """
    ea, eb, t1 = wk[0], wk[1], wk[2]
    # specific force at mid-step (sculling-free rotation by half the step), in n with the
    # attitude at the start of the step
    hx, hy, hz = 0.5 * w_b[0] * dt, 0.5 * w_b[1] * dt, 0.5 * w_b[2] * dt
    fx = f_b[0] + hy * f_b[2] - hz * f_b[1]
    fy = f_b[1] + hz * f_b[0] - hx * f_b[2]
    fz = f_b[2] + hx * f_b[1] - hy * f_b[0]
    fnx = r[0, 0] * fx + r[0, 1] * fy + r[0, 2] * fz
    fny = r[1, 0] * fx + r[1, 1] * fy + r[1, 2] * fz
    fnz = r[2, 0] * fx + r[2, 1] * fy + r[2, 2] * fz
    yaw0 = math.atan2(r[1, 0], r[0, 0]) if hold else 0.0
    exp_so3_into(
        -(w_ie[0] + w_en[0]) * dt, -(w_ie[1] + w_en[1]) * dt, -(w_ie[2] + w_en[2]) * dt, ea
    )
    exp_so3_into(w_b[0] * dt, w_b[1] * dt, w_b[2] * dt, eb)
    mul33_into(r, eb, t1)
    mul33_into(ea, t1, r)
    if hold:
        exp_so3_into(0.0, 0.0, yaw0 - math.atan2(r[1, 0], r[0, 0]), ea)
        mul33_into(ea, r, t1)
        for i in range(3):
            for j in range(3):
                r[i, j] = t1[i, j]
    cx, cy, cz = 2.0 * w_ie[0] + w_en[0], 2.0 * w_ie[1] + w_en[1], 2.0 * w_ie[2] + w_en[2]
    vx = v[0] + (fnx - (cy * v[2] - cz * v[1])) * dt
    vy = v[1] + (fny - (cz * v[0] - cx * v[2])) * dt
    vz = v[2] + (fnz - (cx * v[1] - cy * v[0]) + g) * dt
    lat, h = pos[0], pos[2]
    pos[0] = lat + 0.5 * (v[0] + vx) / (m + h) * dt
    pos[1] = pos[1] + 0.5 * (v[1] + vy) / ((n + h) * math.cos(lat)) * dt
    pos[2] = h - 0.5 * (v[2] + vz) * dt
    v[0], v[1], v[2] = vx, vy, vz


@njit(cache=True, fastmath=_FM, error_model="numpy")
def transition(
    r: np.ndarray,
    f_b: np.ndarray,
    dt: float,
    w_ie: np.ndarray,
    w_en: np.ndarray,
    g: float,
    tau_a: float,
    tau_g: float,
    tau_ge: float,
    hold: bool = False,
    ba_nav: bool = False,
) -> np.ndarray:
    """Transition matrix ``I + F dt + (F dt)^2 / 2`` of the error state over ``dt``.

    ``F`` is :func:`mobilemap.trajectory.mechanization.error_dynamics` plus the Gauss-Markov
    GNSS error block. ``hold``: the heading is held at rest (:func:`mechanize`), the down
    component of the attitude error does not change. ``ba_nav``: the accelerometer bias is a
    navigation-frame vector (``dv' = -delta b^n`` instead of ``-R delta b^b``).
    """
    # F dt written straight into phi (no separate F, F dt and identity), then the second-order
    # term of the INS block and the identity added in place
    phi = np.zeros((N_STATES, N_STATES))
    f_n = mv3(r, f_b)
    s1 = skew(2.0 * w_ie + w_en)
    s2 = skew(f_n)
    s3 = skew(w_ie + w_en)
    for i in range(3):
        phi[P0 + i, V0 + i] = dt
        for j in range(3):
            phi[V0 + i, V0 + j] = -s1[i, j] * dt
            phi[V0 + i, A0 + j] = -s2[i, j] * dt
            if ba_nav:
                phi[V0 + i, BA0 + j] = -dt if i == j else 0.0
            else:
                phi[V0 + i, BA0 + j] = -r[i, j] * dt
            if not hold or i < 2:
                phi[A0 + i, A0 + j] = -s3[i, j] * dt
                phi[A0 + i, BG0 + j] = -r[i, j] * dt
        phi[BA0 + i, BA0 + i] = -dt / tau_a
        phi[BG0 + i, BG0 + i] = -dt / tau_g
        phi[GE0 + i, GE0 + i] = -dt / tau_ge
    phi[5, 2] = 2.0 * g / 6378137.0 * dt
    # the second-order term block by block: the GNSS error and magnetic states do not couple;
    # F dt is sparse (blocks of 3), its zeros skipped
    sq = np.zeros((15, 15))
    for i in range(15):
        for k in range(15):
            fik = phi[i, k]
            if fik != 0.0:
                for j in range(15):
                    sq[i, j] += fik * phi[k, j]
    for i in range(15):
        for j in range(15):
            phi[i, j] += 0.5 * sq[i, j]
    for i in range(3):
        phi[GE0 + i, GE0 + i] += 0.5 * phi[GE0 + i, GE0 + i] ** 2
    for i in range(N_STATES):
        phi[i, i] += 1.0
    return phi


@njit(cache=True, fastmath=_FM, error_model="numpy")
def propagate(p: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``Phi P Phi^T`` for the block structure of :func:`transition` (INS block sparse-dense,
    the other states diagonal and uncoupled in ``Phi``; zeros of ``Phi`` skipped)."""
    ns = N_STATES
    nx = ns - 15
    a = np.zeros((15, ns))  # Phi_15 P[:15, :]
    for i in range(15):
        for k in range(15):
            f = phi[i, k]
            if f != 0.0:
                for j in range(ns):
                    a[i, j] += f * p[k, j]
    b = np.zeros((15, 15))  # a[:, :15] Phi_15^T
    for j in range(15):
        for k in range(15):
            f = phi[j, k]
            if f != 0.0:
                for i in range(15):
                    b[i, j] += a[i, k] * f
    out = np.empty((ns, ns))
    for i in range(15):
        out[i, i] = b[i, i]
        for j in range(i):
            out[i, j] = out[j, i] = 0.5 * (b[i, j] + b[j, i])
    for j in range(nx):
        d = phi[15 + j, 15 + j]
        for i in range(15):
            out[i, 15 + j] = a[i, 15 + j] * d
            out[15 + j, i] = out[i, 15 + j]
    for i in range(nx):
        for j in range(nx):
            out[15 + i, 15 + j] = phi[15 + i, 15 + i] * p[15 + i, 15 + j] * phi[15 + j, 15 + j]
    return out


@njit(cache=True, error_model="numpy")
def process_noise(
    cf: np.ndarray,
    sd_ge: np.ndarray,
    tau_ge: float,
    omega_b: np.ndarray,
    reaid: float,
    hold: bool = False,
    gap: bool = False,
) -> np.ndarray:
    """Diagonal of the process noise spectral density (N_STATES,), per second (no heading
    noise while it is held at rest; the attitude walk of AHRS output only in an RTK gap)."""
    q = np.zeros(N_STATES)
    for i in range(3):
        q[V0 + i] = cf[_VRW] ** 2
        if not hold or i < 2:
            q[A0 + i] = cf[_ARW] ** 2 + (omega_b[i] ** 2) * cf[_SCALEQ]
        q[BA0 + i] = cf[_BAQ] + cf[_BAEXTRA]
        q[BG0 + i] = cf[_BGQ]
        q[GE0 + i] = 2.0 * sd_ge[i] ** 2 / tau_ge
    if gap:
        q[A0] += cf[_TILTQ]
        q[A0 + 1] += cf[_TILTQ]
        if not hold:
            q[A0 + 2] += cf[_YAWQ]
    q[BA0] += reaid
    q[BA0 + 1] += reaid
    q[MB] = cf[_MBRW] + cf[_MBTURN] * abs(omega_b[2])
    return q


@njit(cache=True, error_model="numpy")
def _inv_small(s: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite (m, m) matrix, m <= 3 written out (adjugate),
    larger by LAPACK."""
    m = s.shape[0]
    out = np.empty((m, m))
    if m == 1:
        out[0, 0] = 1.0 / s[0, 0]
    elif m == 2:
        d = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        out[0, 0] = s[1, 1] / d
        out[1, 1] = s[0, 0] / d
        out[0, 1] = -s[0, 1] / d
        out[1, 0] = -s[1, 0] / d
    elif m == 3:
        c00 = s[1, 1] * s[2, 2] - s[1, 2] * s[2, 1]
        c01 = s[1, 2] * s[2, 0] - s[1, 0] * s[2, 2]
        c02 = s[1, 0] * s[2, 1] - s[1, 1] * s[2, 0]
        d = s[0, 0] * c00 + s[0, 1] * c01 + s[0, 2] * c02
        out[0, 0] = c00 / d
        out[1, 0] = c01 / d
        out[2, 0] = c02 / d
        out[0, 1] = (s[0, 2] * s[2, 1] - s[0, 1] * s[2, 2]) / d
        out[1, 1] = (s[0, 0] * s[2, 2] - s[0, 2] * s[2, 0]) / d
        out[2, 1] = (s[0, 1] * s[2, 0] - s[0, 0] * s[2, 1]) / d
        out[0, 2] = (s[0, 1] * s[1, 2] - s[0, 2] * s[1, 1]) / d
        out[1, 2] = (s[0, 2] * s[1, 0] - s[0, 0] * s[1, 2]) / d
        out[2, 2] = (s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]) / d
    else:
        out[:, :] = np.linalg.inv(s)
    return out


@njit(cache=True, fastmath=_FM, error_model="numpy")
def kalman_update(
    p: np.ndarray, y: np.ndarray, h: np.ndarray, r: np.ndarray, gate_chi2: float, gate: bool
) -> tuple:
    """Gated Kalman update: (accepted, nis, dx, p_new); ``p`` is updated in place when accepted.

    The gate is ``nis > gate_chi2 * max(m / 3, 1)`` for an innovation of ``m`` components.
    ``P - K S K^T = P - K (P H^T)^T``, symmetrised: m (N_STATES)^2 operations instead of the
    Joseph form's 2 (N_STATES)^3, the same to rounding for a gain computed in double. H is
    sparse (a few blocks of 3): its zero entries are skipped.
    """
    m = y.size
    ns = p.shape[0]
    ph = np.zeros((ns, m))  # P H^T
    for a in range(m):
        for j in range(ns):
            hj = h[a, j]
            if hj != 0.0:
                for i in range(ns):
                    ph[i, a] += p[i, j] * hj
    s = r.copy()
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for j in range(ns):
                acc += h[a, j] * ph[j, b]
            s[a, b] += acc
    s_inv = _inv_small(s)
    nis = 0.0
    for a in range(m):
        for b in range(m):
            nis += y[a] * s_inv[a, b] * y[b]
    dx = np.zeros(ns)
    if gate and nis > gate_chi2 * max(m / 3.0, 1.0):
        return False, nis, dx, p
    k = ph @ s_inv if m > 3 else np.zeros((ns, m))
    if m <= 3:
        for i in range(ns):
            for b in range(m):
                acc = 0.0
                for a in range(m):
                    acc += ph[i, a] * s_inv[a, b]
                k[i, b] = acc
    for i in range(ns):
        acc = 0.0
        for a in range(m):
            acc += k[i, a] * y[a]
        dx[i] = acc
    for i in range(ns):
        for j in range(i, ns):
            acc_ij = 0.0
            acc_ji = 0.0
            for a in range(m):
                acc_ij += k[i, a] * ph[j, a]
                acc_ji += k[j, a] * ph[i, a]
            pij = 0.5 * ((p[i, j] - acc_ij) + (p[j, i] - acc_ji))
            p[i, j] = pij
            p[j, i] = pij
    return True, nis, dx, p


@njit(cache=True, error_model="numpy")
def apply_correction(
    pos: np.ndarray,
    v: np.ndarray,
    r: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    ge: np.ndarray,
    mb: float,
    dx: np.ndarray,
) -> tuple:
    """Feed the estimated errors back into the nominal state (closed loop), in place; returns
    (pos, v, r, ba, bg, ge, mb) (the same arrays, the new magnetic bias)."""
    s2 = math.sin(pos[0]) ** 2
    w2 = 1.0 - 6.69437999014e-3 * s2
    n = 6378137.0 / math.sqrt(w2)
    m = 6378137.0 * (1.0 - 6.69437999014e-3) / (w2 * math.sqrt(w2))
    pos[0] = pos[0] - dx[0] / (m + pos[2])
    pos[1] = pos[1] - dx[1] / ((n + pos[2]) * math.cos(pos[0]))
    pos[2] = pos[2] + dx[2]
    rot = exp_so3(-dx[A0 : A0 + 3])
    r_new = np.empty((3, 3))
    mul33_into(rot, r, r_new)
    for i in range(3):
        v[i] -= dx[V0 + i]
        ba[i] -= dx[BA0 + i]
        bg[i] -= dx[BG0 + i]
        ge[i] -= dx[GE0 + i]
        for j in range(3):
            r[i, j] = r_new[i, j]
    return pos, v, r, ba, bg, ge, mb - dx[MB]


@njit(cache=True, error_model="numpy")
def _offset_ned(pos: np.ndarray, lat: float, lon: float, h: float) -> np.ndarray:
    """NED offset (m) of a geodetic point from ``pos`` (first order)."""
    s2 = math.sin(pos[0]) ** 2
    w2 = 1.0 - 6.69437999014e-3 * s2
    n = 6378137.0 / math.sqrt(w2)
    m = 6378137.0 * (1.0 - 6.69437999014e-3) / (w2 * math.sqrt(w2))
    dlon = (lon - pos[1] + math.pi) % (2.0 * math.pi) - math.pi
    out = np.empty(3)
    out[0] = (lat - pos[0]) * (m + pos[2])
    out[1] = dlon * (n + pos[2]) * math.cos(pos[0])
    out[2] = -(h - pos[2])
    return out


@njit(cache=True, error_model="numpy")
def _orthonormalise(r: np.ndarray) -> np.ndarray:
    """``R (3 I - R^T R) / 2``: removes the first-order drift of repeated products (1e-15 per
    step), as the SVD would, at a fraction of its cost."""
    a = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            a[i, j] = -0.5 * (r[0, i] * r[0, j] + r[1, i] * r[1, j] + r[2, i] * r[2, j])
        a[i, i] += 1.5
    return mm3(r, a)


@njit(cache=True, error_model="numpy")
def _bias_body(r: np.ndarray, ba: np.ndarray, ba_nav: bool) -> np.ndarray:
    """Accelerometer bias in the body axes: ``R^T b^n`` for a navigation-frame bias."""
    return mtv3(r, ba) if ba_nav else ba.copy()


@njit(cache=True, error_model="numpy")
def run_forward(  # noqa: PLR0913, PLR0915 - the loop takes every prepared array
    cf: np.ndarray,
    t_imu: np.ndarray,
    gyro: np.ndarray,
    acc: np.ndarray,
    i_start: int,
    ev_t: np.ndarray,
    ev_fix: np.ndarray,
    ev_vel: np.ndarray,
    ev_hs: np.ndarray,
    ev_ahrs: np.ndarray,
    ev_flags: np.ndarray,
    ev_vec: np.ndarray,
    ev_reaid: np.ndarray,
    fix_pos: np.ndarray,
    fix_sd: np.ndarray,
    fix_q: np.ndarray,
    fix_tau: np.ndarray,
    fix_vel: np.ndarray,
    fix_sdv: np.ndarray,
    fix_speed: np.ndarray,
    hs_vel: np.ndarray,
    hs_sd: np.ndarray,
    ahrs_dcm: np.ndarray,
    ahrs_sd: np.ndarray,
    lever: np.ndarray,
    pos0: np.ndarray,
    r0: np.ndarray,
    p0: np.ndarray,
    bg0: np.ndarray,
) -> tuple:
    """The forward pass over the events ``ev_t`` (K,).

    Parameters
    ----------
    cf : settings, :data:`CFG_NAMES`
    t_imu, gyro, acc : (N,), (N, 3), (N, 3) inertial samples (rad/s, m/s^2)
    i_start : first inertial sample
    ev_t : (K,) event epochs, s
    ev_fix, ev_vel, ev_hs, ev_ahrs : (K,) index of the position fix, the velocity fix, the HS
        velocity and the AHRS attitude observed at each epoch, -1 for none
    ev_flags : (K, 5) int8: stationary at the mid-interval sample, moving, ZUPT allowed,
        magnetic field available, at rest over the whole interval ending at the epoch
    ev_vec : (K, 28): low-passed specific force at mid-interval (3), low-passed rate there
        (3), raw rate at the epoch (3), vibration angle (3), smoothed field (3), its norm (1),
        the raw rate averaged over the ZUPT window centred on the epoch (3), sd of the rate
        interpolated at the epoch (3), the Mag/IMU smoothed specific force (3) and
        iron-corrected field (3) at the epoch
    ev_reaid : (K,) extra horizontal accelerometer bias noise of the interval, (m/s^2)^2/s
    fix_pos : (F, 3) lat, lon (rad), h (m); fix_sd (F, 3) NED sigmas, m; fix_q (F,) quality;
        fix_tau (F,) correlation time of its error, s; fix_vel (F, 3) NED velocity (NaN down:
        horizontal only); fix_sdv (F,) m/s; fix_speed (F,) speed for the ZUPT veto
    hs_vel, hs_sd : (H, 3), (H,) velocities of the high-sensitivity receiver
    ahrs_dcm, ahrs_sd : (A, 3, 3) AHRS attitudes, (3,) their roll/pitch/yaw sds, rad
    lever : (3,) antenna lever arm, body, m
    pos0, r0, p0, bg0 : initial position (lat, lon, h), attitude, covariance, gyro bias

    Returns
    -------
    tuple of arrays: pos (K, 3), vel (K, 3), r (K, 3, 3), dx (K, N_STATES), p_prior, p_post
    (K, N_STATES, N_STATES), the transition's INS block (K, 15, 15) and the diagonal of the
    other states (K, N_STATES - 15), reset (K,), bias (K, 7), counts (len(COUNT_NAMES),)
    """
    n_imu = t_imu.size
    k_ev = ev_t.size
    ns = N_STATES
    rec_pos = np.empty((k_ev, 3))
    rec_v = np.empty((k_ev, 3))
    rec_r = np.empty((k_ev, 3, 3))
    rec_dx = np.zeros((k_ev, ns))
    rec_pm = np.empty((k_ev, ns, ns))
    rec_pp = np.empty((k_ev, ns, ns))
    rec_phi = np.empty((k_ev, 15, 15))
    rec_phid = np.empty((k_ev, ns - 15))
    rec_reset = np.zeros(k_ev, dtype=np.bool_)
    rec_bias = np.zeros((k_ev, 7))
    counts = np.zeros(len(COUNT_NAMES), dtype=np.int64)

    pos = pos0.copy()
    v = np.zeros(3)
    r = r0.copy()
    p = p0.copy()
    ba = np.zeros(3)
    bg = bg0.copy()
    ge = np.zeros(3)
    mb = 0.0
    tau_ge = 2.0
    sd_ge = np.zeros(3)
    eye = np.eye(ns)
    dx_ep = np.zeros(ns)
    wk3 = np.empty((3, 3, 3))
    w_b = np.zeros(3)
    f_b = np.zeros(3)
    last_fix_t = -np.inf
    last_aid_t = -np.inf  # last RTK fix, GNSS or HS velocity taken
    if fix_q.size > 0:
        last_quality = fix_q[0]
    else:
        last_quality = -1
    have_fix = False
    reject_run = 0
    last_speed = 0.0
    last_nhc_t = -np.inf
    last_mag_t = -np.inf
    last_course_t = -np.inf
    last_zaru_t = -np.inf
    last_mi_t = -np.inf
    heading_done = cf[_HCOURSE] < 0.5
    i = i_start
    tc = t_imu[i_start]
    w_ie, w_en, g, m_r, n_r = earth_terms(pos[0], pos[2], v)
    terms_t = tc
    t_prev_ep = tc
    ahrs_imu = cf[_AHRSIMU] > 0.5
    ba_nav = cf[_BANAV] > 0.5
    ba_b = np.zeros(3)
    for e in range(k_ev):
        te = ev_t[e]
        # at rest over the whole interval (and no GNSS speed says otherwise): the attitude is
        # held, as the platform's is; integrating the gyro noise would make the yaw of a long
        # stop wander by the angle random walk, unobserved
        hold = cf[_HOLD] > 0.5 and ev_flags[e, 4] != 0 and last_speed < cf[_ZSPEED]
        # --- mechanization at the inertial rate from tc to te
        while tc < te - 1e-9:
            while i + 1 < n_imu and t_imu[i + 1] <= tc + 1e-9:
                i += 1
            t_next = t_imu[i + 1] if i + 1 < n_imu else te
            t_step = min(te, t_next)
            dt = t_step - tc
            if ba_nav:  # the navigation-frame bias seen by the body axes at this attitude
                for k in range(3):
                    ba_b[k] = r[0, k] * ba[0] + r[1, k] * ba[1] + r[2, k] * ba[2]
            else:
                for k in range(3):
                    ba_b[k] = ba[k]
            if i + 1 < n_imu:
                # point samples: interpolated at mid-step; interval means (AHRS output): the
                # sample at t[i+1] is the mean over (t[i], t[i+1]]
                if ahrs_imu:
                    a_w = 1.0
                else:
                    a_w = (0.5 * (tc + t_step) - t_imu[i]) / (t_imu[i + 1] - t_imu[i])
                for k in range(3):
                    w_b[k] = (1.0 - a_w) * gyro[i, k] + a_w * gyro[i + 1, k] - bg[k]
                    f_b[k] = (1.0 - a_w) * acc[i, k] + a_w * acc[i + 1, k] - ba_b[k]
            else:
                for k in range(3):
                    w_b[k] = gyro[i, k] - bg[k]
                    f_b[k] = acc[i, k] - ba_b[k]
            if tc - terms_t > 0.1:
                w_ie, w_en, g, m_r, n_r = earth_terms(pos[0], pos[2], v)
                terms_t = tc
            mechanize(pos, v, r, w_b, f_b, dt, w_ie, w_en, g, m_r, n_r, hold, wk3)
            dec = math.exp(-dt / tau_ge)
            for k in range(3):
                ge[k] *= dec
            tc = t_step
        # --- covariance over the epoch interval, with the low-passed specific force (the white
        # noise of single samples would make the heading spuriously observable)
        dt_ep = te - t_prev_ep
        if dt_ep > 0:
            if ev_flags[e, 0]:
                # at rest the specific force is gravity alone
                f_model = np.empty(3)
                for k in range(3):
                    f_model[k] = -g * r[2, k]
            else:
                f_model = ev_vec[e, 0:3] - _bias_body(r, ba, ba_nav)
            omega_b = ev_vec[e, 3:6] - bg
            phi = transition(
                r,
                f_model,
                dt_ep,
                w_ie,
                w_en,
                g,
                cf[_TAUA],
                cf[_TAUG],
                tau_ge,
                hold,
                ba_nav,
            )
            # the attitude walk of AHRS output counts in RTK gaps only: the 10 Hz fixes and the
            # NHC hold the attitude between them (with it there too the cloud of 16 boulevard
            # surveys came out pessimistic, mean squared Mahalanobis 2.18 for 3)
            gap = te - last_fix_t > cf[_RWGAP] if have_fix else False
            q = process_noise(cf, sd_ge, tau_ge, omega_b, ev_reaid[e], hold, gap)
            p = propagate(p, phi)
            for k in range(ns):
                p[k, k] += q[k] * dt_ep
            rec_phi[e] = phi[:15, :15]
            for k in range(ns - 15):
                rec_phid[e, k] = phi[15 + k, 15 + k]
        else:
            rec_phi[e] = eye[:15, :15]
            rec_phid[e] = 1.0
        t_prev_ep = te
        r = _orthonormalise(r)
        rec_pm[e] = p
        dx_ep[:] = 0.0
        moving = ev_flags[e, 1] != 0
        rate_b = ev_vec[e, 6:9] - bg
        sd_rate = ev_vec[e, 19:22].copy()
        # --- GNSS position
        fi = ev_fix[e]
        if fi >= 0:
            q_fix = fix_q[fi]
            outage = te - last_fix_t if have_fix else 0.0
            sd = fix_sd[fi]
            tau = fix_tau[fi]
            if q_fix != last_quality or outage > tau or not have_fix:
                # a new error process: restart the correlated GNSS error state (part of the
                # prediction, so the smoother's prior stays consistent)
                for k in range(ns):
                    for kk in range(3):
                        p[GE0 + kk, k] = 0.0
                        p[k, GE0 + kk] = 0.0
                for kk in range(3):
                    p[GE0 + kk, GE0 + kk] = cf[_FRAC] * sd[kk] ** 2
                    rec_phid[e, GE0 - 15 + kk] = 0.0
                ge = np.zeros(3)
                rec_pm[e] = p
            tau_ge = tau
            sd_ge = math.sqrt(cf[_FRAC]) * sd
            meas = _offset_ned(pos, fix_pos[fi, 0], fix_pos[fi, 1], fix_pos[fi, 2])
            y, hm, rm = gnss_position(meas, r, lever, ge, sd, cf[_FRAC])
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
            if ok:
                pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                dx_ep += dx
                counts[_N_GP] += 1
                reject_run = 0
            else:
                counts[_N_REJ] += 1
                reject_run += 1
                if outage > cf[_RESTART] or reject_run >= cf[_REJMAX]:
                    # consistent fixes keep failing: the inertial error outgrew the model.
                    # Widen position and velocity by process noise sized on the innovation
                    # (recorded as part of this epoch's prediction, so that the smoother spreads
                    # the jump consistently), then take the fix
                    span = max(outage, 1.0)
                    for kk in range(3):
                        p[P0 + kk, P0 + kk] += 4.0 * y[kk] ** 2 + sd[kk] ** 2
                        p[V0 + kk, V0 + kk] += (2.0 * abs(y[kk]) / span) ** 2 + 0.01
                    rec_pm[e] = p
                    ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], False)
                    pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                    dx_ep += dx
                    counts[_N_GP] += 1
                    counts[_N_RST] += 1
                    reject_run = 0
            last_fix_t = te
            last_aid_t = te
            have_fix = True
            last_quality = q_fix
            if not math.isnan(fix_speed[fi]):
                last_speed = fix_speed[fi]
        # --- GNSS velocity (at the epoch it describes)
        vi = ev_vel[e]
        if vi >= 0:
            vm = fix_vel[vi]
            s_v = fix_sdv[vi]
            if math.isnan(vm[2]):
                y, hm, rm = gnss_velocity_horizontal(
                    vm[:2].copy(), v, r, rate_b, lever, s_v, sd_rate
                )
            else:
                y, hm, rm = gnss_velocity(vm, v, r, rate_b, lever, s_v, cf[_VELVF], sd_rate)
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
            if ok:
                pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                dx_ep += dx
                counts[_N_GV] += 1
            else:
                counts[_N_REJ] += 1
            speed = math.hypot(vm[0], vm[1])
            if not heading_done and speed > cf[_COURSEMIN] and moving:
                course = math.atan2(vm[1], vm[0])
                yaw = math.atan2(r[1, 0], r[0, 0])
                dyaw = (course - yaw + math.pi) % (2.0 * math.pi) - math.pi
                sd_c = math.hypot(s_v / speed, 3.0 * math.pi / 180.0)
                if cf[_YAWKNOWN] > 0.5 and abs(dyaw) < 4.0 * math.hypot(math.sqrt(p[8, 8]), sd_c):
                    heading_done = True  # the start heading agrees: the filter refines it
                else:
                    r = mm3(exp_so3(np.array([0.0, 0.0, dyaw])), r)
                    for k in range(ns):
                        p[8, k] = 0.0
                        p[k, 8] = 0.0
                    p[8, 8] = sd_c**2
                    heading_done = True
                    rec_reset[e] = True
                    counts[_N_HR] += 1
            # heading from the motion: the course of the track is the body yaw (no crab)
            if (
                cf[_CMEAS] > 0.5
                and heading_done
                and moving
                and speed > cf[_CSPEED]
                and te - last_course_t >= cf[_CDT] - 1e-6
            ):
                y, hm, rm = gnss_course(vm[:2].copy(), r, s_v, cf[_CCRAB], rate_b, lever, sd_rate)
                ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
                if ok:
                    pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                    dx_ep += dx
                    counts[_N_CRS] += 1
                    last_course_t = te
        # --- velocity of the high-sensitivity receiver while RTK is absent (8.1.2)
        hi = ev_hs[e]
        if hi >= 0 and te - last_fix_t > cf[_HSAFTER]:
            s_hs = hs_sd[hi]
            if not (s_hs > 0):
                s_hs = 0.1
            y, hm, rm = gnss_velocity(
                hs_vel[hi], v, r, rate_b, lever, s_hs * cf[_HSSCALE], cf[_VELVF], sd_rate
            )
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
            if ok:
                pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                dx_ep += dx
                counts[_N_HS] += 1
                last_aid_t = te
            else:
                counts[_N_REJ] += 1
            last_speed = math.sqrt(hs_vel[hi, 0] ** 2 + hs_vel[hi, 1] ** 2 + hs_vel[hi, 2] ** 2)
        # --- zero-velocity update (the IMU at rest over the whole window; a GNSS speed vetoes)
        if cf[_ZUPT] > 0.5 and ev_flags[e, 2] and last_speed < cf[_ZSPEED]:
            y, hm, rm = zupt(v, cf[_ZUPTSD])
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], False)
            pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
            dx_ep += dx
            counts[_N_ZU] += 1
        # --- zero angular rate while the attitude is held: the gyro bias from the window mean
        if hold and te - last_zaru_t >= cf[_ZARUDT] - 1e-6:
            y, hm, rm = zaru(bg, ev_vec[e, 16:19].copy(), r, w_ie, cf[_ZARUSD])
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
            if ok:
                pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                dx_ep += dx
                counts[_N_ZARU] += 1
            else:
                counts[_N_REJ] += 1
            last_zaru_t = te
        # --- non-holonomic constraint while rolling
        if (
            cf[_NHC] > 0.5
            and moving
            and te - last_nhc_t >= cf[_NHCDT] - 1e-6
            and math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) > cf[_NHCMIN]
        ):
            # the vertical row only while the velocity is aided: in a free-inertial gap it would
            # trade the drifting vertical velocity for pitch (boulevard seed 51, no GNSS at all
            # for 40 s: pitch 1.5 deg off, NEES 84)
            sd_nv = cf[_NHCSDV] if te - last_aid_t <= cf[_NHCVAID] else 1.0e3
            y, hm, rm = nhc(v, r, ev_vec[e, 9:12].copy(), cf[_NHCSD], sd_nv, p)
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
            if ok:
                pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                dx_ep += dx
                counts[_N_NHC] += 1
            else:
                counts[_N_REJ] += 1
            last_nhc_t = te
        # --- AHRS attitude
        ai = ev_ahrs[e]
        if ai >= 0:
            y, hm, rm = attitude(r, ahrs_dcm[ai], ahrs_sd)
            ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
            if ok:
                pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                dx_ep += dx
                counts[_N_AH] += 1
            else:
                counts[_N_REJ] += 1
        # --- Mag/IMU attitude (9.4.1.2) under the thesis' three conditions
        if cf[_MION] > 0.5 and te - last_mi_t >= cf[_MIDT] - 1e-6:
            f_now = ev_vec[e, 22:25] - _bias_body(r, ba, ba_nav)
            m_now = ev_vec[e, 25:28].copy()
            # eq. 9.6: a_dyn (neglected, gated by |f| - g) + omega_ib^b x v_b from this filter
            a_kin = np.cross(ev_vec[e, 16:19] - bg, mtv3(r, v))
            if mag_imu_conditions(
                te - last_fix_t if have_fix else 0.0,
                bg,
                r,
                m_now,
                f_now - a_kin,
                cf[_MIREFN],
                cf[_MIREFD],
                g,
                cf[_MIABS],
                cf[_MIBMIN],
                cf[_MINGATE],
                cf[_MIDGATE],
                cf[_MISFGATE],
            ):
                y, hm, rm = mag_imu(
                    r, f_now, m_now, a_kin, cf[_MIDECL], cf[_MISDF], cf[_MISDM], cf[_MIDIAG] > 0.5
                )
                ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
                if ok:
                    pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                    dx_ep += dx
                    counts[_N_MI] += 1
                    last_mi_t = te
                else:
                    counts[_N_REJ] += 1
        # --- magnetic heading (gated on an undisturbed field)
        if cf[_USEMAG] > 0.5 and ev_flags[e, 3]:
            m_s = ev_vec[e, 12:15].copy()
            norm_ok = abs(ev_vec[e, 15] / cf[_MREFN] - 1.0) < cf[_MNGATE]
            m_n = mv3(r, m_s)
            dip = math.atan2(m_n[2], math.hypot(m_n[0], m_n[1]))
            dip_ok = abs(dip - cf[_MREFD]) < cf[_MDGATE]
            if (
                norm_ok
                and dip_ok
                and (heading_done or cf[_YAWKNOWN] > 0.5)
                and te - last_fix_t >= cf[_MAFTER]
                and te - last_mag_t >= cf[_MDT] - 1e-6
            ):
                y, hm, rm = mag_heading_measurement(r, m_s, mb, cf[_MDECL], cf[_MSD])
                ok, nis, dx, p = kalman_update(p, y, hm, rm, cf[_GATE], True)
                if ok:
                    pos, v, r, ba, bg, ge, mb = apply_correction(pos, v, r, ba, bg, ge, mb, dx)
                    dx_ep += dx
                    counts[_N_MAG] += 1
                else:
                    counts[_N_REJ] += 1
                last_mag_t = te
        # --- record
        rec_pos[e] = pos
        rec_v[e] = v
        rec_r[e] = r
        rec_dx[e] = dx_ep
        rec_pp[e] = p
        rec_bias[e, 0:3] = ba
        rec_bias[e, 3:6] = bg
        rec_bias[e, 6] = mb
    return (
        rec_pos,
        rec_v,
        rec_r,
        rec_dx,
        rec_pm,
        rec_pp,
        rec_phi,
        rec_phid,
        rec_reset,
        rec_bias,
        counts,
    )
