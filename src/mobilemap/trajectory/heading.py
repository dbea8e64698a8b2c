"""Dead-reckoning heading from the track and its fusion with the AHRS heading (thesis 8.1.3).

Eq. 8.15 takes the heading of the displacement between two successive epochs,
``psi = atan2(dE, dN)`` in NED (the thesis writes it with x and y in its plane frame). Between
epochs 50 ms apart the displacement is a few centimetres and the heading is noise, so the
thesis low-pass filters it (a moving mean over 7 samples, fig. 8.11). Here the moving mean is
taken on the displacement vectors rather than on the angles: the mean of the successive
displacements over a centred window is the chord ``p(t + T/2) - p(t - T/2)``, whose heading
is wrap-safe by construction (no +/-180 deg jump to unwrap), and, on a circular arc, equals the
tangent heading at the window's centre (no lag, no bias from the curvature).

Uncertainty (eq. 8.16, error propagation). For a chord of length ``L`` between points of
position covariances ``C_a`` and ``C_b``, with ``u`` the unit normal to the chord in the
horizontal plane and ``s_a^2 = u^T C_a u``, ``s_b^2 = u^T C_b u`` the lateral variances,
``var(psi) = (s_a^2 + s_b^2 - 2 rho s_a s_b) / L^2``, ``rho`` the correlation of the two ends'
lateral errors (``end_correlation``; 0, independent ends, is conservative for a smooth fit,
whose errors are positively correlated). Epochs where the chord is shorter than
``min_chord_m`` (static platform, very slow motion) get no DR heading: ``valid`` is False and
the heading NaN.

The DR heading is the course (direction of motion), equal to the body yaw for a platform
without sideslip driving forwards, which is the case of a cart or a trailer; epochs where the
course is opposite to the AHRS heading by more than ``max_diff_rad`` (reversing, or an AHRS
solution gone astray) are not fused.

Fusion (eq. 8.17): the fused heading is the weighted mean of the DR heading and the AHRS
heading, wrap-safe (the weighted correction is applied to the wrapped difference). Eq. 8.17
as printed pairs each heading with the other one's error; the minimum-variance combination of
two independent estimates weights each by the inverse of its own variance, which is what
:func:`fuse_heading` does by default (``weighting="variance"``; ``"sd"`` weights by the inverse
standard deviation, the thesis' normalised-error variant).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mobilemap import frames

__all__ = ["DrHeading", "dr_heading", "fuse_heading", "smooth_heading_bias"]


@dataclass(frozen=True, kw_only=True)
class DrHeading:
    """Dead-reckoning heading at every epoch of the track.

    Attributes
    ----------
    t_gps_s : (N,) s
    yaw_rad : (N,) rad in [-pi, pi), NaN where not ``valid``
    sd_rad : (N,) rad one-sigma, NaN where not ``valid``
    chord_m : (N,) m, length of the displacement the heading is taken from
    valid : (N,) bool
    span_s : (N,) s, time between the chord's ends (NaN when not given)
    """

    t_gps_s: np.ndarray
    yaw_rad: np.ndarray
    sd_rad: np.ndarray
    chord_m: np.ndarray
    valid: np.ndarray
    span_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.span_s is None:
            object.__setattr__(self, "span_s", np.full(self.t_gps_s.shape, np.nan))


def dr_heading(
    t_gps_s: np.ndarray,
    pos_ne_m: np.ndarray,
    cov_ne_m2: np.ndarray | None = None,
    *,
    window_s: float = 0.35,
    min_chord_m: float = 0.5,
    min_chord_sd: float = 5.0,
    end_correlation: float = 0.0,
) -> DrHeading:
    """Heading of the track's displacement over a centred window (eq. 8.15-8.16).

    Parameters
    ----------
    t_gps_s : (N,) s, increasing
    pos_ne_m : (N, 2) m, north and east of the track (e.g. a fitted trajectory in local NED)
    cov_ne_m2 : (N, 2, 2) m^2, horizontal position covariance (default: 1 cm isotropic)
    window_s : length of the low-pass window (the thesis: 7 AHRS samples at 20 Hz, 0.35 s)
    min_chord_m : chords shorter than this give no heading
    min_chord_sd : nor chords shorter than this many times the end points' lateral sd
    end_correlation : correlation coefficient of the lateral errors of the two ends (0:
        independent, conservative; a smooth fit over pieces much longer than the window makes
        them strongly correlated, e.g. 0.9)

    Returns
    -------
    DrHeading
    """
    t = np.asarray(t_gps_s, dtype=float)
    p = np.asarray(pos_ne_m, dtype=float)[:, :2]
    n = t.size
    if cov_ne_m2 is None:
        cov = np.broadcast_to(np.eye(2) * 1e-4, (n, 2, 2))
    else:
        cov = np.asarray(cov_ne_m2, dtype=float)[:, :2, :2]
    half = 0.5 * window_s
    # ends of the centred window, clipped to the data (one-sided at the ends of the track)
    ia = np.clip(np.searchsorted(t, t - half, side="left"), 0, n - 1)
    ib = np.clip(np.searchsorted(t, t + half, side="right") - 1, 0, n - 1)
    d = p[ib] - p[ia]
    chord = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.stack([-d[:, 1], d[:, 0]], axis=-1) / chord[:, None]  # lateral unit vector
    va = np.einsum("ni,nij,nj->n", u, cov[ia], u)
    vb = np.einsum("ni,nij,nj->n", u, cov[ib], u)
    lat_var = va + vb - 2.0 * end_correlation * np.sqrt(np.abs(va * vb))
    lat_var = np.where(np.isfinite(lat_var), lat_var, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        valid = (ib > ia) & (chord > min_chord_m) & (chord > min_chord_sd * np.sqrt(lat_var))
        yaw = np.where(valid, np.arctan2(d[:, 1], d[:, 0]), np.nan)
        sd = np.where(valid, np.sqrt(lat_var) / chord, np.nan)
    yaw = np.where(valid, frames.wrap_angle(np.nan_to_num(yaw)), np.nan)
    return DrHeading(
        t_gps_s=t,
        yaw_rad=yaw,
        sd_rad=sd,
        chord_m=chord,
        valid=np.asarray(valid),
        span_s=t[ib] - t[ia],
    )


def fuse_heading(
    yaw_ahrs_rad: np.ndarray,
    sd_ahrs_rad: np.ndarray,
    dr: DrHeading,
    *,
    weighting: Literal["variance", "sd"] = "variance",
    max_diff_rad: float = np.pi / 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted mean of the AHRS and DR headings on the circle (eq. 8.17).

    Parameters
    ----------
    yaw_ahrs_rad, sd_ahrs_rad : (N,) rad, AHRS heading and its one-sigma (e.g. from
        :func:`mobilemap.trajectory.ahrs.ahrs_attitude_cov`) at the epochs of ``dr``
    dr : DrHeading
    weighting : "variance" (inverse variance, minimum variance) or "sd" (inverse sd)
    max_diff_rad : epochs where the two differ by more are not fused

    Returns
    -------
    yaw : (N,) rad in [-pi, pi), the fused heading (the AHRS's where DR is not valid)
    sd : (N,) rad, its one-sigma (inverse-variance combination; the AHRS's where not fused)
    w_dr : (N,) weight given to the DR heading (0 where not fused)
    """
    ya = np.asarray(yaw_ahrs_rad, dtype=float)
    va = np.asarray(sd_ahrs_rad, dtype=float) ** 2
    vd = dr.sd_rad**2
    diff = np.asarray(frames.wrap_angle(np.nan_to_num(dr.yaw_rad - ya)))
    use = dr.valid & np.isfinite(vd) & np.isfinite(va) & (np.abs(diff) <= max_diff_rad)
    with np.errstate(invalid="ignore", divide="ignore"):
        if weighting == "variance":
            w = va / (va + vd)
        elif weighting == "sd":
            sa, sdd = np.sqrt(va), np.sqrt(vd)
            w = sa / (sa + sdd)
        else:
            raise ValueError(f"weighting {weighting!r}, expected 'variance' or 'sd'")
    w = np.where(use, w, 0.0)
    yaw = np.asarray(frames.wrap_angle(ya + w * diff))
    var = (1 - w) ** 2 * va + w**2 * np.where(use, vd, 0.0)
    return yaw, np.sqrt(var), w


def smooth_heading_bias(
    yaw_ahrs_rad: np.ndarray,
    sd_ahrs_rad: np.ndarray,
    dr: DrHeading,
    *,
    tau_s: float = 20.0,
    sample_s: float | None = None,
    max_diff_rad: float = np.pi / 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 8.17 with the AHRS heading error modelled as a bias correlated in time.

    Eq. 8.17 weighs the two headings epoch by epoch. The AHRS heading error is not white: it is
    a bias that wanders with the gyro bias and the magnetometer's disturbances (correlation of
    seconds to minutes, the "curves that cross many times with large gaps" of fig. 8.12), while
    DR headings from chords that do not overlap are independent. So the difference
    ``AHRS - DR`` observes the bias ``b``, modelled as a first-order Gauss-Markov process of sd
    ``sd_ahrs`` and correlation time ``tau_s``; a scalar Kalman filter and RTS smoother over
    the epochs give ``b`` everywhere, also where the platform stands still or moves too slowly
    for a DR heading (the bias decays to 0 and its sd back to the AHRS's away from motion).
    The DR headings are used every ``sample_s`` (default: the DR window, from the chords'
    time span) so that their errors are independent.

    Parameters
    ----------
    yaw_ahrs_rad, sd_ahrs_rad : (N,) rad at the epochs of ``dr``
    dr : DrHeading
    tau_s : correlation time of the AHRS heading error, s
    sample_s : spacing of the DR headings used, s
    max_diff_rad : epochs where AHRS and DR differ by more are not used (reversing)

    Returns
    -------
    yaw : (N,) rad in [-pi, pi), the AHRS heading minus the smoothed bias
    sd : (N,) rad, its one-sigma (the smoothed bias sd)
    used : (N,) bool, epochs whose DR heading entered the smoother
    """
    t = dr.t_gps_s
    n = t.size
    ya = np.asarray(yaw_ahrs_rad, dtype=float)
    va = np.asarray(sd_ahrs_rad, dtype=float) ** 2
    diff = np.asarray(frames.wrap_angle(ya - np.nan_to_num(dr.yaw_rad)))
    ok = dr.valid & np.isfinite(dr.sd_rad) & np.isfinite(va) & (np.abs(diff) <= max_diff_rad)
    used = np.zeros(n, dtype=bool)
    if sample_s is None:
        span = dr.span_s if dr.span_s is not None else np.full(n, np.nan)
        sample_s = (
            float(np.nanmedian(span[ok])) if ok.any() and np.isfinite(span[ok]).any() else 1.0
        )
    last = -np.inf
    for k in np.flatnonzero(ok):  # one DR heading per independent chord
        if t[k] - last >= sample_s:
            used[k] = True
            last = t[k]
    xf = np.zeros(n)
    pf = np.zeros(n)
    xp = np.zeros(n)
    pp = np.zeros(n)
    x, p = 0.0, float(va[0])
    r = dr.sd_rad**2
    for i in range(n):
        if i > 0:
            phi = np.exp(-(t[i] - t[i - 1]) / tau_s)
            x, p = phi * x, phi * phi * p + (1.0 - phi * phi) * va[i]
        xp[i], pp[i] = x, p
        if used[i]:
            k = p / (p + r[i])
            x, p = x + k * (diff[i] - x), (1.0 - k) * p
        xf[i], pf[i] = x, p
    xs, ps = xf.copy(), pf.copy()
    for i in range(n - 2, -1, -1):
        phi = np.exp(-(t[i + 1] - t[i]) / tau_s)
        g = pf[i] * phi / pp[i + 1] if pp[i + 1] > 0 else 0.0
        xs[i] = xf[i] + g * (xs[i + 1] - xp[i + 1])
        ps[i] = pf[i] + g * g * (ps[i + 1] - pp[i + 1])
    yaw = np.asarray(frames.wrap_angle(ya - xs))
    return yaw, np.sqrt(np.maximum(ps, 0.0)), used
