"""Geodesy and rotation conventions: the one module where every frame convention is written.

Frames (thesis annex D, DESIGN.md section 2):

- ``e`` Earth-centred Earth-fixed, WGS84: X towards (lat 0, lon 0), Z towards the North pole.
- ``n`` navigation frame, local tangent plane North-East-Down (NED). ENU is provided for output.
- ``b`` body frame: x forward, y right, z down. Attitude roll phi, pitch theta, yaw psi with
  ``R_b^n = Rz(psi) Ry(theta) Rx(phi)`` (annex D), so that ``v^n = R_b^n v^b``.
- ``s`` scanner frame, eq. 6.3: ``x = r cos(gamma) cos(phi)``, ``y = r cos(gamma) sin(phi)``,
  ``z = r sin(gamma)``, phi horizontal angle, gamma vertical angle above the horizontal.
- Boresight ``R_s^b = Rx(omega) Ry(phi) Rz(kappa)``, the rotation order of eq. 7.5.

Every function is vectorised over leading axes with numpy broadcasting. Angles are radians,
lengths metres, times seconds. Functions follow the pymap3d style: one formula per function,
a comment per term.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap.errors import ValidationError

__all__ = [
    "OMEGA_IE",
    "WGS84_A",
    "WGS84_B",
    "WGS84_E2",
    "WGS84_EP2",
    "WGS84_F",
    "WGS84_GM",
    "boresight2dcm",
    "dcm2boresight",
    "dcm2rpy",
    "dcm_ecef2ned",
    "dcm_ned2enu",
    "earth_rate_ned",
    "ecef2enu",
    "ecef2geodetic",
    "ecef2ned",
    "enu2ecef",
    "enu2geodetic",
    "geodetic2ecef",
    "geodetic2enu",
    "geodetic2ned",
    "grid_heading2true",
    "gravity_ned",
    "interp_dcm",
    "meridian_convergence",
    "ned2ecef",
    "ned2geodetic",
    "radii_of_curvature",
    "rpy2dcm",
    "scanner2spherical",
    "skew",
    "slerp_rpy",
    "spherical2scanner",
    "transport_rate_ned",
    "true_heading2grid",
    "wrap_angle",
]

Float = NDArray[np.float64]

# --- WGS84 ellipsoid (NIMA TR8350.2) -----------------------------------------------------------
#: Semi-major axis, m.
WGS84_A = 6378137.0
#: Flattening.
WGS84_F = 1.0 / 298.257223563
#: Semi-minor axis, m.
WGS84_B = WGS84_A * (1.0 - WGS84_F)
#: First eccentricity squared, e^2 = f (2 - f).
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
#: Second eccentricity squared, e'^2 = e^2 / (1 - e^2).
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)
#: Earth rotation rate, rad/s.
OMEGA_IE = 7.292115e-5
#: Earth gravitational constant GM (with atmosphere), m^3/s^2.
WGS84_GM = 3.986004418e14
# Somigliana normal gravity: equatorial gravity (m/s^2) and k = (b g_p - a g_e) / (a g_e).
_GAMMA_E = 9.7803253359
_SOMIGLIANA_K = 0.00193185265241
# m = omega^2 a^2 b / GM, the geodetic parameter of the free-air correction.
_M_RATIO = OMEGA_IE**2 * WGS84_A**2 * WGS84_B / WGS84_GM

_TWO_PI = 2.0 * np.pi


def _f(a: ArrayLike) -> Float:
    return np.asarray(a, dtype=np.float64)


def _out(a: Float) -> Any:
    """Return a Python float for 0-d results, the array otherwise."""
    return a[()] if a.ndim == 0 else a


# --- angles ------------------------------------------------------------------------------------


def wrap_angle(a: ArrayLike) -> Any:
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    a : array_like, rad

    Returns
    -------
    ndarray or float, rad, same shape as ``a``.
    """
    a = _f(a)
    w = np.mod(a + np.pi, _TWO_PI) - np.pi
    # np.mod of a tiny negative number rounds to 2 pi, which would give +pi: fold it back.
    w = np.where(w >= np.pi, w - _TWO_PI, w)
    return _out(w)


# --- ellipsoid ---------------------------------------------------------------------------------


def radii_of_curvature(lat_rad: ArrayLike) -> tuple[Any, Any]:
    """Meridian and prime-vertical radii of curvature of WGS84 (M and N of thesis eq. 4.8).

    Parameters
    ----------
    lat_rad : array_like, rad
        Geodetic latitude.

    Returns
    -------
    M_m : ndarray, m
        Meridian radius ``a (1 - e^2) / (1 - e^2 sin^2 lat)^(3/2)``.
    N_m : ndarray, m
        Prime-vertical (transverse) radius ``a / sqrt(1 - e^2 sin^2 lat)``.
    """
    s = np.sin(_f(lat_rad))
    w2 = 1.0 - WGS84_E2 * s * s  # 1 - e^2 sin^2(lat)
    n = WGS84_A / np.sqrt(w2)  # prime vertical
    m = WGS84_A * (1.0 - WGS84_E2) / (w2 * np.sqrt(w2))  # meridian
    return _out(m), _out(n)


def geodetic2ecef(lat_rad: ArrayLike, lon_rad: ArrayLike, h_m: ArrayLike) -> tuple[Any, Any, Any]:
    """Geodetic WGS84 coordinates to ECEF.

    Parameters
    ----------
    lat_rad, lon_rad : array_like, rad
        Geodetic latitude and longitude.
    h_m : array_like, m
        Ellipsoidal height.

    Returns
    -------
    x, y, z : ndarray, m
        ECEF coordinates, broadcast shape of the inputs.
    """
    lat, lon, h = np.broadcast_arrays(_f(lat_rad), _f(lon_rad), _f(h_m))
    _, n = radii_of_curvature(lat)
    cl = np.cos(lat)
    x = (n + h) * cl * np.cos(lon)  # (N + h) cos(lat) cos(lon)
    y = (n + h) * cl * np.sin(lon)  # (N + h) cos(lat) sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * np.sin(lat)  # (N (1 - e^2) + h) sin(lat)
    return _out(x), _out(y), _out(z)


def ecef2geodetic(
    x: ArrayLike, y: ArrayLike, z: ArrayLike, *, max_iter: int = 10
) -> tuple[Any, Any, Any]:
    """ECEF to geodetic WGS84 coordinates (Bowring's iteration, converged to float precision).

    Latitude is iterated with Bowring's formula on the reduced latitude until it changes by
    less than 1e-15 rad (two or three iterations anywhere near the Earth's surface); the height
    uses the form ``p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat)``, which stays accurate
    at the poles and the equator.

    Parameters
    ----------
    x, y, z : array_like, m
        ECEF coordinates.
    max_iter : int
        Iteration cap.

    Returns
    -------
    lat_rad : ndarray, rad, in [-pi/2, pi/2]
    lon_rad : ndarray, rad, in [-pi, pi]
    h_m : ndarray, m
    """
    x, y, z = np.broadcast_arrays(_f(x), _f(y), _f(z))
    p = np.hypot(x, y)  # distance from the polar axis
    lon = np.arctan2(y, x)
    # Start from the latitude exact for h = 0 (tan lat = z / ((1 - e^2) p)).
    lat = np.arctan2(z, (1.0 - WGS84_E2) * p)
    for _ in range(max_iter):
        # Reduced (parametric) latitude: tan(beta) = (1 - f) tan(lat).
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        sb, cb = np.sin(beta), np.cos(beta)
        new = np.arctan2(
            z + WGS84_EP2 * WGS84_B * sb**3,  # z + e'^2 b sin^3(beta)
            p - WGS84_E2 * WGS84_A * cb**3,  # p - e^2 a cos^3(beta)
        )
        done = np.all(np.abs(new - lat) < 1e-15)
        lat = new
        if done:
            break
    sl, cl = np.sin(lat), np.cos(lat)
    h = p * cl + z * sl - WGS84_A * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return _out(lat), _out(lon), _out(h)


# --- local tangent planes ----------------------------------------------------------------------


def dcm_ecef2ned(lat_rad: ArrayLike, lon_rad: ArrayLike) -> Float:
    """Rotation matrix ``R_e^n`` from ECEF to the local NED frame (annex D).

    Parameters
    ----------
    lat_rad, lon_rad : array_like, rad
        Geodetic latitude and longitude of the tangent point, shape (...).

    Returns
    -------
    R : ndarray of shape (..., 3, 3)
        ``v^n = R v^e``.
    """
    lat, lon = np.broadcast_arrays(_f(lat_rad), _f(lon_rad))
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    r = np.empty(lat.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 0, 2] = -sl * co, -sl * so, cl  # north
    r[..., 1, 0], r[..., 1, 1], r[..., 1, 2] = -so, co, 0.0  # east
    r[..., 2, 0], r[..., 2, 1], r[..., 2, 2] = -cl * co, -cl * so, -sl  # down
    return r


def dcm_ned2enu() -> Float:
    """Constant rotation matrix from NED to ENU (swap north/east, flip down), shape (3, 3)."""
    return np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def ecef2ned(
    x: ArrayLike,
    y: ArrayLike,
    z: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """ECEF to NED about the origin (lat0, lon0, h0).

    Parameters
    ----------
    x, y, z : array_like, m
        ECEF coordinates.
    lat0_rad, lon0_rad : array_like, rad
        Origin geodetic latitude and longitude.
    h0_m : array_like, m
        Origin ellipsoidal height.

    Returns
    -------
    n, e, d : ndarray, m
    """
    x0, y0, z0 = geodetic2ecef(lat0_rad, lon0_rad, h0_m)
    dx, dy, dz = _f(x) - x0, _f(y) - y0, _f(z) - z0
    lat0, lon0 = _f(lat0_rad), _f(lon0_rad)
    sl, cl, so, co = np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0)
    t = co * dx + so * dy  # component along the origin's meridian plane, equatorial direction
    n = -sl * t + cl * dz  # north
    e = -so * dx + co * dy  # east
    d = -cl * t - sl * dz  # down
    return _out(_f(n)), _out(_f(e)), _out(_f(d))


def ned2ecef(
    n: ArrayLike,
    e: ArrayLike,
    d: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """NED about the origin (lat0, lon0, h0) to ECEF; inverse of :func:`ecef2ned`.

    Returns
    -------
    x, y, z : ndarray, m
    """
    x0, y0, z0 = geodetic2ecef(lat0_rad, lon0_rad, h0_m)
    n, e, d = _f(n), _f(e), _f(d)
    lat0, lon0 = _f(lat0_rad), _f(lon0_rad)
    sl, cl, so, co = np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0)
    t = -sl * n - cl * d  # equatorial-plane component along the origin meridian
    dx = co * t - so * e
    dy = so * t + co * e
    dz = cl * n - sl * d
    return _out(_f(x0 + dx)), _out(_f(y0 + dy)), _out(_f(z0 + dz))


def geodetic2ned(
    lat_rad: ArrayLike,
    lon_rad: ArrayLike,
    h_m: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """Geodetic coordinates to NED about (lat0, lon0, h0). Returns ``n, e, d`` in m."""
    return ecef2ned(*geodetic2ecef(lat_rad, lon_rad, h_m), lat0_rad, lon0_rad, h0_m)


def ned2geodetic(
    n: ArrayLike,
    e: ArrayLike,
    d: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """NED about (lat0, lon0, h0) to geodetic. Returns ``lat_rad, lon_rad, h_m``."""
    return ecef2geodetic(*ned2ecef(n, e, d, lat0_rad, lon0_rad, h0_m))


def ecef2enu(
    x: ArrayLike,
    y: ArrayLike,
    z: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """ECEF to ENU about (lat0, lon0, h0). Returns ``e, n, u`` in m."""
    n, e, d = ecef2ned(x, y, z, lat0_rad, lon0_rad, h0_m)
    return e, n, _out(-_f(d))  # east = east, north = north, up = -down


def enu2ecef(
    e: ArrayLike,
    n: ArrayLike,
    u: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """ENU about (lat0, lon0, h0) to ECEF. Returns ``x, y, z`` in m."""
    return ned2ecef(n, e, -_f(u), lat0_rad, lon0_rad, h0_m)


def geodetic2enu(
    lat_rad: ArrayLike,
    lon_rad: ArrayLike,
    h_m: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """Geodetic coordinates to ENU about (lat0, lon0, h0). Returns ``e, n, u`` in m."""
    return ecef2enu(*geodetic2ecef(lat_rad, lon_rad, h_m), lat0_rad, lon0_rad, h0_m)


def enu2geodetic(
    e: ArrayLike,
    n: ArrayLike,
    u: ArrayLike,
    lat0_rad: ArrayLike,
    lon0_rad: ArrayLike,
    h0_m: ArrayLike,
) -> tuple[Any, Any, Any]:
    """ENU about (lat0, lon0, h0) to geodetic. Returns ``lat_rad, lon_rad, h_m``."""
    return ecef2geodetic(*enu2ecef(e, n, u, lat0_rad, lon0_rad, h0_m))


# --- attitude ----------------------------------------------------------------------------------


def _last3(a: ArrayLike, name: str) -> Float:
    arr = _f(a)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValidationError(f"{name}: expected an array of shape (..., 3), got {arr.shape}")
    return arr


def _mat33(a: ArrayLike, name: str) -> Float:
    arr = _f(a)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise ValidationError(f"{name}: expected an array of shape (..., 3, 3), got {arr.shape}")
    return arr


def rpy2dcm(rpy_rad: ArrayLike) -> Float:
    """Body-to-navigation rotation ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)`` (annex D).

    Parameters
    ----------
    rpy_rad : array_like of shape (..., 3), rad
        Roll phi, pitch theta, yaw psi.

    Returns
    -------
    R : ndarray of shape (..., 3, 3)
        ``v^n = R v^b``; column 0 is the body x axis (forward) in NED.
    """
    rpy = _last3(rpy_rad, "rpy_rad")
    sr, cr = np.sin(rpy[..., 0]), np.cos(rpy[..., 0])
    sp, cp = np.sin(rpy[..., 1]), np.cos(rpy[..., 1])
    sy, cy = np.sin(rpy[..., 2]), np.cos(rpy[..., 2])
    r = np.empty(rpy.shape[:-1] + (3, 3))
    # Annex D prints two elements wrongly ((2,3) loses a term, (3,2) reads cos(beta)); these are
    # the elements of the product Rz(psi) Ry(theta) Rx(phi).
    r[..., 0, 0] = cp * cy
    r[..., 0, 1] = -cr * sy + sr * sp * cy
    r[..., 0, 2] = sr * sy + cr * sp * cy
    r[..., 1, 0] = cp * sy
    r[..., 1, 1] = cr * cy + sr * sp * sy
    r[..., 1, 2] = -sr * cy + cr * sp * sy
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


def dcm2rpy(dcm: ArrayLike) -> Float:
    """Roll, pitch, yaw of ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)``.

    Pitch comes from ``atan2(-R31, hypot(R11, R21))``, accurate near +/-90 deg. At exactly
    +/-90 deg (gimbal lock, ``hypot(R11, R21) < 1e-12``) only yaw - roll (pitch +90) or
    yaw + roll (pitch -90) is defined: roll is then set to 0 and the whole rotation put in yaw.

    Parameters
    ----------
    dcm : array_like of shape (..., 3, 3)

    Returns
    -------
    rpy_rad : ndarray of shape (..., 3), rad
        Roll in [-pi, pi), pitch in [-pi/2, pi/2], yaw in [-pi, pi).
    """
    r = _mat33(dcm, "dcm")
    cp = np.hypot(r[..., 0, 0], r[..., 1, 0])  # |cos(pitch)|
    pitch = np.arctan2(-r[..., 2, 0], cp)
    lock = cp < 1e-12
    roll = np.where(lock, 0.0, np.arctan2(r[..., 2, 1], r[..., 2, 2]))
    # With roll = 0 at lock, R12 = -sin(yaw), R22 = cos(yaw) for either sign of the pitch.
    yaw = np.where(
        lock,
        np.arctan2(-r[..., 0, 1], r[..., 1, 1]),
        np.arctan2(r[..., 1, 0], r[..., 0, 0]),
    )
    out = np.stack([wrap_angle(roll), pitch, wrap_angle(yaw)], axis=-1)
    return np.asarray(out, dtype=np.float64)


def _rx(a: Float) -> Float:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(a.shape + (3, 3))
    r[..., 0, 0] = 1.0
    r[..., 1, 1], r[..., 1, 2] = c, -s
    r[..., 2, 1], r[..., 2, 2] = s, c
    return r


def _ry(a: Float) -> Float:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(a.shape + (3, 3))
    r[..., 1, 1] = 1.0
    r[..., 0, 0], r[..., 0, 2] = c, s
    r[..., 2, 0], r[..., 2, 2] = -s, c
    return r


def _rz(a: Float) -> Float:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(a.shape + (3, 3))
    r[..., 2, 2] = 1.0
    r[..., 0, 0], r[..., 0, 1] = c, -s
    r[..., 1, 0], r[..., 1, 1] = s, c
    return r


def boresight2dcm(
    omega_rad: ArrayLike, phi_rad: ArrayLike, kappa_rad: ArrayLike, *, small_angle: bool = False
) -> Float:
    """Boresight rotation ``R_s^b`` (scanner to body) from (omega, phi, kappa), thesis eq. 7.5.

    The rotation order is that of eq. 7.5: ``R_s^b = Rx(omega) Ry(phi) Rz(kappa)``, rotation
    about x by omega, then y by phi, then z by kappa, multiplied left to right (so
    ``scipy.spatial.transform.Rotation.from_euler('XYZ', [omega, phi, kappa])``, intrinsic).
    With ``Rx(w) = [[1, 0, 0], [0, cos w, -sin w], [0, sin w, cos w]]`` and likewise for y, z.

    By default the exact (orthonormal) product is returned. Eq. 7.5 itself is its first-order
    expansion in omega and phi (kappa exact), returned with ``small_angle=True``; that matrix is
    not orthonormal and is provided only to reproduce the thesis.

    Parameters
    ----------
    omega_rad, phi_rad, kappa_rad : array_like, rad, shape (...)

    Returns
    -------
    R : ndarray of shape (..., 3, 3)
        ``v^b = R v^s``.
    """
    w, p, k = np.broadcast_arrays(_f(omega_rad), _f(phi_rad), _f(kappa_rad))
    if not small_angle:
        return np.asarray(_rx(w) @ _ry(p) @ _rz(k), dtype=np.float64)
    ck, sk = np.cos(k), np.sin(k)
    r = np.empty(w.shape + (3, 3))
    # Eq. 7.5 term by term.
    r[..., 0, 0], r[..., 0, 1], r[..., 0, 2] = ck, -sk, p
    r[..., 1, 0], r[..., 1, 1], r[..., 1, 2] = sk, ck, -w
    r[..., 2, 0] = -p * ck + w * sk
    r[..., 2, 1] = p * sk + w * ck
    r[..., 2, 2] = 1.0
    return r


def dcm2boresight(dcm: ArrayLike) -> tuple[Any, Any, Any]:
    """Inverse of :func:`boresight2dcm`: (omega, phi, kappa) of ``R = Rx(omega) Ry(phi) Rz(kappa)``.

    Parameters
    ----------
    dcm : array_like of shape (..., 3, 3)

    Returns
    -------
    omega_rad, phi_rad, kappa_rad : ndarray, rad
        omega and kappa in [-pi, pi), phi in [-pi/2, pi/2].
    """
    r = _mat33(dcm, "dcm")
    # R13 = sin(phi), R11 = cos(phi) cos(kappa), R12 = -cos(phi) sin(kappa),
    # R23 = -sin(omega) cos(phi), R33 = cos(omega) cos(phi).
    phi = np.arctan2(r[..., 0, 2], np.hypot(r[..., 0, 0], r[..., 0, 1]))
    omega = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    kappa = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    return _out(_f(wrap_angle(omega))), _out(phi), _out(_f(wrap_angle(kappa)))


def skew(v: ArrayLike) -> Float:
    """Skew-symmetric cross-product matrix: ``skew(v) @ u == cross(v, u)``.

    Parameters
    ----------
    v : array_like of shape (..., 3)

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    v = _last3(v, "v")
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


# --- scanner frame -----------------------------------------------------------------------------


def spherical2scanner(range_m: ArrayLike, h_angle_rad: ArrayLike, v_angle_rad: ArrayLike) -> Float:
    """Scanner spherical measurement to scanner-frame Cartesian coordinates (thesis eq. 6.3).

    Parameters
    ----------
    range_m : array_like, m
        Measured range r.
    h_angle_rad : array_like, rad
        Horizontal angle phi, counted from the scanner x axis towards its y axis.
    v_angle_rad : array_like, rad
        Vertical angle gamma above the scanner's horizontal (xy) plane.

    Returns
    -------
    xyz : ndarray of shape (..., 3), m
        Broadcast shape of the inputs plus a last axis of 3 ((N, 3) for (N,) inputs).
    """
    r, phi, gam = np.broadcast_arrays(_f(range_m), _f(h_angle_rad), _f(v_angle_rad))
    rc = r * np.cos(gam)  # horizontal distance r cos(gamma)
    return np.stack([rc * np.cos(phi), rc * np.sin(phi), r * np.sin(gam)], axis=-1)


def scanner2spherical(xyz: ArrayLike) -> tuple[Any, Any, Any]:
    """Inverse of :func:`spherical2scanner`.

    Parameters
    ----------
    xyz : array_like of shape (..., 3), m

    Returns
    -------
    range_m : ndarray, m
    h_angle_rad : ndarray, rad, in [-pi, pi)
    v_angle_rad : ndarray, rad, in [-pi/2, pi/2]
    """
    p = _last3(xyz, "xyz")
    rho = np.hypot(p[..., 0], p[..., 1])
    r = np.sqrt(rho**2 + p[..., 2] ** 2)
    phi = wrap_angle(np.arctan2(p[..., 1], p[..., 0]))
    gam = np.arctan2(p[..., 2], rho)
    return _out(r), phi, _out(gam)


# --- interpolation on SO(3) --------------------------------------------------------------------


def _check_times(t_query: ArrayLike, t: ArrayLike, n: int) -> tuple[Float, Float]:
    tq, tt = _f(t_query), _f(t)
    if tt.ndim != 1 or tt.shape[0] != n:
        raise ValidationError(f"t: expected shape ({n},) matching the rotations, got {tt.shape}")
    if n < 2:
        raise ValidationError(f"interpolation needs at least 2 epochs, got {n}")
    if not np.all(np.isfinite(tt)) or not np.all(np.isfinite(tq)):
        raise ValidationError("interpolation times must be finite")
    bad = np.flatnonzero(np.diff(tt) <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValidationError(
            f"t must be strictly increasing: t[{i}] = {tt[i]!r}, t[{i + 1}] = {tt[i + 1]!r}"
        )
    if tq.size and (tq.min() < tt[0] or tq.max() > tt[-1]):
        raise ValidationError(
            f"query times [{tq.min()!r}, {tq.max()!r}] outside the interpolation span "
            f"[{tt[0]!r}, {tt[-1]!r}]"
        )
    return tq, tt


def interp_dcm(t_query: ArrayLike, t: ArrayLike, dcm: ArrayLike) -> Float:
    """Interpolate rotation matrices on SO(3) (spherical linear interpolation).

    Parameters
    ----------
    t_query : array_like of shape (...), s
        Times inside ``[t[0], t[-1]]``.
    t : array_like of shape (N,), s
        Strictly increasing epochs.
    dcm : array_like of shape (N, 3, 3)
        Rotation matrices at ``t``.

    Returns
    -------
    ndarray of shape (..., 3, 3)

    Raises
    ------
    ValidationError
        Non-increasing ``t``, mismatched shapes or query times outside the span.
    """
    from scipy.spatial.transform import Rotation, Slerp

    r = _mat33(dcm, "dcm")
    if r.ndim != 3:
        raise ValidationError(f"dcm: expected shape (N, 3, 3), got {r.shape}")
    tq, tt = _check_times(t_query, t, r.shape[0])
    slerp = Slerp(tt, Rotation.from_matrix(r))
    out = slerp(tq.ravel()).as_matrix()
    return np.asarray(out.reshape(tq.shape + (3, 3)), dtype=np.float64)


def slerp_rpy(t_query: ArrayLike, t: ArrayLike, rpy_rad: ArrayLike) -> Float:
    """Interpolate roll, pitch, yaw on SO(3), never angle by angle (safe across yaw +/-180 deg).

    Parameters
    ----------
    t_query : array_like of shape (...), s
        Times inside ``[t[0], t[-1]]``.
    t : array_like of shape (N,), s
        Strictly increasing epochs.
    rpy_rad : array_like of shape (N, 3), rad

    Returns
    -------
    ndarray of shape (..., 3), rad
        Roll, pitch, yaw; yaw in [-pi, pi).
    """
    rpy = _last3(rpy_rad, "rpy_rad")
    if rpy.ndim != 2:
        raise ValidationError(f"rpy_rad: expected shape (N, 3), got {rpy.shape}")
    return dcm2rpy(interp_dcm(t_query, t, rpy2dcm(rpy)))


# --- map projections ---------------------------------------------------------------------------


def meridian_convergence(crs: Any, lon_rad: ArrayLike, lat_rad: ArrayLike) -> Any:
    """Meridian convergence gamma of a projected CRS, from pyproj.

    Convention (pinned by a test that projects a short true-north segment): **grid north is true
    north rotated by gamma**, clockwise positive seen from above; equivalently a true-north line
    has grid azimuth ``-gamma``. In UTM, gamma is positive east of the central meridian in the
    northern hemisphere. This is the sign of pyproj's
    ``Proj(crs).get_factors().meridian_convergence``.

    Parameters
    ----------
    crs : anything pyproj.Proj accepts ("EPSG:32631", a pyproj.CRS, a compound CRS...)
        Geographic CRSs give 0.
    lon_rad, lat_rad : array_like, rad
        Geodetic longitude and latitude on the CRS's own datum (WGS84 for WGS84-based CRSs;
        the datum shift of other CRSs changes gamma by a negligible amount).

    Returns
    -------
    gamma_rad : ndarray or float, rad
    """
    import pyproj

    lon, lat = np.broadcast_arrays(_f(lon_rad), _f(lat_rad))
    pcrs = pyproj.CRS.from_user_input(crs)
    if pcrs.is_geographic:
        return _out(np.zeros(lon.shape))
    proj = pyproj.Proj(pcrs)
    fac = proj.get_factors(np.degrees(lon), np.degrees(lat), errcheck=True)
    gamma = np.radians(np.asarray(fac.meridian_convergence, dtype=np.float64))
    return _out(np.reshape(gamma, lon.shape))


def true_heading2grid(yaw_rad: ArrayLike, gamma_rad: ArrayLike) -> Any:
    """Heading from true north to grid north: ``yaw_grid = wrap(yaw_true - gamma)``.

    See :func:`meridian_convergence` for the sign of gamma. Result in [-pi, pi).
    """
    return wrap_angle(_f(yaw_rad) - _f(gamma_rad))


def grid_heading2true(yaw_grid_rad: ArrayLike, gamma_rad: ArrayLike) -> Any:
    """Heading from grid north to true north: ``yaw_true = wrap(yaw_grid + gamma)``."""
    return wrap_angle(_f(yaw_grid_rad) + _f(gamma_rad))


# --- gravity and rotation rates ------------------------------------------------------------------


def gravity_ned(lat_rad: ArrayLike, h_m: ArrayLike) -> Any:
    """Magnitude of WGS84 normal gravity (Somigliana on the ellipsoid, then free-air in height).

    The NED gravity vector is ``(0, 0, g)`` (down positive).

    ``g0 = g_e (1 + k sin^2 lat) / sqrt(1 - e^2 sin^2 lat)`` and
    ``g = g0 (1 - 2 h / a (1 + f + m - 2 f sin^2 lat) + 3 h^2 / a^2)`` (NIMA TR8350.2 eq. 4-3).

    Parameters
    ----------
    lat_rad : array_like, rad
    h_m : array_like, m
        Ellipsoidal height.

    Returns
    -------
    g : ndarray or float, m/s^2
    """
    lat, h = np.broadcast_arrays(_f(lat_rad), _f(h_m))
    s2 = np.sin(lat) ** 2
    g0 = _GAMMA_E * (1.0 + _SOMIGLIANA_K * s2) / np.sqrt(1.0 - WGS84_E2 * s2)  # on the ellipsoid
    free_air = (
        1.0
        - 2.0 / WGS84_A * (1.0 + WGS84_F + _M_RATIO - 2.0 * WGS84_F * s2) * h  # first order in h
        + 3.0 * h**2 / WGS84_A**2  # second order in h
    )
    return _out(g0 * free_air)


def earth_rate_ned(lat_rad: ArrayLike) -> Float:
    """Earth rotation rate in NED, ``omega_ie^n = OMEGA_IE (cos lat, 0, -sin lat)``.

    Parameters
    ----------
    lat_rad : array_like of shape (...), rad

    Returns
    -------
    ndarray of shape (..., 3), rad/s
    """
    lat = _f(lat_rad)
    return np.stack([OMEGA_IE * np.cos(lat), np.zeros_like(lat), -OMEGA_IE * np.sin(lat)], axis=-1)


def transport_rate_ned(lat_rad: ArrayLike, h_m: ArrayLike, vel_ned: ArrayLike) -> Float:
    """Transport rate ``omega_en^n``: rotation of NED relative to ECEF as the platform moves.

    ``omega_en^n = (v_e / (N + h), -v_n / (M + h), -v_e tan(lat) / (N + h))``.

    Parameters
    ----------
    lat_rad : array_like of shape (...), rad
    h_m : array_like of shape (...), m
    vel_ned : array_like of shape (..., 3), m/s

    Returns
    -------
    ndarray of shape (..., 3), rad/s
    """
    v = _last3(vel_ned, "vel_ned")
    m, n = radii_of_curvature(lat_rad)
    lat, h = _f(lat_rad), _f(h_m)
    vn, ve = v[..., 0], v[..., 1]
    return np.stack(
        [
            ve / (n + h),  # east velocity turns the frame about north
            -vn / (m + h),  # north velocity turns it about east (negative)
            -ve * np.tan(lat) / (n + h),  # east velocity turns it about down via latitude
        ],
        axis=-1,
    )
