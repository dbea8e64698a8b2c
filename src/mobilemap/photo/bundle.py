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
from scipy import stats

from mobilemap.errors import EstimationError
from mobilemap.photo.bundle_solve import gauss_newton, range_residuals
from mobilemap.photo.collinearity import pixel2image, project
from mobilemap.photo.laser_seed import triangulate
from mobilemap.records import CameraInterior

__all__ = ["BundleInput", "BundleResult", "adjust_strip"]


@dataclass(frozen=True, eq=False)
class BundleInput:
    """What the adjustment needs (object frame: a local NED, m).

    Attributes
    ----------
    cam : CameraInterior
    centre, r_c_o : (K, 3), (K, 3, 3) the direct orientations (priors and starting values).
    prior_cov : (6K, 6K) their covariance (per photo: centre; left attitude error), the
        correlations between photos included (:mod:`mobilemap.photo.priors`).
    obs_photo, obs_point : (N,) int, obs_px : (N, 2) pixel (col, row) of the tie points.
    n_points : int
    xyz0 : (M, 3) starting coordinates of the points (NaN: none).
    laser_xyz, laser_sd : (M, 3), (M,) laser observations (NaN: none).
    range_photo, range_m, range_sd : (M,) laser ranges: the distance of point ``j`` from the
        centre of photo ``range_photo[j]`` (-1: none), its sd (m); None: none.
    """

    cam: CameraInterior
    centre: np.ndarray
    r_c_o: np.ndarray
    prior_cov: np.ndarray
    obs_photo: np.ndarray
    obs_point: np.ndarray
    obs_px: np.ndarray
    n_points: int
    xyz0: np.ndarray
    laser_xyz: np.ndarray
    laser_sd: np.ndarray
    range_photo: np.ndarray | None = None
    range_m: np.ndarray | None = None
    range_sd: np.ndarray | None = None

    def range_mask(self) -> np.ndarray:
        """(M,) bool: the points with a laser range."""
        if self.range_photo is None or self.range_m is None or self.range_sd is None:
            return np.zeros(self.n_points, bool)
        sd = np.asarray(self.range_sd, float)
        return (np.asarray(self.range_photo) >= 0) & np.isfinite(self.range_m) & (sd > 0)

    @property
    def cov6(self) -> np.ndarray:
        """(K, 6, 6) each prior's own covariance."""
        k = len(self.centre)
        full = self.prior_cov.reshape(k, 6, k, 6)
        return np.asarray(full[np.arange(k), :, np.arange(k), :])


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
    n_ranges: int = 0
    ranges_rejected: int = 0
    warnings: list[str] = field(default_factory=list)


def adjust_strip(
    inp: BundleInput,
    *,
    sigma_px: float = 0.5,
    reject_sigma: float = 4.0,
    huber_sigma: float = 2.0,
    max_rounds: int = 6,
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
    ranges = inp.range_mask()
    rng_rej = 0
    rejected: list[str] = []
    notes: list[str] = []
    laser_rej = 0
    sigma_mm = sigma_px * pix
    xy_obs = pixel2image(cam, inp.obs_px[:, 0], inp.obs_px[:, 1])
    centre, r_c_o, io, xyz = inp.centre.copy(), inp.r_c_o.copy(), cam.params.copy(), inp.xyz0.copy()
    xyz[~good_pt] = 0.0
    info: dict[str, float] = {}
    s_inv = np.zeros((0, 0))
    iters = 0
    # rejection limits coming down to reject_sigma: a blunder of hundreds of pixels drags the
    # orientations, and the good observations' residuals with them, until it is gone
    limits = [max(reject_sigma, 64.0 / 2.0**r) for r in range(max_rounds)]
    limits += [reject_sigma] * max_rounds  # until nothing is left to reject
    rnd = 0
    while True:
        # points seen at least twice
        cnt = np.bincount(inp.obs_point[obs], minlength=inp.n_points)
        obs &= cnt[inp.obs_point] >= 2
        if not obs.any():
            raise EstimationError("strip adjustment: no tie point seen in two photos (no overlap)")
        use_l = laser & (cnt >= 2)
        use_r = ranges & (cnt >= 2)
        final = rnd >= len(limits)
        # the robust rounds need not converge fully: the next one starts where they stop
        centre, r_c_o, io, xyz, s_inv, info = gauss_newton(
            inp, centre, r_c_o, io, xyz, obs, use_l, sigma_mm, None if final else huber_sigma,
            max_iter=15 if final else 6, damping=1e-9 if final else 1e-6, ranges=use_r,
        )  # fmt: skip
        iters += int(info["iterations"])
        if final:
            break
        pred, front = project(io, centre[inp.obs_photo], r_c_o[inp.obs_photo], xyz[inp.obs_point])
        # a point a blunder threw behind a camera or far off: intersected again from its rays
        lost = obs & (~front | ~np.isfinite(pred).all(axis=1) | (np.abs(pred).max(axis=1) > 1e3))
        if lost.any():
            again = np.isin(inp.obs_point, inp.obs_point[lost]) & obs
            x2 = triangulate(
                cam, centre, r_c_o, inp.obs_photo[again], inp.obs_point[again],
                inp.obs_px[again], inp.n_points,
            )  # fmt: skip
            fix = np.isfinite(x2[:, 0])
            xyz[fix] = x2[fix]
            pred, _ = project(io, centre[inp.obs_photo], r_c_o[inp.obs_photo], xyz[inp.obs_point])
        res = xy_obs - pred
        n_pts = int((cnt >= 2).sum())
        red = max(2 * int(obs.sum()) - 3 * n_pts, 1)
        # the image sd: robust (median) while blunders remain, then from the kept residuals
        # (redundancy: two per observation, three per point)
        med = 1.4826 * float(np.median(np.abs(res[obs])))
        sigma_mm = med * np.sqrt(2 * int(obs.sum()) / red)
        nr = np.linalg.norm(res, axis=1) / sigma_mm
        bad = obs & (nr > limits[rnd])
        # the worst observation of each point only: a blunder drags its point, and with it the
        # point's good observations
        worst = np.zeros(inp.n_points)
        np.maximum.at(worst, inp.obs_point[bad], nr[bad])
        bad &= nr >= worst[inp.obs_point]
        lres = np.linalg.norm(np.where(use_l[:, None], inp.laser_xyz - xyz, 0.0), axis=1)
        lbad = use_l & (lres / np.where(use_l, inp.laser_sd, 1.0) > limits[rnd])
        rbad = use_r & (np.abs(range_residuals(inp, centre, xyz, use_r)) > limits[rnd])
        for i in np.flatnonzero(bad):
            rejected.append(
                f"tie point {int(inp.obs_point[i])} in photo {int(inp.obs_photo[i])}:"
                f" residual {nr[i] * sigma_mm / pix:.2f} px"
            )
        obs &= ~bad
        laser &= ~lbad
        laser_rej += int(lbad.sum())
        ranges &= ~rbad
        rng_rej += int(rbad.sum())
        if limits[rnd] <= reject_sigma and not bad.any() and not lbad.any() and not rbad.any():
            rnd = len(limits)  # nothing left to reject: the final, unweighted solution
        else:
            rnd += 1
        if rnd >= len(limits):
            if bad.any() or lbad.any() or rbad.any():
                notes.append(f"blunders still found after {len(limits)} rounds")
            keep = obs & (cnt[inp.obs_point] >= 2)
            sigma_mm = float(np.sqrt(np.sum(res[keep] ** 2) / red))
    cnt = np.bincount(inp.obs_point[obs], minlength=inp.n_points)
    use_l = laser & (cnt >= 2)
    use_r = ranges & (cnt >= 2)
    free = np.flatnonzero(np.asarray(cam.sd) > 0)
    n_pts = int((cnt >= 2).sum())
    n_e = 2 * int(obs.sum()) + 6 * k_ph + 3 * int(use_l.sum()) + int(use_r.sum()) + len(free)
    n_u = 6 * k_ph + 3 * n_pts + len(free)
    dof = n_e - n_u
    vwv = info["vwv_img"] + info["vwv_eo"] + info["vwv_laser"] + info["vwv_range"] + info["vwv_io"]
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
        n_ranges=int(use_r.sum()),
        ranges_rejected=rng_rej,
        warnings=notes,
    )
