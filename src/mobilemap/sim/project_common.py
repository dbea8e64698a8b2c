"""Pieces both scenario writers of :func:`mobilemap.sim.project.simulate_project` share.

The summary it returns (:class:`SimSummary`), the declared sigmas of what the surveyor measured
(``SD_LATENCY_S``, ``SD_LOGGER_DELAY_S``), the geodetic -> output CRS conversion, the
byte-reproducible TOML and npz writers, the GNSS receivers' simulation, the ``project.toml``
builder and the truth files every scenario writes (calibration, trajectory, scene). The mobile
writer is :mod:`mobilemap.sim.project_mobile`, the static calibration one
:mod:`mobilemap.sim.project_static`; the files are listed in :mod:`mobilemap.sim.project`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from mobilemap.records import Calibration, Motion
from mobilemap.sim.platform import t0_gps_s
from mobilemap.sim.scenario import Scenario
from mobilemap.sim.scene import Scene

ProgressFn = Callable[[str, float], None]


@dataclass(frozen=True)
class SimSummary:
    """What :func:`simulate_project` wrote.

    Attributes
    ----------
    out_dir : Path
    scenario, seed, duration_s : the inputs (duration as simulated).
    files : dict role -> Path of every file written (roles as in the module docstring: "project",
        "rtk", "hs", "ahrs", "ahrs_arrival", "scanner", "targets", "truth_trajectory", ...).
    counts : dict name -> int (shots, zero_shots, scan_files, pauses, rtk_fixes, hs_fixes,
        ahrs_packets, targets, masked_samples).
    outages_s : (K, 2) GPS start and end of the spans where the sky is masked.
    """

    out_dir: Path
    scenario: str
    seed: int
    duration_s: float
    files: dict[str, Path] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    outages_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (paths as strings relative to ``out_dir``)."""
        return {
            "out_dir": str(self.out_dir),
            "scenario": self.scenario,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "files": {k: str(v.relative_to(self.out_dir)) for k, v in self.files.items()},
            "counts": dict(self.counts),
            "outages_s": self.outages_s.tolist(),
        }


#: One-sigma error of the scanner latency measured on the bench (7.5.4), s.
SD_LATENCY_S = 0.001
#: One-sigma error of the AHRS logger delay the project declares, s.
SD_LOGGER_DELAY_S = 0.0005


def to_output_crs(
    crs: str, lat_rad: np.ndarray, lon_rad: np.ndarray, h_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic WGS84 to the output CRS: (x, y, z), z the ellipsoidal height."""
    import pyproj

    tr = pyproj.Transformer.from_crs("EPSG:4979", crs, always_xy=True)
    x, y = tr.transform(np.rad2deg(lon_rad), np.rad2deg(lat_rad))
    return np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(h_m, dtype=float)


def _toml(path: Path, doc: dict[str, Any]) -> None:
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")


def _savez(path: Path, **arrays: np.ndarray) -> None:
    """Like ``numpy.savez_compressed`` but with fast deflate and fixed zip timestamps."""
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            a = np.ascontiguousarray(arr)
            with zf.open(info, "w", force_zip64=True) as f:
                # what np.lib.format.write_array writes, fed in 4 MB slices instead of its
                # 16 MB buffer plus a copy of it (the big truth arrays peak the memory)
                np.lib.format.write_array_header_1_0(f, np.lib.format.header_data_from_array_1_0(a))
                flat = a.reshape(-1).view(np.uint8) if a.size else np.zeros(0, np.uint8)
                for i in range(0, flat.size, 1 << 22):
                    f.write(flat[i : i + (1 << 22)].data)


def _truth_trajectory(out: Path, motion: Motion) -> tuple[Path, Path]:
    from mobilemap.io.trajectory_csv import write_trajectory_csv

    traj = motion.to_trajectory()
    p_csv = out / "truth" / "trajectory.csv"
    write_trajectory_csv(p_csv, traj)
    p_npz = out / "truth" / "trajectory.npz"
    motion.save(p_npz)
    return p_csv, p_npz


def _sensors_gnss(
    sc: Scenario,
    motion: Motion,
    cal: Calibration,
    masked: np.ndarray,
    masked_hs: np.ndarray,
    rng: dict[str, np.random.Generator],
) -> tuple[Any, Any]:
    from mobilemap.sim.gnss import simulate_hs, simulate_rtk

    ant = np.asarray(cal.antenna_lever_arm_m)
    rtk = simulate_rtk(
        motion, rng["rtk"], rate_hz=sc.rtk_rate_hz, masked=masked, antenna_lever_arm_b_m=ant
    )
    hs = simulate_hs(
        motion, rng["hs"], rate_hz=sc.hs_rate_hz, masked_hs=masked_hs, antenna_lever_arm_b_m=ant
    )
    return rtk, hs


def _project_config(
    sc: Scenario,
    seed: int,
    raw: dict[str, Any],
    cal_path: str,
    n_v: int,
    reference: dict[str, str] | None = None,
    options: dict[str, Any] | None = None,
) -> Any:
    from mobilemap.project import (
        AhrsSensor,
        CalibrationSource,
        CameraSensor,
        CrsConfig,
        GnssSensor,
        ProjectConfig,
        RawFiles,
        ReferenceFiles,
        ScannerSensor,
        Sensors,
        SimulationInfo,
    )
    from mobilemap.timebase import leap_seconds_at

    t0 = t0_gps_s(sc)
    has = set(raw)
    sensors = Sensors(
        rtk=GnssSensor(model="Leica TP1200", format="nmea", rate_hz=sc.rtk_rate_hz),
        hs=GnssSensor(model="u-blox EVK-5", format="ubx", rate_hz=sc.hs_rate_hz)
        if "hs" in has
        else None,
        ahrs=AhrsSensor(
            packet="N1" if sc.ahrs_packet == "N1" else "A1",
            rate_hz=sc.ahrs_rate_hz,
            baud=sc.clock.ahrs_baud,
        ),
        scanner=ScannerSensor(
            shot_rate_hz=sc.scanner.shot_rate_hz,
            v_step_deg=sc.scanner.v_step_deg,
            h_step_deg=sc.scanner.h_step_deg,
            shots_per_column=n_v,
            columns_per_file=2,
        )
        if "scanner" in has
        else None,
        camera=CameraSensor(
            model=sc.camera.model,
            interval_s=sc.camera.interval_s,
            width_px=sc.camera.full_width_px // sc.camera.reduction,
            height_px=sc.camera.full_height_px // sc.camera.reduction,
        )
        if "photos" in has and sc.camera is not None
        else None,
    )
    return ProjectConfig(
        name=sc.name,
        gps_week=sc.gps_week,
        leap_seconds=int(leap_seconds_at(t0)),
        crs=CrsConfig(output=sc.output_crs, height="ellipsoidal"),
        raw=RawFiles(**raw),
        sensors=sensors,
        calibration=CalibrationSource(
            source="targets" if sc.kind == "static" else "file", path=cal_path
        ),
        options=options or {},
        reference=ReferenceFiles(**reference) if reference else None,
        simulation=SimulationInfo(scenario=sc.name, seed=int(seed)),
    )


def _write_common_truth(
    out: Path, sc: Scenario, motion: Motion, scene: Scene, cal: Calibration, files: dict[str, Path]
) -> None:
    from mobilemap.io.calibration_toml import write_calibration_toml

    p_cal = out / "truth" / "calibration.toml"
    write_calibration_toml(
        p_cal, cal, comment=f"true calibration of the simulated {sc.name} survey"
    )
    files["truth_calibration"] = p_cal
    files["truth_trajectory"], files["truth_trajectory_npz"] = _truth_trajectory(out, motion)
    p_scene = out / "truth" / "scene.npz"
    _savez(
        p_scene,
        p0=scene.p0,
        u=scene.u,
        v=scene.v,
        material=scene.material,
        sphere_center=scene.sphere_center,
        sphere_radius=scene.sphere_radius,
        mask_zones=scene.mask_zones,
        pos_ned_m=motion.pos_ned_m[::10],
    )
    files["truth_scene"] = p_scene
