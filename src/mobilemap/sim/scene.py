"""The simulated street and laser ray casting against it.

Frame: the local NED frame at the scenario origin (the road surface at the start of the track,
see :mod:`mobilemap.sim.platform`); x north, y east, z down, metres. The road is the plane z = 0.

Geometry is a list of planar rectangles ``p0 + a u + b v`` (``0 <= a, b <= 1``, ``u`` and ``v``
orthogonal) with a material id, plus spheres for tree crowns. Along every straight stretch of the
track the scene holds, on the right-hand side (the side the scanner looks at): a curb, a raised
sidewalk, blocks of facades 15-25 m from the track (some set back at 40-60 m) with windows
(glass), balconies and pitched roofs, gable walls at the block ends, trees along the curb (a
trunk and a porous crown); on the left-hand side facades 12-18 m away; over the street, a few
sky-masking zones (tree canopies or arcades) where the GNSS loses the sky. A large ground plane
covers everything (the curves and crossings are open).

Materials decide what a shot returns (:data:`MATERIALS`): solid surfaces return, glass returns
nothing or noise (decided by the scanner model), foliage (crowns, canopies) returns with a
probability that grows with the path length through it.

Ray casting walks a uniform 2D grid of 8 m cells (each rectangle and sphere registered in the
cells its footprint touches) with a numba kernel, stopping at the first cell whose exit is beyond
the nearest hit found, skipping the cells whose items all lie below the ray's segment in them, and
stopping once a rising ray is above every item of the scene (the same hits, fewer tests).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numba
import numpy as np

from mobilemap.sim.platform import Track, moving_distance_m
from mobilemap.sim.scenario import Scenario

__all__ = ["MATERIALS", "Hits", "Material", "Scene", "build_scene"]


@dataclass(frozen=True)
class Material:
    """A surface material: id, name, reflectivity (0-1, for intensity) and kind."""

    id: int
    name: str
    reflectivity: float
    kind: int  # 0 solid, 1 glass, 2 foliage


SOLID, GLASS, FOLIAGE = 0, 1, 2

MATERIALS: tuple[Material, ...] = (
    Material(0, "ground", 0.12, SOLID),
    Material(1, "sidewalk", 0.30, SOLID),
    Material(2, "curb", 0.35, SOLID),
    Material(3, "facade", 0.55, SOLID),
    Material(4, "glass", 0.05, GLASS),
    Material(5, "balcony", 0.45, SOLID),
    Material(6, "roof", 0.20, SOLID),
    Material(7, "trunk", 0.18, SOLID),
    Material(8, "crown", 0.30, FOLIAGE),
    Material(9, "canopy", 0.30, FOLIAGE),
    Material(10, "arcade", 0.40, SOLID),
    Material(11, "gable", 0.50, SOLID),
)
_KIND = np.array([m.kind for m in MATERIALS], dtype=np.int64)
REFLECTIVITY = np.array([m.reflectivity for m in MATERIALS])
_MID = {m.name: m.id for m in MATERIALS}

_CELL = 8.0  # grid cell size, m

#: Held while the parallel ray-casting kernel runs: the simulator's threads take turns (numba's
#: workqueue threading layer must not be entered by two threads at once; the others would
#: oversubscribe the cores)
PARALLEL_LOCK = threading.Lock()


@dataclass(frozen=True, eq=False)
class Hits:
    """Result of casting N rays.

    Attributes
    ----------
    range_m : (N,) m, distance to the hit along the unit direction; inf when nothing was hit.
    material : (N,) int, material id of the hit, -1 when nothing was hit.
    cos_incidence : (N,) cosine of the angle between the ray and the surface normal (0-1).
    rect : (N,) int, index of the rectangle hit, -1 for none, the ground plane or a sphere.
    """

    range_m: np.ndarray
    material: np.ndarray
    cos_incidence: np.ndarray
    rect: np.ndarray


@numba.njit(cache=True)
def _ray_rects(o, d, ids, p0, u, v, nrm, uu, vv, mat, kind, tbest, u_fol, opaque, out, mbox, ray):  # noqa: ANN001
    """Test the rectangles ``ids`` against one ray; update the best hit in ``out``.

    ``mbox[k] == ray``: rectangle k was tested against this ray in an earlier cell (a big
    rectangle is registered in every cell it touches); its test cannot change the best hit
    now (its distance was then rejected or became the best, and the best only decreases), so
    it is skipped: the same hits, fewer tests.
    """
    best = tbest
    for k in ids:
        if mbox[k] == ray:
            continue
        mbox[k] = ray
        dn = d[0] * nrm[k, 0] + d[1] * nrm[k, 1] + d[2] * nrm[k, 2]
        if abs(dn) < 1e-12:
            continue
        w0 = p0[k, 0] - o[0]
        w1 = p0[k, 1] - o[1]
        w2 = p0[k, 2] - o[2]
        t = (w0 * nrm[k, 0] + w1 * nrm[k, 1] + w2 * nrm[k, 2]) / dn
        if t <= 1e-6 or t >= best:
            continue
        q0 = o[0] + t * d[0] - p0[k, 0]
        q1 = o[1] + t * d[1] - p0[k, 1]
        q2 = o[2] + t * d[2] - p0[k, 2]
        a = (q0 * u[k, 0] + q1 * u[k, 1] + q2 * u[k, 2]) / uu[k]
        if a < 0.0 or a > 1.0:
            continue
        b = (q0 * v[k, 0] + q1 * v[k, 1] + q2 * v[k, 2]) / vv[k]
        if b < 0.0 or b > 1.0:
            continue
        m = mat[k]
        if kind[m] == 2 and not opaque:
            # a canopy sheet: returns with probability 0.35 (one draw per ray)
            if u_fol >= 0.35:
                continue
        best = t
        out[0] = t
        out[1] = m
        out[2] = abs(dn)
        out[3] = k
    return best


@numba.njit(cache=True)
def _ray_spheres(o, d, ids, c, rad, mat, density, tbest, u_fol, u_depth, opaque, out):  # noqa: ANN001
    """Test porous spheres (tree crowns) against one ray; update the best hit."""
    best = tbest
    for k in ids:
        w0 = o[0] - c[k, 0]
        w1 = o[1] - c[k, 1]
        w2 = o[2] - c[k, 2]
        b = w0 * d[0] + w1 * d[1] + w2 * d[2]
        cc = w0 * w0 + w1 * w1 + w2 * w2 - rad[k] * rad[k]
        disc = b * b - cc
        if disc <= 0.0:
            continue
        sq = np.sqrt(disc)
        t0 = -b - sq
        t1 = -b + sq
        if t1 <= 1e-6:
            continue
        if t0 < 1e-6:
            t0 = 1e-6
        if t0 >= best:
            continue
        if opaque:
            t = t0
        else:
            # return probability 1 - exp(-density * chord); depth exponential within the chord
            chord = t1 - t0
            p = 1.0 - np.exp(-density * chord)
            if u_fol >= p:
                continue
            t = t0 - np.log(1.0 - u_depth * p) / density
            if t >= best:
                continue
        best = t
        out[0] = t
        out[1] = mat
        # normal of the sphere at the entry point, a fair stand-in for a leaf orientation
        n0 = (o[0] + t0 * d[0] - c[k, 0]) / rad[k]
        n1 = (o[1] + t0 * d[1] - c[k, 1]) / rad[k]
        n2 = (o[2] + t0 * d[2] - c[k, 2]) / rad[k]
        out[2] = abs(n0 * d[0] + n1 * d[1] + n2 * d[2])
        out[3] = -1.0
    return best


_CAST_BLOCK = (
    2048  # rays per parallel block (each ray is independent: any thread count, same bytes)
)


@numba.njit(cache=True, parallel=True)
def _cast_kernel(  # noqa: ANN001
    orig, dirs, uni, max_range, opaque,
    p0, u, v, nrm, uu, vv, mat, kind,
    sc, srad, smat, sdens,
    gx0, gy0, cell, nx, ny, rstart, ritems, sstart, sitems, ctop,
    ground_z, top_z,
    out_t, out_m, out_c, out_r,
):  # fmt: skip
    n = orig.shape[0]
    for blk in numba.prange((n + _CAST_BLOCK - 1) // _CAST_BLOCK):
        _cast_block(
            blk * _CAST_BLOCK, min(n, (blk + 1) * _CAST_BLOCK),
            orig, dirs, uni, max_range, opaque,
            p0, u, v, nrm, uu, vv, mat, kind,
            sc, srad, smat, sdens,
            gx0, gy0, cell, nx, ny, rstart, ritems, sstart, sitems, ctop,
            ground_z, top_z,
            out_t, out_m, out_c, out_r,
        )  # fmt: skip


@numba.njit(cache=True)
def _cast_block(  # noqa: ANN001
    a0, a1, orig, dirs, uni, max_range, opaque,
    p0, u, v, nrm, uu, vv, mat, kind,
    sc, srad, smat, sdens,
    gx0, gy0, cell, nx, ny, rstart, ritems, sstart, sitems, ctop,
    ground_z, top_z,
    out_t, out_m, out_c, out_r,
):  # fmt: skip
    res = np.empty(4)
    mbox = np.full(p0.shape[0], -1, dtype=np.int64)  # the last ray each rectangle was tested on
    for i in range(a0, a1):
        o = orig[i]
        d = dirs[i]
        best = max_range
        res[0] = np.inf
        res[1] = -1.0
        res[2] = 0.0
        res[3] = -1.0
        # the ground plane z = ground_z (down positive): solid everywhere
        if d[2] > 1e-12:
            tg = (ground_z - o[2]) / d[2]
            if 1e-6 < tg < best:
                best = tg
                res[0] = tg
                res[1] = 0.0
                res[2] = d[2]
                res[3] = -1.0
        # 2D DDA through the grid
        x = (o[0] - gx0) / cell
        y = (o[1] - gy0) / cell
        ix = int(np.floor(x))
        iy = int(np.floor(y))
        dx = d[0]
        dy = d[1]
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        hx = np.sqrt(dx * dx + dy * dy)
        if abs(dx) > 1e-12:
            nxt = (ix + 1 - x) if dx > 0 else (x - ix)
            tmax_x = nxt * cell / abs(dx)
            tdx = cell / abs(dx)
        else:
            tmax_x = np.inf
            tdx = np.inf
        if abs(dy) > 1e-12:
            nxt = (iy + 1 - y) if dy > 0 else (y - iy)
            tmax_y = nxt * cell / abs(dy)
            tdy = cell / abs(dy)
        else:
            tmax_y = np.inf
            tdy = np.inf
        # an upward ray is above every item of the grid (z < top_z) beyond t_top: the walk can
        # stop there (sky rays of the photos would otherwise cross the whole range)
        t_top = np.inf
        if d[2] < -1e-12:
            t_top = max((top_z - o[2]) / d[2], 0.0)
        t_enter = 0.0
        while True:
            t_exit = min(tmax_x, tmax_y)
            # the lowest point of the ray in this cell (z down); above the top of every item
            # of the cell, nothing there can be hit (an item whose hit lies in a later cell is
            # tested there again)
            z_low = o[2] + (t_enter if d[2] < 0.0 else min(t_exit, best)) * d[2]
            if 0 <= ix < nx and 0 <= iy < ny and z_low >= ctop[ix * ny + iy]:
                cid = ix * ny + iy
                ids = ritems[rstart[cid] : rstart[cid + 1]]
                best = _ray_rects(o, d, ids, p0, u, v, nrm, uu, vv, mat, kind, best, uni[i, 0],
                                  opaque, res, mbox, i)  # fmt: skip
                sids = sitems[sstart[cid] : sstart[cid + 1]]
                if sids.size:
                    best = _ray_spheres(o, d, sids, sc, srad, smat, sdens, best, uni[i, 0],
                                        uni[i, 1], opaque, res)  # fmt: skip
            if best <= t_exit or t_enter >= best or hx < 1e-9 or t_exit > t_top:
                break
            # leave the grid: nothing more to hit
            if (ix < 0 and step_x < 0) or (ix >= nx and step_x > 0):
                break
            if (iy < 0 and step_y < 0) or (iy >= ny and step_y > 0):
                break
            if tmax_x < tmax_y:
                t_enter = tmax_x
                tmax_x += tdx
                ix += step_x
            else:
                t_enter = tmax_y
                tmax_y += tdy
                iy += step_y
            if t_enter >= best:
                break
        out_t[i] = res[0]
        out_m[i] = int(res[1])
        out_c[i] = res[2]
        out_r[i] = int(res[3])


def _build_grid(
    bb_min: np.ndarray, bb_max: np.ndarray, gx0: float, gy0: float, nx: int, ny: int
) -> tuple[np.ndarray, np.ndarray]:
    """CSR arrays (start (nx*ny+1,), items) registering each box's items in the cells it touches."""
    cells: list[np.ndarray] = []
    owners: list[np.ndarray] = []
    for k in range(bb_min.shape[0]):
        i0 = max(int(np.floor((bb_min[k, 0] - gx0) / _CELL)), 0)
        i1 = min(int(np.floor((bb_max[k, 0] - gx0) / _CELL)), nx - 1)
        j0 = max(int(np.floor((bb_min[k, 1] - gy0) / _CELL)), 0)
        j1 = min(int(np.floor((bb_max[k, 1] - gy0) / _CELL)), ny - 1)
        if i1 < i0 or j1 < j0:
            continue
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        cid = (ii * ny + jj).ravel()
        cells.append(cid)
        owners.append(np.full(cid.size, k, dtype=np.int64))
    if cells:
        cid_all = np.concatenate(cells)
        own = np.concatenate(owners)
    else:
        cid_all = np.zeros(0, dtype=np.int64)
        own = np.zeros(0, dtype=np.int64)
    order = np.argsort(cid_all, kind="stable")
    counts = np.bincount(cid_all, minlength=nx * ny)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return start, own[order].astype(np.int64)


@dataclass(frozen=True, eq=False)
class Scene:
    """Rectangles and porous spheres in the origin's NED frame, with a ray-casting grid.

    Attributes
    ----------
    p0, u, v : (M, 3) m, rectangle corner and edge vectors (``u`` orthogonal to ``v``).
    material : (M,) int, material id of each rectangle.
    sphere_center : (K, 3) m, sphere_radius : (K,) m, tree crowns (material "crown").
    mask_zones : (Z, 4) sky-masking zones: arc-length start, end (m), height (m), 1 for an arcade
        (solid, also blocks the high-sensitivity receiver) or 0 for a tree canopy.
    foliage_density_per_m : return probability per metre of crown crossed (Beer-Lambert).
    """

    p0: np.ndarray
    u: np.ndarray
    v: np.ndarray
    material: np.ndarray
    sphere_center: np.ndarray
    sphere_radius: np.ndarray
    mask_zones: np.ndarray
    foliage_density_per_m: float = 0.5
    ground_z_m: float = 0.0
    _grid: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        nrm = np.cross(self.u, self.v)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        corners = np.stack(
            [self.p0, self.p0 + self.u, self.p0 + self.v, self.p0 + self.u + self.v], axis=1
        )
        bb_min = np.concatenate(
            [corners.min(axis=1), self.sphere_center - self.sphere_radius[:, None]]
        )
        bb_max = np.concatenate(
            [corners.max(axis=1), self.sphere_center + self.sphere_radius[:, None]]
        )
        gx0, gy0 = float(bb_min[:, 0].min()) - _CELL, float(bb_min[:, 1].min()) - _CELL
        nx = int(np.ceil((bb_max[:, 0].max() - gx0) / _CELL)) + 2
        ny = int(np.ceil((bb_max[:, 1].max() - gy0) / _CELL)) + 2
        m = self.p0.shape[0]
        rstart, ritems = _build_grid(bb_min[:m], bb_max[:m], gx0, gy0, nx, ny)
        sstart, sitems = _build_grid(bb_min[m:], bb_max[m:], gx0, gy0, nx, ny)
        # per cell: 1 um above the highest point of its items (+inf when empty)
        ctop = np.full(nx * ny, np.inf)
        cell_of = np.repeat(np.arange(nx * ny), np.diff(rstart))
        np.minimum.at(ctop, cell_of, bb_min[ritems, 2] - 1e-6)
        cell_of = np.repeat(np.arange(nx * ny), np.diff(sstart))
        np.minimum.at(ctop, cell_of, bb_min[m + sitems, 2] - 1e-6)
        self._grid.update(
            ctop=ctop,
            nrm=np.ascontiguousarray(nrm),
            uu=np.einsum("ij,ij->i", self.u, self.u),
            vv=np.einsum("ij,ij->i", self.v, self.v),
            geo=np.array([gx0, gy0, nx, ny], dtype=float),
            # 1 um above the highest point of any rectangle or sphere (z down: the smallest z)
            top_z=np.array(float(bb_min[:, 2].min(initial=np.inf)) - 1e-6),
            rstart=rstart,
            ritems=ritems,
            sstart=sstart,
            sitems=sitems,
        )

    @property
    def n_rectangles(self) -> int:
        return int(self.p0.shape[0])

    def cast(
        self,
        origin_ned_m: np.ndarray,
        dir_ned: np.ndarray,
        uniforms: np.ndarray | None = None,
        *,
        max_range_m: float = 1000.0,
        opaque: bool = False,
    ) -> Hits:
        """Cast rays and return the first return of each.

        Parameters
        ----------
        origin_ned_m : (N, 3) m, ray origins.
        dir_ned : (N, 3), unit directions.
        uniforms : (N, 2), optional
            Uniform [0, 1) draws per ray deciding foliage returns (first: whether, second: depth).
            Required unless ``opaque``.
        max_range_m : float
            Hits beyond this are ignored (reported as no hit).
        opaque : bool
            Treat foliage as opaque (for sky masking), needing no draws.
        """
        o = np.ascontiguousarray(origin_ned_m, dtype=np.float64).reshape(-1, 3)
        d = np.ascontiguousarray(dir_ned, dtype=np.float64).reshape(-1, 3)
        if uniforms is None:
            if not opaque:
                raise ValueError("uniforms are required to cast rays through foliage")
            uni = np.zeros((o.shape[0], 2))
        else:
            uni = np.ascontiguousarray(uniforms, dtype=np.float64).reshape(-1, 2)
        n = o.shape[0]
        out_t = np.empty(n)
        out_m = np.empty(n, dtype=np.int64)
        out_c = np.empty(n)
        out_r = np.empty(n, dtype=np.int64)
        g = self._grid
        gx0, gy0, nx, ny = g["geo"]
        with PARALLEL_LOCK:
            _cast_kernel(
                o, d, uni, float(max_range_m), bool(opaque),
                self.p0, self.u, self.v, g["nrm"], g["uu"], g["vv"], self.material, _KIND,
                self.sphere_center, self.sphere_radius, _MID["crown"], self.foliage_density_per_m,
                gx0, gy0, _CELL, int(nx), int(ny), g["rstart"], g["ritems"], g["sstart"],
                g["sitems"], g["ctop"], self.ground_z_m, float(g["top_z"]),
                out_t, out_m, out_c, out_r,
            )  # fmt: skip
        return Hits(range_m=out_t, material=out_m, cos_incidence=out_c, rect=out_r)

    def sky_masked(self, pos_ned_m: np.ndarray, *, cutoff_fraction: float = 0.6) -> np.ndarray:
        """Whether buildings, canopies or arcades block the sky at each position.

        The sky is sampled by 17 rays: the zenith and 8 azimuths at 40 and at 65 degrees of
        elevation. A position is masked when the zenith ray is blocked or at least
        ``cutoff_fraction`` of the rays are (foliage counts as blocking).

        Parameters
        ----------
        pos_ned_m : (N, 3) m, antenna positions in the scene frame.

        Returns
        -------
        (N,) bool
        """
        p = np.asarray(pos_ned_m, dtype=float).reshape(-1, 3)
        dirs = [np.array([0.0, 0.0, -1.0])]
        for el in (np.deg2rad(40.0), np.deg2rad(65.0)):
            for az in np.arange(8) * np.pi / 4.0:
                dirs.append(
                    np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
                )
        dd = np.array(dirs)
        k = dd.shape[0]
        o = np.repeat(p, k, axis=0)
        d = np.tile(dd, (p.shape[0], 1))
        hits = self.cast(o, d, opaque=True, max_range_m=500.0)
        blocked = np.isfinite(hits.range_m).reshape(-1, k)
        return np.asarray(blocked[:, 0] | (blocked.mean(axis=1) >= cutoff_fraction))

    def arcade_overhead(self, pos_ned_m: np.ndarray) -> np.ndarray:
        """Whether an arcade (a solid roof over the street) is right above each position.

        Under an arcade even the high-sensitivity receiver loses the signal; under a tree
        canopy it keeps tracking (``masked_hs`` of :func:`mobilemap.sim.gnss.simulate_hs`).
        """
        p = np.asarray(pos_ned_m, dtype=float).reshape(-1, 3)
        d = np.tile(np.array([0.0, 0.0, -1.0]), (p.shape[0], 1))
        hits = self.cast(p, d, opaque=True, max_range_m=50.0)
        return np.asarray(hits.material == _MID["arcade"])


class _Builder:
    def __init__(self) -> None:
        self.p0: list[np.ndarray] = []
        self.u: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.mat: list[int] = []

    def rect(self, p0: np.ndarray, u: np.ndarray, v: np.ndarray, mat: str) -> None:
        self.p0.append(np.asarray(p0, float))
        self.u.append(np.asarray(u, float))
        self.v.append(np.asarray(v, float))
        self.mat.append(_MID[mat])


def build_scene(scenario: Scenario, track: Track, rng: np.random.Generator) -> Scene:
    """Draw the street around ``track`` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Uses ``scenario.scene`` (distances, heights, trees, mask zones).
    track : Track
        The track the platform follows; facades line its straight stretches.
    rng : numpy Generator
    """
    cfg = scenario.scene
    b = _Builder()
    up = np.array([0.0, 0.0, -1.0])
    spheres_c: list[np.ndarray] = []
    spheres_r: list[float] = []
    margin = 12.0  # keep the curves and crossings open
    for s_a, s_b in track.straights:
        a0, a1 = s_a + margin * (s_a > 0), s_b - margin
        if a1 - a0 < 10.0:
            continue
        ne, psi, _ = track.at(np.array([a0]))
        ps = float(psi[0])
        t_ax = np.array([np.cos(ps), np.sin(ps), 0.0])
        r_ax = np.array([-np.sin(ps), np.cos(ps), 0.0])
        base = np.array([ne[0, 0], ne[0, 1], 0.0])
        length = a1 - a0
        # curb (vertical), raised sidewalk up to beyond the set-back facades
        ch = cfg.curb_height_m
        b.rect(base + cfg.curb_offset_m * r_ax, length * t_ax, ch * up, "curb")
        b.rect(
            base + cfg.curb_offset_m * r_ax + ch * up,
            length * t_ax,
            (cfg.setback_distance_m[1] + 15.0 - cfg.curb_offset_m) * r_ax,
            "sidewalk",
        )
        # right-hand blocks
        x = 0.0
        while x < length - 5.0:
            bl = min(float(rng.uniform(*cfg.block_length_m)), length - x)
            setback = rng.random() < cfg.setback_fraction
            dist = float(
                rng.uniform(*(cfg.setback_distance_m if setback else cfg.facade_distance_m))
            )
            _block(b, rng, base + x * t_ax, t_ax, r_ax, dist, bl, cfg.facade_height_m, ch)
            x += bl
            if rng.random() < 0.2:
                x += float(rng.uniform(4.0, 10.0))  # a passage or a side street
        # left-hand blocks (facing the track: mirror the lateral axis)
        x = 0.0
        while x < length - 5.0:
            bl = min(float(rng.uniform(*cfg.block_length_m)), length - x)
            dist = float(rng.uniform(*cfg.left_distance_m))
            _block(b, rng, base + (x + bl) * t_ax, -t_ax, -r_ax, dist, bl, cfg.facade_height_m, 0.0)
            x += bl + (float(rng.uniform(4.0, 10.0)) if rng.random() < 0.2 else 0.0)
        # trees along the curb
        x = float(rng.uniform(2.0, cfg.tree_spacing_m))
        while x < length - 2.0:
            if rng.random() < cfg.tree_fraction:
                lat = cfg.curb_offset_m + 1.2
                foot = base + x * t_ax + lat * r_ax + ch * up
                b.rect(foot - 0.2 * t_ax, 0.4 * t_ax, 3.5 * up, "trunk")
                rad = cfg.tree_crown_radius_m * float(rng.uniform(0.7, 1.2))
                spheres_c.append(foot + (3.5 + rad * 0.8) * up)
                spheres_r.append(rad)
            x += cfg.tree_spacing_m * float(rng.uniform(0.8, 1.2))
    # sky-masking zones over the track: tree canopies and arcades
    zones: list[tuple[float, float, float, float]] = []
    # zones lie on the part of the track actually travelled, so short surveys have one too
    travel = min(moving_distance_m(scenario), track.length_m)
    n_z = max(1, int(round(cfg.canopy_per_km * travel / 1000.0)))
    lo_s, hi_s = 0.2 * travel, 0.85 * travel
    placed: list[tuple[float, float]] = []
    for _ in range(20 * n_z):
        if len(zones) >= n_z or travel < 10.0:
            break
        zl = min(float(rng.uniform(*cfg.canopy_length_m)), 0.4 * travel)
        z0 = float(rng.uniform(lo_s, max(hi_s - zl, lo_s + 0.1)))
        if any(z0 < p1 + 25.0 and z0 + zl > p0 - 25.0 for p0, p1 in placed):
            continue
        placed.append((z0, z0 + zl))
        arcade = rng.random() < 0.3
        height = float(rng.uniform(4.5, 7.0))
        zones.append((z0, z0 + zl, height, 1.0 if arcade else 0.0))
        ss = np.arange(z0, z0 + zl, 2.0)
        ne, psi, _ = track.at(ss)
        for k in range(ss.size):
            t_ax = np.array([np.cos(psi[k]), np.sin(psi[k]), 0.0])
            r_ax = np.array([-np.sin(psi[k]), np.cos(psi[k]), 0.0])
            c0 = np.array([ne[k, 0], ne[k, 1], -height]) - 8.0 * r_ax - 0.05 * t_ax
            b.rect(c0, 2.1 * t_ax, (8.0 + cfg.curb_offset_m + 3.0) * r_ax,
                   "arcade" if arcade else "canopy")  # fmt: skip
    return Scene(
        p0=np.array(b.p0),
        u=np.array(b.u),
        v=np.array(b.v),
        material=np.array(b.mat, dtype=np.int64),
        sphere_center=np.array(spheres_c).reshape(-1, 3),
        sphere_radius=np.array(spheres_r, dtype=float),
        mask_zones=np.array(zones, dtype=float).reshape(-1, 4),
        foliage_density_per_m=cfg.tree_density_per_m,
    )


def _block(
    b: _Builder,
    rng: np.random.Generator,
    start: np.ndarray,
    t_ax: np.ndarray,
    r_ax: np.ndarray,
    dist: float,
    length: float,
    height_range: tuple[float, float],
    z_base: float,
) -> None:
    """One building: facade, windows, balconies, gable walls and a pitched roof.

    ``start`` is on the track line at ground level; ``r_ax`` points from the track to the
    facade; ``z_base`` is the height of the ground at the facade (the sidewalk).
    """
    up = np.array([0.0, 0.0, -1.0])
    h = float(rng.uniform(*height_range))
    foot = start + dist * r_ax + z_base * up
    tg = h - z_base
    b.rect(foot, length * t_ax, tg * up, "facade")
    depth = 12.0
    b.rect(foot, depth * r_ax, tg * up, "gable")
    b.rect(foot + length * t_ax, depth * r_ax, tg * up, "gable")
    # pitched roof: from the eave up to the ridge over half the depth
    rise = float(rng.uniform(2.0, 5.0))
    b.rect(foot + tg * up, length * t_ax, 0.5 * depth * r_ax + rise * up, "roof")
    # windows: floors every 3 m from 1 m; bays every 3 m; glass 2 cm in front of the facade
    n_floor = int((tg - 1.5) // 3.0)
    n_bay = int((length - 1.0) // 3.0)
    front = -0.02 * r_ax
    balcony_floors = {f for f in range(1, n_floor) if rng.random() < 0.35}
    for f in range(n_floor):
        zf = 1.0 + 3.0 * f
        for k in range(n_bay):
            x = 1.0 + 3.0 * k + 0.9
            b.rect(foot + x * t_ax + zf * up + front, 1.2 * t_ax, 1.6 * up, "glass")
        if f in balcony_floors and n_bay > 0:
            # a slab 1 m deep along the facade with a 1 m high front parapet
            x0 = 1.0
            bl = max(length - 2.0, 1.0)
            slab = foot + x0 * t_ax + (zf - 0.2) * up - 1.0 * r_ax
            b.rect(slab, bl * t_ax, 1.0 * r_ax, "balcony")
            b.rect(slab, bl * t_ax, 1.0 * up, "balcony")
