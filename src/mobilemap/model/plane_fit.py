"""Weighted plane fit with an honest covariance (thesis 12.1.2.1, eq. 12.1-12.2).

The point is the weighted barycentre of eq. 12.1, with the one weight ``w0`` per point of eq.
12.2 rather than a weight per axis (see :func:`fit_weighted_plane`), the normal the eigenvector
of the smallest eigenvalue of ``B = A^T W A`` (eq. 12.2, ``w0 = 1 /
sigma_0``, ``sigma_0 = sqrt(sigma_x^2 + sigma_y^2 + sigma_z^2)``). Without per-point sigmas the
weights are equal.

Covariance. A plane perturbed by errors ``e_i`` of its points along the normal moves by
``(delta, alpha, beta) = G e``, the weighted least-squares solution of ``e_i = delta + alpha u_i
+ beta v_i`` (``u, v`` the in-plane coordinates about the barycentre): ``delta`` the offset at the
barycentre, ``alpha, beta`` the rotation of the normal towards the in-plane axes. Two shares:

- *independent*: the residual scatter ``s_r`` (scanner noise, texture), ``s_r^2 G G^T``;
- *correlated*: the rest of each point's propagated variance along the normal, ``c_i^2 = n^T C_i n
  - s_r^2``, is mostly the trajectory's and moves neighbouring points together (a whole facade
  shifts with the position error of the seconds it was scanned in). It is modelled as ``c_i
  xi(t_i)``, ``xi`` a unit process with correlation ``exp(-|t_i - t_j| / T)`` over the shot
  times (``T`` the trajectory errors' correlation time; infinite without times: every point of
  the plane moves together). Treating these errors as independent would divide the offset sd by
  about ``sqrt(n)``: 20-40 times too small on a facade.

``sd_angle_rad`` is the RMS angle the covariance predicts (``sqrt(var alpha + var beta)``, the root
of the trace of the normal's covariance), ``sd_offset_m`` the sd of the offset at the barycentre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobilemap.errors import EstimationError

__all__ = ["PlaneFit", "fit_weighted_plane", "sigma_along"]


@dataclass(frozen=True)
class PlaneFit:
    """A fitted plane ``normal . x = d_m`` with its uncertainty.

    Attributes
    ----------
    normal : ndarray of shape (3,)
        Unit normal.
    centre_m : ndarray of shape (3,), m
        Weighted barycentre (eq. 12.1).
    axes : ndarray of shape (2, 3)
        In-plane unit axes (largest spread first; :mod:`.street` gives its planes the axes of
        their outlines: horizontal first on walls and roofs).
    rms_m : float
        RMS of the point-plane distances.
    cov_normal : ndarray of shape (3, 3)
        Covariance of the unit normal (in the plane's tangent space).
    sd_offset_m : float
        Sd of the plane's offset at the barycentre.
    sd_angle_rad : float
        RMS angle of the normal the covariance predicts.
    sd_offset_independent_m, sd_angle_independent_rad : float
        The same from the residuals alone (what a fit treating errors as independent claims).
    n : int
    weighted : bool
    """

    normal: np.ndarray
    centre_m: np.ndarray
    axes: np.ndarray
    rms_m: float
    cov_normal: np.ndarray
    sd_offset_m: float
    sd_angle_rad: float
    sd_offset_independent_m: float
    sd_angle_independent_rad: float
    n: int
    weighted: bool

    @property
    def d_m(self) -> float:
        """Offset of ``normal . x = d``."""
        return float(self.normal @ self.centre_m)

    def cov_nd(self) -> np.ndarray:
        """(4, 4) covariance of ``(nx, ny, nz, d)``: ``d = n . c`` moves with the normal."""
        c = self.centre_m
        j = np.zeros((4, 4))
        j[:3, :3] = np.eye(3)
        j[3, :3] = c
        j[3, 3] = 1.0
        e = np.zeros((4, 4))
        e[:3, :3] = self.cov_normal
        e[3, 3] = self.sd_offset_m**2
        return j @ e @ j.T


def sigma_along(cov6_m2: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(N,) sd of each point along ``normal`` from cov6 (xx, yy, zz, xy, xz, yz), m."""
    n0, n1, n2 = normal
    c = cov6_m2
    var = (
        c[:, 0] * n0 * n0
        + c[:, 1] * n1 * n1
        + c[:, 2] * n2 * n2
        + 2.0 * (c[:, 3] * n0 * n1 + c[:, 4] * n0 * n2 + c[:, 5] * n1 * n2)
    )
    return np.sqrt(np.maximum(var, 0.0))


def _weights(cov6: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis weights (N, 3) of eq. 12.1 and w0 (N,) of eq. 12.2."""
    if cov6 is None:
        return np.ones((n, 3)), np.ones(n)
    var = np.maximum(cov6[:, :3], 1e-12)
    w_axis = 1.0 / np.sqrt(var)
    w0 = 1.0 / np.sqrt(var.sum(axis=1))
    return w_axis, w0


def fit_weighted_plane(
    xyz_m: np.ndarray,
    cov6_m2: np.ndarray | None = None,
    t_s: np.ndarray | None = None,
    *,
    correlation_time_s: float = 10.0,
    origin_m: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> PlaneFit:
    """Weighted plane of the points (eq. 12.1-12.2) and its covariance (module docstring).

    Parameters
    ----------
    xyz_m : ndarray of shape (N >= 3, 3), m
        Coordinates relative to ``origin_m`` (small numbers: precision).
    cov6_m2 : ndarray of shape (N, 6), optional
        Per-point covariance (xx, yy, zz, xy, xz, yz), m^2; None: unweighted, no correlated share.
    t_s : ndarray of shape (N,), optional
        Shot times; None or non-finite: the correlated share is taken as fully correlated.
    correlation_time_s : float
        ``T`` of the correlated share.
    origin_m : ndarray of shape (3,), optional
        Added back to the barycentre.
    weights : ndarray of shape (N,), optional
        ``w0`` of each point instead of ``1 / sigma_0``: the inverse sd of the point's
        *independent* error. A share common to the plane's points (the trajectory's) moves the
        plane as a whole and belongs to its covariance, not to the weights: with a common-mode
        error the generalised least squares fit is the fit weighted by the independent errors.

    Raises
    ------
    EstimationError
        Fewer than 3 points, or points on a line (no plane).
    """
    p = np.asarray(xyz_m, float)
    n = p.shape[0]
    if n < 3:
        raise EstimationError(f"a plane needs at least 3 points, got {n}")
    cov = None if cov6_m2 is None else np.asarray(cov6_m2, float)
    if cov is not None and not np.all(np.isfinite(cov[:, :3])):
        cov = None
    _, w0 = _weights(cov, n)
    if weights is not None:
        w0 = np.asarray(weights, float)
        if w0.shape != (n,) or not np.all(np.isfinite(w0) & (w0 > 0)):
            raise EstimationError(f"weights: expected {n} positive finite values")
    # eq. 12.1 weighs each axis apart (1 / sigma_x, ...), which moves the barycentre off the plane
    # of eq. 12.2 when the axes' sigmas differ (centimetres on an oblique facade); one weight per
    # point, w0, keeps it on the plane
    c = (p * w0[:, None]).sum(axis=0) / w0.sum()
    a = p - c
    b = (a * w0[:, None]).T @ a  # eq. 12.2
    val, vec = np.linalg.eigh(b / w0.sum())
    if val[1] <= 1e-10 * max(val[2], 1e-30):
        raise EstimationError(
            f"{n} points on a line (eigenvalues {val[0]:.3g}, {val[1]:.3g}, {val[2]:.3g} m^2):"
            " no plane"
        )
    nrm = vec[:, 0].copy()
    axes = vec[:, [2, 1]].T.copy()
    r = a @ nrm
    rms = float(np.sqrt(np.mean(r**2)))
    # the perturbation model e = delta + alpha u + beta v, weighted by w0
    u, v = a @ axes[0], a @ axes[1]
    design = np.column_stack([np.ones(n), u, v])
    m = (design * w0[:, None]).T @ design
    minv = np.linalg.inv(m)
    g = minv @ (design * w0[:, None]).T  # (3, N)
    s_r2 = float(np.sum(w0 * r**2) / w0.sum()) * n / max(n - 3, 1)
    cov_ind = s_r2 * (g @ g.T)
    cov_par = cov_ind.copy()
    if cov is not None:
        s_n2 = sigma_along(cov, nrm) ** 2
        cc = np.sqrt(np.maximum(s_n2 - s_r2, 0.0))
        cov_par += _correlated(g * cc[None, :], t_s, correlation_time_s)
    e = axes.T  # (3, 2): the normal moves by -alpha e1 - beta e2
    cov_n = e @ cov_par[1:, 1:] @ e.T
    return PlaneFit(
        normal=nrm,
        centre_m=c + (np.zeros(3) if origin_m is None else np.asarray(origin_m, float)),
        axes=axes,
        rms_m=rms,
        cov_normal=cov_n,
        sd_offset_m=math.sqrt(max(cov_par[0, 0], 0.0)),
        sd_angle_rad=math.sqrt(max(cov_par[1, 1] + cov_par[2, 2], 0.0)),
        sd_offset_independent_m=math.sqrt(max(cov_ind[0, 0], 0.0)),
        sd_angle_independent_rad=math.sqrt(max(cov_ind[1, 1] + cov_ind[2, 2], 0.0)),
        n=n,
        weighted=cov is not None,
    )


def _correlated(gc: np.ndarray, t_s: np.ndarray | None, tau_s: float) -> np.ndarray:
    """``sum_ij gc_i gc_j^T rho(t_i - t_j)`` with ``rho = exp(-|dt| / tau)``, over time bins.

    Points within one bin (at most 1/1000 of the span, at least 0.1 s) are taken as fully
    correlated: the bins are much shorter than ``tau``.
    """
    t = None if t_s is None else np.asarray(t_s, float)
    if t is None or not np.all(np.isfinite(t)) or not math.isfinite(tau_s):
        s = gc.sum(axis=1)
        return np.outer(s, s)
    t0, t1 = float(t.min()), float(t.max())
    width = max((t1 - t0) / 1000.0, 0.1, tau_s / 50.0)
    b = np.floor((t - t0) / width).astype(np.int64)
    nb = int(b.max()) + 1
    gb = np.column_stack([np.bincount(b, gc[k], minlength=nb) for k in range(3)])  # (B, 3)
    used = np.flatnonzero(np.any(gb != 0.0, axis=1))
    gb = gb[used]
    tb = (used + 0.5) * width
    rho = np.exp(-np.abs(tb[:, None] - tb[None, :]) / tau_s)
    return gb.T @ rho @ gb
