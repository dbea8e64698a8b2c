"""Planes split by an occlusion joined again (thesis 12.1.2.1: a plane is one surface).

Sequential RANSAC with connectivity keeps a plane to one connected patch. A facade seen behind a
tree, a car or a pole comes out in pieces: each piece's fit then follows the slowly varying
georeferencing error of its own seconds, and tenths of a degree separate the pieces of one wall.
Two pieces are joined when

- their normals agree within ``angle_deg`` and their closest points are at most ``max_gap_m``
  apart;
- near that closest approach they are one plane: the joint fit of their points within
  ``local_m`` is hardly worse than each piece alone (``rms_factor``): a balcony front 0.2 m
  in front of its facade, or a sidewalk a curb above the road, is not;
- the gap between them is an occlusion, not a hole: of the shots whose ray crosses the plane in
  the corridor between the two pieces, those stopped in front of it (by the occluder) outnumber
  those that went through (to a facade behind the gap between two balconies, or down a side
  street between two buildings); a gap no ray crossed (dropouts, shots without a return) only
  when shorter than ``unseen_m``. This needs each point's viewpoint (the scanner's position at
  the shot); without it only pieces closer than ``touch_m`` are joined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["GapSettings", "attach_free_patches", "merge_across_gaps"]


@dataclass(frozen=True)
class GapSettings:
    """Settings of :func:`merge_across_gaps` (lengths in m).

    Tuned on simulated boulevard seed 51 (300 s); the acceptance check's seeds 41, 43, 45 test.
    """

    max_gap_m: float = 8.0
    angle_deg: float = 2.5
    local_m: float = 2.0
    rms_factor: float = 1.5
    rms_add_m: float = 0.002
    touch_m: float = 0.3
    unseen_m: float = 3.0
    margin_m: float = 0.1
    corridor_m: float = 0.5
    min_rays: int = 5
    max_through_share: float = 0.25
    sample: int = 4000
    patch_rms: float = 3.0
    patch_band_m: float = 0.02
    patch_normal_deg: float = 20.0
    patch_step_m: float = 0.5
    patch_min_points: int = 20
    #: pieces closer than step_gap_m whose local planes meet at a step (their heights at the
    #: closest approach more than step_m and step_sd sds apart) are two surfaces: a facade set
    #: back a few cm from its neighbour's, a sidewalk above the road
    step_gap_m: float = 1.0
    step_m: float = 0.025
    step_sd: float = 4.0
    seed: int = 0


def _svd(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centroid, unit normal and RMS distance of the plane of ``q`` (n >= 3)."""
    c = q.mean(axis=0)
    _, s, vt = np.linalg.svd(q - c, full_matrices=False)
    return c, vt[2], float(s[2] / math.sqrt(q.shape[0]))


def merge_across_gaps(
    xyz_m: np.ndarray,
    labels: np.ndarray,
    viewpoint_m: np.ndarray | None,
    settings: GapSettings | None = None,
) -> tuple[np.ndarray, int]:
    """Labels with the pieces of occluded planes joined (module docstring).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
        Coordinates about a local origin.
    labels : ndarray of shape (N,), int64
        Plane of each point, 0..K-1, or -1.
    viewpoint_m : ndarray of shape (N, 3), m, optional
        The scanner's position at each point's shot, same frame.
    settings : GapSettings, optional

    Returns
    -------
    labels : ndarray of shape (N,), int64
        0..K'-1 (the lowest old label of each group first), -1 kept.
    joined : int
        Pieces joined to another.
    """
    s = settings or GapSettings()
    p = np.asarray(xyz_m, float)
    lab = np.asarray(labels, np.int64)
    k_all = int(lab.max()) + 1 if lab.size else 0
    if k_all < 2:
        return lab.copy(), 0
    rng = np.random.default_rng(s.seed)
    order = np.argsort(lab, kind="stable")
    start = np.searchsorted(lab[order], np.arange(k_all + 1))
    members = [order[start[k] : start[k + 1]] for k in range(k_all)]
    subs, trees, nrm, lo, hi = [], [], [], [], []
    for idx in members:
        sub = idx if idx.size <= s.sample else rng.choice(idx, s.sample, replace=False)
        q = p[sub]
        subs.append(sub)
        trees.append(cKDTree(q) if q.shape[0] >= 3 else None)
        nrm.append(_svd(q)[1] if q.shape[0] >= 3 else np.zeros(3))
        lo.append(q.min(axis=0) if q.size else np.full(3, np.inf))
        hi.append(q.max(axis=0) if q.size else np.full(3, -np.inf))
    n_arr, lo_a, hi_a = np.array(nrm), np.array(lo), np.array(hi)
    cos_a = math.cos(math.radians(s.angle_deg))
    par = np.arange(k_all)

    def find(i: int) -> int:
        while par[i] != i:
            par[i] = par[par[i]]
            i = int(par[i])
        return i

    joined = 0
    for i in range(k_all):
        tree_i = trees[i]
        if tree_i is None:
            continue
        box_gap = np.maximum(lo_a - hi_a[i], 0.0) + np.maximum(lo_a[i] - hi_a, 0.0)
        near = np.flatnonzero(
            (np.linalg.norm(box_gap, axis=1) <= s.max_gap_m) & (np.abs(n_arr @ n_arr[i]) >= cos_a)
        )
        for j in near[near > i]:
            if trees[j] is None or find(i) == find(int(j)):
                continue
            qj = p[subs[j]]
            d, nn = tree_i.query(qj, distance_upper_bound=s.max_gap_m)
            if not np.isfinite(d).any():
                continue
            m = int(np.argmin(d))
            gap = float(d[m])
            pa, pb = p[subs[i][nn[m]]], qj[m]
            la = members[i][np.linalg.norm(p[members[i]] - pa, axis=1) < s.local_m]
            lb = members[j][np.linalg.norm(p[members[j]] - pb, axis=1) < s.local_m]
            if la.size < 10 or lb.size < 10:
                continue
            ra, rb = _svd(p[la])[2], _svd(p[lb])[2]
            c, n, rj = _svd(np.vstack([p[la], p[lb]]))
            if rj > s.rms_factor * max(ra, rb) + s.rms_add_m:
                continue
            if gap <= s.step_gap_m and _step(p[la], p[lb], 0.5 * (pa + pb), n, s):
                continue
            if gap > s.touch_m:
                if viewpoint_m is None:
                    continue
                if not _occluded(p, viewpoint_m, np.r_[la, lb], c, n, pa, pb, s):
                    continue
            par[find(int(j))] = find(i)
            joined += 1
    roots = np.array([find(k) for k in range(k_all)])
    _, new = np.unique(roots, return_inverse=True)
    out = np.where(lab >= 0, new[np.clip(lab, 0, None)], -1).astype(np.int64)
    return out, joined


def _step(qa: np.ndarray, qb: np.ndarray, mid: np.ndarray, n: np.ndarray, s: GapSettings) -> bool:
    """Whether the local planes of ``qa`` and ``qb`` lie at a step where they meet: their
    heights along ``n`` at ``mid`` more than ``step_m`` and ``step_sd`` sds apart (a plane warped
    by the trajectory is continuous where its pieces touch: scanned in the same seconds)."""
    h, var = [], 0.0
    for q in (qa, qb):
        c, nq, rms = _svd(q)
        cos = float(nq @ n)
        if abs(cos) < 0.5:
            return False
        h.append(float(nq @ (c - mid)) / cos)
        var += rms * rms / q.shape[0]
    step = abs(h[0] - h[1])
    return step > s.step_m and step > s.step_sd * math.sqrt(var)


def _occluded(
    p: np.ndarray,
    viewpoint_m: np.ndarray,
    local: np.ndarray,
    c: np.ndarray,
    n: np.ndarray,
    pa: np.ndarray,
    pb: np.ndarray,
    s: GapSettings,
) -> bool:
    """Whether the rays crossing the plane ``(c, n)`` in the corridor from ``pa`` to ``pb`` were
    mostly stopped in front of it (an occlusion) rather than passing through (a hole)."""
    o = viewpoint_m
    if float(np.mean((o[local] - c) @ n)) < 0:
        n = -n  # the scanner's side positive
    a = pa - (pa - c) @ n * n
    b = pb - (pb - c) @ n * n
    ab = b - a
    length = float(np.linalg.norm(ab))
    if length <= 0:
        return True
    e = ab / length
    mid = 0.5 * (a + b)
    # only points that can lie on a ray through the corridor: within the viewpoints' reach
    reach = float(np.max(np.linalg.norm(o[local] - mid, axis=1))) * 3.0 + length
    cand = np.flatnonzero(np.all(np.abs(p - mid) < reach, axis=1))
    sq = (p[cand] - c) @ n
    so = (o[cand] - c) @ n
    front = sq > s.margin_m
    behind = sq < -s.margin_m
    use = (so > s.margin_m) & (front | behind)
    cand, sq, so, front = cand[use], sq[use], so[use], front[use]
    t = so / (so - sq)  # ray o -> q meets the plane at o + t (q - o); t > 1: beyond q
    x = o[cand] + t[:, None] * (p[cand] - o[cand])
    along = (x - a) @ e
    lateral = np.linalg.norm((x - a) - np.outer(along, e), axis=1)
    lo_t = min(s.touch_m, 0.25 * length)
    inside = (along > lo_t) & (along < length - lo_t) & (lateral < s.corridor_m)
    blocked = int((inside & front & (t > 1.0)).sum())
    through = int((inside & ~front).sum())
    if blocked + through < s.min_rays:
        return length <= s.unseen_m  # no ray there (dropouts): a short gap only
    return through <= s.max_through_share * (blocked + through)


def attach_free_patches(
    xyz_m: np.ndarray,
    labels: np.ndarray,
    normal_m: np.ndarray,
    viewpoint_m: np.ndarray | None,
    settings: GapSettings | None = None,
) -> tuple[np.ndarray, int]:
    """Labels with the small patches of a plane beyond an occlusion given to that plane.

    The end of a balcony seen past a tree is a patch of fewer points than a plane needs, on the
    plane but apart from it: RANSAC leaves it out, and the outline stops short of the corner. The
    free points within a plane's band (``patch_rms`` times its RMS, at least ``patch_band_m``)
    whose local normal agrees are grouped (steps of ``patch_step_m``); a group of at least
    ``patch_min_points`` joins the plane when :func:`merge_across_gaps` would join it.

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
    labels : ndarray of shape (N,), int64
        Plane of each point, 0..K-1, or -1.
    normal_m : ndarray of shape (N, 3)
        Local unit normal of each point.
    viewpoint_m : ndarray of shape (N, 3), m, optional
    settings : GapSettings, optional

    Returns
    -------
    labels : ndarray of shape (N,), int64
        The planes 0..K-1 kept, some free points given to them.
    attached : int
        Points given to a plane.
    """
    from mobilemap.model.vegetation import grow_regions

    s = settings or GapSettings()
    p = np.asarray(xyz_m, float)
    lab = np.asarray(labels, np.int64).copy()
    k_all = int(lab.max()) + 1 if lab.size else 0
    if k_all == 0 or viewpoint_m is None:
        return lab, 0
    free = np.flatnonzero(lab < 0)
    if free.size == 0:
        return lab, 0
    claim = np.full(free.size, -1, np.int64)
    best = np.full(free.size, np.inf)
    cos_n = math.cos(math.radians(s.patch_normal_deg))
    for k in range(k_all):
        idx = np.flatnonzero(lab == k)
        if idx.size < 3:
            continue
        c, n, rms = _svd(p[idx])
        lo, hi = p[idx].min(axis=0) - s.max_gap_m, p[idx].max(axis=0) + s.max_gap_m
        inbox = np.all((p[free] >= lo) & (p[free] <= hi), axis=1)
        d = np.full(free.size, np.inf)
        d[inbox] = np.abs((p[free[inbox]] - c) @ n)
        ok = (d < max(s.patch_rms * rms, s.patch_band_m)) & (d < best)
        ok &= np.abs(normal_m[free] @ n) >= cos_n
        claim[ok] = k
        best[ok] = d[ok]
    got = np.flatnonzero(claim >= 0)
    if got.size == 0:
        return lab, 0
    ext = lab.copy()
    nxt = k_all
    temp: dict[int, int] = {}
    for k in np.unique(claim[got]):
        g = got[claim[got] == k]
        reg = grow_regions(p[free[g]], s.patch_step_m)
        cnt = np.bincount(reg)
        for r in np.flatnonzero(cnt >= s.patch_min_points):
            ext[free[g[reg == r]]] = nxt
            temp[nxt] = int(k)
            nxt += 1
    if not temp:
        return lab, 0
    merged, _ = merge_across_gaps(p, ext, viewpoint_m, s)
    attached = 0
    for t, k in temp.items():
        m = ext == t
        if merged[m][0] == merged[lab == k][0]:
            lab[m] = k
            attached += int(m.sum())
    return lab, attached
