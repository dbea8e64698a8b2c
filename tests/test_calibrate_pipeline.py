"""The calibrate pipeline step on simulated calibration stations (thesis 7.4)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from mobilemap import frames
from mobilemap.calib.static import static_gnss_mean
from mobilemap.errors import ConfigError, EstimationError, MissingInputError, ParseError
from mobilemap.io.calibration_toml import read_calibration_toml
from mobilemap.io.targets_csv import read_targets_csv
from mobilemap.pipeline.calibrate_step import run_calibration
from mobilemap.project import load_project, save_project
from mobilemap.records import FixQuality, GnssFixes, Motion
from mobilemap.sim.project import simulate_project

DURATION_S = 240.0  # 4 static AHRS runs of 60 s, 2400 RTK epochs


def _measured_antenna(root: Path, rng: np.random.Generator) -> np.ndarray:
    """The antenna lever arm as a tacheometer would give it: truth + 1 mm noise (7.7.1)."""
    truth = read_calibration_toml(root / "truth" / "calibration.toml")
    return np.asarray(truth.antenna_lever_arm_m) + rng.normal(0.0, 0.001, 3)


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cal") / "s3"
    simulate_project(root, "calibration", 3, duration_s=DURATION_S)
    return root


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    products = dst / "products"
    if products.exists():
        shutil.rmtree(products)
    return dst


def _without_measured_lever_arm(root: Path) -> Path:
    cfg = load_project(root)
    opt = {k: v for k, v in cfg.options["calibration"].items() if "scanner_lever_arm" not in k}
    save_project(cfg.model_copy(update={"options": {**cfg.options, "calibration": opt}}), root)
    return root


def test_products_and_outputs(station: Path, tmp_path: Path) -> None:
    root = _without_measured_lever_arm(_copy(station, tmp_path / "p"))
    ant = _measured_antenna(root, np.random.default_rng(1))
    res = run_calibration(root, target_sd_m=0.002, antenna_lever_arm_m=ant, plot=True)
    back = read_calibration_toml(root / "products" / "calibration.toml")
    np.testing.assert_allclose(back.boresight_rad, res.calibration.boresight_rad, atol=1e-12)
    np.testing.assert_allclose(back.lever_arm_m, res.calibration.lever_arm_m, atol=1e-12)
    np.testing.assert_allclose(back.antenna_lever_arm_m, ant, atol=1e-12)
    # the time section comes from the project's latency bench (7.5.4)
    assert back.scanner_latency_s == pytest.approx(res.calibration.scanner_latency_s)
    assert res.sources["latency"] == "latency bench (7.5.4)"
    report = (root / "products" / "calibration-report.md").read_text()
    assert "table 7.1" in report and "table 7.2" in report and "sigma0" in report
    for tid in res.targets.target_id:
        assert f"| {tid} |" in report
    assert (root / "products" / "calibration.png").stat().st_size > 10_000
    d = json.loads(json.dumps(res.to_dict()))
    assert d["n_targets"] == 6 and len(d["ahrs_runs"]) == 4
    assert len(d["residuals"]) == 7 and d["residuals"][-1]["target"] == "RMS"
    lines = res.summary_lines()
    assert any(line.startswith("boresight omega") for line in lines)
    # eq. 7.10 with the lever arm of the same station gives back the fit's residuals
    np.testing.assert_allclose(
        res.residuals.d_3d, np.linalg.norm(res.fit.residuals, axis=1), atol=1e-9
    )
    assert res.residuals.rms_3d < 0.01
    # the exact grid -> NED conversion differs from enu2ned only by the scale factor
    assert 1e-4 < res.grid_check_max_m < 0.02


def test_scanner_pose_from_targets_matches_truth(station: Path) -> None:
    """The target fit alone agrees with the true scanner pose within its own covariance."""
    from scipy.spatial.transform import Rotation

    ant = _measured_antenna(station, np.random.default_rng(2))
    res = run_calibration(station, target_sd_m=0.002, antenna_lever_arm_m=ant, write=False)
    m = Motion.load(station / "truth" / "trajectory.npz")
    truth = read_calibration_toml(station / "truth" / "calibration.toml")
    r_bn = frames.rpy2dcm(m.rpy_rad[0])
    r_sn = r_bn @ frames.boresight2dcm(*truth.boresight_rad)
    dth = Rotation.from_matrix(res.fit.rotation @ r_sn.T).as_rotvec()
    c = res.fit.cov_apriori
    assert np.rad2deg(np.linalg.norm(dth)) < 0.05
    assert dth @ np.linalg.solve(c[:3, :3], dth) < 16.3  # chi-square(3) at 0.999
    # true scanner centre, from the simulator's NED frame to the station's
    o = m.pos_ned_m[0] + r_bn @ np.asarray(truth.lever_arm_m)
    lat, lon, h = frames.ned2geodetic(*o, m.lat0_rad, m.lon0_rad, m.h0_m)
    g = res.gnss
    o_st = np.array(frames.geodetic2ned(lat, lon, h, g.lat_rad, g.lon_rad, g.h_m))
    dt = res.fit.translation - o_st
    assert np.max(np.abs(dt)) < 0.01
    assert dt @ np.linalg.solve(c[3:, 3:], dt) < 16.3


def test_latency_and_antenna_from_options(station: Path, tmp_path: Path) -> None:
    root = _copy(station, tmp_path / "p")
    cfg = load_project(root)
    ant = [-0.2, 0.01, -1.1]
    opts = {
        "calibration": {
            "antenna_lever_arm_m": ant,
            "sd_antenna_lever_arm_m": 0.003,
            "scanner_latency_s": 0.0123,
            "sd_scanner_latency_s": 0.0004,
        }
    }
    save_project(cfg.model_copy(update={"options": opts}), root / "project.toml")
    res = run_calibration(root, write=False)
    c = res.calibration
    assert c.antenna_lever_arm_m == pytest.approx(tuple(ant))
    assert c.sd_antenna_lever_arm_m == pytest.approx((0.003,) * 3)
    assert (c.scanner_latency_s, c.sd_scanner_latency_s) == pytest.approx((0.0123, 0.0004))
    assert res.sources["antenna_lever_arm"] == "options.calibration"
    assert res.sources["target_sd"] == "default"


def test_missing_antenna_lever_arm_is_named(station: Path, tmp_path: Path) -> None:
    import tomllib

    import tomli_w

    root = _copy(station, tmp_path / "p")
    cfg = tomllib.loads((root / "project.toml").read_text())
    cfg.get("options", {}).pop("calibration", None)  # the simulator's tacheometer measurement
    (root / "project.toml").write_text(tomli_w.dumps(cfg))
    with pytest.raises(ConfigError, match="antenna lever arm is unknown"):
        run_calibration(root, write=False)


def test_antenna_lever_arm_from_the_project(station: Path) -> None:
    res = run_calibration(station, write=False)
    assert res.sources["antenna_lever_arm"] == "options.calibration"


def _edit_targets(root: Path, rows: list[str]) -> None:
    lines = (root / "raw" / "targets.csv").read_text().splitlines()
    (root / "raw" / "targets.csv").write_text("\n".join([lines[0], *rows]) + "\n")


def test_two_targets(station: Path, tmp_path: Path) -> None:
    root = _copy(station, tmp_path / "p")
    lines = (root / "raw" / "targets.csv").read_text().splitlines()
    _edit_targets(root, lines[1:3])
    with pytest.raises(EstimationError, match=r"targets\.csv: rigid transform: 3 targets needed"):
        run_calibration(root, antenna_lever_arm_m=[0, 0, -1], write=False)


def test_collinear_targets(station: Path, tmp_path: Path) -> None:
    root = _copy(station, tmp_path / "p")
    t = read_targets_csv(root / "raw" / "targets.csv")
    # four targets on one line, in both frames
    s = np.linspace(0.0, 1.0, 4)[:, None]
    xs = t.xyz_s_m[0] + s * (t.xyz_s_m[1] - t.xyz_s_m[0])
    xk = t.xyz_crs_m[0] + s * (t.xyz_crs_m[1] - t.xyz_crs_m[0])
    rows = [
        f"C{i},{xs[i, 0]:.4f},{xs[i, 1]:.4f},{xs[i, 2]:.4f},{xk[i, 0]:.4f},{xk[i, 1]:.4f},"
        f"{xk[i, 2]:.4f}"
        for i in range(4)
    ]
    _edit_targets(root, rows)
    with pytest.raises(EstimationError, match="collinear"):
        run_calibration(root, antenna_lever_arm_m=[0, 0, -1], write=False)


def test_bad_targets_file(tmp_path: Path) -> None:
    p = tmp_path / "targets.csv"
    p.write_text("target_id,x_s_m,y_s_m,z_s_m,x_m,y_m\nT1,1,2,3,4,5\n")
    with pytest.raises(ParseError, match="lacks z_m"):
        read_targets_csv(p)
    p.write_text("target_id,x_s_m,y_s_m,z_s_m,x_m,y_m,z_m\nT1,1,2,3,4,5,6\nT1,1,2,x,4,5,6\n")
    with pytest.raises(ParseError, match="appears twice") as exc:
        read_targets_csv(p)
    assert exc.value.line == 3
    p.write_text("target_id,x_s_m,y_s_m,z_s_m,x_m,y_m,z_m\nT1,1,2,x,4,5,6\n")
    with pytest.raises(ParseError, match="z_s_m = 'x'"):
        read_targets_csv(p)


def test_static_gnss_standard_error_is_honest() -> None:
    """Correlated (AR(1), 5 s) noise: the reported sd of the mean matches the actual error."""
    rng = np.random.default_rng(7)
    n, dt, tau, sd = 3000, 0.1, 5.0, 0.015
    phi = np.exp(-dt / tau)
    z = []
    for _ in range(60):
        w = rng.normal(0.0, sd * np.sqrt(1 - phi**2), (n, 3))
        x = np.zeros((n, 3))
        x[0] = rng.normal(0.0, sd, 3)
        for i in range(1, n):
            x[i] = phi * x[i - 1] + w[i]
        lat0, lon0, h0 = np.deg2rad(48.58), np.deg2rad(7.765), 190.0
        lat, lon, h = frames.ned2geodetic(x[:, 0], x[:, 1], x[:, 2], lat0, lon0, h0)
        fixes = GnssFixes(
            t_gps_s=np.arange(n) * dt,
            lat_rad=lat,
            lon_rad=lon,
            h_m=h,
            quality=np.full(n, int(FixQuality.RTK_FIXED), dtype=np.int8),
            sd_n_m=np.full(n, 0.8 * sd),
            sd_e_m=np.full(n, 0.8 * sd),
            sd_d_m=np.full(n, 0.8 * sd),
        )
        g = static_gnss_mean(fixes)
        err = np.array(frames.geodetic2ned(g.lat_rad, g.lon_rad, g.h_m, lat0, lon0, h0))
        z.append(err / g.sd_ned_m)
        assert g.n_eff[0] < n / 10  # far fewer independent epochs than epochs
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.3


@pytest.mark.slow
def test_twenty_stations_accuracy_and_normalised_errors(tmp_path: Path) -> None:
    """20 seeds: errors against truth and errors / reported sigma, per parameter family.

    The scanner lever arm measured by tacheometer (1 mm, 7.7.1; the simulated project's
    ``[options.calibration] scanner_lever_arm_m``) is joined to the station's: the lever arm is
    then within 2 mm RMS of truth. The boresight relates the scanner to the AHRS body, so with
    the AHRS runs it is as good as their averaged attitude (tenths of a degree: 7.4 "les erreurs
    de l'AHRS sont la seule source d'erreur"); even with the true attitude the station (6
    targets, 2 mm noise, 8-35 m) fixes the scanner rotation to ~0.006 deg RMS, so the issue's
    0.005 deg is out of reach of this set-up. The normalised errors must hold in every case.
    """
    rng = np.random.default_rng(20)
    e_b, z_b, e_l, z_l = [], [], [], []
    e_b0, z_b0, e_l0, z_l0 = [], [], [], []
    for seed in range(20):
        root = tmp_path / f"s{seed}"
        simulate_project(root, "calibration", seed, duration_s=DURATION_S)
        truth = read_calibration_toml(root / "truth" / "calibration.toml")
        m = Motion.load(root / "truth" / "trajectory.npz")
        ant = _measured_antenna(root, rng)
        for rpy, eb, zb, el, zl in (
            (None, e_b, z_b, e_l, z_l),
            (m.rpy_rad[0], e_b0, z_b0, e_l0, z_l0),
        ):
            res = run_calibration(
                root,
                target_sd_m=0.002,
                antenna_lever_arm_m=ant,
                nav_attitude_rad=rpy,
                sd_nav_attitude_rad=0.0 if rpy is not None else None,
                write=False,
            )
            c = res.calibration
            db = np.asarray(frames.wrap_angle(np.subtract(c.boresight_rad, truth.boresight_rad)))
            dl = np.subtract(c.lever_arm_m, truth.lever_arm_m)
            eb.append(db)
            zb.append(db / np.asarray(c.sd_boresight_rad))
            el.append(dl)
            zl.append(dl / np.asarray(c.sd_lever_arm_m))

    def rms(a: list[np.ndarray]) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    msg = (
        f"true attitude: boresight {np.rad2deg(rms(e_b0)):.4f} deg, lever {rms(e_l0) * 1e3:.2f}"
        f" mm, z {rms(z_b0):.2f} / {rms(z_l0):.2f}; AHRS runs: boresight "
        f"{np.rad2deg(rms(e_b)):.3f} deg, lever {rms(e_l) * 1e3:.1f} mm, z {rms(z_b):.2f} / "
        f"{rms(z_l):.2f}"
    )
    print(msg)
    # attitude known: the targets give the scanner rotation, the tacheometer the lever arm
    assert np.rad2deg(rms(e_b0)) < 0.008, msg
    assert rms(e_l0) < 0.002, msg
    assert 0.7 < rms(z_b0) < 1.4, msg
    assert 0.7 < rms(z_l0) < 1.4, msg
    # AHRS runs: the boresight limited by the AHRS, and honest about it; the lever arm measured
    assert 0.05 < np.rad2deg(rms(e_b)) < 1.5, msg
    assert rms(e_l) < 0.002, msg
    assert 0.7 < rms(z_b) < 1.4, msg
    assert 0.7 < rms(z_l) < 1.4, msg


def test_measured_lever_arm_is_joined_and_checked(station: Path, tmp_path: Path) -> None:
    """The project's tacheometer lever arm is joined; a wrong one is flagged, not hidden."""
    truth = read_calibration_toml(station / "truth" / "calibration.toml")
    ant = _measured_antenna(station, np.random.default_rng(5))
    res = run_calibration(station, target_sd_m=0.002, antenna_lever_arm_m=ant, write=False)
    j = res.lever_arm_check
    assert j is not None and j.passed()
    assert "measured" in res.sources["lever_arm"]
    err = np.subtract(res.calibration.lever_arm_m, truth.lever_arm_m)
    assert np.all(np.abs(err) < 4 * 0.001)
    assert np.all(np.asarray(res.calibration.sd_lever_arm_m) < 0.0011)
    assert "lever_arm_check" in res.to_dict() and "measured scanner lever arm" in (
        res.report_markdown()
    )
    # a lever arm measured to the wrong point (5 cm off along y) fails the check, named
    bad = np.asarray(truth.lever_arm_m) + [0.0, 0.05, 0.0]
    res2 = run_calibration(
        station,
        target_sd_m=0.002,
        antenna_lever_arm_m=ant,
        scanner_lever_arm_m=bad,
        sd_scanner_lever_arm_m=0.001,
        write=False,
    )
    assert res2.lever_arm_check is not None and not res2.lever_arm_check.passed()
    assert any("measured scanner lever arm" in w for w in res2.warnings)


def test_static_scan_table_7_3(station: Path, tmp_path: Path) -> None:
    """Table 7.3: the static scan by the station and by GNSS/AHRS + calibration (eq. 7.10)."""
    ant = _measured_antenna(station, np.random.default_rng(6))
    res = run_calibration(station, target_sd_m=0.002, antenna_lever_arm_m=ant, write=False)
    st = res.static_scan
    assert st is not None and st.n_points > 10_000 and st.n_points < st.n_shots
    # the scan ran during the last AHRS run: its attitude, not the average, georeferences it
    assert st.attitude_source == f"AHRS run {res.run_names[-1]}"
    np.testing.assert_allclose(st.rpy_rad, res.run_rpy_rad[-1])
    # the offset is the rotation between the station's scanner attitude and the GNSS/AHRS one
    c = res.calibration
    r_gnss = frames.rpy2dcm(st.rpy_rad) @ frames.boresight2dcm(*c.boresight_rad)
    np.testing.assert_allclose(st.offset.fit.rotation, res.fit.rotation @ r_gnss.T, atol=1e-9)
    assert st.offset.rms_after_m < 1e-6  # the same shots: a rigid transform apart
    assert 0.0 < st.offset.rms_before_m < 1.0
    assert "table 7.3" in res.report_markdown() and res.to_dict()["static_scan"]["n_points"]
    # with the attitude given (no AHRS run) and no measured lever arm, the two clouds differ
    # only by the static GNSS during the scan against its mean over the station
    root = _without_measured_lever_arm(_copy(station, tmp_path / "given"))
    m = Motion.load(root / "truth" / "trajectory.npz")
    res2 = run_calibration(
        root, antenna_lever_arm_m=ant, nav_attitude_rad=m.rpy_rad[0], write=False
    )
    st2 = res2.static_scan
    assert st2 is not None and st2.attitude_source == "the station's attitude"
    np.testing.assert_allclose(st2.offset.fit.rotation, np.eye(3), atol=1e-9)
    r_ant = st2.nav_position_ned_m + frames.rpy2dcm(st2.rpy_rad) @ ant
    np.testing.assert_allclose(st2.offset.mean_offset_m, -r_ant, atol=1e-9)
    assert 0.0 < np.linalg.norm(r_ant) < 0.03


def test_latency_from_the_bench(station: Path) -> None:
    """The project's latency bench (7.5.4) gives products/calibration.toml [time]."""
    import tomllib

    ant = _measured_antenna(station, np.random.default_rng(6))
    res = run_calibration(station, target_sd_m=0.002, antenna_lever_arm_m=ant, write=False)
    assert res.sources["latency"] == "latency bench (7.5.4)" and res.latency_bench is not None
    truth = tomllib.loads((station / "truth" / "latency_bench.toml").read_text())
    c = res.calibration
    assert c.scanner_latency_s == res.latency_bench.latency_s
    err = c.scanner_latency_s - truth["latency"]["latency_base_s"]
    assert abs(err) < 4 * c.sd_scanner_latency_s
    assert 1e-4 < c.sd_scanner_latency_s < 2e-3
    assert any(line.startswith("latency bench: ") for line in res.summary_lines())


def test_static_scan_bad_inputs(station: Path, tmp_path: Path) -> None:
    """A missing static scan, a damaged one, one with no returns: clear errors naming the file."""
    from mobilemap.io.gx import read_gx, write_gx

    ant = _measured_antenna(station, np.random.default_rng(6))
    root = _copy(station, tmp_path / "p")
    scan = root / "raw" / "static_scan.bin"
    shots = read_gx(scan).data.shots
    scan.unlink()
    with pytest.raises(MissingInputError, match=r"static_scan\.bin \(named by \[raw\] static_scan"):
        run_calibration(root, antenna_lever_arm_m=ant, write=False)
    # every shot a zero shot (range 0, no point): nothing to compare
    zero = dataclasses.replace(
        shots, range_m=np.zeros(len(shots)), xyz_s_m=np.zeros((len(shots), 3))
    )
    write_gx(scan, zero)
    with pytest.raises(EstimationError, match=r"static_scan\.bin: 0 shots with a return"):
        run_calibration(root, antenna_lever_arm_m=ant, write=False)
    # a truncated file is a ParseError from the GX reader, with the file
    scan.write_bytes(write_gx(None, shots)[:-5000])
    with pytest.raises(ParseError, match="static_scan"):
        run_calibration(root, antenna_lever_arm_m=ant, write=False)
