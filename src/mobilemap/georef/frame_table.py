"""The output frame as a polynomial of the local offset, per track segment.

The track is cut into segments within ``track_m`` (100 m) of their first epoch, the segment's
base point. Every point georeferenced in one of the segment's intervals lies within about
``track_m`` + the scanner's reach of the base, and there the map ECEF -> output frame
(:func:`mobilemap.georef.output.ecef2output`: projection or geographic coordinates and
ellipsoidal height) is smooth on the scale of the Earth's radius R. In the base's NED axes,
with ``s = u / half_m`` the scaled offset,

- the coordinates are the cubic in ``s`` through the frame's values on a 4 x 4 x 4 Chebyshev
  grid of the cube ``|u_k| <= half_m`` (pyproj evaluated there, least squares); the next term of
  the Taylor series is about ``|u|^4 / R^3``: 1.5e-11 m at 250 m, 4e-9 m at 1 km;
- the covariance axes (:func:`mobilemap.georef.output.output_axes`: ENU at the point, turned
  by the meridian convergence and scaled by the grid scale factor) are the quadratic through
  the same grid, relative error about ``(|u| / R)^3``, below 1e-13 at 250 m.

Every segment's fit is checked against the exact frame on a 5 x 5 x 5 grid of the cube
(corners included): :func:`frame_table` returns None (and the caller uses the exact per-point
path) when the coordinates are off by more than ``tol_m`` or the axes by more than ``tol_axes``,
or for orthometric heights (a geoid grid is interpolated piecewise; not fitted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.georef.interpolate import TrajTable
from mobilemap.georef.kernel import monomials
from mobilemap.georef.output import OutputFrame, ecef2output, output_axes

__all__ = ["FrameTable", "frame_table"]

Float = NDArray[np.float64]
_NODES = np.cos((2.0 * np.arange(4) + 1.0) * np.pi / 8.0)  # Chebyshev nodes on [-1, 1]
_CHECK = np.linspace(-1.0, 1.0, 5)


@dataclass(frozen=True, eq=False)
class FrameTable:
    """Per-segment polynomials of the output frame (see the module docstring).

    Attributes
    ----------
    frame : OutputFrame
    seg : (N - 1,) int64, segment of every trajectory interval.
    xb : (S, 3) m, ECEF base point of each segment.  cenb : (S, 3, 3) ``R_e^n`` at the base.
    outb : (S, 3) the frame's coordinates of the base.
    cx : (S, 3, 20) cubic coefficients of the coordinates minus ``outb`` (monomial order of
        :func:`mobilemap.georef.kernel.monomials`).
    cm : (S, 9, 10) quadratic coefficients of the row-major 3 x 3 covariance axes.
    half_m : float, m, half side of the fitted cube.
    err_m, err_axes : float, worst misfit at the check grid (frame units: m, or degrees for
        geographic longitude/latitude; axes: absolute).
    """

    frame: OutputFrame
    seg: NDArray[np.int64]
    xb: Float
    cenb: Float
    outb: Float
    cx: Float
    cm: Float
    half_m: float
    err_m: float
    err_axes: float


@njit(cache=True)
def _segments(xe: Float, track_m: float) -> NDArray[np.int64]:
    """Segment of every interval: a new one when an epoch is ``track_m`` from the base."""
    n = xe.shape[0]
    seg = np.empty(max(n - 1, 0), dtype=np.int64)
    base = 0
    k = 0
    for i in range(n - 1):
        d2 = 0.0
        for c in range(3):
            d2 += (xe[i, c] - xe[base, c]) ** 2
        if d2 > track_m * track_m:
            base = i
            k += 1
        seg[i] = k
    return seg


def frame_table(
    table: TrajTable,
    frame: OutputFrame,
    *,
    track_m: float = 100.0,
    half_m: float = 250.0,
    tol_m: float = 1e-6,
    tol_axes: float = 1e-9,
) -> FrameTable | None:
    """Fit the output frame per segment of the trajectory ``table`` (module docstring).

    Returns
    -------
    FrameTable, or None for ECEF (nothing to fit), orthometric heights, or a fit off by more
    than ``tol_m`` (coordinates; 1e-6 m is 1e-11 deg for geographic) or ``tol_axes``.
    """
    if frame.kind == "ecef" or frame.height == "orthometric":
        return None
    lat, lon, h = table.pos[:, 0], table.pos[:, 1], table.pos[:, 2]
    xe = np.stack(frames.geodetic2ecef(lat, lon, h), axis=-1)
    seg = _segments(np.ascontiguousarray(xe), float(track_m))
    first = np.flatnonzero(np.r_[True, np.diff(seg) != 0]) if seg.size else np.zeros(1, int)
    xb = xe[first]
    cenb = frames.dcm_ecef2ned(lat[first], lon[first])
    n_seg = first.size
    g = np.meshgrid(_NODES, _NODES, _NODES, indexing="ij")
    fit_s = np.stack([a.ravel() for a in g], axis=-1)  # (64, 3)
    g = np.meshgrid(_CHECK, _CHECK, _CHECK, indexing="ij")
    chk_s = np.stack([a.ravel() for a in g], axis=-1)  # (125, 3)
    s_all = np.concatenate([np.zeros((1, 3)), fit_s, chk_s])
    # ECEF of every (segment, node): base + R_n^e u
    u = s_all * half_m
    p = xb[:, None, :] + np.einsum("sji,kj->ski", cenb, u)
    flat = p.reshape(-1, 3)
    vals, _ = ecef2output(flat, None, frame)
    vals = vals.reshape(n_seg, -1, 3)
    axes = output_axes(flat, frame).reshape(n_seg, -1, 9)
    outb = vals[:, 0]
    nf = fit_s.shape[0]
    v3 = monomials(fit_s)
    cx = np.einsum("qk,skc->scq", np.linalg.pinv(v3), vals[:, 1 : 1 + nf] - outb[:, None])
    cm = np.einsum("qk,ske->seq", np.linalg.pinv(v3[:, :10]), axes[:, 1 : 1 + nf])
    vc = monomials(chk_s)
    got = outb[:, None] + np.einsum("scq,kq->skc", cx, vc)
    err_m = float(np.max(np.abs(got - vals[:, 1 + nf :])))
    got_ax = np.einsum("seq,kq->ske", cm, vc[:, :10])
    err_axes = float(np.max(np.abs(got_ax - axes[:, 1 + nf :])))
    tol = tol_m if frame.kind != "geographic" else tol_m / 111_000.0
    if not (err_m <= tol and err_axes <= tol_axes):
        return None
    return FrameTable(
        frame=frame,
        seg=np.ascontiguousarray(seg),
        xb=np.ascontiguousarray(xb),
        cenb=np.ascontiguousarray(cenb),
        outb=np.ascontiguousarray(outb),
        cx=np.ascontiguousarray(cx),
        cm=np.ascontiguousarray(cm),
        half_m=float(half_m),
        err_m=err_m,
        err_axes=err_axes,
    )
