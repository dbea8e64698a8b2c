"""The compiled georeferencing pass (kernel.py, fast.py, frame_table.py): threads, fast against
exact, the output-frame polynomials against pyproj, shot order, the small-angle helpers."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import njit

from mobilemap import frames
from mobilemap.georef import georeference_cloud, kernel, passes, resolve_output
from mobilemap.georef.frame_table import frame_table
from mobilemap.georef.interpolate import traj_table
from mobilemap.georef.kernel import _sincos, monomials
from mobilemap.georef.output import ecef2output, output_axes
from mobilemap.georef.uncertainty import ScannerErrorModel, scan_errors
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.records import Calibration, Motion, ScanShots, Trajectory
from mobilemap.sim.project import simulate_project

# seed 7: a test seed (nothing is tuned on it)
SEED = 7


@pytest.fixture(scope="module")
def survey(tmp_path_factory: pytest.TempPathFactory) -> tuple[ScanShots, Trajectory, Calibration]:
    out = tmp_path_factory.mktemp("kernel_survey")
    simulate_project(out, "boulevard", seed=SEED, duration_s=40, camera=False, reference=False)
    traj = Motion.load(out / "truth" / "trajectory.npz").to_trajectory()
    z = np.load(out / "truth" / "shots_scanner.npz")
    rng = np.random.default_rng(SEED)
    n = z["shot_id"].size
    shots = ScanShots(
        shot_id=z["shot_id"],
        column_id=z["column_id"],
        xyz_s_m=z["xyz_true_s_m"],
        h_angle_rad=z["h_true_rad"],
        v_angle_rad=z["v_true_rad"],
        range_m=z["range_true_m"],
        intensity=z["intensity"],
        t_gps_s=z["t_gps_s"],
        sd_t_s=rng.uniform(5e-4, 2e-3, n),
    )
    cal = read_calibration_toml(out / "truth" / "calibration.toml")
    # a covariance for every epoch (the truth has none): what the filter would give
    m = len(traj)
    traj = traj.replace(
        cov_pos_ned_m2=np.broadcast_to(np.diag([4e-4, 5e-4, 1e-3]), (m, 3, 3)).copy(),
        cov_rpy_rad2=np.broadcast_to(
            np.array([[3e-5, 1e-6, 0.0], [1e-6, 3e-5, 0.0], [0.0, 0.0, 3e-4]]), (m, 3, 3)
        ).copy(),
    )
    cal = Calibration(
        boresight_rad=cal.boresight_rad,
        sd_boresight_rad=(1e-4, 2e-4, 3e-4),
        lever_arm_m=cal.lever_arm_m,
        sd_lever_arm_m=(1e-3, 2e-3, 3e-3),
    )
    return shots, traj, cal


def _cloud(shots: ScanShots, traj: Trajectory, cal: Calibration, crs: str) -> tuple:  # type: ignore[type-arg]
    c, rep = georeference_cloud(shots, traj, cal, crs=crs, shares=True, chunk_size=20_000)
    return c.xyz_m, c.cov6_m2, np.stack([rep.shares[k] for k in sorted(rep.shares)], axis=-1)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread only")
@pytest.mark.parametrize("crs", ["EPSG:2154", "ecef"])
def test_parallel_equals_serial(
    survey: tuple[ScanShots, Trajectory, Calibration], crs: str
) -> None:
    shots, traj, cal = survey
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = _cloud(shots, traj, cal, crs)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = _cloud(shots, traj, cal, crs)
    finally:
        numba.set_num_threads(before)
    for a, b in zip(one, many, strict=True):
        assert a.shape == b.shape and a.shape[0] > 10_000
        np.testing.assert_array_equal(a, b)  # bit for bit


def _rows(shots: ScanShots, traj: Trajectory, cal: Calibration, crs: str, exact: bool) -> tuple:  # type: ignore[type-arg]
    tab = traj_table(traj)
    ftab = frame_table(tab, resolve_output(crs))
    keep = ~shots.is_zero
    return passes.run(
        tab,
        shots.t_gps_s[keep],
        cal=cal,
        xyz_s_m=shots.xyz_s_m[keep],
        range_m=shots.range_m[keep],
        h_angle_rad=shots.h_angle_rad[keep],
        v_angle_rad=shots.v_angle_rad[keep],
        sd_t_s=shots.sd_t_s[keep],
        scan_err=scan_errors(ScannerErrorModel()),
        ftab=ftab,
        want_cov=True,
        want_share=True,
        exact=exact,
    )


@pytest.mark.parametrize("crs", ["EPSG:2154", "ecef"])
def test_fast_pass_equals_exact_pass(
    survey: tuple[ScanShots, Trajectory, Calibration], crs: str
) -> None:
    """Per-interval polynomials in w against the per-point evaluation of the same model."""
    shots, traj, cal = survey
    xf, cf, sf = _rows(shots, traj, cal, crs, exact=False)
    xe, ce, se = _rows(shots, traj, cal, crs, exact=True)
    # 1e-8 m: a few units in the last place of coordinates of 6.8e6 m
    assert np.abs(xf - xe).max() < 1e-8
    scale = np.sqrt(ce[:, [0]] * ce[:, [1]])
    assert np.max(np.abs(cf - ce) / scale) < 1e-12
    np.testing.assert_allclose(sf, se, rtol=1e-12, atol=0)


def test_sharp_turns_take_the_exact_pass() -> None:
    """Intervals turning by more than MAX_ROT: the per-point pass, the same result."""
    tt = 1.0e9 + np.arange(0.0, 20.0, 0.5)  # 2 Hz, yaw 1 rad/s: 0.5 rad per interval
    m = tt.size
    tau = tt - tt[0]
    lat, lon, h = frames.ned2geodetic(3.0 * tau, 0.0 * tau, 0.0 * tau, 0.8, 0.1, 100.0)
    traj = Trajectory(
        t_gps_s=tt,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        vel_ned_mps=np.stack([np.full(m, 3.0), np.zeros(m), np.zeros(m)], axis=-1),
        rpy_rad=np.stack([np.zeros(m), np.zeros(m), frames.wrap_angle(1.0 * tau)], axis=-1),
        cov_pos_ned_m2=np.broadcast_to(np.eye(3) * 1e-4, (m, 3, 3)).copy(),
        cov_rpy_rad2=np.broadcast_to(np.eye(3) * 1e-5, (m, 3, 3)).copy(),
    )
    rng = np.random.default_rng(SEED)
    n = 5000
    r, ha, va = rng.uniform(2, 50, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 0.6, n)
    shots = ScanShots(
        shot_id=np.arange(n, dtype=np.uint64),
        column_id=np.zeros(n, dtype=np.uint32),
        xyz_s_m=frames.spherical2scanner(r, ha, va),
        h_angle_rad=ha,
        v_angle_rad=va,
        range_m=r,
        intensity=np.zeros(n, dtype=np.uint8),
        t_gps_s=np.sort(rng.uniform(tt[0], tt[-1], n)),
        sd_t_s=np.full(n, 1e-3),
    )
    cal = Calibration(boresight_rad=(0.01, -0.02, 0.03), lever_arm_m=(0.1, 0.2, -0.3))
    assert np.linalg.norm(traj_table(traj).phi, axis=-1).min() > kernel.MAX_ROT
    xf, cf, _ = _rows(shots, traj, cal, "EPSG:2154", exact=False)
    xe, ce, _ = _rows(shots, traj, cal, "EPSG:2154", exact=True)
    np.testing.assert_array_equal(xf, xe)
    np.testing.assert_array_equal(cf, ce)


def test_frame_polynomials_against_pyproj(
    survey: tuple[ScanShots, Trajectory, Calibration],
) -> None:
    """Points up to 100 m from the track (and 250 m): coordinates and covariance axes."""
    _, traj, _ = survey
    frame = resolve_output("EPSG:2154")
    tab = traj_table(traj)
    ft = frame_table(tab, frame)
    assert ft is not None and ft.err_m < 1e-8
    rng = np.random.default_rng(SEED)
    for reach, tol in ((100.0, 1e-8), (250.0, 1e-8)):
        i = rng.integers(0, len(traj) - 1, 4000)
        k = ft.seg[i]
        xe = np.stack(frames.geodetic2ecef(traj.lat_rad[i], traj.lon_rad[i], traj.h_m[i]), -1)
        d = rng.normal(size=(i.size, 3))
        d *= (reach * rng.uniform(0, 1, i.size) ** (1 / 3) / np.linalg.norm(d, axis=1))[:, None]
        d[:, 2] *= 0.2  # points mostly beside the track, within +/- 0.2 reach vertically
        p = xe + np.einsum("nji,nj->ni", ft.cenb[k], d)  # NED offset at the segment base
        u = np.einsum("nij,nj->ni", ft.cenb[k], p - ft.xb[k]) / ft.half_m
        mon = monomials(u)
        got = ft.outb[k] + np.einsum("ncq,nq->nc", ft.cx[k], mon)
        want, _ = ecef2output(p, None, frame)
        err = np.abs(got - want).max()
        assert err < tol, (reach, err)  # the issue asks below 1e-4 m (0.1 mm)
        ax = np.einsum("neq,nq->ne", ft.cm[k], mon[:, :10]).reshape(-1, 3, 3)
        assert np.abs(ax - output_axes(p, frame)).max() < 1e-10


def test_unsorted_shots_give_the_same_points(
    survey: tuple[ScanShots, Trajectory, Calibration],
) -> None:
    shots, traj, cal = survey
    keep = np.flatnonzero(~shots.is_zero)[:30_000]
    perm = np.random.default_rng(SEED).permutation(keep.size)
    tab = traj_table(traj)
    ftab = frame_table(tab, resolve_output("EPSG:2154"))
    args = {"cal": cal, "ftab": ftab}
    a, _, _ = passes.run(tab, shots.t_gps_s[keep], xyz_s_m=shots.xyz_s_m[keep], **args)  # type: ignore[arg-type]
    b, _, _ = passes.run(
        tab,
        shots.t_gps_s[keep][perm],
        xyz_s_m=shots.xyz_s_m[keep][perm],
        **args,  # type: ignore[arg-type]
    )
    np.testing.assert_array_equal(a[perm], b)


@njit(cache=True)
def _sincos_all(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, c = np.empty_like(x), np.empty_like(x)
    for k in range(x.size):
        s[k], c[k] = _sincos(x[k])
    return s, c


def test_sincos_within_a_few_ulp() -> None:
    x = np.concatenate(
        [
            np.linspace(-4 * np.pi, 4 * np.pi, 100_001),
            np.random.default_rng(SEED).normal(0, 2, 10**5),
        ]
    )
    s, c = _sincos_all(x)
    assert np.abs(s - np.sin(x)).max() <= 4.5e-16
    assert np.abs(c - np.cos(x)).max() <= 4.5e-16
