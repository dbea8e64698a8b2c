"""Output frames: projected / ECEF / ENU agree; the convergence sign; orthometric errors."""

from __future__ import annotations

import warnings

import numpy as np
import pyproj
import pytest

from mobilemap import frames
from mobilemap.errors import ConfigError
from mobilemap.georef.output import OutputFrame, ecef2output, grid_factors, resolve_output
from mobilemap.georef.uncertainty import cov6_to_full, full_to_cov6

LAT0, LON0, H0 = np.deg2rad(48.58), np.deg2rad(7.75), 150.0  # east of Lambert-93's 3 deg E


def sample(n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    e, nn, u = rng.uniform(-300, 300, n), rng.uniform(-300, 300, n), rng.uniform(-5, 20, n)
    xyz = np.stack(frames.enu2ecef(e, nn, u, LAT0, LON0, H0), axis=-1)
    a = rng.standard_normal((n, 3, 3)) * 0.05
    return xyz, full_to_cov6(a @ np.swapaxes(a, 1, 2))


def test_frames_agree() -> None:
    xyz, cov = sample()
    p_e, c_e = ecef2output(xyz, cov, resolve_output("ecef"))
    np.testing.assert_array_equal(p_e, xyz)
    enu = OutputFrame.enu(LAT0, LON0, H0)
    p_l, c_l = ecef2output(xyz, cov, enu)
    back = np.stack(frames.enu2ecef(p_l[:, 0], p_l[:, 1], p_l[:, 2], LAT0, LON0, H0), axis=-1)
    np.testing.assert_allclose(back, xyz, atol=1e-8)
    p_g, c_g = ecef2output(xyz, cov, resolve_output("EPSG:2154"))
    tr = pyproj.Transformer.from_crs("EPSG:2154", "EPSG:4979", always_xy=True)
    lon, lat = tr.transform(p_g[:, 0], p_g[:, 1])
    back = np.stack(frames.geodetic2ecef(np.deg2rad(lat), np.deg2rad(lon), p_g[:, 2]), axis=-1)
    np.testing.assert_allclose(back, xyz, atol=1e-6)
    # sigma_3d: rotations keep the trace; the projection scales the horizontal part by k
    tr_e = c_e[:, :3].sum(1)
    np.testing.assert_allclose(c_l[:, :3].sum(1), tr_e, rtol=1e-10)
    assert c_g is not None and c_l is not None
    g, k = grid_factors("EPSG:2154", np.full(1, LON0), np.full(1, LAT0))
    assert 0.999 < k[0] < 1.0
    # vertical variance unchanged; horizontal trace of ENU (at the point ~ at the origin) * k^2
    np.testing.assert_allclose(c_g[:, 2], c_l[:, 2], rtol=1e-3)
    np.testing.assert_allclose(
        c_g[:, 0] + c_g[:, 1], (c_l[:, 0] + c_l[:, 1]) * k[0] ** 2, rtol=1e-3
    )
    # unscaled: pure rotation
    _, c_u = ecef2output(
        xyz, cov, OutputFrame(kind="projected", crs="EPSG:2154", apply_scale=False)
    )
    assert c_u is not None
    np.testing.assert_allclose(c_u[:, :3].sum(1), tr_e, rtol=1e-10)


def test_grid_covariance_follows_projected_displacements() -> None:
    """A covariance goes through the projection like a small displacement (convergence sign)."""
    frame = resolve_output("EPSG:2154")
    p0 = np.stack(frames.geodetic2ecef(LAT0, LON0, H0))[None]
    g, k = grid_factors("EPSG:2154", np.full(1, LON0), np.full(1, LAT0))
    assert g[0] > 0.05  # 7.75 deg E is east of the 3 deg central meridian: gamma > 0
    x0, _ = ecef2output(p0, None, frame)
    j = np.empty((3, 3))
    for c, d_enu in enumerate(np.eye(3)):
        p1 = np.stack(frames.enu2ecef(*(d_enu * 0.5), LAT0, LON0, H0), axis=-1)[None]
        x1, _ = ecef2output(p1, None, frame)
        j[:, c] = (x1[0] - x0[0]) / 0.5
    # true north goes to grid azimuth -gamma
    assert np.arctan2(j[0, 1], j[1, 1]) == pytest.approx(-g[0], abs=1e-6)
    cov_enu = np.diag([0.01, 0.04, 0.09]) + 0.005 * (np.ones((3, 3)) - np.eye(3))
    r = frames.dcm_ned2enu() @ frames.dcm_ecef2ned(LAT0, LON0)
    cov_e = full_to_cov6(r.T @ cov_enu @ r)[None]
    _, cg = ecef2output(p0, cov_e, frame)
    assert cg is not None
    np.testing.assert_allclose(cov6_to_full(cg)[0], j @ cov_enu @ j.T, rtol=1e-5, atol=1e-9)


def test_orthometric_needs_compound_and_grid() -> None:
    with pytest.raises(ConfigError, match="vertical"):
        resolve_output("EPSG:2154", height="orthometric")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        grp = pyproj.transformer.TransformerGroup("EPSG:4979", "EPSG:2154+5720", always_xy=True)
    if grp.best_available:
        pytest.skip("this PROJ has the NGF-IGN69 geoid grid")
    with pytest.raises(ConfigError, match="geoid"):
        resolve_output("EPSG:2154+5720", height="orthometric")
    with pytest.raises(ConfigError, match="compound"):
        resolve_output("EPSG:2154+5720")
    with pytest.raises(ConfigError, match="origin"):
        resolve_output("enu")
    with pytest.raises(ConfigError, match="unknown"):
        resolve_output("EPSG:999999")


def test_wkt_and_plane_fit() -> None:
    c = pyproj.CRS.from_wkt(resolve_output("EPSG:2154").wkt())
    assert c.is_projected and len(c.axis_info) == 3
    assert "ENGCRS" in OutputFrame.enu(LAT0, LON0, H0).wkt()
    rng = np.random.default_rng(1)
    lon = LON0 + rng.uniform(-2e-4, 2e-4, 5000)
    lat = LAT0 + rng.uniform(-2e-4, 2e-4, 5000)
    g, k = grid_factors("EPSG:2154", lon, lat)
    ge = np.radians(
        pyproj.Proj("EPSG:2154").get_factors(np.degrees(lon), np.degrees(lat)).meridian_convergence
    )
    np.testing.assert_allclose(g, ge, atol=1e-7)
    np.testing.assert_allclose(
        g[:3],
        [frames.meridian_convergence("EPSG:2154", lon[i], lat[i]) for i in range(3)],
        atol=1e-7,
    )
