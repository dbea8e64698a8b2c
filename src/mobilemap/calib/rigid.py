"""Rigid (optionally similarity) transform between two sets of corresponding 3D points.

The closed form is the thesis' SVD solution (eq. 7.1-7.7, after Lorusso et al. 1995), weighted as
in Umeyama (1991), with the determinant guard against reflections. It is then refined by a
Gauss-Newton least-squares adjustment on the six parameters (a small rotation vector and the
translation, plus the log-scale with ``allow_scale``), which gives what eq. 7.1-7.7 alone cannot
(the thesis notes it): a covariance of the parameters, the a posteriori variance factor and the
residuals of every target.

Model: ``dst_i = s R src_i + t + v_i``. The rotation is perturbed on the left,
``R = exp([dtheta]x) R_hat``, so ``dtheta`` is a small rotation vector expressed in the
destination frame; the parameter vector is ``(dtheta_x, dtheta_y, dtheta_z, t_x, t_y, t_z)``,
followed by ``ln s`` with a scale.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from scipy.spatial.transform import Rotation

from mobilemap import frames
from mobilemap.errors import EstimationError

__all__ = ["RigidFit", "angles2rotvec_jacobian", "fit_rigid_transform"]

Float = NDArray[np.float64]


def angles2rotvec_jacobian(omega_rad: float, phi_rad: float) -> Float:
    """Jacobian of the left rotation vector with respect to (omega, phi, kappa) of eq. 7.5.

    For ``R = Rx(omega) Ry(phi) Rz(kappa)`` perturbed as ``exp([dtheta]x) R``,
    ``dtheta = M (domega, dphi, dkappa)`` with ``M = [e_x, Rx(omega) e_y, Rx(omega) Ry(phi) e_z]``.
    Its inverse maps a rotation-vector covariance to an angle covariance.

    Parameters
    ----------
    omega_rad, phi_rad : float, rad

    Returns
    -------
    M : ndarray of shape (3, 3)
    """
    rx = frames.boresight2dcm(omega_rad, 0.0, 0.0)
    rxy = frames.boresight2dcm(omega_rad, phi_rad, 0.0)
    return np.column_stack([[1.0, 0.0, 0.0], rx[:, 1], rxy[:, 2]])


@dataclass(frozen=True, kw_only=True)
class RigidFit:
    """Result of :func:`fit_rigid_transform`: ``dst = scale * rotation @ src + translation``.

    Attributes
    ----------
    rotation : ndarray of shape (3, 3)
        Proper rotation (det +1) from the source to the destination frame.
    translation : ndarray of shape (3,), m
        Origin of the source frame in the destination frame.
    scale : float
        1.0 unless ``allow_scale``.
    cov_apriori : ndarray of shape (6, 6) or (7, 7)
        ``(J^T P J)^-1`` from the given weights or covariances, parameters
        ``(dtheta (rad, destination frame), t (m)[, ln s])``. Meaningful only when the inputs
        carried their uncertainty (``weighted`` is True); with unit weights it is in m^-2 units.
    cov_aposteriori : ndarray, same shape
        ``sigma0_sq * cov_apriori``.
    sigma0_sq : float
        A posteriori variance factor ``v^T P v / dof``.
    dof : int
        Degrees of freedom ``3N - 6`` (``3N - 7`` with scale).
    chi2_pvalue : float
        Two-sided p-value of ``dof * sigma0_sq`` under chi-square(dof) (a priori weights correct).
    residuals : ndarray of shape (N, 3), m
        ``dst - (s R src + t)`` per target.
    weighted : bool
        Whether weights or covariances were given.
    n_iter : int
        Gauss-Newton iterations run.
    """

    rotation: Float
    translation: Float
    scale: float
    cov_apriori: Float
    cov_aposteriori: Float
    sigma0_sq: float
    dof: int
    chi2_pvalue: float
    residuals: Float
    weighted: bool
    n_iter: int

    @property
    def residual_norm(self) -> Float:
        """3D residual of every target, m, shape (N,)."""
        return np.asarray(np.linalg.norm(self.residuals, axis=1), dtype=np.float64)

    @property
    def rms(self) -> float:
        """RMS of the 3D residuals, m."""
        return float(np.sqrt(np.mean(self.residual_norm**2)))

    @property
    def chi2_statistic(self) -> float:
        """``v^T P v = dof * sigma0_sq``."""
        return self.dof * self.sigma0_sq

    def chi2_passed(self, alpha: float = 0.05) -> bool:
        """Whether the variance factor is compatible with 1 at the two-sided level ``alpha``."""
        return bool(self.chi2_pvalue >= alpha)

    @property
    def rotation_angles_rad(self) -> tuple[float, float, float]:
        """(omega, phi, kappa) of the rotation, ``R = Rx(omega) Ry(phi) Rz(kappa)`` (eq. 7.5)."""
        w, p, k = frames.dcm2boresight(self.rotation)
        return float(w), float(p), float(k)

    def covariance(self, kind: Literal["apriori", "aposteriori"] = "aposteriori") -> Float:
        """The a priori or a posteriori parameter covariance."""
        if kind == "apriori":
            return self.cov_apriori
        if kind == "aposteriori":
            return self.cov_aposteriori
        raise ValueError(f"kind must be 'apriori' or 'aposteriori', got {kind!r}")

    def cov_angles(self, kind: Literal["apriori", "aposteriori"] = "aposteriori") -> Float:
        """Covariance (3, 3), rad^2, of (omega, phi, kappa), propagated from the rotation vector."""
        w, p, _ = self.rotation_angles_rad
        minv = np.linalg.inv(angles2rotvec_jacobian(w, p))
        c = self.covariance(kind)[:3, :3]
        return np.asarray(minv @ c @ minv.T, dtype=np.float64)


def _as_points(a: ArrayLike, name: str) -> Float:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise EstimationError(f"{name}: expected an array of shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise EstimationError(f"{name}: non-finite coordinates at rows {bad.tolist()}")
    return arr


def _as_covs(a: ArrayLike, n: int, name: str) -> Float:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != (n, 3, 3):
        raise EstimationError(f"{name}: expected an array of shape ({n}, 3, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise EstimationError(f"{name}: non-finite covariance values")
    return arr


def _umeyama(
    src: Float, dst: Float, w: Float, allow_scale: bool
) -> tuple[Float, Float, float, float]:
    """Weighted closed form (eq. 7.2-7.4 with weights); returns R, t, s, det(V U^T)."""
    wn = w / w.sum()
    mu_s = wn @ src
    mu_d = wn @ dst
    a = src - mu_s
    b = dst - mu_d
    h = (a * wn[:, None]).T @ b  # eq. 7.2, H = sum w (src - mean)(dst - mean)^T
    u, sv, vt = np.linalg.svd(h)  # eq. 7.3
    v = vt.T
    d = float(np.sign(np.linalg.det(v @ u.T)))
    if d == 0.0:
        d = 1.0
    # Determinant guard: flip the weakest singular direction rather than return a reflection.
    dm = np.diag([1.0, 1.0, d])
    r = v @ dm @ u.T  # eq. 7.4
    s = 1.0
    if allow_scale:
        var_s = float(np.sum(wn * np.sum(a * a, axis=1)))
        s = float(np.sum(sv * np.diag(dm)) / var_s)
    t = mu_d - s * r @ mu_s  # eq. 7.7
    return r, t, s, d


def fit_rigid_transform(
    src_xyz: ArrayLike,
    dst_xyz: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    dst_cov: ArrayLike | None = None,
    src_cov: ArrayLike | None = None,
    allow_scale: bool = False,
    collinear_tol: float = 1e-3,
    check_handedness: bool = True,
    max_iter: int = 20,
) -> RigidFit:
    """Fit ``dst = s R src + t`` to corresponding points by SVD, then Gauss-Newton.

    Parameters
    ----------
    src_xyz : array_like of shape (N, 3), m
        Points in the source frame (e.g. targets in the scanner frame).
    dst_xyz : array_like of shape (N, 3), m
        The same points in the destination frame (e.g. known coordinates, local NED).
    weights : array_like of shape (N,), 1/m^2, optional
        Inverse variance of every coordinate of each point (isotropic). Exclusive with ``dst_cov``.
    dst_cov : array_like of shape (N, 3, 3), m^2, optional
        Covariance of each destination point.
    src_cov : array_like of shape (N, 3, 3), m^2, optional
        Covariance of each source point, rotated into the destination frame and added to the
        destination covariance at every iteration (effective variance).
    allow_scale : bool
        Also estimate a scale factor (similarity transform, 7 parameters).
    collinear_tol : float
        The second singular value of the centred source configuration must exceed
        ``collinear_tol`` times the first, otherwise the rotation about the line is undetermined.
    check_handedness : bool
        When the unconstrained SVD optimum is a reflection and it fits the points much better
        (RMS ratio above 10) than the best proper rotation, the two frames have opposite
        handedness (e.g. ENU coordinates with only two axes swapped): raise instead of returning
        a meaningless rotation. Needs non-coplanar points (with 3 targets it cannot be detected).
    max_iter : int
        Maximum Gauss-Newton iterations.

    Returns
    -------
    RigidFit

    Raises
    ------
    EstimationError
        Fewer than 3 points, mismatched shapes, non-finite values, collinear points, non-positive
        weights, opposite-handed frames, or a singular normal matrix.
    """
    src = _as_points(src_xyz, "src_xyz")
    dst = _as_points(dst_xyz, "dst_xyz")
    if src.shape != dst.shape:
        raise EstimationError(
            f"src_xyz and dst_xyz must have the same shape, got {src.shape} and {dst.shape}"
        )
    n = src.shape[0]
    if n < 3:
        raise EstimationError(f"rigid transform: 3 targets needed, found {n}")
    if weights is not None and dst_cov is not None:
        raise EstimationError("give either weights or dst_cov, not both")
    weighted = weights is not None or dst_cov is not None or src_cov is not None

    # Per-point weight matrices P_i (3x3) before the source covariance is added.
    if dst_cov is not None:
        c_dst = _as_covs(dst_cov, n, "dst_cov")
    else:
        if weights is None:
            w = np.ones(n)
        else:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != (n,):
                raise EstimationError(f"weights: expected shape ({n},), got {w.shape}")
            if not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise EstimationError("weights must be finite and positive")
        c_dst = np.eye(3)[None, :, :] / w[:, None, None]
    c_src = None if src_cov is None else _as_covs(src_cov, n, "src_cov")

    # Collinearity: singular values of the centred configuration, relative to the spread.
    for name, pts in (("src_xyz", src), ("dst_xyz", dst)):
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if sv[0] == 0.0 or sv[1] < collinear_tol * sv[0]:
            raise EstimationError(
                f"rigid transform: {name} targets are collinear or coincident (singular values "
                f"{np.array2string(sv, precision=4)} m; the second must exceed "
                f"{collinear_tol:g} x the first): the rotation about their line is undetermined"
            )

    # Closed form with scalar weights (the mean inverse variance of each point).
    c0 = c_dst if c_src is None else c_dst + c_src
    w0 = 3.0 / np.trace(c0, axis1=1, axis2=2)
    r, t, s, det_sign = _umeyama(src, dst, w0, allow_scale)
    if check_handedness and det_sign < 0:
        u_r, u_t, u_s = _reflection_fit(src, dst, w0, allow_scale)
        rms_ref = float(np.sqrt(np.mean(np.sum((dst - (u_s * src @ u_r.T + u_t)) ** 2, axis=1))))
        rms_rot = float(np.sqrt(np.mean(np.sum((dst - (s * src @ r.T + t)) ** 2, axis=1))))
        if rms_rot > 10.0 * rms_ref + 1e-12 * float(np.ptp(dst)):
            raise EstimationError(
                "rigid transform: the source and destination frames have opposite handedness "
                f"(a reflection fits with RMS {rms_ref:.4g} m, the best rotation with "
                f"{rms_rot:.4g} m). Typical cause: ENU coordinates used as NED with only the "
                "axes swapped or only Up negated; convert with calib.boresight.enu2ned"
            )

    npar = 7 if allow_scale else 6

    def linearise(r: Float, t: Float, s: float) -> tuple[Float, Float, Float, Float]:
        """Residuals v, weight matrices P, normal matrix and right-hand side at (r, t, s)."""
        c = c_dst if c_src is None else c_dst + s * s * (r @ c_src @ r.T)
        try:
            p_all = np.linalg.inv(c)
        except np.linalg.LinAlgError as exc:
            raise EstimationError("rigid transform: a point covariance is singular") from exc
        model = s * src @ r.T  # s R src_i
        v = dst - (model + t)
        # Jacobian of the model: d/dtheta = -[s R src]x, d/dt = I, d/dlns = s R src.
        jac = np.zeros((n, 3, npar))
        jac[:, :, :3] = -frames.skew(model)
        jac[:, :, 3:6] = np.eye(3)
        if allow_scale:
            jac[:, :, 6] = model
        jtp = np.einsum("nki,nkl->nil", jac, p_all)
        normal = np.einsum("nil,nlj->ij", jtp, jac)
        rhs = np.einsum("nil,nl->i", jtp, v)
        return v, np.asarray(p_all, dtype=np.float64), normal, rhs

    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        _, _, normal, rhs = linearise(r, t, s)
        try:
            dx = np.linalg.solve(normal, rhs)
        except np.linalg.LinAlgError as exc:
            raise EstimationError("rigid transform: singular normal matrix") from exc
        r = Rotation.from_rotvec(dx[:3]).as_matrix() @ r
        t = t + dx[3:6]
        if allow_scale:
            s = s * float(np.exp(dx[6]))
        if np.max(np.abs(dx[:3])) < 1e-12 and np.max(np.abs(dx[3:6])) < 1e-10 * (
            1.0 + float(np.max(np.abs(t)))
        ):
            break
    # Residuals and normal matrix at the final estimate.
    v, p_all, normal, _ = linearise(r, t, s)
    cond = np.linalg.cond(normal)
    if not np.isfinite(cond) or cond > 1e14:
        raise EstimationError(f"rigid transform: ill-conditioned normal matrix (cond {cond:.3g})")
    cov_apriori = np.linalg.inv(normal)
    cov_apriori = 0.5 * (cov_apriori + cov_apriori.T)
    dof = 3 * n - npar
    vtpv = float(np.einsum("ni,nij,nj->", v, p_all, v))
    sigma0_sq = vtpv / dof
    cdf = float(stats.chi2.cdf(vtpv, dof))
    pvalue = 2.0 * min(cdf, 1.0 - cdf)
    return RigidFit(
        rotation=r,
        translation=t,
        scale=s,
        cov_apriori=cov_apriori,
        cov_aposteriori=sigma0_sq * cov_apriori,
        sigma0_sq=sigma0_sq,
        dof=dof,
        chi2_pvalue=pvalue,
        residuals=v,
        weighted=weighted,
        n_iter=n_iter,
    )


def _reflection_fit(
    src: Float, dst: Float, w: Float, allow_scale: bool
) -> tuple[Float, Float, float]:
    """Best orthogonal fit without the determinant guard (may be a reflection)."""
    wn = w / w.sum()
    mu_s, mu_d = wn @ src, wn @ dst
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd((a * wn[:, None]).T @ b)
    q = vt.T @ u.T
    s = float(np.sum(sv) / np.sum(wn * np.sum(a * a, axis=1))) if allow_scale else 1.0
    return q, mu_d - s * q @ mu_s, s
