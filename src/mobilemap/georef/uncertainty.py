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
from numba import njit
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.georef.interpolate import (
    TrajTable,
    interp_attitude,
    interp_position,
    locate,
)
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
_A = frames.WGS84_A
_E2 = frames.WGS84_E2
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


@njit(cache=True, inline="always")
def _outer(s: Float, c0: float, c1: float, c2: float, var: float) -> float:
    """s += var c c^T; returns var |c|^2 (the trace added)."""
    s[0, 0] += var * c0 * c0
    s[0, 1] += var * c0 * c1
    s[0, 2] += var * c0 * c2
    s[1, 1] += var * c1 * c1
    s[1, 2] += var * c1 * c2
    s[2, 2] += var * c2 * c2
    return var * (c0 * c0 + c1 * c1 + c2 * c2)


@njit(cache=True, inline="always")
def _mv(r: Float, x0: float, x1: float, x2: float) -> tuple[float, float, float]:
    return (
        r[0, 0] * x0 + r[0, 1] * x1 + r[0, 2] * x2,
        r[1, 0] * x0 + r[1, 1] * x1 + r[1, 2] * x2,
        r[2, 0] * x0 + r[2, 1] * x1 + r[2, 2] * x2,
    )


@njit(cache=True, inline="always")
def _cross(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _cov_kernel(
    idx: NDArray[np.int64],
    w: Float,
    rng: Float,
    hang: Float,
    vang: Float,
    sd_t: Float,
    t: Float,
    pos: Float,
    rate: Float,
    vel: Float,
    dcm: Float,
    phi: Float,
    cov_pos: Float,
    cov_rpy: Float,
    hermite: bool,
    rsb: Float,
    bore: Float,
    sd_bore: Float,
    lever: Float,
    cov_lever: Float,
    scan_err: Float,
    nan_as_zero: bool,
    out_cov: Float,
    out_share: Float,
    want_share: bool,
) -> None:
    p = np.empty(3)
    r = np.empty((3, 3))
    s = np.empty((3, 3))
    ja = np.empty((3, 3))
    sa = np.empty((3, 3))
    cne = np.empty((3, 3))
    tr_att = np.empty(3)
    cw, sw = np.cos(bore[0]), np.sin(bore[0])
    for m in range(idx.size):
        i = idx[m]
        wm = w[m]
        w1 = 1.0 - wm
        interp_position(i, wm, t, pos, rate, hermite, p)
        interp_attitude(i, wm, dcm, phi, r)
        for a in range(3):
            for b in range(3):
                s[a, b] = 0.0
        # --- position: Sigma_pos, interpolated linearly
        tr_pos = 0.0
        for a in range(3):
            for b in range(a, 3):
                c = w1 * cov_pos[i, a, b] + wm * cov_pos[i + 1, a, b]
                if nan_as_zero and not np.isfinite(c):
                    c = 0.0
                s[a, b] += c
                if a == b:
                    tr_pos += c
        # --- scanner vector and lever
        ch, sh = np.cos(hang[m]), np.sin(hang[m])
        cg, sg = np.cos(vang[m]), np.sin(vang[m])
        rho = rng[m]
        x0, x1, x2 = rho * cg * ch, rho * cg * sh, rho * sg
        b0, b1, b2 = _mv(rsb, x0, x1, x2)  # R_s^b x^s
        l0, l1, l2 = b0 + lever[0], b1 + lever[1], b2 + lever[2]
        # --- attitude (exact derivatives of Rz Ry Rx)
        roll = np.arctan2(r[2, 1], r[2, 2])
        c0, c1, c2 = _cross(1.0, 0.0, 0.0, l0, l1, l2)
        ja[0, 0], ja[1, 0], ja[2, 0] = _mv(r, c0, c1, c2)
        c0, c1, c2 = _cross(0.0, np.cos(roll), -np.sin(roll), l0, l1, l2)
        ja[0, 1], ja[1, 1], ja[2, 1] = _mv(r, c0, c1, c2)
        n0, n1, n2 = _mv(r, l0, l1, l2)
        ja[0, 2], ja[1, 2], ja[2, 2] = -n1, n0, 0.0  # e3 x (R l)
        for a in range(3):
            for b in range(3):
                c = w1 * cov_rpy[i, a, b] + wm * cov_rpy[i + 1, a, b]
                if nan_as_zero and not np.isfinite(c):
                    c = 0.0
                sa[a, b] = c
        for a in range(3):
            for b in range(a, 3):
                acc = 0.0
                for u in range(3):
                    for v in range(3):
                        acc += ja[a, u] * sa[u, v] * ja[b, v]
                s[a, b] += acc
        for k in range(3):
            tr_att[k] = sa[k, k] * (ja[0, k] ** 2 + ja[1, k] ** 2 + ja[2, k] ** 2)
        # --- scanner: range and angles through R R_s^b
        sd_r = scan_err[0] + scan_err[1] * rho
        q0, q1, q2 = _mv(rsb, cg * ch, cg * sh, sg)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        tr_rng = _outer(s, c0, c1, c2, sd_r * sd_r)
        q0, q1, q2 = _mv(rsb, -rho * cg * sh, rho * cg * ch, 0.0)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        tr_ang = _outer(s, c0, c1, c2, scan_err[2] * scan_err[2])
        q0, q1, q2 = _mv(rsb, -rho * sg * ch, -rho * sg * sh, rho * cg)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        tr_ang += _outer(s, c0, c1, c2, scan_err[3] * scan_err[3])
        # --- boresight (exact derivatives of Rx Ry Rz) and lever arm
        q0, q1, q2 = _cross(1.0, 0.0, 0.0, b0, b1, b2)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        tr_cal = _outer(s, c0, c1, c2, sd_bore[0] * sd_bore[0])
        q0, q1, q2 = _cross(0.0, cw, sw, b0, b1, b2)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        tr_cal += _outer(s, c0, c1, c2, sd_bore[1] * sd_bore[1])
        e0, e1, e2 = _cross(0.0, 0.0, 1.0, x0, x1, x2)
        q0, q1, q2 = _mv(rsb, e0, e1, e2)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        tr_cal += _outer(s, c0, c1, c2, sd_bore[2] * sd_bore[2])
        for a in range(3):
            for b in range(a, 3):
                acc = 0.0
                for u in range(3):
                    for v in range(3):
                        acc += r[a, u] * cov_lever[u, v] * r[b, v]
                s[a, b] += acc
                if a == b:
                    tr_cal += acc
        # --- time: dp/dt = v + R (omega x l)
        v0 = w1 * vel[i, 0] + wm * vel[i + 1, 0]
        v1 = w1 * vel[i, 1] + wm * vel[i + 1, 1]
        v2 = w1 * vel[i, 2] + wm * vel[i + 1, 2]
        if not (np.isfinite(v0) and np.isfinite(v1) and np.isfinite(v2)):
            # chord velocity of the position interpolant
            dt = t[i + 1] - t[i]
            sl = np.sin(p[0])
            wq = 1.0 - _E2 * sl * sl
            nn = _A / np.sqrt(wq)
            mm = _A * (1.0 - _E2) / (wq * np.sqrt(wq))
            v0 = (pos[i + 1, 0] - pos[i, 0]) / dt * (mm + p[2])
            dl = pos[i + 1, 1] - pos[i, 1]
            dl = (dl + np.pi) % (2.0 * np.pi) - np.pi
            v1 = dl / dt * (nn + p[2]) * np.cos(p[0])
            v2 = -(pos[i + 1, 2] - pos[i, 2]) / dt
        dti = t[i + 1] - t[i]
        o0, o1, o2 = phi[i, 0] / dti, phi[i, 1] / dti, phi[i, 2] / dti
        q0, q1, q2 = _cross(o0, o1, o2, l0, l1, l2)
        c0, c1, c2 = _mv(r, q0, q1, q2)
        st = sd_t[m]
        tr_t = _outer(s, v0 + c0, v1 + c1, v2 + c2, st * st)
        s[1, 0], s[2, 0], s[2, 1] = s[0, 1], s[0, 2], s[1, 2]
        # --- NED (navigation centre) -> ECEF: C s C^T, C = R_n^e
        sla, cla = np.sin(p[0]), np.cos(p[0])
        slo, clo = np.sin(p[1]), np.cos(p[1])
        cne[0, 0], cne[0, 1], cne[0, 2] = -sla * clo, -slo, -cla * clo
        cne[1, 0], cne[1, 1], cne[1, 2] = -sla * slo, clo, -cla * slo
        cne[2, 0], cne[2, 1], cne[2, 2] = cla, 0.0, -sla
        k = 0
        for a, b in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
            acc = 0.0
            for u in range(3):
                for v in range(3):
                    acc += cne[a, u] * s[u, v] * cne[b, v]
            out_cov[m, k] = acc
            k += 1
        if want_share:
            out_share[m, 0] = np.sqrt(tr_pos)
            out_share[m, 1] = np.sqrt(tr_att[0])
            out_share[m, 2] = np.sqrt(tr_att[1])
            out_share[m, 3] = np.sqrt(tr_att[2])
            out_share[m, 4] = np.sqrt(tr_rng + tr_ang)
            out_share[m, 5] = np.sqrt(tr_cal)
            out_share[m, 6] = np.sqrt(tr_t)
            out_share[m, 7] = np.sqrt(tr_rng)
            out_share[m, 8] = np.sqrt(tr_ang)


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
    i, w = locate(table.t, t_gps_s)
    n = i.size
    arrs = [np.ascontiguousarray(a, dtype=np.float64) for a in (range_m, h_angle_rad, v_angle_rad)]
    sd_t = np.ascontiguousarray(sd_t_s, dtype=np.float64)
    names = ("range_m", "h_angle_rad", "v_angle_rad", "sd_t_s")
    for name, a in zip(names, [*arrs, sd_t], strict=True):
        if a.shape != (n,):
            raise ValidationError(f"{name}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(sd_t)):
        raise ValidationError("sd_t_s: non-finite values, expected a time sigma for every shot")
    rsb = np.ascontiguousarray(frames.boresight2dcm(*cal.boresight_rad))
    out = np.empty((n, 6))
    sh = np.empty((n, len(SHARE_NAMES)) if shares else (1, len(SHARE_NAMES)))
    _cov_kernel(
        i, w, arrs[0], arrs[1], arrs[2], sd_t,
        table.t, table.pos, table.rate, table.vel, table.dcm, table.phi,
        table.cov_pos, table.cov_rpy, table.hermite,
        rsb,
        np.asarray(cal.boresight_rad, dtype=np.float64),
        np.asarray(cal.sd_boresight_rad, dtype=np.float64),
        np.asarray(cal.lever_arm_m, dtype=np.float64),
        np.diag(np.asarray(cal.sd_lever_arm_m, dtype=np.float64) ** 2),
        np.array([se.range_sd_const_m, se.range_sd_per_m, se.h_angle_sd_rad, se.v_angle_sd_rad]),
        missing_cov == "zero",
        out, sh, shares,
    )  # fmt: skip
    return out, (sh if shares else None)
