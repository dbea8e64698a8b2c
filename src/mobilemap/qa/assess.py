"""One reference against the assessed cloud: every method, the blocks of ``assessment.json``.

Containers and arrays in, dictionaries and per-point arrays out; the files are read and written
by :mod:`mobilemap.pipeline.assess_step`. The reference must already be in the cloud's CRS
(:func:`mobilemap.qa.overlap.to_crs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobilemap.project import AssessOptions
from mobilemap.qa.c2c import cloud2cloud
from mobilemap.qa.icp import icp_first_iteration, icp_point_to_plane
from mobilemap.qa.m3c2 import m3c2
from mobilemap.qa.normalised import normalised_distances, normalised_summary, sigma2_along
from mobilemap.qa.overlap import crop_to_overlap
from mobilemap.qa.plan2d import footprint_edges, height_above_ground, points2edges
from mobilemap.qa.planes import match_lines, match_planes, planes_block, segment_planes
from mobilemap.qa.segments import SEGMENT_NAMES, range_band_names
from mobilemap.qa.stats import distance_stats, group_stats
from mobilemap.qa.surface import cloud2surface
from mobilemap.records import Cloud, Footprints

__all__ = ["METHODS", "Assessment", "assess_against_cloud", "assess_against_plan"]

#: Methods of ``mobilemap assess`` (``normalised`` comes with ``c2m`` and ``plan``).
METHODS = ("c2c", "c2m", "m3c2", "icp", "planes", "plan", "normalised")


@dataclass
class Assessment:
    """The JSON block of one reference, per-point distances (N of the whole cloud, NaN where
    not paired) and what the figures need."""

    block: dict[str, Any] = field(default_factory=dict)
    per_point: dict[str, np.ndarray] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)


def _groups(
    d: np.ndarray,
    h: np.ndarray | None,
    v: np.ndarray | None,
    range_label: np.ndarray | None,
    segment: np.ndarray | None,
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if range_label is not None:
        out["bands"] = group_stats(d, range_label, range_band_names(), h=h, v=v)
    if segment is not None:
        out["segments"] = group_stats(d, segment, SEGMENT_NAMES, h=h, v=v)
    return out


def assess_against_cloud(
    cloud: Cloud,
    ref: Cloud,
    methods: tuple[str, ...],
    opts: AssessOptions,
    *,
    range_label: np.ndarray | None = None,
    segment: np.ndarray | None = None,
    core_m: np.ndarray | None = None,
) -> Assessment:
    """Compare ``cloud`` (N points) with the reference cloud ``ref`` by ``methods``.

    Parameters
    ----------
    range_label, segment : ndarray of shape (N,), int, optional
        Range band (:func:`mobilemap.qa.segments.range_band_labels`) and straight / curved
        label (:func:`mobilemap.qa.segments.segment_labels`) of each point.
    core_m : ndarray of shape (C, 3), m, optional
        M3C2 core points (default: every ``m3c2_core_spacing``-th point of the overlap).
    """
    out = Assessment()
    p_all = cloud.xyz_m
    n = p_all.shape[0]
    margin = max(opts.max_distance_m, opts.c2m_radius_m)
    if "m3c2" in methods:  # the cylinders reach this far from the core points
        margin = max(
            margin,
            float(np.hypot(opts.m3c2_cylinder_radius_m, opts.m3c2_half_length_m))
            + opts.m3c2_normal_radius_m,
        )
    ov = crop_to_overlap(p_all, ref.xyz_m, margin_m=margin)
    out.block["overlap"] = ov.counts()
    ip = np.flatnonzero(ov.cloud)
    p = p_all[ip]
    q = ref.xyz_m[ov.reference]
    ref_cov = ref.cov6_m2[ov.reference]
    rl = None if range_label is None else range_label[ip]
    sg = None if segment is None else segment[ip]
    has_cov = np.isfinite(cloud.cov6_m2).all(axis=1)

    if "c2c" in methods:
        r = cloud2cloud(p, q, max_distance_m=opts.max_distance_m, chunk=opts.chunk_points)
        ok = r.paired
        b = distance_stats(r.distance_m[ok], h=r.h_m[ok], v=r.v_m[ok])
        b |= {"max_distance_m": opts.max_distance_m, "n_unpaired": int((~ok).sum())}
        b |= _groups(
            r.distance_m[ok],
            r.h_m[ok],
            r.v_m[ok],
            None if rl is None else rl[ok],
            None if sg is None else sg[ok],
        )
        out.block["c2c"] = b
        full = np.full(n, np.nan)
        full[ip[ok]] = r.distance_m[ok]
        out.per_point["c2c_m"] = full
        out.figures["c2c"] = full

    if "c2m" in methods or "normalised" in methods:
        with np.errstate(invalid="ignore"):
            sd_ref = np.sqrt(np.nanmean(ref_cov[:, :3], axis=1))
        sd_ref = np.where(np.isfinite(sd_ref), sd_ref, 0.0)
        s = cloud2surface(
            p,
            q,
            ref_sd_m=sd_ref,
            k=opts.c2m_k,
            radius_m=opts.c2m_radius_m,
            planarity=opts.c2m_planarity,
            max_distance_m=opts.c2m_max_distance_m,
        )
        ok = s.valid
        d = s.distance_m[ok]
        nh = np.hypot(s.normal[ok, 0], s.normal[ok, 1])
        b = distance_stats(d, h=d * nh, v=d * s.normal[ok, 2])
        b["mean_abs_m"] = float(np.mean(np.abs(d))) if d.size else None
        b |= {
            "max_distance_m": opts.c2m_max_distance_m,
            "signed": "positive in front of the reference surface",
        }
        b |= _groups(d, None, None, None if rl is None else rl[ok], None if sg is None else sg[ok])
        out.block["c2m"] = b
        full = np.full(n, np.nan)
        full[ip[ok]] = d
        out.per_point["c2m_m"] = full
        sel = ok & has_cov[ip]
        z = normalised_distances(
            s.distance_m[sel], cloud.cov6_m2[ip[sel]], s.normal[sel], s.var_ref_m2[sel]
        )
        nb = normalised_summary(z)
        nb["along"] = "normal of the reference's local plane (c2m)"
        nb["reference_sd_m"] = float(np.median(sd_ref)) if sd_ref.size else None
        nb |= _groups(
            z, None, None, None if rl is None else rl[sel], None if sg is None else sg[sel]
        )
        for grp in ("bands", "segments"):
            for k in list(nb.get(grp, {})):
                nb[grp][k] = normalised_summary(z[_mask(grp, k, rl, sg, sel)])
        out.block["normalised"] = nb
        out.figures["c2m"] = full
        out.figures["normalised"] = z
        out.figures["c2m_sigma"] = (
            s.distance_m[sel],
            np.sqrt(sigma2_along(cloud.cov6_m2[ip[sel]], s.normal[sel]) + s.var_ref_m2[sel]),
        )

    if "m3c2" in methods:
        core = core_m if core_m is not None else p[:: opts.m3c2_core_spacing]
        r3 = m3c2(
            p,
            q,
            core,
            normal_radius_m=opts.m3c2_normal_radius_m,
            cylinder_radius_m=opts.m3c2_cylinder_radius_m,
            half_length_m=opts.m3c2_half_length_m,
        )
        ok = np.isfinite(r3.distance_m)
        b = distance_stats(r3.distance_m[ok])
        b |= {
            "n_core": int(core.shape[0]),
            "n_significant": int(r3.significant.sum()),
            "normal_radius_m": opts.m3c2_normal_radius_m,
            "cylinder_radius_m": opts.m3c2_cylinder_radius_m,
            "half_length_m": opts.m3c2_half_length_m,
            "sign": "reference minus assessed cloud along the upward normal of the assessed cloud",
            "median_sd_m": float(np.median(r3.sd_m[ok])) if ok.any() else None,
        }
        out.block["m3c2"] = b
        out.figures["m3c2"] = r3
        # per point: the distance of the nearest core point within the cylinder's reach
        reach = max(opts.m3c2_cylinder_radius_m, opts.m3c2_normal_radius_m)
        full = np.full(n, np.nan)
        if ok.any():
            from scipy.spatial import cKDTree

            dk, jk = cKDTree(core[ok]).query(p, distance_upper_bound=reach)
            hit = np.isfinite(dk)
            full[ip[hit]] = r3.distance_m[ok][jk[hit]]
        out.per_point["m3c2_m"] = full
        b["per_point"] = f"each point takes its nearest core point's distance within {reach:g} m"

    if "planes" in methods:
        out.block["planes"] = _planes(p, q, cloud.cov6_m2[ip], ref_cov, opts)

    if "icp" in methods:
        step = max(1, p.shape[0] // opts.icp_max_points)
        sub = p[::step]
        first = icp_first_iteration(sub, q, max_distance_m=opts.icp_max_distance_m)
        full_icp = icp_point_to_plane(sub, q, max_distance_m=opts.icp_max_distance_m)
        b = full_icp.to_dict()
        fb = first.to_dict()
        b["first_iteration"] = {k: fb[k] for k in ("rotation_deg", "translation_m", "centre_m")}
        b["first_iteration"] |= {"n_pairs": first.n_pairs, "rms_m": first.rms_m}
        b["method"] = "point-to-plane ICP (first_iteration: the thesis' one step, eq. 9.1)"
        out.block["icp"] = b
        out.figures["icp"] = full_icp.residuals_m
    return out


def _inverse_variance(cov6: np.ndarray) -> np.ndarray | None:
    """1 / (sx^2 + sy^2 + sz^2) of each point, None unless every point has its covariance."""
    tr = cov6[:, 0] + cov6[:, 1] + cov6[:, 2]
    if tr.size == 0 or not np.all(np.isfinite(tr) & (tr > 0)):
        return None
    return 1.0 / tr


def _planes(
    p: np.ndarray, q: np.ndarray, cov_p: np.ndarray, cov_q: np.ndarray, opts: AssessOptions
) -> dict[str, Any]:
    """Planes of both clouds matched, and the lines of matched pairs (tables 10.1-10.3)."""
    view = p.mean(axis=0)  # vertical planes' normals face the middle of the assessed cloud
    kw: dict[str, Any] = {
        "distance_m": opts.plane_distance_m,
        "min_points": opts.plane_min_points,
        "max_planes": opts.plane_max_planes,
        "max_sample": opts.plane_max_sample,
        "cell_m": opts.plane_cell_m,
        "viewpoint_m": view,
    }
    # seed 0 for both clouds: the segmentation is a fixed function of the points
    pa = segment_planes(p, _inverse_variance(cov_p), **kw)
    pr = segment_planes(q, _inverse_variance(cov_q), **kw)
    m = match_planes(
        pa,
        pr,
        p,
        max_angle_deg=opts.plane_max_angle_deg,
        max_offset_m=opts.plane_max_offset_m,
    )
    lines = match_lines(
        pa, pr, m, p, q, min_planes_angle_deg=opts.line_min_angle_deg, reach_m=opts.line_reach_m
    )
    return planes_block(pa, pr, m, lines)


def _facade_points(
    xyz_m: np.ndarray, signed_m: np.ndarray, edge_normal: np.ndarray, opts: AssessOptions
) -> np.ndarray:
    """(N,) bool: inliers of the vertical planes of ``xyz_m`` that run along their points'
    footprint edges (within 10 deg) and lie within ``plane_max_offset_m`` of them."""
    out = np.zeros(xyz_m.shape[0], bool)
    planes = segment_planes(
        xyz_m,
        distance_m=opts.plane_distance_m,
        min_points=opts.plane_min_points,
        max_planes=opts.plane_max_planes,
        max_sample=opts.plane_max_sample,
        cell_m=opts.plane_cell_m,
    )
    cos10 = math.cos(math.radians(10.0))
    for pl in planes:
        if abs(pl.normal[2]) > math.sin(math.radians(10.0)):
            continue
        along = np.abs(edge_normal[pl.inliers, :2] @ pl.normal[:2])
        near = abs(float(np.median(signed_m[pl.inliers]))) <= opts.plane_max_offset_m
        if near and float(np.median(along)) >= cos10:
            out[pl.inliers] = True
    return out


def _mask(
    grp: str, name: str, rl: np.ndarray | None, sg: np.ndarray | None, sel: np.ndarray
) -> np.ndarray:
    if grp == "bands" and rl is not None:
        inv = {v: k for k, v in range_band_names().items()}
        return rl[sel] == inv[name]
    assert sg is not None
    inv = {v: k for k, v in SEGMENT_NAMES.items()}
    return sg[sel] == inv[name]


def assess_against_plan(
    cloud: Cloud,
    plan: Footprints,
    opts: AssessOptions,
    *,
    range_label: np.ndarray | None = None,
    segment: np.ndarray | None = None,
) -> Assessment:
    """Horizontal distances of the cloud's points to the plan's footprint edges (9.2.1)."""
    out = Assessment()
    a, b = footprint_edges(plan.rings)
    verts = np.vstack([np.asarray(r, float)[:, :2] for r in plan.rings])
    ov = crop_to_overlap(cloud.xyz_m, verts, margin_m=opts.plan_max_distance_m, horizontal=True)
    ip = np.flatnonzero(ov.cloud)
    r = points2edges(cloud.xyz_m[ip], a, b, max_distance_m=opts.plan_max_distance_m)
    ok = r.edge >= 0
    d = r.distance_m[ok]
    blk = distance_stats(d, h=d, v=np.zeros(d.size))
    blk |= {
        "max_distance_m": opts.plan_max_distance_m,
        "n_unpaired": int((~ok).sum()),
        "n_edges": int(a.shape[0]),
        "mean_signed_m": float(np.mean(r.signed_m[ok])) if ok.any() else None,
        "note": "2D: horizontal distance to the nearest footprint edge (mean_v_m is 0)",
    }
    per_edge = {}
    for e in np.unique(r.edge[ok]):
        m = r.edge[ok] == e
        if m.sum() >= 10:
            per_edge[str(int(e))] = distance_stats(d[m]) | {
                "mean_signed_m": float(np.mean(r.signed_m[ok][m]))
            }
    blk["edges"] = per_edge
    rl = None if range_label is None else range_label[ip][ok]
    sg = None if segment is None else segment[ip][ok]
    blk |= _groups(d, None, None, rl, sg)
    out.block["overlap"] = ov.counts()
    out.block["plan"] = blk
    full = np.full(len(cloud), np.nan)
    full[ip[ok]] = r.signed_m[ok]
    out.per_point["plan_m"] = full
    cov = cloud.cov6_m2[ip[ok]]
    # facade points only: the ground at a wall's foot and the balconies in front of it are
    # within reach of its edge in plan, but their distance is not the cloud's error
    fac = _facade_points(cloud.xyz_m[ip[ok]], r.signed_m[ok], r.normal[ok], opts)
    hag = height_above_ground(cloud.xyz_m[ip])[ok]
    has = np.isfinite(cov).all(axis=1) & (hag >= opts.plan_min_height_m) & fac
    z = normalised_distances(r.signed_m[ok][has], cov[has], r.normal[ok][has], opts.plan_sd_m**2)
    nb = normalised_summary(z)
    nb["along"] = "horizontal normal of the nearest footprint edge (plan)"
    nb["selection"] = (
        "facade points: inliers of vertical planes parallel to their edge and within"
        f" {opts.plane_max_offset_m:g} m of it, at least {opts.plan_min_height_m:g} m above the"
        " ground under them"
    )
    nb["n_paired"] = int(ok.sum())
    nb["reference_sd_m"] = opts.plan_sd_m
    out.block["normalised"] = nb
    out.figures["plan"] = full
    out.figures["normalised"] = z
    return out
