"""Strip bundle adjustment with the trajectory as priors (thesis 11.6, eq. 11.10-11.23).

Unknowns: every photo's projection centre and attitude (left small rotations), every tie point's
object coordinates and the free interior parameters (those with an sd > 0 in ``camera.toml``).
Observations: the tie points' image coordinates (collinearity, eq. 11.10; sd ``sigma_px``), the
direct exterior orientations with the trajectory's covariance (eq. 11.11, 11.20), the laser
coordinates of the tie points (11.5) and the laboratory interior orientation, each weighted by
its covariance. Gauss-Newton on the normal equations with the points eliminated (Schur
complement: the reduced system has 6 unknowns per photo), then:

- the image sd is re-estimated from the image residuals (a variance component; the a priori
  ``sigma_px`` only starts it), so that sigma0 (eq. 11.22) tests the weights of the priors;
- blunders: iteratively reweighted (Huber) while converging, then data snooping: image
  observations whose normalised residual exceeds ``reject_sigma`` and laser observations beyond
  the same limit are removed and the adjustment repeated; every removal is listed;
- posterior covariance of the orientations (eq. 11.23): the inverse of the reduced normal
  matrix, scaled by sigma0^2 when sigma0 > 1 (never made smaller than the priors allow).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse, stats

from mobilemap.errors import EstimationError
from mobilemap.photo.collinearity import pixel2image, project, project_jacobian
from mobilemap.records import CameraInterior

__all__ = ["BundleInput", "BundleResult", "adjust_strip", "error_correlation"]


@dataclass(frozen=True, eq=False)
class BundleInput:
    """What the adjustment needs (object frame: a local NED, m).

    Attributes
    ----------
    cam : CameraInterior
    centre, r_c_o : (K, 3), (K, 3, 3) the direct orientations (priors and starting values).
    cov6 : (K, 6, 6) their covariance (centre; left attitude error).
    obs_photo, obs_point : (N,) int, obs_px : (N, 2) pixel (col, row) of the tie points.
    n_points : int
    xyz0 : (M, 3) starting coordinates of the points (NaN: none).
    laser_xyz, laser_sd : (M, 3), (M,) laser observations (NaN: none).
    """

    cam: CameraInterior
    centre: np.ndarray
    r_c_o: np.ndarray
    cov6: np.ndarray
    obs_photo: np.ndarray
    obs_point: np.ndarray
    obs_px: np.ndarray
    n_points: int
    xyz0: np.ndarray
    laser_xyz: np.ndarray
    laser_sd: np.ndarray
    t_s: np.ndarray | None = None
    corr_time_s: float = 0.0
    corr_fraction: float | tuple[float, ...] = 0.0

    @property
    def prior_cov(self) -> np.ndarray:
        """(6K, 6K) covariance of the priors: ``cov6`` on the diagonal and ``C_ij = S_i rho_ij
        S_j^T`` between photos (``S`` the Cholesky factors, ``rho`` :func:`error_correlation`):
        the trajectory's errors are slow."""
        k = len(self.centre)
        t = np.zeros(k) if self.t_s is None else np.asarray(self.t_s, float)
        rho = error_correlation(t[:, None] - t[None, :], self.corr_time_s, self.corr_fraction)
        if self.t_s is None:
            rho = np.broadcast_to(np.eye(k)[:, :, None], (k, k, 6))
        sq = np.linalg.cholesky(self.cov6 + 1e-18 * np.eye(6))
        return np.einsum("iab,ijb,jcb->iajc", sq, rho, sq).reshape(6 * k, 6 * k)


@dataclass(eq=False)
class BundleResult:
    """Adjusted orientations and the adjustment's statistics."""

    centre: np.ndarray
    r_c_o: np.ndarray
    cov6: np.ndarray
    cov_full: np.ndarray  # (6K, 6K) of all the orientations
    adjusted: np.ndarray  # (K,) bool: the photo has image observations
    io_params: np.ndarray
    io_sd: np.ndarray
    xyz: np.ndarray
    sigma0: float
    dof: int
    chi2: float
    chi2_p: float
    sigma_px: float
    n_obs: int
    n_points: int
    n_laser: int
    iterations: int
    residual_px: np.ndarray  # (N, 2) per observation (NaN: rejected)
    kept: np.ndarray  # (N,) bool
    rejected: list[str] = field(default_factory=list)
    laser_rejected: int = 0


def error_correlation(
    dt_s: np.ndarray, tau_s: float, fraction: float | tuple[float, ...]
) -> np.ndarray:
    """Correlation of the trajectory's errors ``dt_s`` apart, shape ``dt_s.shape + (6,)``: per
    component (the whitened position, then attitude), a part constant over the strip
    (``fraction``, a scalar or 6 values) and a first-order Gauss-Markov part of correlation time
    ``tau_s``, ``rho = fraction + (1 - fraction) exp(-|dt| / tau)`` (``tau_s <= 0``: white)."""
    dt = np.abs(np.asarray(dt_s, float))
    gm = np.exp(-dt / tau_s) if tau_s > 0 else (dt == 0).astype(float)
    f = np.broadcast_to(np.asarray(fraction, float), (6,))
    return np.asarray(f + (1.0 - f) * gm[..., None])


def _rotvec(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(r).as_rotvec())


def _expm(v: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_rotvec(v).as_matrix())


def _solve(
    inp: BundleInput,
    centre: np.ndarray,
    r_c_o: np.ndarray,
    io: np.ndarray,
    xyz: np.ndarray,
    obs: np.ndarray,
    laser: np.ndarray,
    sigma_mm: float,
    huber: float | None,
    max_iter: int = 15,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, float]]:
    """Gauss-Newton from the given state with observations ``obs`` (bool mask) and laser
    observations ``laser`` (bool mask of points); returns the state, the covariance of the
    reduced unknowns and the weighted sums."""
    cam = inp.cam
    k_ph = len(centre)
    io_sd = np.asarray(cam.sd, float)
    free = np.flatnonzero(io_sd > 0)
    n_e = 6 * k_ph + len(free)
    io0 = cam.params
    w_prior = np.linalg.inv(inp.prior_cov)
    w_eo = w_prior
    xy_obs = pixel2image(cam, inp.obs_px[:, 0], inp.obs_px[:, 1])
    ph, pt = inp.obs_photo[obs], inp.obs_point[obs]
    m = len(xyz)
    info: dict[str, float] = {}
    s_inv = np.zeros((n_e, n_e))
    for it in range(max_iter):
        pred, _ = project(io, centre[ph], r_c_o[ph], xyz[pt])
        v = xy_obs[obs] - pred  # mm
        jc, ja, jx, jio = project_jacobian(io, centre[ph], r_c_o[ph], xyz[pt])
        wgt = np.full(len(v), 1.0 / sigma_mm**2)
        if huber is not None:
            nr = np.linalg.norm(v, axis=1) / sigma_mm
            wgt *= np.minimum(1.0, huber / np.maximum(nr, 1e-12))
        n_rows = len(v)
        w2 = np.repeat(wgt, 2)
        r2 = np.arange(2 * n_rows)
        # Jacobians as sparse matrices: reduced unknowns (photos, interior) and points
        cols_e = np.concatenate(
            [
                6 * ph[:, None] + np.arange(6)[None, :],
                6 * k_ph + np.arange(len(free))[None, :].repeat(n_rows, 0),
            ],
            axis=1,
        )
        vals_e = np.concatenate([jc, ja, jio[:, :, free]], axis=2)  # (n, 2, 6 + nf)
        je = sparse.csr_matrix(
            (
                vals_e.reshape(-1),
                (np.repeat(r2, cols_e.shape[1]), np.repeat(cols_e, 2, axis=0).reshape(-1)),
            ),
            shape=(2 * n_rows, n_e),
        )
        cols_x = 3 * pt[:, None] + np.arange(3)[None, :]
        jxs = sparse.csr_matrix(
            (jx.reshape(-1), (np.repeat(r2, 3), np.repeat(cols_x, 2, axis=0).reshape(-1))),
            shape=(2 * n_rows, 3 * m),
        )
        wje = je.multiply(w2[:, None]).tocsr()
        a = (je.T @ wje).toarray()
        g_e = wje.T @ v.reshape(-1)
        # priors of the orientations (a full information matrix: neighbours correlated)
        e_all = np.column_stack(
            [centre - inp.centre, _rotvec(r_c_o @ np.transpose(inp.r_c_o, (0, 2, 1)))]
        )
        a[: 6 * k_ph, : 6 * k_ph] += w_prior
        g_e[: 6 * k_ph] -= w_prior @ e_all.reshape(-1)
        for c, f in enumerate(free):
            a[6 * k_ph + c, 6 * k_ph + c] += 1.0 / io_sd[f] ** 2
            g_e[6 * k_ph + c] -= (io[f] - io0[f]) / io_sd[f] ** 2
        # point blocks
        d = np.zeros((m, 3, 3))
        g_x = np.zeros((m, 3))
        np.add.at(d, pt, np.einsum("nri,n,nrj->nij", jx, wgt, jx))
        np.add.at(g_x, pt, np.einsum("nri,n,nr->ni", jx, wgt, v))
        w_l = np.where(laser, 1.0 / np.where(laser, inp.laser_sd, 1.0) ** 2, 0.0)
        d += w_l[:, None, None] * np.eye(3)
        dl = np.where(laser[:, None], inp.laser_xyz - xyz, 0.0)
        g_x += w_l[:, None] * dl
        b = (wje.T @ jxs).toarray().reshape(n_e, m, 3).transpose(1, 0, 2)  # (m, n_e, 3)
        d_inv = np.linalg.inv(d + 1e-12 * np.eye(3))
        bd = np.einsum("mei,mij->mej", b, d_inv)
        s = a - bd.transpose(1, 0, 2).reshape(n_e, -1) @ b.transpose(1, 0, 2).reshape(n_e, -1).T
        rhs = g_e - np.einsum("mej,mj->e", bd, g_x)
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            raise EstimationError("strip adjustment: singular normal matrix") from None
        de = s_inv @ rhs
        dx = np.einsum("mij,mj->mi", d_inv, g_x - np.einsum("mej,e->mj", b, de))
        centre = centre + de[: 6 * k_ph].reshape(k_ph, 6)[:, :3]
        r_c_o = _expm(de[: 6 * k_ph].reshape(k_ph, 6)[:, 3:]) @ r_c_o
        io = io.copy()
        io[free] += de[6 * k_ph :]
        xyz = xyz + dx
        step = float(np.max(np.abs(de[: 6 * k_ph].reshape(k_ph, 6)[:, 3:]))) if k_ph else 0.0
        info["iterations"] = it + 1
        if step < 1e-8 and float(np.max(np.abs(dx))) < 1e-5:
            break
    # weighted sums at the solution
    pred, _ = project(io, centre[ph], r_c_o[ph], xyz[pt])
    v = xy_obs[obs] - pred
    info["vwv_img"] = float(np.sum(v * v) / sigma_mm**2)
    e_all = np.column_stack(
        [centre - inp.centre, _rotvec(r_c_o @ np.transpose(inp.r_c_o, (0, 2, 1)))]
    )
    info["vwv_eo"] = float(e_all.reshape(-1) @ w_eo @ e_all.reshape(-1))
    dl = np.where(laser[:, None], inp.laser_xyz - xyz, 0.0)
    w_l = np.where(laser, 1.0 / np.where(laser, inp.laser_sd, 1.0) ** 2, 0.0)
    info["vwv_laser"] = float(np.sum(w_l[:, None] * dl**2))
    info["vwv_io"] = float(np.sum(((io - io0)[free] / io_sd[free]) ** 2))
    return centre, r_c_o, io, xyz, s_inv, info


def adjust_strip(
    inp: BundleInput,
    *,
    sigma_px: float = 0.5,
    reject_sigma: float = 4.0,
    huber_sigma: float = 2.0,
    max_rounds: int = 4,
) -> BundleResult:
    """Adjust the strip (see the module docstring).

    Raises
    ------
    EstimationError
        No tie point seen twice, or a singular system.
    """
    cam = inp.cam
    k_ph = len(inp.centre)
    pix = cam.pixel_mm
    good_pt = np.isfinite(inp.xyz0[:, 0])
    obs = good_pt[inp.obs_point].copy()
    laser = np.isfinite(inp.laser_xyz[:, 0]) & np.isfinite(inp.laser_sd) & (inp.laser_sd > 0)
    rejected: list[str] = []
    laser_rej = 0
    sigma_mm = sigma_px * pix
    xy_obs = pixel2image(cam, inp.obs_px[:, 0], inp.obs_px[:, 1])
    centre, r_c_o, io, xyz = inp.centre.copy(), inp.r_c_o.copy(), cam.params.copy(), inp.xyz0.copy()
    xyz[~good_pt] = 0.0
    info: dict[str, float] = {}
    s_inv = np.zeros((0, 0))
    iters = 0
    for rnd in range(max_rounds + 2):
        # points seen at least twice
        cnt = np.bincount(inp.obs_point[obs], minlength=inp.n_points)
        obs &= cnt[inp.obs_point] >= 2
        if not obs.any():
            raise EstimationError("strip adjustment: no tie point seen in two photos (no overlap)")
        use_l = laser & (cnt >= 2)
        robust = huber_sigma if rnd < max_rounds else None
        centre, r_c_o, io, xyz, s_inv, info = _solve(
            inp,
            inp.centre.copy() if rnd == 0 else centre,
            r_c_o,
            io,
            xyz,
            obs,
            use_l,
            sigma_mm,
            robust,
        )
        iters += int(info["iterations"])
        pred, _ = project(io, centre[inp.obs_photo], r_c_o[inp.obs_photo], xyz[inp.obs_point])
        res = xy_obs - pred
        nr = np.linalg.norm(res, axis=1) / sigma_mm
        # the image sd from the image residuals (redundancy: two per observation, three per point)
        n_pts = int((np.bincount(inp.obs_point[obs], minlength=inp.n_points) >= 2).sum())
        inl = obs & (nr < reject_sigma)
        red = max(2 * int(inl.sum()) - 3 * n_pts, 1)
        s_new = float(np.sqrt(np.sum(res[inl] ** 2) / red))
        bad = obs & (nr > reject_sigma)
        lres = np.linalg.norm(np.where(use_l[:, None], inp.laser_xyz - xyz, 0.0), axis=1)
        lbad = use_l & (lres / np.where(use_l, inp.laser_sd, 1.0) > reject_sigma)
        sigma_mm = s_new if rnd < max_rounds else sigma_mm
        if rnd >= max_rounds:
            break
        for i in np.flatnonzero(bad):
            rejected.append(
                f"tie point {int(inp.obs_point[i])} in photo {int(inp.obs_photo[i])}:"
                f" residual {nr[i] * sigma_mm / pix:.2f} px"
            )
        obs &= ~bad
        laser &= ~lbad
        laser_rej += int(lbad.sum())
        if rnd >= 1 and not bad.any() and not lbad.any():
            # converged robustly: the final, unweighted solution next
            rnd_final = True
        else:
            rnd_final = False
        if rnd_final:
            centre, r_c_o, io, xyz, s_inv, info = _solve(
                inp, centre, r_c_o, io, xyz, obs, laser & (cnt >= 2), sigma_mm, None
            )
            iters += int(info["iterations"])
            break
    cnt = np.bincount(inp.obs_point[obs], minlength=inp.n_points)
    use_l = laser & (cnt >= 2)
    free = np.flatnonzero(np.asarray(cam.sd) > 0)
    n_pts = int((cnt >= 2).sum())
    n_e = 2 * int(obs.sum()) + 6 * k_ph + 3 * int(use_l.sum()) + len(free)
    n_u = 6 * k_ph + 3 * n_pts + len(free)
    dof = n_e - n_u
    vwv = info["vwv_img"] + info["vwv_eo"] + info["vwv_laser"] + info["vwv_io"]
    sigma0 = float(np.sqrt(vwv / max(dof, 1)))
    scale = max(sigma0, 1.0) ** 2
    cov6 = np.zeros((k_ph, 6, 6))
    for k in range(k_ph):
        cov6[k] = scale * s_inv[6 * k : 6 * k + 6, 6 * k : 6 * k + 6]
    io_sd = np.zeros(5)
    io_sd[free] = np.sqrt(np.diag(s_inv)[6 * k_ph :] * scale)
    pred, _ = project(io, centre[inp.obs_photo], r_c_o[inp.obs_photo], xyz[inp.obs_point])
    res_px = (xy_obs - pred) / pix
    res_px[~obs] = np.nan
    adjusted = np.bincount(inp.obs_photo[obs], minlength=k_ph) > 0
    return BundleResult(
        centre=centre,
        r_c_o=r_c_o,
        cov6=cov6,
        cov_full=scale * s_inv[: 6 * k_ph, : 6 * k_ph],
        adjusted=adjusted,
        io_params=io,
        io_sd=io_sd,
        xyz=np.where((cnt >= 2)[:, None], xyz, np.nan),
        sigma0=sigma0,
        dof=dof,
        chi2=vwv,
        chi2_p=float(stats.chi2.sf(vwv, max(dof, 1))),
        sigma_px=sigma_mm / pix,
        n_obs=int(obs.sum()),
        n_points=n_pts,
        n_laser=int(use_l.sum()),
        iterations=iters,
        residual_px=res_px,
        kept=obs,
        rejected=rejected,
        laser_rejected=laser_rej,
    )
