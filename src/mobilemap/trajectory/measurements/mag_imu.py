"""Mag/IMU attitude observation of the thesis' cascaded AHRS filter (9.4.1.2, annex F), compiled.

Roll and pitch of gravity in the body frame (eq. 9.5-9.6, ``g_b = a_kin - f_b``) and the
tilt-compensated heading of the iron-corrected field, with the first-order propagation of the
accelerometer and magnetometer noise (annex F); the same formulas as
:func:`mobilemap.trajectory.magimu.mag_imu_measurement` (the numpy reference, tested to agree),
and the thesis' three conditions of :func:`mobilemap.trajectory.magimu.conditions_met` as a
boolean (:func:`mag_imu_conditions`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap.trajectory.measurements.geometry import A0, N_STATES, dcm2rpy, mv3

__all__ = ["mag_imu", "mag_imu_conditions", "psi2rpy"]


@njit(cache=True, error_model="numpy")
def psi2rpy(rpy: np.ndarray) -> np.ndarray:
    """``d(roll, pitch, yaw) / d psi`` (3, 3) for ``R_hat = (I + [psi x]) R``, ``R = Rz Ry Rx``.

    The inverse of ``psi = Rz Ry x d_roll + Rz y d_pitch + z d_yaw``
    (:func:`mobilemap.trajectory.ekf_result.psi2rpy_jacobian`), written out.
    """
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    out = np.zeros((3, 3))
    out[0, 0] = cy / cp
    out[0, 1] = sy / cp
    out[1, 0] = -sy
    out[1, 1] = cy
    out[2, 0] = sp * cy / cp
    out[2, 1] = sp * sy / cp
    out[2, 2] = 1.0
    return out


@njit(cache=True, error_model="numpy")
def mag_imu_conditions(
    gnss_gap_s: float,
    bias_b_radps: np.ndarray,
    r_b_n: np.ndarray,
    m_b: np.ndarray,
    f_b: np.ndarray,
    ref_norm: float,
    ref_dip_rad: float,
    g_mps2: float,
    absent_s: float,
    bias_min_radps: float,
    norm_gate: float,
    dip_gate_rad: float,
    sf_gate_mps2: float,
) -> bool:
    """The three conditions of 9.4.1.2: GNSS absent, vertical gyro bias, undisturbed field.

    ``f_b`` is the specific force minus the kinematic acceleration (``f - a_kin``); the field
    dip is that of ``R m_b``; ``bias_min_radps <= 0`` drops the gyro-bias condition.
    """
    if not gnss_gap_s > absent_s:
        return False
    if bias_min_radps > 0.0:
        b = bias_b_radps
        bz = abs(r_b_n[2, 0] * b[0] + r_b_n[2, 1] * b[1] + r_b_n[2, 2] * b[2])
        if not bz > bias_min_radps:
            return False
    m_n = mv3(r_b_n, m_b)
    norm = math.sqrt(m_n[0] ** 2 + m_n[1] ** 2 + m_n[2] ** 2)
    if not abs(norm / ref_norm - 1.0) < norm_gate:
        return False
    dip = math.atan2(m_n[2], math.hypot(m_n[0], m_n[1]))
    dd = (dip - ref_dip_rad + math.pi) % (2.0 * math.pi) - math.pi
    if not abs(dd) < dip_gate_rad:
        return False
    fn = math.sqrt(f_b[0] ** 2 + f_b[1] ** 2 + f_b[2] ** 2)
    return abs(fn - g_mps2) < sf_gate_mps2


@njit(cache=True, error_model="numpy")
def mag_imu(
    r_b_n: np.ndarray,
    f_b: np.ndarray,
    m_b: np.ndarray,
    a_kin_b: np.ndarray,
    declination_rad: float,
    sd_f: float,
    sd_m: float,
    diagonal: bool,
) -> tuple:
    """Innovation (3,) ``rpy(R) - rpy_meas`` (wrapped), H (3, N_STATES), R (3, 3).

    Parameters
    ----------
    r_b_n : (3, 3) attitude
    f_b : (3,) bias-corrected (low-passed) specific force, m/s^2
    m_b : (3,) iron-corrected (low-passed) field, gauss
    a_kin_b : (3,) ``a_dyn + omega_ib^b x v_b`` of eq. 9.6, m/s^2
    declination_rad : added to the magnetic heading
    sd_f, sd_m : sd of one specific-force component (m/s^2), one field component (gauss)
    diagonal : keep only the diagonal of R (annex F)
    """
    gx, gy, gz = a_kin_b[0] - f_b[0], a_kin_b[1] - f_b[1], a_kin_b[2] - f_b[2]
    rho2 = gy * gy + gz * gz
    rho = math.sqrt(rho2)
    n2 = rho2 + gx * gx
    roll = math.atan2(gy, gz)
    pitch = math.atan2(-gx, rho)
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    mx, my, mz = m_b[0], m_b[1], m_b[2]
    hx = mx * cp + my * sr * sp + mz * cr * sp
    hy = my * cr - mz * sr
    yaw = (math.atan2(-hy, hx) + declination_rad + math.pi) % (2.0 * math.pi) - math.pi
    # Jacobians w.r.t. g (dg/df = -I: the sign drops out of the covariance) and m
    j_g = np.zeros((3, 3))
    j_g[0, 1] = gz / rho2
    j_g[0, 2] = -gy / rho2
    j_g[1, 0] = -rho / n2
    j_g[1, 1] = gx * gy / (rho * n2)
    j_g[1, 2] = gx * gz / (rho * n2)
    h2 = hx * hx + hy * hy
    dpsi_dhx, dpsi_dhy = hy / h2, -hx / h2
    dpsi_droll = dpsi_dhx * (my * cr * sp - mz * sr * sp) + dpsi_dhy * (-my * sr - mz * cr)
    dpsi_dpitch = dpsi_dhx * (-mx * sp + my * sr * cp + mz * cr * cp)
    for j in range(3):
        j_g[2, j] = dpsi_droll * j_g[0, j] + dpsi_dpitch * j_g[1, j]
    j_m = np.zeros(3)  # only the heading row depends on m
    j_m[0] = dpsi_dhx * cp
    j_m[1] = dpsi_dhx * sr * sp + dpsi_dhy * cr
    j_m[2] = dpsi_dhx * cr * sp - dpsi_dhy * sr
    r = np.zeros((3, 3))
    vf, vm = sd_f * sd_f, sd_m * sd_m
    for i in range(3):
        for j in range(3):
            if diagonal and i != j:
                continue
            acc = 0.0
            for k in range(3):
                acc += j_g[i, k] * j_g[j, k]
            r[i, j] = acc * vf
    r[2, 2] += vm * (j_m[0] ** 2 + j_m[1] ** 2 + j_m[2] ** 2)
    rpy = dcm2rpy(r_b_n)
    y = np.empty(3)
    y[0] = (rpy[0] - roll + math.pi) % (2.0 * math.pi) - math.pi
    y[1] = (rpy[1] - pitch + math.pi) % (2.0 * math.pi) - math.pi
    y[2] = (rpy[2] - yaw + math.pi) % (2.0 * math.pi) - math.pi
    jac = psi2rpy(rpy)
    h = np.zeros((3, N_STATES))
    for i in range(3):
        for j in range(3):
            h[i, A0 + j] = jac[i, j]
    return y, h, r
