"""Per-point covariance by first-order propagation through eq. 7.14 (thesis 7.7, 9.4.2, 9.4.3).

In the local NED frame of the navigation centre, a point is

    p^n = r_nav^n + R(roll, pitch, yaw) [R_s^b(omega, phi, kappa) x^s(rho, phi_h, gamma) + a^b]

and its covariance is ``J Sigma J^T`` summed over independent sources (eq. 9.17), with the full
Jacobian derived here rather than the thesis' small-angle forms (eq. 9.10-9.16 carry sign slips:
9.14 puts ``z^s`` where the derivative of ``x^s`` w.r.t. the horizontal angle has 0, 9.15 has the
wrong sign on y). Writing ``l = R_s^b x^s + a^b``, ``b = R_s^b x^s``, ``R = R_b^n``,
``K_i = skew(e_i)``:

- position: ``dp/dr_nav = I``; ``Sigma`` the trajectory's NED position covariance.
- attitude, exact (``R = Rz Ry Rx``): ``dR/droll = R K_1``; ``dR/dpitch = Rz Ry K_2 Rx
  = R skew(Rx^T e_2) = R skew((0, cos roll, -sin roll))``; ``dR/dyaw = K_3 R``; applied to
  ``l``; ``Sigma`` the trajectory's (roll, pitch, yaw) covariance, correlations included.
- scanner (eq. 6.3): ``dx/drho = u``, ``dx/dphi_h = rho (-cos g sin h, cos g cos h, 0)``,
  ``dx/dgamma = rho (-sin g cos h, -sin g sin h, cos g)``, through ``R R_s^b``;
  ``sigma_rho = a + b rho``, angle sigmas of the :class:`ScannerErrorModel`.
- boresight, exact (``R_s^b = Rx Ry Rz``): ``dR_s^b/domega = K_1 R_s^b``, ``dR_s^b/dphi =
  skew(Rx(omega) e_2) R_s^b = skew((0, cos omega, sin omega)) R_s^b``, ``dR_s^b/dkappa =
  R_s^b K_3``, applied to ``x^s`` and through ``R``.
- lever arm: ``dp/da = R``.
- time (eq. 7.20-7.23): ``dp/dt = v^n + R (omega_nb^b x l)``, ``v`` the interpolated velocity
  and ``omega`` the rate of the attitude interpolant; ``sigma_t`` the shot's ``sd_t_s``. The
  rotation of NED itself along the track (transport rate, ~1e-6 of ``|l|`` per m/s) is ignored.

The NED covariance is rotated to ECEF with the navigation centre's ``R_n^e``; :mod:`.output`
takes it on to the output frame.

Shares (fig. 9.8, 10.14, eq. 9.20): each source's ``sqrt(trace(J_k Sigma_k J_k^T))`` in metres,
for position, roll, pitch, yaw (each angle with its own variance, as eq. 9.9-9.13 treat them; the
total uses the full attitude covariance, so the three need not add up to the attitude part when
the angles are correlated), scanner (range and both angles), calibration (boresight and lever
arm), sync; and, finer, range and scan angles. Frame-independent (a trace).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mobilemap.errors import ValidationError
from mobilemap.georef import passes
from mobilemap.georef.interpolate import TrajTable, check_times
from mobilemap.records import Calibration

__all__ = [
    "SHARE_NAMES",
    "ScannerErrorModel",
    "cov6_to_full",
    "full_to_cov6",
    "propagate_rows",
    "sigma_3d",
]

Float = NDArray[np.float64]
ProgressFn = Callable[[str, float], None]
_ARCSEC = np.pi / (180.0 * 3600.0)

#: Order of the columns of the shares array.
SHARE_NAMES: tuple[str, ...] = (
    "position",
    "roll",
    "pitch",
    "yaw",
    "scanner",
    "calibration",
    "sync",
    "range",
    "scan_angles",
)


@dataclass(frozen=True)
class ScannerErrorModel:
    """Random errors of the scanner's measurements (thesis 6.6, table of 9.5).

    ``sd_range = range_sd_const_m + range_sd_per_m * range``. The defaults are the thesis'
    values for the Trimble GX (9.5: ``7e-5 rho`` on the range, i.e. 7 mm at 100 m as in the GX
    data sheet's distance accuracy; 14" on the horizontal angle, 12" on the vertical angle);
    the GX data sheet's position accuracy of 12 mm at 100 m is the combined effect.

    Attributes
    ----------
    range_sd_const_m : float, m
    range_sd_per_m : float, m per m of range
    h_angle_sd_rad, v_angle_sd_rad : float, rad
    """

    range_sd_const_m: float = 0.0
    range_sd_per_m: float = 7e-5
    h_angle_sd_rad: float = 14.0 * _ARCSEC
    v_angle_sd_rad: float = 12.0 * _ARCSEC

    def __post_init__(self) -> None:
        for name in ("range_sd_const_m", "range_sd_per_m", "h_angle_sd_rad", "v_angle_sd_rad"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise ValidationError(f"ScannerErrorModel.{name}: expected >= 0, got {v!r}")

    def range_sd_m(self, range_m: NDArray[np.float64]) -> Float:
        """One-sigma range error, m, at ``range_m`` (m)."""
        return self.range_sd_const_m + self.range_sd_per_m * np.asarray(range_m, dtype=float)


def full_to_cov6(c: Float) -> Float:
    """(..., 3, 3) -> (..., 6) as (xx, yy, zz, xy, xz, yz)."""
    return np.stack(
        [c[..., 0, 0], c[..., 1, 1], c[..., 2, 2], c[..., 0, 1], c[..., 0, 2], c[..., 1, 2]],
        axis=-1,
    )


def cov6_to_full(c6: Float) -> Float:
    """(..., 6) (xx, yy, zz, xy, xz, yz) -> symmetric (..., 3, 3)."""
    c6 = np.asarray(c6, dtype=np.float64)
    out = np.empty(c6.shape[:-1] + (3, 3))
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2] = c6[..., 0], c6[..., 1], c6[..., 2]
    out[..., 0, 1] = out[..., 1, 0] = c6[..., 3]
    out[..., 0, 2] = out[..., 2, 0] = c6[..., 4]
    out[..., 1, 2] = out[..., 2, 1] = c6[..., 5]
    return out


def sigma_3d(cov6: Float) -> Float:
    """Eq. 9.21: ``sqrt(sxx + syy + szz)`` (m) from (..., 6) covariances (m^2)."""
    c = np.asarray(cov6, dtype=np.float64)
    return np.asarray(np.sqrt(c[..., 0] + c[..., 1] + c[..., 2]))


def propagate_rows(
    table: TrajTable,
    t_gps_s: Float,
    range_m: Float,
    h_angle_rad: Float,
    v_angle_rad: Float,
    sd_t_s: Float,
    cal: Calibration,
    scanner_errors: ScannerErrorModel | None = None,
    *,
    shares: bool = False,
    missing_cov: Literal["nan", "zero"] = "nan",
) -> tuple[Float, Float | None]:
    """Per-point ECEF covariance of eq. 7.14 (one compiled pass; chunk outside).

    Parameters
    ----------
    table : TrajTable (:func:`mobilemap.georef.interpolate.traj_table`)
    t_gps_s : (M,) s, inside the trajectory span.
    range_m, h_angle_rad, v_angle_rad : (M,) the scanner's measurement (eq. 6.3).
    sd_t_s : (M,) s, one-sigma time error of each shot (NaN is an error here: the caller
        chooses the fallback).
    cal : Calibration
        Boresight and lever arm with their one-sigma errors (independent components).
    scanner_errors : ScannerErrorModel, optional (default: the thesis' GX values).
    shares : bool
        Also return each source's share (columns :data:`SHARE_NAMES`), m.
    missing_cov : {"nan", "zero"}
        What an unknown (NaN) trajectory covariance does: make the point's covariance NaN, or
        count as zero (e.g. a truth trajectory).

    Returns
    -------
    cov6_ecef_m2 : (M, 6) m^2, (xx, yy, zz, xy, xz, yz) in ECEF.
    shares_m : (M, 9) m or None.
    """
    if missing_cov not in ("nan", "zero"):
        raise ValidationError(f"missing_cov: expected 'nan' or 'zero', got {missing_cov!r}")
    se = scanner_errors if scanner_errors is not None else ScannerErrorModel()
    t = np.ascontiguousarray(t_gps_s, dtype=np.float64)
    check_times(table.t, t)
    n = t.size
    arrs = [np.ascontiguousarray(a, dtype=np.float64) for a in (range_m, h_angle_rad, v_angle_rad)]
    sd_t = np.ascontiguousarray(sd_t_s, dtype=np.float64)
    names = ("range_m", "h_angle_rad", "v_angle_rad", "sd_t_s")
    for name, a in zip(names, [*arrs, sd_t], strict=True):
        if a.shape != (n,):
            raise ValidationError(f"{name}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(sd_t)):
        raise ValidationError("sd_t_s: non-finite values, expected a time sigma for every shot")
    _, out, sh = passes.run(
        table,
        t,
        cal=cal,
        range_m=arrs[0],
        h_angle_rad=arrs[1],
        v_angle_rad=arrs[2],
        sd_t_s=sd_t,
        scan_err=scan_errors(se),
        want_xyz=False,
        want_cov=True,
        want_share=shares,
        nan_as_zero=missing_cov == "zero",
    )
    return out, (sh if shares else None)


def scan_errors(se: ScannerErrorModel) -> Float:
    """(4,) the model as the kernel takes it: range const, range per m, h and v angle sigmas."""
    return np.array([se.range_sd_const_m, se.range_sd_per_m, se.h_angle_sd_rad, se.v_angle_sd_rad])
