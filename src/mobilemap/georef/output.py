"""From ECEF to the output frame, coordinates and covariances (DESIGN.md section 2, frame ``g``).

Output frames (:class:`OutputFrame`):

- ``projected``: a map projection through pyproj (``EPSG:4979`` -> the CRS, easting and northing)
  with the **ellipsoidal** height as third coordinate, as the simulator writes its truth
  (``"EPSG:2154"`` means Lambert-93 + WGS84/GRS80 ellipsoidal height), or the **orthometric**
  height when the CRS is compound with a vertical CRS (``"EPSG:2154+5720"``) and PROJ has the
  geoid grid; otherwise :class:`~mobilemap.errors.ConfigError` says what is missing.
  The covariance is turned from local ENU into grid axes by the meridian convergence gamma
  (:func:`mobilemap.frames.meridian_convergence`: grid north is true north turned clockwise by
  gamma, so ``E_g = e cos g - n sin g``, ``N_g = e sin g + n cos g``) and its horizontal part is
  scaled by the point scale factor ``k`` of the (conformal) projection times the height
  reduction ``R / (R + h)`` (``apply_scale``; k - 1 is a few 1e-4 in Lambert-93 and h / R a few
  1e-5: negligible changes of a sigma, but consistent ones).
- ``geographic``: longitude, latitude in degrees and ellipsoidal height; covariance in local ENU
  metres (a covariance in degrees is of no use to anyone).
- ``ecef``: WGS84 ECEF (EPSG:4978).
- ``enu``: local East-North-Up about a given origin.

Gamma and k are evaluated with pyproj on a subsample of each block and fitted by a plane in
(lon, lat), checked at the subsample (falls back to every point if the fit is off by more than
1e-7 rad or 1e-7 in scale): the projection factors cost ~0.5 us a point otherwise.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.errors import ConfigError

__all__ = ["OutputFrame", "ecef2output", "grid_factors", "output_axes", "resolve_output"]

Float = NDArray[np.float64]
_SUB = 257  # subsample stride for the projection factors


@dataclass(frozen=True)
class OutputFrame:
    """Where the cloud is written.

    Attributes
    ----------
    kind : {"projected", "geographic", "ecef", "enu"}
    crs : str, the pyproj CRS for projected/geographic ("" otherwise).
    height : {"ellipsoidal", "orthometric"}
    origin : (lat_rad, lon_rad, h_m) of the ENU frame, or None.
    apply_scale : bool, scale the horizontal covariance by the projection's scale factor.
    """

    kind: Literal["projected", "geographic", "ecef", "enu"]
    crs: str = ""
    height: Literal["ellipsoidal", "orthometric"] = "ellipsoidal"
    origin: tuple[float, float, float] | None = None
    apply_scale: bool = True

    @classmethod
    def enu(cls, lat0_rad: float, lon0_rad: float, h0_m: float) -> OutputFrame:
        return cls(kind="enu", origin=(float(lat0_rad), float(lon0_rad), float(h0_m)))

    @classmethod
    def ecef(cls) -> OutputFrame:
        return cls(kind="ecef", crs="EPSG:4978")

    def wkt(self) -> str:
        """WKT2 of the frame (an engineering CRS with the origin in a remark for ENU)."""
        import pyproj

        if self.kind == "enu":
            assert self.origin is not None
            lat, lon, h = self.origin
            return (
                'ENGCRS["local ENU",EDATUM["topocentric origin on WGS84"],'
                'CS[Cartesian,3],AXIS["east (E)",east],AXIS["north (N)",north],'
                'AXIS["up (U)",up],LENGTHUNIT["metre",1],'
                f'REMARK["origin lat {np.rad2deg(lat):.12f} deg, lon {np.rad2deg(lon):.12f} deg,'
                f' h {h:.4f} m (WGS84 ellipsoidal)"]]'
            )
        c = pyproj.CRS.from_user_input(self.crs)
        if self.kind in ("projected", "geographic") and self.height == "ellipsoidal":
            c = c.to_3d()
        return str(c.to_wkt())


def resolve_output(
    crs: str | OutputFrame, height: Literal["ellipsoidal", "orthometric"] = "ellipsoidal"
) -> OutputFrame:
    """An :class:`OutputFrame` from a CRS string (as in ``project.toml``) or a frame.

    Raises
    ------
    ConfigError
        Unknown CRS, an ENU frame without origin, or an orthometric height that cannot be had.
    """
    import pyproj

    if isinstance(crs, OutputFrame):
        frame = crs
    else:
        if crs.strip().lower() in ("ecef", "epsg:4978"):
            return OutputFrame.ecef()
        if crs.strip().lower() == "enu":
            raise ConfigError("output frame 'enu' needs an origin: use OutputFrame.enu(...)")
        try:
            c = pyproj.CRS.from_user_input(crs)
        except pyproj.exceptions.CRSError as exc:
            raise ConfigError(f"output CRS {crs!r} unknown to pyproj ({exc})") from None
        if c.is_geocentric:
            return OutputFrame.ecef()
        horiz = c.sub_crs_list[0] if c.is_compound else c
        kind: Literal["projected", "geographic"] = (
            "projected" if horiz.is_projected else "geographic"
        )
        frame = OutputFrame(kind=kind, crs=crs, height=height)
    if frame.kind == "enu" and frame.origin is None:
        raise ConfigError("output frame 'enu' needs an origin (lat_rad, lon_rad, h_m)")
    if frame.kind in ("projected", "geographic"):
        c = pyproj.CRS.from_user_input(frame.crs)
        if frame.height == "orthometric":
            if not c.is_compound:
                raise ConfigError(
                    f"orthometric heights asked for with {frame.crs!r}, which has no vertical "
                    "CRS: give a compound CRS such as 'EPSG:2154+5720' (Lambert-93 + NGF-IGN69), "
                    "or use height = 'ellipsoidal'"
                )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # the ConfigError below says it
                grp = pyproj.transformer.TransformerGroup("EPSG:4979", c, always_xy=True)
            if not grp.best_available or not grp.transformers:
                missing = sorted(
                    {g.short_name for op in grp.unavailable_operations for g in op.grids}
                    if grp.unavailable_operations
                    else set()
                )
                raise ConfigError(
                    f"orthometric heights in {frame.crs!r} need the geoid grid(s) {missing} "
                    "that PROJ cannot find: install them (projsync --file <name>, or "
                    "PROJ_NETWORK=ON) or use height = 'ellipsoidal'"
                )
        elif c.is_compound:
            raise ConfigError(
                f"{frame.crs!r} is compound (it has a vertical CRS) but height = 'ellipsoidal':"
                " give the horizontal CRS alone or ask for orthometric heights"
            )
    return frame


def grid_factors(
    crs: Any, lon_rad: Float, lat_rad: Float, *, fit: bool = True
) -> tuple[Float, Float]:
    """Meridian convergence (rad, sign of :func:`frames.meridian_convergence`) and scale factor.

    Evaluated by pyproj on a subsample and fitted by a plane in (lon, lat) when that is within
    1e-7 of pyproj there; at every point otherwise (always when ``fit`` is False).
    """
    import pyproj

    lon = np.asarray(lon_rad, dtype=np.float64)
    lat = np.asarray(lat_rad, dtype=np.float64)
    c = pyproj.CRS.from_user_input(crs)
    if c.is_compound:
        c = c.sub_crs_list[0]
    if not c.is_projected:
        return np.zeros(lon.shape), np.ones(lon.shape)
    proj = pyproj.Proj(c)

    def exact(lo: Float, la: Float) -> tuple[Float, Float]:
        f = proj.get_factors(np.degrees(lo), np.degrees(la), errcheck=True)
        g = np.radians(np.asarray(f.meridian_convergence, dtype=np.float64))
        k = np.sqrt(
            np.asarray(f.meridional_scale, dtype=np.float64)
            * np.asarray(f.parallel_scale, dtype=np.float64)
        )
        return np.reshape(g, lo.shape), np.reshape(k, lo.shape)

    if lon.size <= 4 * _SUB or not fit:
        return exact(lon, lat)
    sub = np.unique(np.concatenate([np.arange(0, lon.size, _SUB), [lon.size - 1]]))
    g_s, k_s = exact(lon[sub], lat[sub])
    lo0, la0 = float(lon[sub].mean()), float(lat[sub].mean())
    a = np.stack([np.ones(sub.size), lon[sub] - lo0, lat[sub] - la0], axis=-1)
    cg, *_ = np.linalg.lstsq(a, g_s, rcond=None)
    ck, *_ = np.linalg.lstsq(a, k_s, rcond=None)
    if np.max(np.abs(a @ cg - g_s)) > 1e-7 or np.max(np.abs(a @ ck - k_s)) > 1e-7:
        return exact(lon, lat)
    b = np.stack([np.ones(lon.size), lon - lo0, lat - la0], axis=-1)
    return b @ cg, b @ ck


def _rotate_cov6(cov6: Float, r: Float) -> Float:
    """(M, 6) covariances rotated by (M, 3, 3) or (3, 3) ``r``: ``r S r^T``."""
    from mobilemap.georef.uncertainty import cov6_to_full, full_to_cov6

    s = cov6_to_full(cov6)
    return full_to_cov6(r @ s @ np.swapaxes(r, -1, -2) if r.ndim == 3 else r @ s @ r.T)


def ecef2output(
    xyz_ecef_m: Float, cov6_ecef_m2: Float | None, frame: OutputFrame
) -> tuple[Float, Float | None]:
    """ECEF points (and covariances) to the output frame.

    Parameters
    ----------
    xyz_ecef_m : (M, 3) m
    cov6_ecef_m2 : (M, 6) m^2 (xx, yy, zz, xy, xz, yz) in ECEF, or None.
    frame : OutputFrame (from :func:`resolve_output`).

    Returns
    -------
    xyz : (M, 3) in the frame (m; degrees for geographic lon/lat).
    cov6 : (M, 6) m^2 in the frame's axes (ENU / grid E, N, Up), or None.
    """
    import pyproj

    p = np.asarray(xyz_ecef_m, dtype=np.float64)
    if frame.kind == "ecef":
        return p.copy(), None if cov6_ecef_m2 is None else np.array(cov6_ecef_m2, dtype=float)
    if frame.kind == "enu":
        assert frame.origin is not None
        lat0, lon0, h0 = frame.origin
        e, n, u = frames.ecef2enu(p[:, 0], p[:, 1], p[:, 2], lat0, lon0, h0)
        xyz = np.stack([e, n, u], axis=-1)
        if cov6_ecef_m2 is None:
            return xyz, None
        r = frames.dcm_ned2enu() @ frames.dcm_ecef2ned(lat0, lon0)
        return xyz, _rotate_cov6(cov6_ecef_m2, r)
    lat, lon, h = frames.ecef2geodetic(p[:, 0], p[:, 1], p[:, 2])
    lat, lon, h = np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)
    c = pyproj.CRS.from_user_input(frame.crs)
    if frame.height == "orthometric":
        tr = pyproj.Transformer.from_crs("EPSG:4979", c, always_xy=True, only_best=True)
        x, y, z = tr.transform(np.rad2deg(lon), np.rad2deg(lat), h, errcheck=True)
    elif frame.kind == "geographic":
        x, y, z = np.rad2deg(lon), np.rad2deg(lat), h
    else:
        tr = pyproj.Transformer.from_crs("EPSG:4979", c, always_xy=True)
        x, y = tr.transform(np.rad2deg(lon), np.rad2deg(lat), errcheck=True)
        z = h
    xyz = np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)], axis=-1)
    if cov6_ecef_m2 is None:
        return xyz, None
    return xyz, _rotate_cov6(cov6_ecef_m2, _axes(lat, lon, h, frame, c, fit=True))


def _axes(lat: Float, lon: Float, h: Float, frame: OutputFrame, c: Any, *, fit: bool) -> Float:
    """(M, 3, 3) rotation (and grid scaling) from ECEF to the frame's axes at geodetic points."""
    # ECEF -> local ENU at each point
    r = np.einsum("ij,njk->nik", frames.dcm_ned2enu(), frames.dcm_ecef2ned(lat, lon))
    if frame.kind == "projected":
        g, k = grid_factors(c, lon, lat, fit=fit)
        cg, sg = np.cos(g), np.sin(g)
        # grid metres per ground metre: the projection's k times the height reduction to the
        # ellipsoid R / (R + h) (R the Gaussian radius; 2e-5 at 150 m)
        m_r, n_r = frames.radii_of_curvature(lat)
        rg = np.sqrt(m_r * n_r)
        kk = k * rg / (rg + h) if frame.apply_scale else np.ones_like(k)
        rot = np.zeros((lat.size, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1] = kk * cg, -kk * sg  # E_g = k (e cos g - n sin g)
        rot[:, 1, 0], rot[:, 1, 1] = kk * sg, kk * cg  # N_g = k (e sin g + n cos g)
        rot[:, 2, 2] = 1.0
        r = rot @ r
    return np.asarray(r)


def output_axes(xyz_ecef_m: Float, frame: OutputFrame) -> Float:
    """(M, 3, 3) the matrix ``T`` with ``cov_frame = T cov_ecef T^T`` of :func:`ecef2output`.

    Grid factors are evaluated by pyproj at every point (no plane fit).
    """
    import pyproj

    p = np.asarray(xyz_ecef_m, dtype=np.float64).reshape(-1, 3)
    if frame.kind == "ecef":
        return np.broadcast_to(np.eye(3), (p.shape[0], 3, 3)).copy()
    if frame.kind == "enu":
        assert frame.origin is not None
        lat0, lon0, _ = frame.origin
        r = frames.dcm_ned2enu() @ frames.dcm_ecef2ned(lat0, lon0)
        return np.broadcast_to(r, (p.shape[0], 3, 3)).copy()
    lat, lon, h = frames.ecef2geodetic(p[:, 0], p[:, 1], p[:, 2])
    lat, lon, h = np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)
    return _axes(lat, lon, h, frame, pyproj.CRS.from_user_input(frame.crs), fit=False)
