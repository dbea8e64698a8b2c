"""Pin every frame and rotation convention of mobilemap.frames."""

from __future__ import annotations

import numpy as np
import pymap3d
import pyproj
import pytest
from scipy.spatial.transform import Rotation

from mobilemap import frames as fr
from mobilemap.errors import ValidationError

D = np.radians
# One float64 ulp of an ECEF coordinate (|x| < 8.4e6 m) is 9.3e-10 m: round trips through
# ECEF carry a few of them (see test_geodetic_round_trip_random).
ULP_ECEF = float(np.spacing(6.5e6))


def _grid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lat = D(np.r_[-90.0, -89.9999, -60, -45, -1e-9, 0, 1e-9, 30, 45, 60, 89.9999, 90])
    lon = D(np.r_[-180.0, -179.9999, -90, 0, 1e-9, 90, 179.9999, 180])
    h = np.r_[-6000.0, -100, 0, 100, 1e4, 1e5]
    g = np.meshgrid(lat, lon, h, indexing="ij")
    return g[0].ravel(), g[1].ravel(), g[2].ravel()


def _lat_lon_err_m(lat, lon, lat2, lon2):
    m, n = fr.radii_of_curvature(lat)
    return np.abs(lat2 - lat) * m, np.abs(fr.wrap_angle(lon2 - lon)) * n * np.cos(lat)


# --- constants and ellipsoid ---------------------------------------------------------------------


def test_wgs84_constants():
    assert fr.WGS84_A == 6378137.0
    assert fr.WGS84_F == pytest.approx(1 / 298.257223563, rel=1e-15)
    assert fr.WGS84_E2 == pytest.approx(6.69437999014e-3, rel=1e-11)
    assert fr.OMEGA_IE == 7.292115e-5


def test_radii_of_curvature_eq_4_8():
    m, n = fr.radii_of_curvature(np.r_[0.0, np.pi / 2, D(45.0)])
    a, e2 = fr.WGS84_A, fr.WGS84_E2
    # Equator: M = a (1 - e^2), N = a; pole: M = N = a / sqrt(1 - e^2) = a^2 / b.
    assert m[0] == pytest.approx(a * (1 - e2), abs=1e-6)
    assert n[0] == pytest.approx(a, abs=1e-6)
    assert m[1] == pytest.approx(a**2 / fr.WGS84_B, abs=1e-6)
    assert n[1] == pytest.approx(a**2 / fr.WGS84_B, abs=1e-6)
    # Textbook values at 45 deg.
    assert m[2] == pytest.approx(6367381.816, abs=1e-3)
    assert n[2] == pytest.approx(6388838.290, abs=1e-3)


# --- geodetic / ECEF ---------------------------------------------------------------------------


def test_geodetic2ecef_known_points():
    x, y, z = fr.geodetic2ecef(np.r_[0.0, 0, np.pi / 2], np.r_[0.0, np.pi / 2, 0], np.r_[0, 10, 0])
    np.testing.assert_allclose(x, [fr.WGS84_A, 0, 0], atol=1e-9)
    np.testing.assert_allclose(y, [0, fr.WGS84_A + 10, 0], atol=1e-9)
    np.testing.assert_allclose(z, [0, 0, fr.WGS84_B], atol=1e-9)
    # Scalars come back as floats.
    x0, _, _ = fr.geodetic2ecef(0.0, 0.0, 0.0)
    assert isinstance(x0, float)


def test_geodetic_round_trip_grid():
    lat, lon, h = _grid()
    x, y, z = fr.geodetic2ecef(lat, lon, h)
    lat2, lon2, h2 = fr.ecef2geodetic(x, y, z)
    e_lat, e_lon = _lat_lon_err_m(lat, lon, lat2, lon2)
    assert e_lat.max() < 1e-9
    assert e_lon.max() < 1e-9
    assert np.abs(h2 - h).max() < 2 * ULP_ECEF
    # Poles come back exactly at +/-90 deg, the equator at 0.
    assert np.all(lat2[lat == np.pi / 2] == np.pi / 2)
    assert np.all(lat2[lat == -np.pi / 2] == -np.pi / 2)
    assert np.all(np.abs(lat2[lat == 0]) < 1e-17)
    x2, y2, z2 = fr.geodetic2ecef(lat2, lon2, h2)
    assert max(np.abs(x2 - x).max(), np.abs(y2 - y).max(), np.abs(z2 - z).max()) < 2 * ULP_ECEF


def test_geodetic_round_trip_random():
    rng = np.random.default_rng(7)
    lat = rng.uniform(-np.pi / 2, np.pi / 2, 20000)
    lon = rng.uniform(-np.pi, np.pi, 20000)
    h = rng.uniform(-1e4, 1e5, 20000)
    lat2, lon2, h2 = fr.ecef2geodetic(*fr.geodetic2ecef(lat, lon, h))
    e_lat, e_lon = _lat_lon_err_m(lat, lon, lat2, lon2)
    # Float64 floor: a few ulps of 6.4e6 m, from the forward and inverse roundings together.
    assert e_lat.max() < 3 * ULP_ECEF
    assert e_lon.max() < 1e-9
    assert np.abs(h2 - h).max() < 5 * ULP_ECEF
    assert np.median(np.abs(h2 - h)) < 1e-9


def test_ecef2geodetic_converged_far_from_surface():
    # Low orbit and deep inside the Earth still converge (no iteration cap reached).
    lat = D(np.r_[10.0, 50.0, -80.0])
    lon = D(np.r_[20.0, -120.0, 170.0])
    h = np.r_[2.0e7, -3.0e6, 4.0e5]
    lat2, lon2, h2 = fr.ecef2geodetic(*fr.geodetic2ecef(lat, lon, h))
    np.testing.assert_allclose(lat2, lat, atol=1e-14)
    np.testing.assert_allclose(h2, h, atol=1e-7)


def test_ecef2geodetic_vs_pymap3d_and_pyproj():
    lat, lon, h = _grid()
    x, y, z = fr.geodetic2ecef(lat, lon, h)
    px, py, pz = pymap3d.geodetic2ecef(lat, lon, h, deg=False)
    np.testing.assert_allclose(np.c_[x, y, z], np.c_[px, py, pz], rtol=0, atol=1e-8)
    tr = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    qx, qy, qz = tr.transform(np.degrees(lon), np.degrees(lat), h)
    np.testing.assert_allclose(np.c_[x, y, z], np.c_[qx, qy, qz], rtol=0, atol=1e-6)
    # Inverse: pymap3d's closed form is good to ~1e-6 m; ours round trips to ~1e-9 m.
    plat, plon, ph = pymap3d.ecef2geodetic(x, y, z, deg=False)
    e_lat, e_lon = _lat_lon_err_m(plat, plon, *fr.ecef2geodetic(x, y, z)[:2])
    assert e_lat.max() < 1e-5 and e_lon.max() < 1e-5
    np.testing.assert_allclose(ph, fr.ecef2geodetic(x, y, z)[2], atol=1e-5)


# --- NED / ENU ---------------------------------------------------------------------------------


def test_dcm_ecef2ned_matches_annex_d():
    lat, lon = D(48.8), D(2.35)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    annex_d = np.array(
        [[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]],
    )
    r = fr.dcm_ecef2ned(lat, lon)
    np.testing.assert_allclose(r, annex_d, atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)
    # Vectorised shape.
    assert fr.dcm_ecef2ned(np.zeros((4, 2)), np.zeros((4, 2))).shape == (4, 2, 3, 3)
    # At (0, 0): north = +Z_e, east = +Y_e, down = -X_e.
    np.testing.assert_allclose(fr.dcm_ecef2ned(0.0, 0.0), [[0, 0, 1], [0, 1, 0], [-1, 0, 0]])


def test_dcm_ned2enu():
    np.testing.assert_array_equal(fr.dcm_ned2enu() @ [1.0, 2.0, 3.0], [2.0, 1.0, -3.0])


def test_ned_directions():
    lat0, lon0, h0 = D(45.0), D(7.0), 300.0
    # A point 100 m higher is d = -100.
    n, e, d = fr.geodetic2ned(lat0, lon0, h0 + 100.0, lat0, lon0, h0)
    np.testing.assert_allclose([n, e, d], [0, 0, -100.0], atol=1e-8)
    # A point slightly north has n > 0, slightly east e > 0.
    n, e, d = fr.geodetic2ned(lat0 + 1e-6, lon0 + 1e-6, h0, lat0, lon0, h0)
    assert n > 6.0 and e > 4.0 and abs(d) < 1e-3
    e2, n2, u2 = fr.geodetic2enu(lat0 + 1e-6, lon0 + 1e-6, h0, lat0, lon0, h0)
    np.testing.assert_allclose([e2, n2, u2], [e, n, -d], atol=1e-12)


@pytest.mark.parametrize(
    ("lat0_deg", "lon0_deg", "h0"),
    [
        (90.0, 0.0, 0.0),
        (-90.0, 45.0, 10.0),
        (0.0, 0.0, -50.0),
        (45.0, 180.0, 200.0),
        (-33.0, -179.9999, 1500.0),
        (0.0, -180.0, -400.0),
    ],
)
def test_ned_enu_round_trips(lat0_deg, lon0_deg, h0):
    rng = np.random.default_rng(3)
    lat0, lon0 = D(lat0_deg), D(lon0_deg)
    ned = rng.uniform(-5000, 5000, (500, 3))
    lat, lon, h = fr.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], lat0, lon0, h0)
    back = np.c_[fr.geodetic2ned(lat, lon, h, lat0, lon0, h0)]
    assert np.abs(back - ned).max() < 5 * ULP_ECEF
    x, y, z = fr.ned2ecef(ned[:, 0], ned[:, 1], ned[:, 2], lat0, lon0, h0)
    assert np.abs(np.c_[fr.ecef2ned(x, y, z, lat0, lon0, h0)] - ned).max() < 3 * ULP_ECEF
    enu = ned[:, [1, 0, 2]] * [1, 1, -1]
    lat2, lon2, h2 = fr.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, h0)
    e_lat, e_lon = _lat_lon_err_m(lat, lon, lat2, lon2)
    assert e_lat.max() < 3 * ULP_ECEF and e_lon.max() < 3 * ULP_ECEF
    assert np.abs(h2 - h).max() < 3 * ULP_ECEF
    assert np.abs(np.c_[fr.ecef2enu(x, y, z, lat0, lon0, h0)] - enu).max() < 3 * ULP_ECEF
    xe, ye, ze = fr.enu2ecef(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, h0)
    assert np.abs(np.c_[xe - x, ye - y, ze - z]).max() < 3 * ULP_ECEF


def test_ned_enu_vs_pymap3d():
    rng = np.random.default_rng(5)
    lat0, lon0, h0 = D(43.6), D(179.95), 150.0
    lat = lat0 + rng.uniform(-1e-3, 1e-3, 200)
    lon = lon0 + rng.uniform(-1e-3, 1e-3, 200)
    h = h0 + rng.uniform(-50, 50, 200)
    ours = np.c_[fr.geodetic2ned(lat, lon, h, lat0, lon0, h0)]
    theirs = np.c_[pymap3d.geodetic2ned(lat, lon, h, lat0, lon0, h0, deg=False)]
    np.testing.assert_allclose(ours, theirs, atol=1e-8)
    ours = np.c_[fr.geodetic2enu(lat, lon, h, lat0, lon0, h0)]
    theirs = np.c_[pymap3d.geodetic2enu(lat, lon, h, lat0, lon0, h0, deg=False)]
    np.testing.assert_allclose(ours, theirs, atol=1e-8)
    x, y, z = fr.geodetic2ecef(lat, lon, h)
    np.testing.assert_allclose(
        np.c_[fr.ecef2enu(x, y, z, lat0, lon0, h0)],
        np.c_[pymap3d.ecef2enu(x, y, z, lat0, lon0, h0, deg=False)],
        atol=1e-8,
    )
    e, n, u = fr.geodetic2enu(lat, lon, h, lat0, lon0, h0)
    np.testing.assert_allclose(
        np.c_[fr.enu2geodetic(e, n, u, lat0, lon0, h0)],
        np.c_[pymap3d.enu2geodetic(e, n, u, lat0, lon0, h0, deg=False)],
        atol=1e-9,
    )


# --- attitude ----------------------------------------------------------------------------------


def _random_rpy(rng, n):
    return np.c_[
        rng.uniform(-np.pi, np.pi, n),
        rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, n),
        rng.uniform(-np.pi, np.pi, n),
    ]


def test_rpy2dcm_vs_scipy_zyx():
    rng = np.random.default_rng(11)
    rpy = _random_rpy(rng, 1000)
    ref = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(fr.rpy2dcm(rpy), ref, atol=1e-14)
    assert fr.rpy2dcm(rpy.reshape(10, 100, 3)).shape == (10, 100, 3, 3)


def test_rpy2dcm_annex_d_elements():
    phi, theta, psi = D(12.0), D(-7.0), D(130.0)
    r = fr.rpy2dcm([phi, theta, psi])
    c, s = np.cos, np.sin
    # Annex D, element by element (its (2,3) and (3,2) entries carry misprints; the
    # product Rz Ry Rx has these).
    expected = np.array(
        [
            [
                c(theta) * c(psi),
                -c(phi) * s(psi) + c(psi) * s(phi) * s(theta),
                s(phi) * s(psi) + c(phi) * c(psi) * s(theta),
            ],
            [
                c(theta) * s(psi),
                c(phi) * c(psi) + s(phi) * s(theta) * s(psi),
                -s(phi) * c(psi) + c(phi) * s(theta) * s(psi),
            ],
            [-s(theta), c(theta) * s(phi), c(phi) * c(theta)],
        ]
    )
    np.testing.assert_allclose(r, expected, atol=1e-15)


def test_attitude_physical_meaning():
    x_b, y_b = np.r_[1.0, 0, 0], np.r_[0, 1.0, 0]
    # Yaw 90 deg: the nose (body x) points East.
    np.testing.assert_allclose(fr.rpy2dcm([0, 0, D(90)]) @ x_b, [0, 1, 0], atol=1e-15)
    # Pitch up 10 deg: the nose rises, i.e. its NED down component is negative.
    nose = fr.rpy2dcm([0, D(10), 0]) @ x_b
    assert nose[2] == pytest.approx(-np.sin(D(10)))
    assert nose[0] > 0
    # Roll right 10 deg: the right wing (body y) goes down (NED down positive).
    wing = fr.rpy2dcm([D(10), 0, 0]) @ y_b
    assert wing[2] == pytest.approx(np.sin(D(10)))


def test_dcm2rpy_round_trip_and_ranges():
    rng = np.random.default_rng(12)
    rpy = _random_rpy(rng, 2000)
    back = fr.dcm2rpy(fr.rpy2dcm(rpy))
    np.testing.assert_allclose(fr.wrap_angle(back - rpy), 0.0, atol=1e-12)
    assert np.all(back[:, 2] >= -np.pi) and np.all(back[:, 2] < np.pi)
    # Yaw exactly +180 deg comes back as -180 deg ([-pi, pi)).
    assert fr.dcm2rpy(fr.rpy2dcm([0.0, 0.0, np.pi]))[2] == pytest.approx(-np.pi)


def test_dcm2rpy_near_and_at_gimbal_lock():
    for pitch in (D(89.999), D(-89.999), D(89.9999999)):
        rpy = np.r_[D(20.0), pitch, D(-150.0)]
        back = fr.dcm2rpy(fr.rpy2dcm(rpy))
        tol = 1e-15 / np.cos(pitch) + 1e-12
        np.testing.assert_allclose(fr.wrap_angle(back - rpy), 0.0, atol=tol)
    for pitch in (np.pi / 2, -np.pi / 2):
        r = fr.rpy2dcm([D(20.0), pitch, D(-150.0)])
        back = fr.dcm2rpy(r)
        assert back[0] == 0.0
        assert back[1] == pytest.approx(pitch)
        # The rotation itself is preserved.
        np.testing.assert_allclose(fr.rpy2dcm(back), r, atol=1e-12)


def test_wrap_angle():
    a = np.r_[-np.pi, np.pi, 3 * np.pi, -3 * np.pi, 0.0, -1e-10, 7.0, -7.0, -np.pi - 4e-16]
    w = fr.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(w[:4], -np.pi)
    np.testing.assert_allclose(w[5:], [-1e-10, 7 - 2 * np.pi, -7 + 2 * np.pi, -np.pi])
    assert isinstance(fr.wrap_angle(1.0), float)


# --- boresight ---------------------------------------------------------------------------------


def test_boresight_rotation_order():
    w, p, k = D(1.5), D(-0.8), D(47.0)
    r = fr.boresight2dcm(w, p, k)
    np.testing.assert_allclose(r, Rotation.from_euler("XYZ", [w, p, k]).as_matrix(), atol=1e-15)
    rx = Rotation.from_rotvec([w, 0, 0]).as_matrix()
    ry = Rotation.from_rotvec([0, p, 0]).as_matrix()
    rz = Rotation.from_rotvec([0, 0, k]).as_matrix()
    np.testing.assert_allclose(r, rx @ ry @ rz, atol=1e-15)


def test_boresight_eq_7_5_elements():
    w, p, k = D(0.3), D(-0.2), D(47.0)
    c, s = np.cos, np.sin
    eq75 = np.array(
        [
            [c(k), -s(k), p],
            [s(k), c(k), -w],
            [-p * c(k) + w * s(k), p * s(k) + w * c(k), 1.0],
        ]
    )
    np.testing.assert_allclose(fr.boresight2dcm(w, p, k, small_angle=True), eq75, atol=1e-15)
    # The exact matrix agrees with eq. 7.5 to second order in the small angles.
    err = np.abs(fr.boresight2dcm(w, p, k) - eq75).max()
    assert err < (abs(w) + abs(p)) ** 2
    assert err > 1e-7  # and is not the approximation itself
    # With omega = phi = 0, eq. 7.5 is exact.
    np.testing.assert_allclose(
        fr.boresight2dcm(0.0, 0.0, k), fr.boresight2dcm(0.0, 0.0, k, small_angle=True), atol=0
    )


def test_dcm2boresight_round_trip():
    rng = np.random.default_rng(13)
    ang = np.c_[rng.uniform(-3, 3, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-3, 3, 500)]
    r = fr.boresight2dcm(ang[:, 0], ang[:, 1], ang[:, 2])
    back = np.c_[fr.dcm2boresight(r)]
    np.testing.assert_allclose(fr.wrap_angle(back - ang), 0, atol=1e-12)


def test_skew():
    rng = np.random.default_rng(14)
    v, u = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", fr.skew(v), u), np.cross(v, u), atol=1e-15)
    s = fr.skew(v[0])
    np.testing.assert_array_equal(s, -s.T)


# --- scanner -----------------------------------------------------------------------------------


def test_spherical2scanner_eq_6_3():
    r, phi, gam = 10.0, D(30.0), D(20.0)
    xyz = fr.spherical2scanner(np.r_[r], np.r_[phi], np.r_[gam])
    assert xyz.shape == (1, 3)
    np.testing.assert_allclose(
        xyz[0],
        [r * np.cos(gam) * np.cos(phi), r * np.cos(gam) * np.sin(phi), r * np.sin(gam)],
        atol=1e-14,
    )
    # gamma above the horizontal: positive gamma gives positive z; phi from x towards y.
    assert xyz[0, 2] > 0
    np.testing.assert_allclose(fr.spherical2scanner(1.0, D(90), 0.0), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(fr.spherical2scanner(1.0, 0.0, D(90)), [0, 0, 1], atol=1e-15)


def test_scanner2spherical_round_trip():
    rng = np.random.default_rng(15)
    r = rng.uniform(0.5, 300, 1000)
    phi = rng.uniform(-np.pi, np.pi, 1000)
    gam = rng.uniform(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6, 1000)
    r2, phi2, gam2 = fr.scanner2spherical(fr.spherical2scanner(r, phi, gam))
    np.testing.assert_allclose(r2, r, rtol=1e-13)
    np.testing.assert_allclose(fr.wrap_angle(phi2 - phi), 0, atol=1e-12)
    np.testing.assert_allclose(gam2, gam, atol=1e-12)
    assert np.all(phi2 >= -np.pi) and np.all(phi2 < np.pi)
    _, p, _ = fr.scanner2spherical([[-1.0, 0.0, 0.0]])
    assert p[0] == pytest.approx(-np.pi)


# --- interpolation -----------------------------------------------------------------------------


def test_slerp_across_yaw_wrap():
    t = np.r_[0.0, 1.0]
    rpy = np.array([[0, 0, D(179.0)], [0, 0, D(-179.0)]])
    mid = fr.slerp_rpy(np.r_[0.5], t, rpy)
    assert abs(abs(mid[0, 2]) - np.pi) < 1e-12  # +/-180, not 0
    q = fr.slerp_rpy(np.r_[0.25, 0.75], t, rpy)
    np.testing.assert_allclose(q[:, 2], [D(179.5), D(-179.5)], atol=1e-12)
    np.testing.assert_allclose(q[:, :2], 0, atol=1e-12)


def test_slerp_matches_constant_rate_rotation():
    # A constant-rate rotation about a fixed axis is interpolated exactly by slerp.
    axis = np.r_[0.3, -0.5, 0.8] / np.linalg.norm([0.3, -0.5, 0.8])
    r0 = Rotation.from_euler("ZYX", [2.0, 0.3, -0.2])
    t = np.linspace(0, 10, 11)
    rot = [Rotation.from_rotvec(axis * 0.2 * ti) * r0 for ti in t]
    dcm = np.stack([r.as_matrix() for r in rot])
    tq = np.r_[0.37, 4.5, 9.99]
    expected = np.stack([(Rotation.from_rotvec(axis * 0.2 * ti) * r0).as_matrix() for ti in tq])
    np.testing.assert_allclose(fr.interp_dcm(tq, t, dcm), expected, atol=1e-12)
    rpy = fr.dcm2rpy(dcm)
    np.testing.assert_allclose(fr.rpy2dcm(fr.slerp_rpy(tq, t, rpy)), expected, atol=1e-12)
    # At the nodes the input comes back.
    np.testing.assert_allclose(fr.slerp_rpy(t, t, rpy), rpy, atol=1e-12)


def test_interp_rejects_bad_input():
    t = np.r_[0.0, 1.0, 1.0]
    rpy = np.zeros((3, 3))
    with pytest.raises(ValidationError, match="strictly increasing"):
        fr.slerp_rpy(np.r_[0.5], t, rpy)
    with pytest.raises(ValidationError, match="outside"):
        fr.slerp_rpy(np.r_[1.5], np.r_[0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(ValidationError, match="shape"):
        fr.rpy2dcm(np.zeros((3, 2)))


# --- projections -------------------------------------------------------------------------------


def _grid_azimuth_of_true_north(crs: str, lon_deg: float, lat_deg: float) -> float:
    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x0, y0 = tr.transform(lon_deg, lat_deg)
    x1, y1 = tr.transform(lon_deg, lat_deg + 1e-5)  # ~1 m towards true north
    return float(np.arctan2(x1 - x0, y1 - y0))


@pytest.mark.parametrize(
    ("crs", "lon_deg", "lat_deg"),
    [
        ("EPSG:32631", 5.0, 45.0),
        ("EPSG:32631", 1.0, 45.0),
        ("EPSG:2154", 6.5, 47.0),
        ("EPSG:32733", 17.0, -30.0),
    ],
)
def test_meridian_convergence_sign_against_projected_segment(crs, lon_deg, lat_deg):
    gamma = fr.meridian_convergence(crs, D(lon_deg), D(lat_deg))
    az = _grid_azimuth_of_true_north(crs, lon_deg, lat_deg)
    # Grid north = true north rotated by gamma: a true-north line has grid azimuth -gamma.
    assert az == pytest.approx(-gamma, abs=2e-6)
    assert fr.true_heading2grid(0.0, gamma) == pytest.approx(az, abs=2e-6)
    assert fr.grid_heading2true(az, gamma) == pytest.approx(0.0, abs=2e-6)


def test_meridian_convergence_utm31_east_positive_and_vectorised():
    lon, lat = D(np.r_[5.0, 3.0, 1.0]), D(np.r_[45.0, 45.0, 45.0])
    g = fr.meridian_convergence("EPSG:32631", lon, lat)
    assert g.shape == (3,)
    assert g[0] > 0 and abs(g[1]) < 1e-12 and g[2] < 0
    # Classic approximation (lon - lon0) sin(lat).
    assert g[0] == pytest.approx(D(2.0) * np.sin(D(45.0)), rel=1e-3)
    # A compound CRS uses its horizontal part, a geographic CRS has none.
    assert fr.meridian_convergence("EPSG:2154+5720", D(6.5), D(47.0)) == pytest.approx(
        fr.meridian_convergence("EPSG:2154", D(6.5), D(47.0))
    )
    assert fr.meridian_convergence("EPSG:4326", D(6.5), D(47.0)) == 0.0


def test_heading_grid_true_wrap():
    y = fr.true_heading2grid(D(-179.0), D(2.0))
    assert y == pytest.approx(D(179.0))
    assert fr.grid_heading2true(y, D(2.0)) == pytest.approx(D(-179.0))


# --- gravity and rates -------------------------------------------------------------------------


def test_gravity():
    # WGS84 normal gravity at the equator and the pole on the ellipsoid.
    assert fr.gravity_ned(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert fr.gravity_ned(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    # Free-air gradient ~ -3.086e-6 s^-2 at mid-latitude.
    g0, g1 = fr.gravity_ned(D(45.0), np.r_[0.0, 100.0])
    assert (g1 - g0) / 100.0 == pytest.approx(-3.086e-6, rel=5e-3)


def test_earth_and_transport_rates():
    lat = D(np.r_[0.0, 45.0, 90.0])
    w = fr.earth_rate_ned(lat)
    assert w.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), fr.OMEGA_IE, rtol=1e-15)
    np.testing.assert_allclose(w[0], [fr.OMEGA_IE, 0, 0], atol=1e-20)
    np.testing.assert_allclose(w[2], [0, 0, -fr.OMEGA_IE], atol=1e-20)
    # Driving east at the equator turns the NED frame about north at v / (N + h).
    rho = fr.transport_rate_ned(0.0, 100.0, [0.0, 10.0, 0.0])
    np.testing.assert_allclose(rho, [10.0 / (fr.WGS84_A + 100.0), 0, 0], rtol=1e-14, atol=1e-20)
    # Driving north: latitude rate vn / (M + h), rotation about east negative.
    m, _ = fr.radii_of_curvature(D(45.0))
    rho = fr.transport_rate_ned(D(45.0), 0.0, [10.0, 0.0, 0.0])
    np.testing.assert_allclose(rho, [0, -10.0 / m, 0], rtol=1e-14, atol=1e-20)
    # Consistency with finite differences of the NED frame: omega_en^n from R_e^n.
    lat0, lon0, h0, v = D(45.0), D(7.0), 100.0, np.r_[7.0, -4.0, 0.0]
    m, n = fr.radii_of_curvature(lat0)
    dt = 1e-3
    lat1 = lat0 + v[0] / (m + h0) * dt
    lon1 = lon0 + v[1] / ((n + h0) * np.cos(lat0)) * dt
    r0, r1 = fr.dcm_ecef2ned(lat0, lon0), fr.dcm_ecef2ned(lat1, lon1)
    # R_n^e(t1) = R_n^e(t0) (I + skew(omega_en^n) dt).
    om = (r0 @ r1.T - np.eye(3)) / dt
    omega = np.r_[om[2, 1], om[0, 2], om[1, 0]]
    np.testing.assert_allclose(omega, fr.transport_rate_ned(lat0, h0, v), rtol=1e-3)
