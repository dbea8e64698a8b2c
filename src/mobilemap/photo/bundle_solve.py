"""The normal equations of the strip adjustment (thesis eq. 11.12-11.19), one Gauss-Newton run.

The tie points are eliminated block by block (Schur complement): the reduced system has 6
unknowns per photo plus the free interior parameters, whatever the number of points. The
priors of the orientations enter as a full information matrix (neighbours correlated).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse
from scipy.spatial.transform import Rotation

from mobilemap.errors import EstimationError
from mobilemap.photo.collinearity import pixel2image, project, project_jacobian

if TYPE_CHECKING:
    from mobilemap.photo.bundle import BundleInput

__all__ = ["attitude_difference", "gauss_newton", "range_residuals"]


def attitude_difference(r: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """(K, 3) left small rotations ``d`` with ``r = exp([d]x) r0``."""
    return np.asarray(Rotation.from_matrix(r @ np.transpose(r0, (0, 2, 1))).as_rotvec())


def range_residuals(
    inp: BundleInput, centre: np.ndarray, xyz: np.ndarray, use: np.ndarray
) -> np.ndarray:
    """(M,) normalised residuals of the laser ranges ``use`` (observed minus computed over the
    sd; 0 elsewhere)."""
    out = np.zeros(len(xyz))
    j = np.flatnonzero(use)
    if j.size and inp.range_photo is not None and inp.range_m is not None:
        k = np.asarray(inp.range_photo)[j]
        rho = np.linalg.norm(xyz[j] - centre[k], axis=1)
        out[j] = (np.asarray(inp.range_m)[j] - rho) / np.asarray(inp.range_sd)[j]
    return out


def _expm(v: np.ndarray) -> np.ndarray:
    return np.asarray(Rotation.from_rotvec(v).as_matrix())


def gauss_newton(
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
    damping: float = 1e-9,
    ranges: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, float]]:
    """Gauss-Newton from the given state with image observations ``obs`` (bool mask, image sd
    ``sigma_mm``, Huber weights beyond ``huber`` sds when given) and laser observations
    ``laser`` (bool mask of points) and laser ranges ``ranges`` (bool mask of points: the
    distance from the centre of photo ``inp.range_photo``); at most ``max_iter`` iterations;
    ``damping`` (relative to each point block's trace) keeps the blocks of badly intersected
    points invertible.

    Returns
    -------
    centre, r_c_o, io, xyz : the adjusted state.
    s_inv : (6K + F, 6K + F) the inverse of the reduced normal matrix (orientations, then the
        free interior parameters).
    info : the weighted sums of squares (``vwv_img``, ``vwv_eo``, ``vwv_laser``, ``vwv_io``) and
        ``iterations``.

    Raises
    ------
    EstimationError
        A singular normal matrix.
    """
    cam = inp.cam
    k_ph = len(centre)
    io_sd = np.asarray(cam.sd, float)
    free = np.flatnonzero(io_sd > 0)
    n_e = 6 * k_ph + len(free)
    io0 = cam.params
    w_prior = np.linalg.inv(inp.prior_cov)
    xy_obs = pixel2image(cam, inp.obs_px[:, 0], inp.obs_px[:, 1])
    ph, pt = inp.obs_photo[obs], inp.obs_point[obs]
    m = len(xyz)
    rj = np.flatnonzero(ranges) if ranges is not None else np.zeros(0, int)
    rk = np.asarray(inp.range_photo)[rj] if rj.size else np.zeros(0, int)
    r_obs = np.asarray(inp.range_m)[rj] if rj.size else np.zeros(0)
    r_w = 1.0 / np.asarray(inp.range_sd)[rj] ** 2 if rj.size else np.zeros(0)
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
        e_all = np.column_stack([centre - inp.centre, attitude_difference(r_c_o, inp.r_c_o)])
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
        if rj.size:
            # laser ranges: rho = |X_j - C_k|, d rho / d X_j = n, d rho / d C_k = -n
            kk = rk[:, None] * 6 + np.arange(3)[None, :]
            dv = xyz[rj] - centre[rk]
            rho = np.linalg.norm(dv, axis=1)
            nn = dv / rho[:, None]
            vr = r_obs - rho
            nnt = np.einsum("ni,nj->nij", nn, nn) * r_w[:, None, None]
            d[rj] += nnt
            g_x[rj] += (r_w * vr)[:, None] * nn
            np.add.at(a, (kk[:, :, None], kk[:, None, :]), nnt)
            np.add.at(g_e, kk, -(r_w * vr)[:, None] * nn)
            b[rj[:, None], kk, :] -= nnt
        # a point whose rays nearly agree (or a blunder's point thrown far off) has a nearly
        # singular block: held by a relative damping, never a singular inverse
        tr3 = np.trace(d, axis1=1, axis2=2)
        d_inv = np.linalg.inv(d + (damping * tr3 + 1e-12)[:, None, None] * np.eye(3))
        bd = np.einsum("mei,mij->mej", b, d_inv)
        s = a - bd.transpose(1, 0, 2).reshape(n_e, -1) @ b.transpose(1, 0, 2).reshape(n_e, -1).T
        rhs = g_e - np.einsum("mej,mj->e", bd, g_x)
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            raise EstimationError("strip adjustment: singular normal matrix") from None
        de = s_inv @ rhs
        dx = np.einsum("mij,mj->mi", d_inv, g_x - np.einsum("mej,e->mj", b, de))
        if not (np.isfinite(de).all() and np.isfinite(dx).all()):
            raise EstimationError("strip adjustment: the iterations diverged (non-finite step)")
        # steps of the orientations limited to 1 deg and 0.5 m: a blunder's point far off must
        # not throw the strip away before it is rejected
        d6 = de[: 6 * k_ph].reshape(k_ph, 6)
        big = max(
            np.abs(d6[:, 3:]).max(initial=0.0) / 0.0175,
            np.abs(d6[:, :3]).max(initial=0.0) / 0.5,
            1.0,
        )
        de, dx = de / big, dx / big
        centre = centre + de[: 6 * k_ph].reshape(k_ph, 6)[:, :3]
        r_c_o = _expm(de[: 6 * k_ph].reshape(k_ph, 6)[:, 3:]) @ r_c_o
        io = io.copy()
        io[free] += de[6 * k_ph :]
        xyz = xyz + dx
        de6 = de[: 6 * k_ph].reshape(k_ph, 6)
        info["iterations"] = it + 1
        # converged when the orientations stop moving (1e-7 rad, 0.01 mm: far below their sds);
        # the points follow them
        if k_ph == 0 or (np.max(np.abs(de6[:, 3:])) < 1e-7 and np.max(np.abs(de6[:, :3])) < 1e-5):
            break
    # weighted sums at the solution
    pred, _ = project(io, centre[ph], r_c_o[ph], xyz[pt])
    v = xy_obs[obs] - pred
    info["vwv_img"] = float(np.sum(v * v) / sigma_mm**2)
    e_all = np.column_stack([centre - inp.centre, attitude_difference(r_c_o, inp.r_c_o)])
    info["vwv_eo"] = float(e_all.reshape(-1) @ w_prior @ e_all.reshape(-1))
    dl = np.where(laser[:, None], inp.laser_xyz - xyz, 0.0)
    w_l = np.where(laser, 1.0 / np.where(laser, inp.laser_sd, 1.0) ** 2, 0.0)
    info["vwv_laser"] = float(np.sum(w_l[:, None] * dl**2))
    info["vwv_range"] = (
        float(np.sum(range_residuals(inp, centre, xyz, np.asarray(ranges)) ** 2))
        if rj.size
        else 0.0
    )
    info["vwv_io"] = float(np.sum(((io - io0)[free] / io_sd[free]) ** 2))
    return centre, r_c_o, io, xyz, s_inv, info
