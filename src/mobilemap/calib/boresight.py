"""Boresight ``R_s^b`` and lever arm ``a^b`` from one static station (thesis 7.4, eq. 7.8-7.9).

At the calibration station the scanner observes targets of known coordinates; the rigid fit
(:func:`mobilemap.calib.rigid.fit_rigid_transform`, scanner frame -> local NED) gives the scanner
orientation ``R_s^n`` and centre ``r_s^n``. Static GNSS gives the navigation centre ``r_nav^n``
and the averaged AHRS runs (:func:`mobilemap.calib.attitude_average.average_attitude_runs`) its
attitude ``R_b^n``. Then

- ``R_s^b = (R_b^n)^T R_s^n``                     (eq. 7.8-7.9, written with our conventions)
- ``a^b  = (R_b^n)^T (r_s^n - r_nav^n)``          (lever arm, navigation centre -> scanner, in b)

so that direct georeferencing (eq. 7.14) ``r_p^n = r_nav^n + R_b^n (R_s^b r_p^s + a^b)`` gives
back the targets. The covariance is propagated to first order with analytic Jacobians.

Frames: everything here is in a local NED frame at the station. Target coordinates usually
come in a projected CRS with ENU axes (E, N, Up): convert them with :func:`enu2ned` (a proper
rotation) before the rigid fit. The thesis' warning (7.4, fig. 7.5) about the sign of the yaw is
this: mixing an ENU fit with an NED attitude silently turns the heading the wrong way. A
left-handed mix (only two axes swapped, or only Up negated) is caught by the rigid fit when the
targets are not coplanar; an ENU fit used as NED (a proper rotation, so the fit cannot see it)
is caught here because the levelled scanner's up axis then points down (``scanner_up_s``).

Rotation uncertainties are small rotation vectors perturbing on the left, ``R = exp([d]x) R_hat``,
``d`` expressed in the frame the rotation maps to (n for ``R_s^n`` and ``R_b^n``, b for
``R_s^b``); they are converted to (omega, phi, kappa) of eq. 7.5 for reporting.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.calib.rigid import RigidFit, angles2rotvec_jacobian
from mobilemap.errors import EstimationError
from mobilemap.records import Calibration

__all__ = [
    "BoresightResult",
    "antenna_lever_arm_from_scan",
    "boresight_from_fit",
    "boresight_from_station",
    "enu2ned",
    "ned2enu",
    "rpy_left_jacobian",
]

Float = NDArray[np.float64]


def enu2ned(xyz_enu: ArrayLike, *, convergence_rad: float = 0.0) -> Float:
    """Coordinates (E, N, Up) to (N, E, Down), shape (..., 3) -> (..., 3), m.

    The change of axes is a proper rotation (det +1); applying it to target coordinates from a
    projected CRS (easting, northing, height) gives a right-handed NED frame. Its north is grid
    north: pass the meridian convergence (:func:`mobilemap.frames.meridian_convergence`, grid
    north = true north rotated by gamma) to turn it to true north, the north of the AHRS
    heading; otherwise gamma ends up in the boresight kappa. (The projection's scale factor,
    ~1e-4, is not removed here; reduce the coordinates to the station first if it matters.)

    Parameters
    ----------
    xyz_enu : array_like of shape (..., 3), m
    convergence_rad : float, rad
        Meridian convergence gamma at the station; a grid azimuth a becomes a + gamma.
    """
    a = np.asarray(xyz_enu, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise EstimationError(f"enu2ned: expected shape (..., 3), got {a.shape}")
    ned = a @ frames.dcm_ned2enu()  # R_enu^ned = (R_ned^enu)^T, applied to row vectors
    if convergence_rad != 0.0:
        ned = ned @ frames.rpy2dcm([0.0, 0.0, convergence_rad]).T  # rotate about Down by gamma
    return np.asarray(ned, dtype=np.float64)


def ned2enu(xyz_ned: ArrayLike) -> Float:
    """Coordinates (N, E, Down) to (E, N, Up), shape (..., 3), m."""
    a = np.asarray(xyz_ned, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise EstimationError(f"ned2enu: expected shape (..., 3), got {a.shape}")
    return np.asarray(a @ frames.dcm_ned2enu().T, dtype=np.float64)


def rpy_left_jacobian(rpy_rad: ArrayLike) -> Float:
    """``E`` such that ``R_b^n(rpy + d) ~ exp([E d]x) R_b^n(rpy)``, shape (3, 3).

    With ``R_b^n = Rz(yaw) Ry(pitch) Rx(roll)``: the roll axis is ``Rz Ry e_x``, the pitch axis
    ``Rz e_y`` and the yaw axis ``e_z`` (all in n).
    """
    r, p, y = np.asarray(rpy_rad, dtype=np.float64)
    rzy = frames.rpy2dcm([0.0, p, y])
    rz = frames.rpy2dcm([0.0, 0.0, y])
    return np.column_stack([rzy[:, 0], rz[:, 1], [0.0, 0.0, 1.0]])


def _check_rotation(r: Float, name: str) -> None:
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise EstimationError(f"{name}: expected a finite (3, 3) rotation matrix, got {r.shape}")
    err = float(np.max(np.abs(r @ r.T - np.eye(3))))
    if err > 1e-6:
        raise EstimationError(f"{name}: not orthonormal (max |R R^T - I| = {err:.3g})")
    det = float(np.linalg.det(r))
    if det < 0:
        raise EstimationError(
            f"{name}: determinant {det:+.3f}, a reflection: the frames have opposite handedness "
            "(ENU and NED axes mixed?); convert target coordinates with enu2ned"
        )


def _vec(a: ArrayLike, name: str) -> Float:
    v = np.asarray(a, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise EstimationError(f"{name}: expected 3 finite values, got {v!r}")
    return v


def _cov(a: ArrayLike | None, name: str, shape: tuple[int, int] = (3, 3)) -> Float:
    if a is None:
        return np.zeros(shape)
    c = np.asarray(a, dtype=np.float64)
    if c.shape != shape or not np.all(np.isfinite(c)):
        raise EstimationError(f"{name}: expected a finite {shape} covariance, got {c.shape}")
    return c


def _triple(a: Float) -> tuple[float, float, float]:
    return float(a[0]), float(a[1]), float(a[2])


@dataclass(frozen=True, kw_only=True)
class BoresightResult:
    """Boresight and lever arm with their joint covariance.

    Attributes
    ----------
    rot_s2b : ndarray of shape (3, 3)
        ``R_s^b``, ``v^b = R_s^b v^s``.
    lever_arm_m : ndarray of shape (3,), m
        ``a^b``, navigation centre to scanner centre, in b.
    boresight_rad : ndarray of shape (3,), rad
        (omega, phi, kappa) with ``R_s^b = Rx(omega) Ry(phi) Rz(kappa)`` (eq. 7.5).
    cov : ndarray of shape (6, 6)
        Covariance of (omega, phi, kappa [rad], a_x, a_y, a_z [m]).
    cov_rotvec : ndarray of shape (6, 6)
        Covariance of (rotation vector in b [rad], a [m]), ``R_s^b = exp([d]x) R_hat``.
    """

    rot_s2b: Float
    lever_arm_m: Float
    boresight_rad: Float
    cov: Float
    cov_rotvec: Float

    @property
    def sd_boresight_rad(self) -> Float:
        """One-sigma of (omega, phi, kappa), rad."""
        return np.asarray(np.sqrt(np.diag(self.cov)[:3]), dtype=np.float64)

    @property
    def sd_lever_arm_m(self) -> Float:
        """One-sigma of the lever arm components, m."""
        return np.asarray(np.sqrt(np.diag(self.cov)[3:]), dtype=np.float64)

    def to_calibration(self, base: Calibration | None = None) -> Calibration:
        """A :class:`~mobilemap.records.Calibration` with this boresight and lever arm.

        Parameters
        ----------
        base : Calibration, optional
            Other fields (antenna lever arm, latency, camera) are taken from it; defaults of
            ``Calibration()`` otherwise.
        """
        base = Calibration() if base is None else base
        return dataclasses.replace(
            base,
            boresight_rad=_triple(self.boresight_rad),
            sd_boresight_rad=_triple(self.sd_boresight_rad),
            lever_arm_m=_triple(self.lever_arm_m),
            sd_lever_arm_m=_triple(self.sd_lever_arm_m),
        )


def boresight_from_station(
    rot_s2n: ArrayLike,
    cov_rot_s2n: ArrayLike | None,
    scanner_centre_ned: ArrayLike,
    cov_scanner_centre: ArrayLike | None,
    nav_position_ned: ArrayLike,
    cov_nav_position: ArrayLike | None,
    rpy_nav_rad: ArrayLike,
    cov_rpy_nav: ArrayLike | None,
    *,
    cov_rot_centre: ArrayLike | None = None,
    max_lever_arm_m: float = 10.0,
    scanner_up_s: ArrayLike | None = (0.0, 0.0, 1.0),
    max_scanner_tilt_rad: float = np.deg2rad(45.0),
) -> BoresightResult:
    """Boresight and lever arm from the station's scanner pose and the static nav solution.

    Parameters
    ----------
    rot_s2n : array_like of shape (3, 3)
        ``R_s^n``, scanner to local NED (rotation of the target fit).
    cov_rot_s2n : array_like of shape (3, 3), rad^2, or None
        Covariance of its left rotation vector (in n), e.g. ``fit.cov_aposteriori[:3, :3]``.
    scanner_centre_ned : array_like of shape (3,), m
        ``r_s^n``, the scanner centre in the local NED frame (translation of the fit).
    cov_scanner_centre : array_like of shape (3, 3), m^2, or None
    nav_position_ned : array_like of shape (3,), m
        ``r_nav^n``, navigation centre (IMU) in the same NED frame.
    cov_nav_position : array_like of shape (3, 3), m^2, or None
    rpy_nav_rad : array_like of shape (3,), rad
        Averaged static AHRS roll, pitch, yaw.
    cov_rpy_nav : array_like of shape (3, 3), rad^2, or None
    cov_rot_centre : array_like of shape (3, 3), optional
        Cross-covariance of the rotation vector and the scanner centre (the fit's off-diagonal
        block); zero if omitted.
    max_lever_arm_m : float
        Raise if ``|a^b|`` exceeds this: the usual sign of positions in different frames or
        origins.
    scanner_up_s : array_like of shape (3,), optional
        The scanner's vertical axis in the scanner frame, pointing up when the scanner stands
        on its base (``+z`` of eq. 6.3, gamma above the horizontal). The scanner is levelled at
        the calibration station (thesis 7.4), so ``R_s^n scanner_up_s`` must point up in NED
        (``-z``) within ``max_scanner_tilt_rad``; an ENU target fit used as NED points it down
        and is caught here. ``None`` disables the check (scanner deliberately tilted).
    max_scanner_tilt_rad : float
        Largest accepted angle between the scanner's up axis and the NED up direction.

    Returns
    -------
    BoresightResult

    Raises
    ------
    EstimationError
        Non-rotation or reflection input, bad shapes, implausible lever arm.
    """
    r_sn = np.asarray(rot_s2n, dtype=np.float64)
    _check_rotation(r_sn, "rot_s2n")
    r_s = _vec(scanner_centre_ned, "scanner_centre_ned")
    r_nav = _vec(nav_position_ned, "nav_position_ned")
    rpy = _vec(rpy_nav_rad, "rpy_nav_rad")

    if scanner_up_s is not None:
        up_s = _vec(scanner_up_s, "scanner_up_s")
        up_n = r_sn @ (up_s / np.linalg.norm(up_s))
        tilt = float(np.arccos(np.clip(-up_n[2], -1.0, 1.0)))  # angle to NED up (0, 0, -1)
        if tilt > max_scanner_tilt_rad:
            raise EstimationError(
                f"the scanner's up axis is {np.rad2deg(tilt):.1f} deg from the NED up direction "
                f"(at most {np.rad2deg(max_scanner_tilt_rad):.1f} deg expected for a levelled "
                "scanner): target coordinates in ENU (E, N, Up) fitted as NED? convert them "
                "with enu2ned (or pass scanner_up_s=None for a tilted scanner)"
            )

    r_bn = frames.rpy2dcm(rpy)
    r_nb = r_bn.T
    r_sb = r_nb @ r_sn  # eq. 7.8-7.9: R_s^b = R_n^b R_s^n
    delta = r_s - r_nav
    a_b = r_nb @ delta  # lever arm in b
    length = float(np.linalg.norm(a_b))
    if length > max_lever_arm_m:
        raise EstimationError(
            f"lever arm |a^b| = {length:.3f} m exceeds max_lever_arm_m = {max_lever_arm_m:g} m: "
            "scanner centre and nav position are not in the same frame and origin (ENU target "
            "coordinates used with an NED nav position? convert with enu2ned)"
        )

    # Input covariance of x = (theta_n, r_s, r_nav, rpy), 12 x 12.
    cx = np.zeros((12, 12))
    cx[0:3, 0:3] = _cov(cov_rot_s2n, "cov_rot_s2n")
    cx[3:6, 3:6] = _cov(cov_scanner_centre, "cov_scanner_centre")
    cx[6:9, 6:9] = _cov(cov_nav_position, "cov_nav_position")
    cx[9:12, 9:12] = _cov(cov_rpy_nav, "cov_rpy_nav")
    cross = _cov(cov_rot_centre, "cov_rot_centre")
    cx[0:3, 3:6] = cross
    cx[3:6, 0:3] = cross.T

    e = rpy_left_jacobian(rpy)
    jac = np.zeros((6, 12))
    # d beta (in b) = R_n^b d theta - R_n^b E d rpy: the attitude error rotates the other way.
    jac[0:3, 0:3] = r_nb
    jac[0:3, 9:12] = -r_nb @ e
    # d a = R_n^b (d r_s - d r_nav) + R_n^b [delta]x E d rpy.
    jac[3:6, 3:6] = r_nb
    jac[3:6, 6:9] = -r_nb
    jac[3:6, 9:12] = r_nb @ frames.skew(delta) @ e
    cov_rotvec = jac @ cx @ jac.T

    omega, phi, kappa = frames.dcm2boresight(r_sb)
    minv = np.linalg.inv(angles2rotvec_jacobian(float(omega), float(phi)))
    t = np.eye(6)
    t[0:3, 0:3] = minv
    cov = t @ cov_rotvec @ t.T
    return BoresightResult(
        rot_s2b=r_sb,
        lever_arm_m=a_b,
        boresight_rad=np.array([omega, phi, kappa], dtype=np.float64),
        cov=0.5 * (cov + cov.T),
        cov_rotvec=0.5 * (cov_rotvec + cov_rotvec.T),
    )


def boresight_from_fit(
    fit: RigidFit,
    nav_position_ned: ArrayLike,
    cov_nav_position: ArrayLike | None,
    rpy_nav_rad: ArrayLike,
    cov_rpy_nav: ArrayLike | None,
    *,
    kind: Literal["apriori", "aposteriori"] | None = None,
    max_lever_arm_m: float = 10.0,
    scanner_up_s: ArrayLike | None = (0.0, 0.0, 1.0),
    max_scanner_tilt_rad: float = np.deg2rad(45.0),
) -> BoresightResult:
    """:func:`boresight_from_station` from a scanner -> NED :class:`RigidFit` of the targets.

    The fit's joint 6 x 6 covariance (rotation, centre and their correlation) is used. ``kind``
    selects it; by default the a priori covariance when the fit was weighted (the target and
    scan uncertainties are then known, and with 3 targets the variance factor has only 3 degrees
    of freedom), the a posteriori one otherwise.
    """
    if fit.scale != 1.0:
        raise EstimationError(f"boresight needs a rigid fit, got scale {fit.scale:.9f}")
    if kind is None:
        kind = "apriori" if fit.weighted else "aposteriori"
    c = fit.covariance(kind)
    return boresight_from_station(
        fit.rotation,
        c[0:3, 0:3],
        fit.translation,
        c[3:6, 3:6],
        nav_position_ned,
        cov_nav_position,
        rpy_nav_rad,
        cov_rpy_nav,
        cov_rot_centre=c[0:3, 3:6],
        max_lever_arm_m=max_lever_arm_m,
        scanner_up_s=scanner_up_s,
        max_scanner_tilt_rad=max_scanner_tilt_rad,
    )


def antenna_lever_arm_from_scan(
    antenna_s: ArrayLike,
    cov_antenna_s: ArrayLike | None,
    boresight: BoresightResult,
) -> tuple[Float, Float]:
    """GNSS antenna lever arm in b from the antenna observed by the scanner as a target.

    ``a_ant^b = R_s^b p_ant^s + a^b`` (the antenna expressed like any scanned point, eq. 7.14
    without the trajectory).

    Parameters
    ----------
    antenna_s : array_like of shape (3,), m
        Antenna phase centre in the scanner frame.
    cov_antenna_s : array_like of shape (3, 3), m^2, or None
    boresight : BoresightResult

    Returns
    -------
    lever_arm_m : ndarray of shape (3,), m
    cov : ndarray of shape (3, 3), m^2
        Including the boresight and scanner lever-arm uncertainty.
    """
    p = _vec(antenna_s, "antenna_s")
    cp = _cov(cov_antenna_s, "cov_antenna_s")
    rp = boresight.rot_s2b @ p
    a = rp + boresight.lever_arm_m
    # d(R p) = -[R p]x d beta for R = exp([d beta]x) R_hat; d a = I.
    j = np.hstack([-frames.skew(rp), np.eye(3)])
    cov = j @ boresight.cov_rotvec @ j.T + boresight.rot_s2b @ cp @ boresight.rot_s2b.T
    return a, 0.5 * (cov + cov.T)
