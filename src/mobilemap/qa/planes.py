"""Planes and lines of two clouds, matched (thesis 10.1.3 tables 10.1-10.2, 10.2 table 10.3).

Each cloud is segmented into planes by a sequential, locally sampled RANSAC: candidate planes
through three nearby points of a seeded sample, the one with most inliers kept, its inliers
restricted to their largest connected patch (a 2D grid in the plane) and refitted by weighted
least squares (thesis eq. 12.1-12.2, with inverse-variance weights where the thesis writes
1/sigma), then removed before the next one. A plane's final fit uses every point of the full
cloud within the inlier distance over the patch. Planes of the two clouds are paired when their
normals and offsets agree and their patches overlap; the differences are the angle between the
normals and the offset along the reference normal. Lines are the intersections of pairs of
matched planes that meet along points of both (facade and ground, facade and gable, eaves).

This is the simple segmentation of the assessment; the thesis' adaptive RANSAC (12.1.2.1)
belongs to the modelling stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from mobilemap.errors import EstimationError

__all__ = [
    "Line",
    "Plane",
    "PlaneMatch",
    "LineMatch",
    "fit_plane",
    "segment_planes",
    "match_planes",
    "match_lines",
    "planes_block",
]


@dataclass(frozen=True)
class Plane:
    """One plane: ``normal . (x - centre_m) = 0``.

    Attributes
    ----------
    normal : ndarray of shape (3,)
        Unit normal, upward for non-vertical planes, towards ``viewpoint`` for vertical ones.
    centre_m : ndarray of shape (3,), m
        Weighted centroid of the inliers (eq. 12.1).
    sd_m : float
        sigma_3d of table 10.1: ``sqrt(sum(delta^2) / (n - 1))``, delta the point-plane distance.
    n : int
        Inliers of the final fit.
    sd_offset_m, sd_angle_rad : float
        Noise-only sds of the offset and of the normal's direction (from the residuals and the
        spread of the inliers; errors shared by neighbouring points are not in them).
    axes : ndarray of shape (2, 3)
        Unit in-plane axes (largest spread first).
    extent_m : ndarray of shape (2, 2), m
        Min and max of the inliers along ``axes`` about ``centre_m``.
    patch : ndarray of int64
        Keys of the occupied cells of the patch grid (see :func:`_cell_keys`), sorted.
    cell_m : float
        Patch grid cell.
    inliers : ndarray of int64
        Indices of the inliers in the points given.
    """

    normal: np.ndarray
    centre_m: np.ndarray
    sd_m: float
    n: int
    sd_offset_m: float
    sd_angle_rad: float
    axes: np.ndarray
    extent_m: np.ndarray
    patch: np.ndarray
    cell_m: float
    inliers: np.ndarray

    def distance(self, xyz_m: np.ndarray) -> np.ndarray:
        """(N,) signed distances of points to the plane, m."""
        return (np.asarray(xyz_m, float) - self.centre_m) @ self.normal

    def in_patch(self, xyz_m: np.ndarray) -> np.ndarray:
        """(N,) bool: the point projects onto an occupied cell of the patch."""
        uv = (np.asarray(xyz_m, float) - self.centre_m) @ self.axes.T
        if self.patch.size == 0:
            return np.zeros(uv.shape[0], bool)
        k = _cell_keys(uv, self.cell_m)
        pos = np.clip(np.searchsorted(self.patch, k), 0, self.patch.size - 1)
        return np.asarray(self.patch[pos] == k)

    def to_dict(self) -> dict[str, Any]:
        """JSON fields (degrees at the edge)."""
        size = self.extent_m[:, 1] - self.extent_m[:, 0]
        return {
            "normal": self.normal.tolist(),
            "centre_m": self.centre_m.tolist(),
            "n": self.n,
            "sd_m": self.sd_m,
            "sd_offset_m": self.sd_offset_m,
            "sd_angle_deg": math.degrees(self.sd_angle_rad),
            "size_m": size.tolist(),
            "tilt_deg": _tilt_deg(self.normal),
        }


@dataclass(frozen=True)
class PlaneMatch:
    """An assessed plane paired with a reference plane.

    ``offset_m``: signed distance from the reference plane to the assessed plane's centroid
    along the reference normal; ``angle_deg``: between the normals; ``tilt_deg``: difference of
    the normals' elevations (assessed minus reference, the angle with the horizontal plane of
    table 10.2); ``azimuth_deg``: difference of their azimuths (None for near-horizontal planes).
    """

    assessed: int
    reference: int
    angle_deg: float
    tilt_deg: float
    azimuth_deg: float | None
    offset_m: float
    sd_offset_m: float
    overlap: float


@dataclass(frozen=True)
class Line:
    """Intersection of two planes, over the stretch where both have points.

    ``point_m`` is the middle of that stretch, ``direction`` a unit vector (east first, else
    north, else up positive), ``length_m`` the stretch.
    """

    point_m: np.ndarray
    direction: np.ndarray
    length_m: float


@dataclass(frozen=True)
class LineMatch:
    """The line of two matched assessed planes against the line of their reference planes.

    ``distance_m``: from the assessed line's middle to the reference line; ``offset_m``: that
    vector (perpendicular to the reference line); ``angle_deg``: between the directions.
    """

    planes: tuple[int, int]
    assessed: Line
    reference: Line
    angle_deg: float
    distance_m: float
    offset_m: np.ndarray
    planes_angle_deg: float


def _tilt_deg(n: np.ndarray) -> float:
    """Elevation of the normal above the horizontal plane, deg (90 for a horizontal plane)."""
    return math.degrees(math.asin(min(1.0, abs(float(n[2])))))


def _cell_keys(uv: np.ndarray, cell: float) -> np.ndarray:
    ij = np.floor(uv / cell).astype(np.int64) + (1 << 30)
    return (ij[:, 0] << 32) | ij[:, 1]


def fit_plane(
    xyz_m: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares plane (thesis eq. 12.1-12.2).

    Parameters
    ----------
    xyz_m : ndarray of shape (N >= 3, 3), m
    weights : ndarray of shape (N,), optional
        Point weights (e.g. inverse variances); equal when absent.

    Returns
    -------
    normal : ndarray of shape (3,)
        Eigenvector of the smallest eigenvalue of ``A^T W A``.
    centre_m : ndarray of shape (3,), m
        Weighted centroid.
    eigval : ndarray of shape (3,)
        Eigenvalues of ``A^T W A / sum(W)``, m^2, ascending.
    eigvec : ndarray of shape (3, 3)
        Matching eigenvectors in columns.
    """
    p = np.asarray(xyz_m, float)
    if p.shape[0] < 3:
        raise EstimationError(f"a plane needs 3 points, got {p.shape[0]}")
    w = np.ones(p.shape[0]) if weights is None else np.asarray(weights, float)
    sw = float(w.sum())
    c = (w @ p) / sw
    a = p - c
    b = (a * w[:, None]).T @ a / sw
    val, vec = np.linalg.eigh(b)
    return vec[:, 0].copy(), c, val, vec


def _orient(n: np.ndarray, centre: np.ndarray, viewpoint: np.ndarray | None) -> np.ndarray:
    if abs(n[2]) > 0.5 or viewpoint is None:
        return n if n[2] >= 0 else -n
    return n if (viewpoint - centre)[:2] @ n[:2] >= 0 else -n


def _make_plane(
    p: np.ndarray,
    w: np.ndarray | None,
    idx: np.ndarray,
    cell: float,
    viewpoint: np.ndarray | None,
    origin: np.ndarray,
) -> Plane:
    n, c, val, vec = fit_plane(p[idx], None if w is None else w[idx])
    n = _orient(n, c, viewpoint)
    axes = vec[:, [2, 1]].T
    a = p[idx] - c
    delta = a @ n
    k = idx.size
    sd = float(np.sqrt(np.sum(delta**2) / max(k - 1, 1)))
    uv = a @ axes.T
    spread2 = np.sum(uv**2, axis=0)  # along each in-plane axis, m^2
    sd_ang = float(sd / math.sqrt(max(float(spread2.min()), 1e-12)))
    ext = np.column_stack([uv.min(axis=0), uv.max(axis=0)])
    patch = np.unique(_cell_keys(uv, cell))
    return Plane(
        normal=n,
        centre_m=c + origin,
        sd_m=sd,
        n=int(k),
        sd_offset_m=sd / math.sqrt(k),
        sd_angle_rad=sd_ang,
        axes=axes,
        extent_m=ext,
        patch=patch,
        cell_m=cell,
        inliers=idx,
    )


def _largest_patch(uv: np.ndarray, cell: float) -> np.ndarray:
    """(K,) bool: points of the largest 8-connected patch of occupied cells."""
    ij = np.floor((uv - uv.min(axis=0)) / cell).astype(np.int64)
    shape = tuple(int(s) for s in ij.max(axis=0) + 1)
    if shape[0] * shape[1] > 20_000_000:  # a degenerate sliver: no patch analysis
        return np.ones(uv.shape[0], bool)
    grid = np.zeros(shape, bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, nlab = ndimage.label(grid, structure=np.ones((3, 3), bool))
    if nlab <= 1:
        return np.ones(uv.shape[0], bool)
    pl = lab[ij[:, 0], ij[:, 1]]
    counts = np.bincount(pl, minlength=nlab + 1)
    counts[0] = 0
    return pl == int(np.argmax(counts))


def segment_planes(
    xyz_m: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    distance_m: float = 0.1,
    min_points: int = 200,
    max_planes: int = 40,
    max_sample: int = 200_000,
    candidates: int = 150,
    local_radius_m: float = 2.0,
    cell_m: float = 1.0,
    viewpoint_m: np.ndarray | None = None,
    seed: int = 0,
) -> list[Plane]:
    """Planes of a cloud, largest first.

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
    weights : ndarray of shape (N,), optional
        Weights of the final fits (inverse variances).
    distance_m : float
        Inlier distance to a plane.
    min_points : int
        Least inliers of a plane in the sample (of at most ``max_sample`` points).
    max_planes : int
    max_sample : int
        RANSAC runs on a seeded random sample of this many points.
    candidates : int
        Candidate planes per extracted plane.
    local_radius_m : float
        The three points of a candidate lie within this distance of each other.
    cell_m : float
        Patch grid cell: inliers farther apart than about this are different patches.
    viewpoint_m : ndarray of shape (3,), optional
        Vertical planes' normals face it (default: the cloud's centroid).
    seed : int
        Seed of the sample and of the candidates.

    Returns
    -------
    list of Plane
        Inliers index ``xyz_m``; each point belongs to at most one plane.
    """
    p_all = np.asarray(xyz_m, float)
    n_all = p_all.shape[0]
    if n_all < 3:
        return []
    origin = p_all.min(axis=0)
    p = p_all - origin
    view = (p.mean(axis=0) if viewpoint_m is None else np.asarray(viewpoint_m) - origin).astype(
        float
    )
    rng = np.random.default_rng(seed)
    samp = np.sort(rng.choice(n_all, max_sample, replace=False)) if n_all > max_sample else None
    s = p if samp is None else p[samp]
    tree = cKDTree(s)
    free = np.ones(s.shape[0], bool)
    patches: list[Plane] = []  # the planes of the sample
    misses = 0
    while len(patches) < max_planes and free.sum() >= min_points and misses < 3:
        fidx = np.flatnonzero(free)
        seeds = rng.choice(fidx, candidates)
        nrm = np.zeros((candidates, 3))
        cen = np.zeros((candidates, 3))
        for i, a in enumerate(seeds):
            nb = tree.query_ball_point(s[a], local_radius_m)
            nb = [j for j in nb if free[j] and j != a]
            if len(nb) < 2:
                continue
            b, c = rng.choice(nb, 2, replace=False)
            v = np.cross(s[b] - s[a], s[c] - s[a])
            nv = np.linalg.norm(v)
            if nv < 1e-9 * max(1.0, local_radius_m**2):
                continue
            nrm[i], cen[i] = v / nv, s[a]
        good = np.linalg.norm(nrm, axis=1) > 0
        if not good.any():
            misses += 1
            continue
        nrm, cen = nrm[good], cen[good]
        ev = fidx if fidx.size <= 20_000 else rng.choice(fidx, 20_000, replace=False)
        score = (np.abs((s[ev] @ nrm.T) - np.sum(nrm * cen, axis=1)) < distance_m).sum(axis=0)
        best = int(np.argmax(score))
        n, c = nrm[best], cen[best]
        inl = fidx[np.abs((s[fidx] - c) @ n) < distance_m]
        for _ in range(2):  # refit, re-select
            if inl.size < 3:
                break
            n, c, _, _ = fit_plane(s[inl])
            inl = fidx[np.abs((s[fidx] - c) @ n) < distance_m]
        if inl.size < min_points:
            misses += 1
            continue
        _, _, _, vec = fit_plane(s[inl])
        keep = _largest_patch((s[inl] - c) @ vec[:, [2, 1]], cell_m)
        inl = inl[keep]
        if inl.size < min_points:
            free[inl] = False  # a scatter of small patches: not a plane, not a candidate again
            misses += 1
            continue
        misses = 0
        free[inl] = False
        patches.append(_make_plane(s, None, inl, cell_m, view, np.zeros(3)))
    return _final_fits(p, weights, patches, distance_m, cell_m, view, origin)


def _final_fits(
    p: np.ndarray,
    w: np.ndarray | None,
    planes: list[Plane],
    distance_m: float,
    cell_m: float,
    view: np.ndarray,
    origin: np.ndarray,
) -> list[Plane]:
    """Every point within ``distance_m`` of a sample plane, over its patch, to the nearest."""
    if not planes:
        return []
    n = p.shape[0]
    owner = np.full(n, -1, np.int64)
    best = np.full(n, np.inf)
    chunk = 1_000_000
    for k, pl in enumerate(planes):
        for a in range(0, n, chunk):
            q = p[a : a + chunk]
            d = np.abs(pl.distance(q))
            cand = np.flatnonzero(d < np.minimum(distance_m, best[a : a + chunk]))
            if cand.size == 0:
                continue
            inside = pl.in_patch(q[cand])
            cand = cand[inside]
            owner[a + cand] = k
            best[a + cand] = d[cand]
    out = []
    for k in range(len(planes)):
        idx = np.flatnonzero(owner == k)
        if idx.size < 3:
            continue
        out.append(_make_plane(p, w, idx, cell_m, view, origin))
    out.sort(key=lambda pl: -pl.n)
    return out


def _patch_overlap(a: Plane, b: Plane, xyz_a: np.ndarray, n_test: int = 2000) -> float:
    """Share of ``a``'s inliers (a seeded subset) that project onto ``b``'s patch."""
    idx = a.inliers
    if idx.size > n_test:
        idx = idx[np.linspace(0, idx.size - 1, n_test).astype(np.int64)]
    return float(np.mean(b.in_patch(xyz_a[idx])))


def match_planes(
    assessed: list[Plane],
    reference: list[Plane],
    xyz_assessed_m: np.ndarray,
    *,
    max_angle_deg: float = 10.0,
    max_offset_m: float = 0.5,
    min_overlap: float = 0.2,
) -> list[PlaneMatch]:
    """Pair each assessed plane with at most one reference plane (and the reverse).

    A pair needs normals within ``max_angle_deg``, the assessed centroid within
    ``max_offset_m`` of the reference plane and at least ``min_overlap`` of the assessed
    inliers over the reference patch; among candidates the largest overlap wins, the largest
    assessed planes choosing first.
    """
    out: list[PlaneMatch] = []
    taken: set[int] = set()
    cos_max = math.cos(math.radians(max_angle_deg))
    for i in sorted(range(len(assessed)), key=lambda k: -assessed[k].n):
        a = assessed[i]
        best: tuple[float, int] | None = None
        for j, r in enumerate(reference):
            if j in taken:
                continue
            if abs(float(a.normal @ r.normal)) < cos_max:
                continue
            if abs(float((a.centre_m - r.centre_m) @ r.normal)) > max_offset_m:
                continue
            ov = _patch_overlap(a, r, xyz_assessed_m)
            if ov >= min_overlap and (best is None or ov > best[0]):
                best = (ov, j)
        if best is None:
            continue
        ov, j = best
        taken.add(j)
        r = reference[j]
        na = a.normal if a.normal @ r.normal >= 0 else -a.normal
        ang = math.degrees(math.acos(min(1.0, float(na @ r.normal))))
        tilt = math.degrees(math.asin(float(np.clip(na[2], -1, 1)))) - math.degrees(
            math.asin(float(np.clip(r.normal[2], -1, 1)))
        )
        az = None
        if math.hypot(r.normal[0], r.normal[1]) > 0.2:
            d = math.atan2(na[1], na[0]) - math.atan2(r.normal[1], r.normal[0])
            az = math.degrees((d + math.pi) % (2 * math.pi) - math.pi)
        off = float((a.centre_m - r.centre_m) @ r.normal)
        out.append(
            PlaneMatch(
                assessed=i,
                reference=j,
                angle_deg=ang,
                tilt_deg=tilt,
                azimuth_deg=az,
                offset_m=off,
                sd_offset_m=math.hypot(a.sd_offset_m, r.sd_offset_m),
                overlap=ov,
            )
        )
    return out


def _intersect(a: Plane, b: Plane) -> tuple[np.ndarray, np.ndarray]:
    """A point of the line of two planes (nearest the midpoint of their centres), direction."""
    u = np.cross(a.normal, b.normal)
    u /= np.linalg.norm(u)
    m = 0.5 * (a.centre_m + b.centre_m)
    # the point x with n_a.x = n_a.c_a, n_b.x = n_b.c_b, u.x = u.m
    A = np.vstack([a.normal, b.normal, u])
    rhs = np.array([a.normal @ a.centre_m, b.normal @ b.centre_m, u @ m])
    x = m + np.linalg.solve(A, rhs - A @ m)  # about m: the offsets are small
    for k in range(3):  # one sign convention: east first, then north, then up positive
        if abs(u[k]) > 1e-9:
            if u[k] < 0:
                u = -u
            break
    return x, u


def _support(pl: Plane, xyz: np.ndarray, x0: np.ndarray, u: np.ndarray, reach: float) -> np.ndarray:
    """Line parameters of ``pl``'s inliers within ``reach`` of the line ``x0 + t u``."""
    q = xyz[pl.inliers] - x0
    t = q @ u
    perp = q - t[:, None] * u
    return t[np.einsum("ij,ij->i", perp, perp) < reach * reach]


def _line_of(
    a: Plane, b: Plane, xyz: np.ndarray, reach: float, min_points: int
) -> tuple[Line, np.ndarray] | None:
    x0, u = _intersect(a, b)
    ta = _support(a, xyz, x0, u, reach)
    tb = _support(b, xyz, x0, u, reach)
    if ta.size < min_points or tb.size < min_points:
        return None
    # the stretch where both planes reach the line
    lo = max(np.percentile(ta, 2), np.percentile(tb, 2))
    hi = min(np.percentile(ta, 98), np.percentile(tb, 98))
    if hi - lo <= 0:
        return None
    return Line(point_m=x0 + 0.5 * (lo + hi) * u, direction=u, length_m=float(hi - lo)), np.array(
        [lo, hi]
    )


def match_lines(
    assessed: list[Plane],
    reference: list[Plane],
    matches: list[PlaneMatch],
    xyz_assessed_m: np.ndarray,
    xyz_reference_m: np.ndarray,
    *,
    min_planes_angle_deg: float = 30.0,
    reach_m: float = 0.5,
    min_points: int = 20,
    min_length_m: float = 1.0,
) -> list[LineMatch]:
    """Lines of pairs of matched planes, in both clouds, compared (table 10.3).

    A pair of matched planes gives a line when its assessed planes meet at
    ``min_planes_angle_deg`` or more and each of the four planes has ``min_points`` inliers
    within ``reach_m`` of its cloud's line, over a common stretch of ``min_length_m``.
    """
    out: list[LineMatch] = []
    sin_min = math.sin(math.radians(min_planes_angle_deg))
    for x in range(len(matches)):
        for y in range(x + 1, len(matches)):
            mx, my = matches[x], matches[y]
            a1, a2 = assessed[mx.assessed], assessed[my.assessed]
            r1, r2 = reference[mx.reference], reference[my.reference]
            if np.linalg.norm(np.cross(a1.normal, a2.normal)) < sin_min:
                continue
            if np.linalg.norm(np.cross(r1.normal, r2.normal)) < sin_min:
                continue
            la = _line_of(a1, a2, xyz_assessed_m, reach_m, min_points)
            lr = _line_of(r1, r2, xyz_reference_m, reach_m, min_points)
            if la is None or lr is None:
                continue
            line_a, _ = la
            line_r, _ = lr
            if min(line_a.length_m, line_r.length_m) < min_length_m:
                continue
            e = line_a.point_m - line_r.point_m
            e = e - (e @ line_r.direction) * line_r.direction
            cosang = min(1.0, abs(float(line_a.direction @ line_r.direction)))
            pang = math.degrees(
                math.asin(min(1.0, float(np.linalg.norm(np.cross(a1.normal, a2.normal)))))
            )
            out.append(
                LineMatch(
                    planes=(x, y),
                    assessed=line_a,
                    reference=line_r,
                    angle_deg=math.degrees(math.acos(cosang)),
                    distance_m=float(np.linalg.norm(e)),
                    offset_m=e,
                    planes_angle_deg=pang,
                )
            )
    return out


def _summary(v: np.ndarray) -> dict[str, Any]:
    v = np.asarray(v, float)
    if v.size == 0:
        return {"n": 0}
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "rms": float(np.sqrt(np.mean(v**2))),
        "max_abs": float(np.max(np.abs(v))),
    }


def planes_block(
    assessed: list[Plane],
    reference: list[Plane],
    matches: list[PlaneMatch],
    lines: list[LineMatch],
) -> dict[str, Any]:
    """The ``planes`` block of ``assessment.json``: counts, summaries, pairs and lines."""
    pairs = []
    for m in matches:
        pairs.append(
            {
                "assessed": assessed[m.assessed].to_dict(),
                "reference": reference[m.reference].to_dict(),
                "angle_deg": m.angle_deg,
                "tilt_deg": m.tilt_deg,
                "azimuth_deg": m.azimuth_deg,
                "offset_m": m.offset_m,
                "sd_offset_m": m.sd_offset_m,
                "overlap": m.overlap,
            }
        )
    items = []
    for ln in lines:
        items.append(
            {
                "pairs": list(ln.planes),
                "point_m": ln.assessed.point_m.tolist(),
                "direction": ln.assessed.direction.tolist(),
                "length_m": ln.assessed.length_m,
                "reference_point_m": ln.reference.point_m.tolist(),
                "reference_direction": ln.reference.direction.tolist(),
                "planes_angle_deg": ln.planes_angle_deg,
                "angle_deg": ln.angle_deg,
                "distance_m": ln.distance_m,
                "offset_m": ln.offset_m.tolist(),
                "offset_h_m": float(np.hypot(ln.offset_m[0], ln.offset_m[1])),
                "offset_v_m": float(ln.offset_m[2]),
            }
        )
    off = np.array([m.offset_m for m in matches])
    ang = np.array([m.angle_deg for m in matches])
    return {
        "n_assessed": len(assessed),
        "n_reference": len(reference),
        "n_matched": len(matches),
        "offset_m": _summary(off),
        "angle_deg": _summary(ang),
        "sd_m_assessed": _summary(np.array([assessed[m.assessed].sd_m for m in matches])),
        "sd_m_reference": _summary(np.array([reference[m.reference].sd_m for m in matches])),
        "pairs": pairs,
        "lines": {
            "n": len(lines),
            "angle_deg": _summary(np.array([ln.angle_deg for ln in lines])),
            "distance_m": _summary(np.array([ln.distance_m for ln in lines])),
            "items": items,
        },
        "note": "offset: assessed centroid from the reference plane along its normal; "
        "sd_*: noise only (errors shared by neighbouring points are not in them)",
    }
