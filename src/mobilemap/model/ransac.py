"""Sequential weighted adaptive RANSAC with connectivity (thesis 12.1.2.1).

Each round draws candidate planes through seed points (a free point with a planar neighbourhood
and the normal of that neighbourhood, see :mod:`.normals`), scores them by *weighted support*
(the sum of the weights ``1 / sigma_0`` of eq. 12.2 over their inliers, on a seeded sample of the
free points) and keeps the best. A point is an inlier of a plane when its distance is under its
own threshold ``clip(kappa * sigma_n, min_threshold_m, max_threshold)`` -- ``sigma_n`` its
propagated sd along the candidate normal, ``max_threshold`` a share of the local horizontal
resolution (the thesis sets the threshold to that resolution) -- and its local normal agrees
with the plane's. The inliers are cut to their largest connected patch (an 8-connected grid in the
plane, cells of a few profile spacings): a plane is one connected surface, not every coplanar
point of the street. The plane is refitted by weighted least squares (:mod:`.plane_fit`), its
inliers re-selected, and removed before the next round. Rounds stop after ``max_misses`` rounds in
a row without a plane.

Finally every point of the cloud goes to the nearest plane whose threshold it meets over that
plane's (slightly dilated) patch, edge points included, and each plane is refitted on its points.
The hot loops (scoring candidates, selecting inliers) are numba kernels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numba
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mobilemap.model.normals import LocalShape
from mobilemap.model.plane_fit import fit_weighted_plane, sigma_along
from mobilemap.model.resolution import local_resolution

__all__ = ["RansacSettings", "Segmentation", "segment_planes"]


@dataclass(frozen=True)
class RansacSettings:
    """Settings of :func:`segment_planes` (lengths in m)."""

    kappa: float = 1.0
    min_threshold_m: float = 0.02
    max_threshold_resolution: float = 1.0
    max_threshold_floor_m: float = 0.08
    max_threshold_cap_m: float = 0.1
    #: neighbouring patch cells whose median distances to the plane differ by more than step_m
    #: and step_sd sds are not connected (a curb, a facade set back from its neighbour's)
    step_m: float = 0.015
    step_sd: float = 4.0
    normal_tolerance_deg: float = 20.0
    seed_planarity: float = 0.2
    candidates: int = 64
    sample: int = 40_000
    min_points: int = 200
    min_area_m2: float = 0.5
    max_planes: int = 400
    max_misses: int = 15
    merge_angle_deg: float = 2.0
    merge_rms: float = 3.0
    merge_min_m: float = 0.06
    #: two touching planes whose points meet at a step (medians along the normal apart by this
    #: or by merge_step_sd of its sd) are two surfaces: a facade set back 5 cm from its
    #: neighbour's, a sidewalk a curb above the road
    merge_step_m: float = 0.025
    merge_wide_deg: float = 6.0
    merge_joint_rms: float = 1.25
    merge_step_sd: float = 4.0
    edge_rms: float = 2.5
    tries: int = 10
    refit_sample: int = 150_000
    max_refits: int = 8
    patch_cell_resolution: float = 3.0
    min_patch_cell_m: float = 0.3
    #: the second pass (0: none): threshold kappa * sigma within [min_threshold_m, relaxed_cap_m],
    #: normals within relaxed_normal_deg (tuned on simulated boulevard seed 51; 41, 43, 45 test)
    relaxed_cap_m: float = 0.3
    relaxed_kappa: float = 1.0
    relaxed_normal_deg: float = 40.0
    #: least points of a plane of the second pass: a balcony's slab seen from below at 20-45 m
    #: gives 250-300 returns, a third of them with a local normal off by over 40 deg
    relaxed_min_points: int = 100
    seed: int = 0


@dataclass(frozen=True)
class Segmentation:
    """Planes found in a cloud.

    Attributes
    ----------
    labels : ndarray of shape (N,), int64
        Plane of each point, 0..K-1, or -1.
    normals, offsets_m : ndarray of shape (K, 3), (K,)
        ``normal . x = offset`` in the local frame of the points given.
    thresholds_m : ndarray of shape (K,)
        Median inlier threshold of each plane.
    rounds : int
        RANSAC rounds run.
    """

    labels: np.ndarray
    normals: np.ndarray
    offsets_m: np.ndarray
    thresholds_m: np.ndarray
    rounds: int


# serial kernels: numba's parallel pool cost 40 ms a call on the shared 2-core machine, 30 times
# the work of selecting 250,000 points (benchmarks/bench_model.py)
@numba.njit(cache=True, inline="always")
def _fits(p, cov, nrm, i, n0, n1, n2, d, kappa, tmin, tmax, cosmin, has_cov):  # noqa: ANN001
    """Point ``i`` within its threshold of the plane ``n . x = d``, its normal agreeing.

    The threshold is ``kappa`` times the point's sigma along the normal, clipped to
    ``[tmin, tmax]`` (``tmax`` alone without covariance); ``cosmin`` 0 ignores the normals.
    """
    dist = abs(p[i, 0] * n0 + p[i, 1] * n1 + p[i, 2] * n2 - d)
    if dist > tmax:
        return False
    if has_cov:
        var = (
            cov[i, 0] * n0 * n0
            + cov[i, 1] * n1 * n1
            + cov[i, 2] * n2 * n2
            + 2.0 * (cov[i, 3] * n0 * n1 + cov[i, 4] * n0 * n2 + cov[i, 5] * n1 * n2)
        )
        tau = min(max(kappa * math.sqrt(max(var, 0.0)), tmin), tmax)
        if dist > tau:
            return False
    return not (cosmin > 0.0 and abs(nrm[i, 0] * n0 + nrm[i, 1] * n1 + nrm[i, 2] * n2) < cosmin)


@numba.njit(cache=True)
def _score(p, cov, w, nrm, idx, cn, cd, kappa, tmin, tmax, cosmin, has_cov):  # noqa: ANN001
    """Weighted support of each candidate over the points ``idx``."""
    nc = cn.shape[0]
    out = np.zeros(nc)
    for c in range(nc):
        n0, n1, n2, d = cn[c, 0], cn[c, 1], cn[c, 2], cd[c]
        s = 0.0
        for ii in range(idx.size):
            i = idx[ii]
            if _fits(p, cov, nrm, i, n0, n1, n2, d, kappa, tmin, tmax, cosmin, has_cov):
                s += w[i]
        out[c] = s
    return out


@numba.njit(cache=True)
def _inliers(p, cov, nrm, idx, n, d, kappa, tmin, tmax, cosmin, has_cov):  # noqa: ANN001
    """(len(idx),) bool: the points of ``idx`` within their threshold, normal agreeing."""
    out = np.zeros(idx.size, dtype=np.bool_)
    n0, n1, n2 = n[0], n[1], n[2]
    for ii in range(idx.size):
        out[ii] = _fits(p, cov, nrm, idx[ii], n0, n1, n2, d, kappa, tmin, tmax, cosmin, has_cov)
    return out


def _plane_axes(n: np.ndarray) -> np.ndarray:
    """(2, 3) unit axes completing ``n`` (any in-plane pair)."""
    a = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return np.vstack([e1, np.cross(n, e1)])


def _cells(uv: np.ndarray, cell: float) -> np.ndarray:
    ij = np.floor(uv / cell).astype(np.int64) + (1 << 30)
    return (ij[:, 0] << 32) | ij[:, 1]


def _largest_patch(
    uv: np.ndarray,
    cell: float,
    r: np.ndarray | None = None,
    step_m: float = np.inf,
    step_sd: float = 4.0,
) -> tuple[np.ndarray, int]:
    """Points of the largest 8-connected patch of occupied cells, and its cell count.

    With ``r`` (the points' signed distances to the plane), neighbouring cells whose median
    distances differ by more than ``step_m`` and ``step_sd`` sds of that difference are not
    connected: a step (a curb between a sidewalk and the road, a facade set back a few cm from
    its neighbour's) parts two parallel surfaces that a thick threshold would join. Medians, not
    means; a cell astride a step (the spread of two levels: twice the plane's and over 2 cm)
    connects to nothing, nor do cells of few points (under 0.3 times the median count): these
    join a neighbour's patch afterwards, bridging none.
    """
    keys = _cells(uv, cell)
    uniq, inv = np.unique(keys, return_inverse=True)
    nc = uniq.size
    if nc <= 1:
        return np.ones(uv.shape[0], bool), nc
    cnt = np.bincount(inv, minlength=nc).astype(float)
    med = np.zeros(nc)
    sd2 = np.zeros(nc)
    if r is not None and math.isfinite(step_m):
        o = np.lexsort((r, inv))
        start = np.r_[0, np.cumsum(cnt.astype(np.int64))[:-1]]
        med = r[o[start + (cnt.astype(np.int64) // 2)]]
        dev = np.abs(r - med[inv])
        sd_all = 1.2533 * float(np.mean(dev))
        sd_c = np.maximum(1.2533 * np.bincount(inv, dev, minlength=nc) / cnt, sd_all)
        sd2 = (1.25 * sd_c) ** 2 / cnt  # variance of each cell's median
        # a cell astride the step (two levels, its median anywhere between) has the spread of
        # both: it connects to nothing
        astride = (cnt >= 6) & (sd_c > max(2.0 * sd_all, 0.02))
        sd2[astride] = -np.inf
    # cells of few points (a patch's border, partial cells) cannot tell a step: they bridge
    # nothing and join the patch of a neighbour afterwards
    strong = cnt >= max(2.0, 0.3 * float(np.median(cnt))) if math.isfinite(step_m) else cnt > 0
    rows, cols, weak_i, weak_j = [], [], [], []
    for a, b in ((1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1)):
        k2 = uniq + (a << 32) + b
        pos = np.clip(np.searchsorted(uniq, k2), 0, nc - 1)
        hit = uniq[pos] == k2
        i, j = np.flatnonzero(hit), pos[hit]
        both = strong[i] & strong[j]
        weak_i.append(i[~strong[i] & strong[j]])
        weak_j.append(j[~strong[i] & strong[j]])
        i, j = i[both], j[both]
        jump = np.abs(med[i] - med[j])
        with np.errstate(invalid="ignore"):
            ok = (jump <= step_m) | (jump <= step_sd * np.sqrt(sd2[i] + sd2[j]))
        ok &= np.isfinite(sd2[i]) & np.isfinite(sd2[j])
        rows.append(i[ok])
        cols.append(j[ok])
    ri, ci = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(ri.size), (ri, ci)), shape=(nc, nc))
    _, lab = connected_components(g, directed=False)
    wi, wj = np.concatenate(weak_i), np.concatenate(weak_j)
    lab[wi] = lab[wj]  # a weak cell joins (one of) its strong neighbours' patch
    counts = np.bincount(lab[inv], minlength=int(lab.max()) + 1)
    best = int(np.argmax(counts))
    return lab[inv] == best, int((lab == best).sum())


def _dilated(keys: np.ndarray) -> np.ndarray:
    """Cell keys of the patch and its 8 neighbours, sorted unique."""
    i, j = keys >> 32, keys & 0xFFFFFFFF
    out = [((i + a) << 32) | (j + b) for a in (-1, 0, 1) for b in (-1, 0, 1)]
    return np.unique(np.concatenate(out))


def segment_planes(
    xyz_m: np.ndarray,
    cov6_m2: np.ndarray | None,
    shape: LocalShape,
    resolution_m: float,
    settings: RansacSettings | None = None,
    column_id: np.ndarray | None = None,
) -> Segmentation:
    """Planes of a cloud (module docstring).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
        Coordinates about a local origin.
    cov6_m2 : ndarray of shape (N, 6), optional
        Per-point covariance; None: every point has the largest threshold and weight 1.
    shape : LocalShape
        Local normals and planarity of the points.
    resolution_m : float
        Horizontal resolution of the cloud (distance between profiles): the first thresholds.
    settings : RansacSettings, optional
    column_id : ndarray of shape (N,), optional
        Profiles: each plane's own resolution (its threshold and patch cell) from its points.
    """
    s = settings or RansacSettings()
    p = np.ascontiguousarray(xyz_m, dtype=np.float64)
    n_all = p.shape[0]
    has_cov = cov6_m2 is not None
    cov = np.ascontiguousarray(cov6_m2 if has_cov else np.zeros((1, 6)), dtype=np.float64)
    if has_cov:
        w = 1.0 / np.sqrt(np.maximum(cov[:, :3].sum(axis=1), 1e-12))  # w0 of eq. 12.2
        w = w / np.median(w)
    else:
        w = np.ones(n_all)
    nrm = np.ascontiguousarray(shape.normal, dtype=np.float64)
    res0 = resolution_m if math.isfinite(resolution_m) and resolution_m > 0 else 0.2
    tmin = s.min_threshold_m
    cosmin = math.cos(math.radians(s.normal_tolerance_deg))
    rng = np.random.default_rng(s.seed)
    free = np.ones(n_all, bool)
    # the refits run on a fixed seeded sample of the cloud; the last pass on every free point
    in_sub = np.zeros(n_all, bool)
    in_sub[rng.choice(n_all, min(n_all, s.refit_sample), replace=False)] = True
    planes: list[_Found] = []
    # a failed candidate retires the seeds of its 1 m block (the same blob would win again)
    from mobilemap.model.normals import voxel_keys

    block, _ = voxel_keys(p, 1.0)
    border = np.argsort(block, kind="stable")
    bstart = np.searchsorted(block[border], np.arange(int(block.max()) + 2))
    rounds = 0
    # a second pass with the thresholds of noisy surfaces (a balcony's slab seen from below at
    # 25 m: 10-16 cm RMS about its plane in the cloud, over the first pass' cap), once every
    # surface the first pass allows is out: the road and the sidewalk no longer compete
    passes = [(s, cosmin)]
    if s.relaxed_cap_m > s.max_threshold_cap_m:
        s2 = replace(
            s,
            max_threshold_cap_m=s.relaxed_cap_m,
            max_threshold_floor_m=s.relaxed_cap_m,
            kappa=s.relaxed_kappa,
            min_points=min(s.relaxed_min_points, s.min_points),
        )
        passes.append((s2, math.cos(math.radians(s.relaxed_normal_deg))))
    for sp, cos_p in passes:
        seedable = (shape.planarity >= s.seed_planarity) & free
        misses = 0
        while len(planes) < s.max_planes and misses < s.max_misses:
            rounds += 1
            fidx = np.flatnonzero(free)
            pool = fidx[seedable[fidx]]
            if pool.size < s.min_points:
                break
            seeds = rng.choice(pool, min(s.candidates, pool.size), replace=False)
            cn = np.ascontiguousarray(nrm[seeds])
            cd = np.einsum("ij,ij->i", p[seeds], cn)
            tmax = _tmax(sp, res0)
            samp = fidx if fidx.size <= s.sample else rng.choice(fidx, s.sample, replace=False)
            score = _score(p, cov, w, nrm, samp, cn, cd, sp.kappa, tmin, tmax, cos_p, has_cov)
            got = None
            for best in np.argsort(-score)[: s.tries]:
                if not seedable[seeds[best]]:
                    continue  # retired by a failure of this round
                found = _grow(p, cov if has_cov else None, nrm, fidx, in_sub, cn[best],
                              float(cd[best]), sp, res0, cos_p, column_id)  # fmt: skip
                if (
                    found is not None
                    and found.inliers.size >= sp.min_points
                    and (found.area_m2 >= s.min_area_m2)
                ):
                    got = replace(found, min_points=sp.min_points)
                    break
                b_ = block[seeds[best]]
                seedable[border[bstart[b_] : bstart[b_ + 1]]] = False
                if found is not None:
                    seedable[found.inliers] = False
            if got is None:
                misses += 1
                continue
            misses = 0
            free[got.inliers] = False
            planes.append(got)
    planes = _merge(p, cov if has_cov else None, planes, s)
    return _assign(p, cov if has_cov else None, nrm, planes, s, tmin, cosmin, rounds)


def _merge(
    p: np.ndarray, cov: np.ndarray | None, planes: list[_Found], s: RansacSettings
) -> list[_Found]:
    """Merge planes that are one surface (a warped facade found in pieces): patches that touch
    without a step where they meet (:func:`_junction_step`), and either normals within
    ``merge_angle_deg`` and each centroid within ``merge_rms`` RMS of the other plane, or normals
    within ``merge_wide_deg``, a junction with enough points to show no step, and a joint fit
    hardly worse than the worse piece's (``merge_joint_rms``): a narrow slab's pieces, whose
    normals the noise and the trajectory tilt several degrees apart."""
    cos_m = math.cos(math.radians(s.merge_angle_deg))
    cos_w = math.cos(math.radians(s.merge_wide_deg))
    out = list(planes)
    changed = True
    while changed:
        changed = False
        cen = [p[f.inliers].mean(axis=0) for f in out]
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                a, b = out[i], out[j]
                cos_ab = abs(float(a.normal @ b.normal))
                if cos_ab < cos_w:
                    continue
                wide = cos_ab < cos_m
                # offsets within a few RMS: a parallel surface a curb's height away stays apart
                rms = max(a.rms_m, b.rms_m, s.min_threshold_m / 2)
                tol = min(max(s.merge_rms * rms, s.merge_min_m), a.tmax, b.tmax)
                if not wide and (
                    abs(float(a.normal @ cen[j]) - a.offset) > tol
                    or abs(float(b.normal @ cen[i]) - b.offset) > tol
                ):
                    continue
                near_b = _in_patch(p, b.inliers, a)
                if not near_b.any():
                    continue
                step = _junction_step(p, a, b, near_b, s)
                if step or (wide and step is None):
                    continue
                idx = np.concatenate([a.inliers, b.inliers])
                try:
                    f = fit_weighted_plane(p[idx], None if cov is None else cov[idx])
                except Exception:  # noqa: BLE001 - cannot be: two planes' points
                    continue
                if wide and f.rms_m > s.merge_joint_rms * max(a.rms_m, b.rms_m) + 0.002:
                    continue
                n, d = f.normal, float(f.normal @ f.centre_m)
                cell = max(a.cell, b.cell)
                patch = _dilated(np.unique(_cells(p[idx] @ _plane_axes(n).T, cell)))
                least = min(a.min_points or s.min_points, b.min_points or s.min_points)
                out[i] = _Found(n, d, patch, cell, max(a.tmax, b.tmax), idx,
                                a.area_m2 + b.area_m2, f.rms_m, least)  # fmt: skip
                del out[j]
                changed = True
                break
            if changed:
                break
    return out


def _in_patch(p: np.ndarray, idx: np.ndarray, f: _Found) -> np.ndarray:
    """(len(idx),) bool: the points ``idx`` whose cell in ``f``'s plane is in its (dilated)
    patch."""
    keys = _cells(p[idx] @ _plane_axes(f.normal).T, f.cell)
    pos = np.clip(np.searchsorted(f.patch, keys), 0, f.patch.size - 1)
    return np.asarray(f.patch[pos] == keys)


def _junction_step(
    p: np.ndarray, a: _Found, b: _Found, near_b: np.ndarray, s: RansacSettings
) -> bool | None:
    """Whether the points of ``a`` and ``b`` where they meet (each one's points within a cell of
    the other's patch) lie at a step along ``a``'s normal: their medians more than
    ``merge_step_m`` apart and ``merge_step_sd`` sds of that difference. A plane warped by the
    trajectory is continuous where its pieces meet (scanned in the same seconds); a facade set
    back from its neighbour, or a sidewalk above the road, is not. Too few points to tell: None."""
    ib = b.inliers[near_b]
    ia = a.inliers[_in_patch(p, a.inliers, b)]
    if ia.size < 10 or ib.size < 10:
        return None
    ra, rb = p[ia] @ a.normal - a.offset, p[ib] @ a.normal - a.offset
    ma, mb = float(np.median(ra)), float(np.median(rb))
    # sd of a median: 1.25 sd / sqrt(n), the sd from the median absolute deviation
    sa = 1.4826 * float(np.median(np.abs(ra - ma)))
    sb = 1.4826 * float(np.median(np.abs(rb - mb)))
    sd = 1.25 * math.sqrt(sa * sa / ia.size + sb * sb / ib.size)
    step = abs(mb - ma)
    return step > s.merge_step_m and step > s.merge_step_sd * sd


def _tmax(s: RansacSettings, res: float) -> float:
    """Largest inlier threshold: a share of the resolution, within the floor and the cap (under
    a curb's height: the sidewalk and the road stay apart)."""
    t = max(s.max_threshold_resolution * res, s.max_threshold_floor_m, s.min_threshold_m)
    return min(t, max(s.max_threshold_cap_m, s.min_threshold_m))


@dataclass(frozen=True)
class _Found:
    normal: np.ndarray
    offset: float
    patch: np.ndarray  # dilated cell keys
    cell: float
    tmax: float
    inliers: np.ndarray
    area_m2: float
    rms_m: float = 0.0
    min_points: int = 0  # least points it keeps after the final assignment (its pass')


def _select(
    p: np.ndarray,
    cov: np.ndarray | None,
    nrm: np.ndarray,
    idx: np.ndarray,
    n: np.ndarray,
    d: float,
    s: RansacSettings,
    res: float,
    cosmin: float,
    column_id: np.ndarray | None,
    full: bool = False,
) -> tuple[np.ndarray, int, float, float]:
    """Inliers of ``idx`` cut to their largest patch, the patch's cell count, the cell and the
    largest threshold. The patch cell follows the spacing of the selected points themselves (a
    sparse sample, a far roof, a gable seen at a grazing angle)."""
    c = np.zeros((1, 6)) if cov is None else cov
    tmax = _tmax(s, res)
    sel = idx[_inliers(p, c, nrm, idx, n, d, s.kappa, s.min_threshold_m, tmax, cosmin,
                       cov is not None)]  # fmt: skip
    if sel.size < 3:
        return sel, 0, s.min_patch_cell_m, tmax
    spacing = res
    if column_id is not None:
        r = local_resolution(p[sel], column_id[sel], max_points=2000).horizontal_m
        if math.isfinite(r) and r > 0:
            spacing = max(r, res)
    cell = max(s.patch_cell_resolution * spacing, s.min_patch_cell_m)
    # the step test on the full cloud only: the sample's sparse cells are too noisy for it
    step = s.step_m if full else math.inf
    keep, ncell = _largest_patch(p[sel] @ _plane_axes(n).T, cell, p[sel] @ n - d, step, s.step_sd)
    return sel[keep], ncell, cell, tmax


def _grow(
    p: np.ndarray,
    cov: np.ndarray | None,
    nrm: np.ndarray,
    fidx: np.ndarray,
    in_sub: np.ndarray,
    n: np.ndarray,
    d: float,
    s: RansacSettings,
    res0: float,
    cosmin: float,
    column_id: np.ndarray | None,
) -> _Found | None:
    """Refit a candidate to convergence on the sample, then on every free point (twice: the
    second pass with the plane's own resolution); None when it gathers too few points."""
    sub = fidx[in_sub[fidx]]
    frac = max(sub.size / max(fidx.size, 1), 1e-3)
    need_sub = max(3, int(s.min_points * frac))
    res = res0
    last_size = -1
    for _ in range(s.max_refits):
        new, ncell, cell, tmax = _select(p, cov, nrm, sub, n, d, s, res, cosmin, None)
        if new.size < need_sub:
            return None
        try:
            f = fit_weighted_plane(p[new], None if cov is None else cov[new])
        except Exception:  # noqa: BLE001 - a degenerate patch (a line): no plane
            return None
        n, d = f.normal, float(f.normal @ f.centre_m)
        if new.size == last_size:
            break
        last_size = new.size
    for k in range(2):
        new, ncell, cell, tmax = _select(p, cov, nrm, fidx, n, d, s, res, cosmin, column_id, True)
        if new.size < s.min_points:
            return _Found(n, d, np.zeros(0, np.int64), cell, tmax, new, 0.0)
        try:
            f = fit_weighted_plane(p[new], None if cov is None else cov[new])
        except Exception:  # noqa: BLE001
            return None
        n, d = f.normal, float(f.normal @ f.centre_m)
        if k == 0 and column_id is not None:
            r = local_resolution(p[new], column_id[new], max_points=3000).horizontal_m
            if math.isfinite(r) and r > 0:
                res = r
    keys = np.unique(_cells(p[new] @ _plane_axes(n).T, cell))
    return _Found(n, d, _dilated(keys), cell, tmax, new, ncell * cell * cell, f.rms_m)


def _local_surface(p: np.ndarray, f: _Found) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plane's points' mean residual over each 3x3 block of its patch cells: (sorted cell
    keys, sum of residuals, count), the local surface of a plane warped by the trajectory."""
    r = p[f.inliers] @ f.normal - f.offset
    keys = _cells(p[f.inliers] @ _plane_axes(f.normal).T, f.cell)
    uniq, inv = np.unique(keys, return_inverse=True)
    return uniq, np.bincount(inv, r), np.bincount(inv).astype(float)


def _local_dist(
    p: np.ndarray, idx: np.ndarray, f: _Found, surf: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> np.ndarray:
    """Distance of the points ``idx`` to the plane's local surface (its mean residual over the
    3x3 cells about each point, the plane itself where none): the foot of a facade shifted a few
    cm by the trajectory is nearer the facade there than the slab above it, though not its plane.
    """
    uniq, rsum, cnt = surf
    r = p[idx] @ f.normal - f.offset
    if uniq.size == 0 or idx.size == 0:
        return np.abs(r)
    keys = _cells(p[idx] @ _plane_axes(f.normal).T, f.cell)
    s_r = np.zeros(idx.size)
    s_n = np.zeros(idx.size)
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            k2 = keys + (a << 32) + b
            pos = np.clip(np.searchsorted(uniq, k2), 0, uniq.size - 1)
            hit = uniq[pos] == k2
            s_r[hit] += rsum[pos[hit]]
            s_n[hit] += cnt[pos[hit]]
    off = np.where(s_n > 0, s_r / np.maximum(s_n, 1.0), 0.0)
    return np.abs(r - off)


def _assign(
    p: np.ndarray,
    cov: np.ndarray | None,
    nrm: np.ndarray,
    planes: list[_Found],
    s: RansacSettings,
    tmin: float,
    cosmin: float,
    rounds: int,
) -> Segmentation:
    """Every point to the nearest plane it is an inlier of, the inliers of the extraction kept
    unless a nearer plane takes them. Edge points (whose local normal disagrees) join when within
    ``edge_rms`` times the plane's RMS: an edge, not the band of the next surface."""
    n_all = p.shape[0]
    owner = np.full(n_all, -1, np.int64)
    best = np.full(n_all, np.inf)
    # whether the owner's normal agrees with the point's local one: an edge point (a mixed local
    # normal) goes to the nearest plane, but never away from a plane whose normal it shares (the
    # foot of a facade is nearer the wall than the warped road's plane, yet it is road)
    shared = np.zeros(n_all, bool)
    surfs = [_local_surface(p, f) for f in planes]
    for k, f in enumerate(planes):
        owner[f.inliers] = k
        best[f.inliers] = _local_dist(p, f.inliers, f, surfs[k])
        shared[f.inliers] = np.abs(nrm[f.inliers] @ f.normal) >= cosmin
    thr = np.zeros(len(planes))
    for k, f in enumerate(planes):
        n, d, patch, tmax = f.normal, f.offset, f.patch, f.tmax
        dist = np.abs(p @ n - d)
        cand = np.flatnonzero((dist < tmax) & (owner != k))
        if cov is not None and cand.size:
            tau = np.clip(s.kappa * sigma_along(cov[cand], n), tmin, tmax)
            thr[k] = float(np.median(tau)) if tau.size else tmax
            cand = cand[dist[cand] < tau]
        else:
            thr[k] = tmax
        if cand.size == 0:
            continue
        agree = np.abs(nrm[cand] @ n) >= cosmin
        loc = _local_dist(p, cand, f, surfs[k])
        edge = loc < max(s.edge_rms * f.rms_m, tmin)
        take = (agree | edge) & (
            (agree & ~shared[cand]) | ((agree == shared[cand]) & (loc < best[cand]))
        )
        cand, agree, loc = cand[take], agree[take], loc[take]
        keys = _cells(p[cand] @ _plane_axes(n).T, f.cell)
        pos = np.clip(np.searchsorted(patch, keys), 0, patch.size - 1)
        inside = patch[pos] == keys
        cand, agree, loc = cand[inside], agree[inside], loc[inside]
        owner[cand] = k
        best[cand] = loc
        shared[cand] = agree
    normals: list[np.ndarray] = []
    offsets: list[float] = []
    keep_thr: list[float] = []
    labels = np.full(n_all, -1, np.int64)
    for k in range(len(planes)):
        idx = np.flatnonzero(owner == k)
        if idx.size < (planes[k].min_points or s.min_points):
            continue
        labels[idx] = len(normals)
        normals.append(planes[k].normal)
        offsets.append(planes[k].offset)
        keep_thr.append(thr[k])
    return Segmentation(
        labels=labels,
        normals=np.array(normals).reshape(-1, 3),
        offsets_m=np.array(offsets),
        thresholds_m=np.array(keep_thr),
        rounds=rounds,
    )
