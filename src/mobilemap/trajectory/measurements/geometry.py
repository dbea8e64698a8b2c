"""Small geometry of the compiled filter: state layout, rotations, Earth terms (numba).

Plain numpy arrays in and out, the same formulas as :mod:`mobilemap.frames` (WGS84, the normal
gravity of NIMA TR8350.2) and :mod:`mobilemap.trajectory.mechanization`, written scalar by
scalar so that numba compiles them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobilemap import frames

__all__ = [
    "A0",
    "BA0",
    "BG0",
    "GE0",
    "MB",
    "N_STATES",
    "P0",
    "V0",
    "dcm2rpy",
    "earth_terms",
    "exp_so3",
    "exp_so3_into",
    "mm3",
    "mtv3",
    "mul33_into",
    "mv3",
    "skew",
    "vee",
    "yaw_row",
]

#: first index of each error-state block: position, velocity, attitude, accelerometer bias,
#: gyro bias, correlated GNSS error (3 each), then the magnetic heading bias
P0, V0, A0, BA0, BG0, GE0, MB = 0, 3, 6, 9, 12, 15, 18
N_STATES = 19

_A = frames.WGS84_A
_E2 = frames.WGS84_E2
_F = frames.WGS84_F
_WIE = frames.OMEGA_IE
_GE = frames._GAMMA_E
_K = frames._SOMIGLIANA_K
_MR = frames._M_RATIO


@njit(cache=True, error_model="numpy")
def skew(v: np.ndarray) -> np.ndarray:
    """``[v x]`` (3, 3) of a 3-vector."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(cache=True, error_model="numpy")
def vee(a: np.ndarray) -> np.ndarray:
    """Rotation vector of a nearly skew (3, 3) matrix (the antisymmetric part)."""
    out = np.empty(3)
    out[0] = 0.5 * (a[2, 1] - a[1, 2])
    out[1] = 0.5 * (a[0, 2] - a[2, 0])
    out[2] = 0.5 * (a[1, 0] - a[0, 1])
    return out


@njit(cache=True, error_model="numpy")
def exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (3,) rad (Rodrigues)."""
    x, y, z = phi[0], phi[1], phi[2]
    a2 = x * x + y * y + z * z
    if a2 < 1e-18:
        s, c = 1.0, 0.5
    else:
        a = math.sqrt(a2)
        s, c = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    out = np.empty((3, 3))
    out[0, 0] = 1.0 - c * (y * y + z * z)
    out[1, 1] = 1.0 - c * (x * x + z * z)
    out[2, 2] = 1.0 - c * (x * x + y * y)
    out[0, 1] = -s * z + c * x * y
    out[1, 0] = s * z + c * x * y
    out[0, 2] = s * y + c * x * z
    out[2, 0] = -s * y + c * x * z
    out[1, 2] = -s * x + c * y * z
    out[2, 1] = s * x + c * y * z
    return out


@njit(cache=True, error_model="numpy")
def exp_so3_into(x: float, y: float, z: float, out: np.ndarray) -> None:
    """:func:`exp_so3` of the rotation vector (x, y, z) rad written into ``out`` (3, 3)."""
    a2 = x * x + y * y + z * z
    if a2 < 1e-18:
        s, c = 1.0, 0.5
    else:
        a = math.sqrt(a2)
        s, c = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    out[0, 0] = 1.0 - c * (y * y + z * z)
    out[1, 1] = 1.0 - c * (x * x + z * z)
    out[2, 2] = 1.0 - c * (x * x + y * y)
    out[0, 1] = -s * z + c * x * y
    out[1, 0] = s * z + c * x * y
    out[0, 2] = s * y + c * x * z
    out[2, 0] = -s * y + c * x * z
    out[1, 2] = -s * x + c * y * z
    out[2, 1] = s * x + c * y * z


@njit(cache=True, error_model="numpy")
def mul33_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for (3, 3) arrays (``out`` distinct from both). Small products are
    written out: numba's ``@`` calls BLAS, whose call costs more than the product."""
    for i in range(3):
        a0, a1, a2 = a[i, 0], a[i, 1], a[i, 2]
        for j in range(3):
            out[i, j] = a0 * b[0, j] + a1 * b[1, j] + a2 * b[2, j]


@njit(cache=True, error_model="numpy")
def mm3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` (3, 3) of (3, 3) arrays, written out."""
    out = np.empty((3, 3))
    mul33_into(a, b, out)
    return out


@njit(cache=True, error_model="numpy")
def mv3(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a @ x`` (3,) of a (3, 3) array and a 3-vector, written out."""
    out = np.empty(3)
    for i in range(3):
        out[i] = a[i, 0] * x[0] + a[i, 1] * x[1] + a[i, 2] * x[2]
    return out


@njit(cache=True, error_model="numpy")
def mtv3(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a.T @ x`` (3,) of a (3, 3) array and a 3-vector, written out."""
    out = np.empty(3)
    for i in range(3):
        out[i] = a[0, i] * x[0] + a[1, i] * x[1] + a[2, i] * x[2]
    return out


@njit(cache=True, error_model="numpy")
def dcm2rpy(r: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of ``R = Rz Ry Rx`` (away from the pitch singularity)."""
    out = np.empty(3)
    out[0] = math.atan2(r[2, 1], r[2, 2])
    out[1] = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    out[2] = math.atan2(r[1, 0], r[0, 0])
    return out


@njit(cache=True, error_model="numpy")
def yaw_row(r: np.ndarray) -> np.ndarray:
    """d yaw / d psi (3,): derivative of ``atan2(R10, R00)`` under ``R <- (I + [psi x]) R``."""
    d = r[0, 0] ** 2 + r[1, 0] ** 2
    out = np.empty(3)
    out[0] = -r[0, 0] * r[2, 0] / d
    out[1] = -r[1, 0] * r[2, 0] / d
    out[2] = 1.0
    return out


@njit(cache=True, error_model="numpy")
def earth_terms(lat: float, h: float, v: np.ndarray) -> tuple:
    """Earth rate and transport rate in n (3,), normal gravity, meridian and normal radii."""
    s = math.sin(lat)
    s2 = s * s
    w2 = 1.0 - _E2 * s2
    n = _A / math.sqrt(w2)
    m = _A * (1.0 - _E2) / (w2 * math.sqrt(w2))
    w_ie = np.array([_WIE * math.cos(lat), 0.0, -_WIE * s])
    w_en = np.array([v[1] / (n + h), -v[0] / (m + h), -v[1] * math.tan(lat) / (n + h)])
    g0 = _GE * (1.0 + _K * s2) / math.sqrt(w2)
    g = g0 * (1.0 - 2.0 / _A * (1.0 + _F + _MR - 2.0 * _F * s2) * h + 3.0 * h * h / (_A * _A))
    return w_ie, w_en, g, m, n
