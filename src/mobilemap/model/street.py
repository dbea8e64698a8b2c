"""The model of a street from its cloud (thesis 12): planes, outlines, classes, vegetation.

:func:`model_cloud` chains the steps on arrays (no file): local shape (:mod:`.normals`),
resolution (:mod:`.resolution`), weighted adaptive RANSAC (:mod:`.ransac`), the weighted fit with
its covariance of each plane (:mod:`.plane_fit`), its outline (:mod:`.contour`), foliage
(:mod:`.vegetation`) and the LAS classes: ground 2 (low near-horizontal planes and the low
vertical strips along them, curbs), building 6 (the other planes), vegetation 3 / 4 / 5 (under
0.5 m, 0.5-2 m, over 2 m above the ground), unclassified 1.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from mobilemap.errors import EstimationError, ValidationError
from mobilemap.model.contour import Ring, outline_rings
from mobilemap.model.gaps import GapSettings, attach_free_patches, merge_across_gaps
from mobilemap.model.normals import local_shape
from mobilemap.model.plane_fit import PlaneFit, fit_weighted_plane
from mobilemap.model.ransac import RansacSettings, segment_planes
from mobilemap.model.resolution import Resolution, local_resolution
from mobilemap.model.vegetation import VegetationSettings, vegetation_mask

__all__ = ["ModelSettings", "PlaneModel", "StreetModel", "model_cloud"]

GROUND, BUILDING, UNCLASSIFIED = 2, 6, 1
LOW_VEG, MEDIUM_VEG, HIGH_VEG = 3, 4, 5


@dataclass(frozen=True)
class ModelSettings:
    """Settings of :func:`model_cloud` (lengths in m)."""

    ransac: RansacSettings = field(default_factory=RansacSettings)
    vegetation: VegetationSettings = field(default_factory=VegetationSettings)
    gaps: GapSettings = field(default_factory=GapSettings)
    normal_cell_m: float = 0.15
    normal_k: int = 16
    correlation_time_s: float = 10.0
    alpha_resolution: float = 4.0
    min_alpha_m: float = 0.5
    min_ring_area_m2: float = 0.3
    simplify_resolution: float = 0.5
    min_simplify_m: float = 0.03
    ground_cell_m: float = 5.0
    ground_max_height_m: float = 0.6
    horizontal_deg: float = 15.0
    max_plane_scatter: float = 0.05
    screen_min_points: int = 2000
    #: a small plane amid foliage (most points within the radius vegetation) is a crown's face
    crown_radius_m: float = 1.0
    crown_share: float = 0.5
    crown_max_points_factor: float = 2.0
    #: the scanner's independent error at range R (sd const + per_m * R along the beam, angle
    #: sd * R across): the weights of the final fits when the viewpoints are known
    range_sd_const_m: float = 0.002
    range_sd_per_m: float = 1e-4
    angle_sd_rad: float = 1.2e-5


@dataclass(frozen=True)
class PlaneModel:
    """One plane of the model: id (1..K), fit, outline, class."""

    plane_id: int
    fit: PlaneFit
    area_m2: float
    rings: list[Ring]
    resolution_m: float
    classification: int
    porous: bool


@dataclass(frozen=True)
class StreetModel:
    """The result of :func:`model_cloud`.

    Attributes
    ----------
    planes : list of PlaneModel
    segment_id : ndarray of shape (N,), uint32
        Plane id of each point, 0 for none.
    classification : ndarray of shape (N,), uint8
        LAS class of each point.
    resolution : Resolution
    weighted : bool
        Whether the points' covariances weighted the fits.
    notes : list of str
    """

    planes: list[PlaneModel]
    segment_id: np.ndarray
    classification: np.ndarray
    resolution: Resolution
    weighted: bool
    rounds: int
    notes: list[str]


def _orient(n: np.ndarray) -> np.ndarray:
    """One sign: upward for non-vertical planes, else x (then y) positive."""
    for k in (2, 0, 1):
        if abs(n[k]) > (0.5 if k == 2 else 1e-9):
            return n if n[k] > 0 else -n
    return n


def _outline_axes(n: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """(2, 3) in-plane axes of the outline: horizontal and up the slope for a wall or a roof (the
    edges of a building's surfaces, whose corners the simplification keeps), the axes of largest
    spread for a near-horizontal plane."""
    if abs(float(n[2])) > 0.95:
        return axes
    e1 = np.cross([0.0, 0.0, 1.0], n)
    e1 /= np.linalg.norm(e1)
    return np.vstack([e1, np.cross(n, e1)])


def _ground_height(p: np.ndarray, mask: np.ndarray, cell: float) -> np.ndarray:
    """(N,) ground height under each point: lowest ``mask`` point of its plan cell, the nearest
    filled cell's where empty (the lowest point of all without any)."""
    if not mask.any():
        return np.full(p.shape[0], float(p[:, 2].min()) if p.size else 0.0)
    lo = p[:, :2].min(axis=0)
    ij = np.floor((p[:, :2] - lo) / cell).astype(np.int64)
    shape = ij.max(axis=0) + 1
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    g = np.full(int(shape[0] * shape[1]), np.inf)
    np.minimum.at(g, flat[mask], p[mask, 2])
    filled = np.flatnonzero(np.isfinite(g))
    from scipy.spatial import cKDTree

    fi = np.column_stack([filled // shape[1], filled % shape[1]])
    _, near = cKDTree(fi).query(ij)
    return np.asarray(g[filled[near]])


def _drop_crown_faces(
    p: np.ndarray,
    fits: list[tuple[int, PlaneFit, np.ndarray]],
    plane_cls: list[int],
    porous: np.ndarray,
    veg: np.ndarray,
    labels: np.ndarray,
    s: ModelSettings,
    notes: list[str],
) -> tuple[list[tuple[int, PlaneFit, np.ndarray]], list[int], np.ndarray]:
    """The small planes (under ``crown_max_points_factor`` times a plane's least points) amid
    foliage, faces of a dense crown the relaxed pass took for a plane (no zero-point neighbour
    gives them away), left out: their points become foliage. Amid foliage: at least
    ``crown_share`` of the points within ``crown_radius_m`` of the plane's points (those of the
    small planes left out) are vegetation. ``veg``, ``labels`` updated in place."""
    least = s.crown_max_points_factor * s.ransac.min_points
    small = [j for j, (_, _, idx) in enumerate(fits) if idx.size < least]
    if not small or not veg.any():
        return fits, plane_cls, porous
    from scipy.spatial import cKDTree

    # the points that can tell: foliage, free points, the larger planes' (the other small
    # planes, faces of the same crown, left out)
    in_small = np.zeros(p.shape[0], bool)
    for j in small:
        in_small[fits[j][2]] = True
    tree_all, tree_veg = cKDTree(p[~in_small]), cKDTree(p[veg & ~in_small])
    drop = set()
    for j in small:
        q = p[fits[j][2]]
        n_all = np.sum(tree_all.query_ball_point(q, s.crown_radius_m, return_length=True))
        n_veg = np.sum(tree_veg.query_ball_point(q, s.crown_radius_m, return_length=True))
        if n_all > 0 and n_veg >= s.crown_share * n_all:
            drop.add(j)
    if not drop:
        return fits, plane_cls, porous
    notes.append(f"{len(drop)} small planes amid foliage taken as faces of a crown")
    keep = [j for j in range(len(fits)) if j not in drop]
    new_of = {j: k for k, j in enumerate(keep)}
    labels[:] = -1
    for j in drop:
        veg[fits[j][2]] = True
    for k, j in enumerate(keep):
        labels[fits[j][2]] = k
    por = np.array([new_of[int(x)] for x in porous if int(x) in new_of], np.int64)
    return [fits[j] for j in keep], [plane_cls[j] for j in keep], por


def model_cloud(
    xyz_m: np.ndarray,
    *,
    cov6_m2: np.ndarray | None = None,
    t_gps_s: np.ndarray | None = None,
    column_id: np.ndarray | None = None,
    zero_neighbour: np.ndarray | None = None,
    viewpoint_m: np.ndarray | None = None,
    settings: ModelSettings | None = None,
) -> StreetModel:
    """Model a cloud (module docstring).

    Parameters
    ----------
    xyz_m : ndarray of shape (N, 3), m
        Output-CRS coordinates (z up).
    cov6_m2 : ndarray of shape (N, 6), optional
        Per-point covariance (xx, yy, zz, xy, xz, yz); None: unweighted fits (a warning).
    t_gps_s : ndarray of shape (N,), optional
        Shot times (the correlated share's time scale).
    column_id : ndarray of shape (N,), optional
        Profile of each point (resolution).
    zero_neighbour : ndarray of shape (N,), optional
        Zero-point neighbour flags (vegetation).
    viewpoint_m : ndarray of shape (N, 3), m, optional
        The scanner's position at each shot, output CRS: the pieces of a plane split by an
        occlusion are joined (:mod:`.gaps`); without it only touching pieces.

    Raises
    ------
    ValidationError
        No point, or arrays of different lengths.
    """
    s = settings or ModelSettings()
    xyz = np.asarray(xyz_m, float)
    n = xyz.shape[0] if xyz.ndim == 2 else 0
    if n == 0:
        raise ValidationError("the cloud has no point: nothing to model")
    for name, a in (("cov6_m2", cov6_m2), ("t_gps_s", t_gps_s), ("column_id", column_id),
                    ("zero_neighbour", zero_neighbour), ("viewpoint_m", viewpoint_m)):  # fmt: skip
        if a is not None and len(a) != n:
            raise ValidationError(f"{name} has {len(a)} rows for {n} points")
    notes: list[str] = []
    cov = None if cov6_m2 is None else np.asarray(cov6_m2, float)
    if cov is not None and not np.all(np.isfinite(cov)):
        bad = int((~np.all(np.isfinite(cov), axis=1)).sum())
        notes.append(f"{bad} points without a covariance: the fits are unweighted")
        cov = None
    if cov is None:
        msg = "no per-point covariance: planes fitted unweighted, their sds from the residuals only"
        warnings.warn(msg, stacklevel=2)
        notes.append(msg)
    t = None
    if t_gps_s is not None:
        tt = np.asarray(t_gps_s, float)
        if np.all(np.isfinite(tt)) and float(np.ptp(tt)) > 0:
            t = tt
    origin = np.floor(xyz.mean(axis=0))
    p = xyz - origin
    if n < s.ransac.min_points:
        notes.append(f"{n} points: fewer than a plane's {s.ransac.min_points}, no plane")
    lam = np.linalg.eigvalsh(np.cov(p[:: max(1, n // 100_000)].T)) if n >= 3 else np.zeros(3)
    if lam[1] <= 1e-10 * max(float(lam[2]), 1e-30):
        # degenerate: no plane can be fitted, every point stays unclassified (documented, no error)
        notes.append(f"the {n} points lie on a line or a point (collinear): no plane")
    res = local_resolution(p, column_id)
    r_h = res.horizontal_m if math.isfinite(res.horizontal_m) else 0.2
    shape = local_shape(p, cell_m=s.normal_cell_m, k=s.normal_k)
    seg = segment_planes(p, cov, shape, r_h, s.ransac, column_id)
    view = None if viewpoint_m is None else np.asarray(viewpoint_m, float) - origin
    if view is not None and not np.all(np.isfinite(view)):
        notes.append("viewpoints not finite everywhere: occluded planes not joined across gaps")
        view = None
    seg_labels, joined = merge_across_gaps(p, seg.labels, view, s.gaps)
    if joined:
        notes.append(f"{joined} plane pieces split by an occlusion joined")
    seg_labels, attached = attach_free_patches(p, seg_labels, shape.normal, view, s.gaps)
    if attached:
        notes.append(f"{attached} points of small patches beyond an occlusion given to their plane")
        # the patches given can close the gap between two pieces of a plane: join again
        seg_labels, joined2 = merge_across_gaps(p, seg_labels, view, s.gaps)
        if joined2:
            notes.append(f"{joined2} plane pieces joined through the patches given")
    w_ind = None
    if view is not None and cov is not None:
        rng_m = np.linalg.norm(p - view, axis=1)
        sd_ind = np.hypot(s.range_sd_const_m + s.range_sd_per_m * rng_m, s.angle_sd_rad * rng_m)
        w_ind = 1.0 / np.maximum(sd_ind, 1e-4)
    planes: list[PlaneModel] = []
    labels = np.full(n, -1, np.int64)
    fits: list[tuple[int, PlaneFit, np.ndarray]] = []
    for k in range(int(seg_labels.max()) + 1 if n else 0):
        idx = np.flatnonzero(seg_labels == k)
        if idx.size == 0:
            continue
        try:
            f = fit_weighted_plane(
                p[idx],
                None if cov is None else cov[idx],
                None if t is None else t[idx],
                correlation_time_s=s.correlation_time_s,
                weights=None if w_ind is None else w_ind[idx],
            )
        except EstimationError as exc:
            notes.append(f"a segment of {idx.size} points dropped: {exc}")
            continue
        fits.append((k, f, idx))
    fits.sort(key=lambda x: -x[2].size)
    # porous or scattered "planes" (a canopy sheet, a slice of a crown) are foliage, not planes
    zn_all = None if zero_neighbour is None else np.asarray(zero_neighbour) > 0
    porous_pts = np.zeros(n, bool)
    kept = []
    for k, f, idx in fits:
        zshare = 0.0 if zn_all is None else float(zn_all[idx].mean())
        # scattered (a slice of a crown) only with zero-point neighbours: a balcony's slab and
        # parapet scatter the local shape too (an L), but the beam never passes through them
        if zshare >= s.vegetation.porous_plane_share or (
            float(np.median(shape.scatter[idx])) >= s.max_plane_scatter
            and zshare >= s.vegetation.min_zero_share
        ):
            porous_pts[idx] = True
        else:
            kept.append((k, f, idx))
    if porous_pts.any():
        notes.append(f"{len(fits) - len(kept)} porous or scattered planes taken as foliage")
    fits = kept
    # classes: the ground under everything from the low near-horizontal planes
    cos_h = math.cos(math.radians(s.horizontal_deg))
    horiz = [abs(f.normal[2]) >= cos_h for _, f, _ in fits]
    hmask = np.zeros(n, bool)
    for (_, _, idx), h in zip(fits, horiz, strict=True):
        if h:
            hmask[idx] = True
    ground_z = _ground_height(p, hmask, s.ground_cell_m)
    above = p[:, 2] - ground_z
    cls = np.full(n, UNCLASSIFIED, np.uint8)
    building: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    plane_cls: list[int] = []
    for _, f, idx in fits:
        hi = float(np.percentile(above[idx], 90))
        c = GROUND if hi < s.ground_max_height_m else BUILDING
        plane_cls.append(c)
        if c == BUILDING and abs(f.normal[2]) < 0.3 and idx.size >= s.screen_min_points:
            uv = (p[idx] - f.centre_m) @ f.axes.T
            ext = np.column_stack([uv.min(axis=0), uv.max(axis=0)])
            building.append((f.normal, f.centre_m, f.axes, ext))
    for j, (_, _, idx) in enumerate(fits):
        labels[idx] = j
        cls[idx] = plane_cls[j]
    veg, porous = vegetation_mask(p, labels, zero_neighbour, shape.scatter, building, s.vegetation)
    veg |= porous_pts
    fits, plane_cls, porous = _drop_crown_faces(p, fits, plane_cls, porous, veg, labels, s, notes)
    if zero_neighbour is None:
        notes.append("no zero_neighbour flags: vegetation from the points' scatter alone")
    vcls = np.where(above < 0.5, LOW_VEG, np.where(above < 2.0, MEDIUM_VEG, HIGH_VEG))
    cls[veg] = vcls[veg].astype(np.uint8)
    porous_set = set(int(x) for x in porous)
    for j, (_, f, idx) in enumerate(fits):
        r_p = local_resolution(p[idx], None if column_id is None else column_id[idx]).horizontal_m
        if not math.isfinite(r_p):
            r_p = r_h
        ax = _outline_axes(f.normal, f.axes)
        uv = (p[idx] - f.centre_m) @ ax.T
        alpha = max(s.alpha_resolution * r_p, s.min_alpha_m)
        tol = max(s.simplify_resolution * r_p, s.min_simplify_m)
        try:
            rings = outline_rings(uv, alpha, tolerance_m=tol, min_area_m2=s.min_ring_area_m2)
        except EstimationError as exc:
            notes.append(f"plane {j + 1}: no outline ({exc})")
            rings = []
        area = float(sum(r.area_m2 for r in rings))
        nrm = _orient(f.normal)
        fo = PlaneFit(
            normal=nrm,
            centre_m=f.centre_m + origin,
            axes=ax,
            rms_m=f.rms_m,
            cov_normal=f.cov_normal,
            sd_offset_m=f.sd_offset_m,
            sd_angle_rad=f.sd_angle_rad,
            sd_offset_independent_m=f.sd_offset_independent_m,
            sd_angle_independent_rad=f.sd_angle_independent_rad,
            n=f.n,
            weighted=f.weighted,
        )
        planes.append(
            PlaneModel(
                plane_id=j + 1,
                fit=fo,
                area_m2=area,
                rings=rings,
                resolution_m=float(r_p),
                classification=int(plane_cls[j]),
                porous=j in porous_set,
            )
        )
    segment_id = np.where(labels >= 0, labels + 1, 0).astype(np.uint32)
    return StreetModel(
        planes=planes,
        segment_id=segment_id,
        classification=cls,
        resolution=res,
        weighted=cov is not None,
        rounds=seg.rounds,
        notes=notes,
    )
