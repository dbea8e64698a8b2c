"""The real car drive with the data authors' RTK outages, shared by the drive benchmarks.

``benchmarks/drive_outages.py`` (drift in the outages) and ``benchmarks/filter_bench.py``
(epochs per second) run the same two filters on the same inputs:

- the drive of ``../shared/realdata/gnss-imu-drive`` (README there): the RTKLIB solution
  (:func:`mobilemap.io.rtklib.read_rtklib_pos`) with every epoch inside the outage windows
  removed, the IMU log (:func:`mobilemap.io.rtklib.read_imu_csv_rtklib`, shifted by an IMU time
  offset) rotated to the vehicle body by the published mounting (the frames convention of
  :func:`mobilemap.pipeline.trajectory_step.imu2body`), antenna lever arm (0, -0.05, 0) m;
- the authors' schedule: 11 outages of 15 s, one every 45 s, the first 40 s after the first
  GNSS epoch, each window ``[s, s + 15)`` s;
- mobilemap's ``ekf`` / ``ekf-rts`` (:func:`mobilemap.trajectory.ekf.ekf_forward`,
  :func:`mobilemap.trajectory.rts.rts_smooth`; what :func:`~mobilemap.trajectory.ekf.ekf_trajectory`
  does) with the default noise figures and that lever arm;
- pyins (PyPI ``python-ins``, the ``bench`` extra): its loosely coupled feedback filter
  (``pyins.filters.run_feedback_filter``) with the same noise figures translated to its sensor
  models, the same lever arm, the GNSS positions and velocities with their per-epoch sds, the
  same non-holonomic and zero-velocity constraints, the same static gyro-bias estimate and
  levelling. pyins 1.0 has no smoother: its "EKF smoother" was removed in 1.0 ("a half-baked
  approach", its ``version_1.0.md``), so its figures are those of a forward filter.

Scoring as ``../shared/checks/08-trajectory.py``: the navigation-centre trajectory is moved to
the antenna with its attitude and the lever arm, interpolated linearly at the GNSS epochs, and
compared with the ORIGINAL RTK-fixed positions; per outage window the largest horizontal
distance, then the RMS and the maximum over the windows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap import frames
from mobilemap.io.rtklib import read_imu_csv_rtklib, read_rtklib_pos
from mobilemap.records import FixQuality, GnssFixes, ImuSamples
from mobilemap.trajectory.ekf import EkfConfig, detect_stationary, ekf_forward, level_from_accel
from mobilemap.trajectory.ekf_result import ForwardPass
from mobilemap.trajectory.mounting import imu2body
from mobilemap.trajectory.platform import platform_preset
from mobilemap.trajectory.rts import rts_smooth
from mobilemap.trajectory.time_align import (
    apply_time_offset,
    estimate_imu_time_offset,
    estimate_velocity_lag,
)

REALDATA = Path(__file__).resolve().parents[2] / "shared" / "realdata"
if not REALDATA.is_dir():
    REALDATA = Path("/work/shared/realdata")
DRIVE_DIR = "gnss-imu-drive"
POS_FILE, IMU_FILE = "gnss_1934_sf.pos", "imu_1934.csv"
#: IMU axes to body, R = Rz(yaw) Ry(pitch) Rx(roll) (mobilemap.frames): the published mounting
#: (180, 0, 180) deg then (0, -6.79, 5.35) deg, converted (08-trajectory.py), deg
MOUNTING_RPY_DEG = (-179.36394952, 6.76028246, -174.61243248)
#: antenna relative to the IMU in body axes (x forward, y right, z down), m
LEVER_ARM_B_M = (0.0, -0.05, 0.0)
#: the data authors' outages: count, length (s), period (s), start after the first GNSS epoch (s)
SCHEDULE = (11, 15.0, 45.0, 40.0)
#: IMU time offset: None estimates it from the data as the pipeline does ("auto": -0.255 s on
#: the drive, the reader's stamping plus the authors' logging delay)
IMU_TIME_OFFSET_S: float | None = None
#: velocity time tags: None estimates the lag of the .pos velocities from the fixes (they
#: average the previous 0.25 s: about 0.125 s), used by both filters
VELOCITY_LAG_S: float | None = None


@dataclass(frozen=True)
class Drive:
    """The inputs of both filters and what the scores need.

    Attributes
    ----------
    gnss_all : GnssFixes, every epoch of the .pos
    gnss : GnssFixes, without the epochs inside the outage windows
    imu : ImuSamples, body axes, re-timed
    windows_ms : list of (start, end) ms since the GPS epoch, ``[start, end)``
    velocity_lag_s : lag of the receiver's velocities, s
    """

    gnss_all: GnssFixes
    gnss: GnssFixes
    imu: ImuSamples
    windows_ms: list[tuple[int, int]]
    velocity_lag_s: float = 0.0


@dataclass(frozen=True)
class Solution:
    """A navigation-centre trajectory to score: times (s), lat/lon (rad), h (m), rpy (rad)."""

    t_gps_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    rpy_rad: np.ndarray


@dataclass(frozen=True)
class DriftScore:
    """Largest horizontal distance to the RTK-fixed positions in each outage window, m."""

    per_window_m: list[float | None]
    rms_m: float
    max_m: float


def t_ms(t_gps_s: np.ndarray) -> np.ndarray:
    """Seconds since the GPS epoch to integer milliseconds (the .pos has ms resolution)."""
    return np.round(np.asarray(t_gps_s) * 1000.0).astype(np.int64)


def outage_windows_ms(
    t0_ms: int, schedule: tuple[int, float, float, float]
) -> list[tuple[int, int]]:
    """Outage windows ``[start, end)`` in ms since the GPS epoch, as 08-trajectory.py."""
    n, length, every, first = schedule
    out = []
    for k in range(int(n)):
        s = t0_ms + int(round(1000 * (first + k * every)))
        out.append((s, s + int(round(1000 * length))))
    return out


def in_windows(tm: np.ndarray, windows: list[tuple[int, int]]) -> np.ndarray:
    m = np.zeros(tm.shape, bool)
    for s, e in windows:
        m |= (tm >= s) & (tm < e)
    return m


def load_drive(
    realdata: Path = REALDATA,
    *,
    imu_time_offset_s: float | None = IMU_TIME_OFFSET_S,
    velocity_lag_s: float | None = VELOCITY_LAG_S,
    schedule: tuple[int, float, float, float] | None = SCHEDULE,
) -> Drive:
    """Read the drive, remove the GNSS epochs of the outage windows, rotate the IMU to body;
    the IMU time offset and the velocity lag estimated from the data when None (as the
    pipeline's "auto")."""
    d = Path(realdata) / DRIVE_DIR
    gnss_all = read_rtklib_pos(d / POS_FILE).data
    imu_raw = read_imu_csv_rtklib(d / IMU_FILE, time_offset_s=imu_time_offset_s or 0.0).data
    tm = t_ms(gnss_all.t_gps_s)
    windows = outage_windows_ms(int(tm[0]), schedule) if schedule is not None else []
    if windows and windows[-1][1] > tm[-1]:
        raise SystemExit("the outage schedule runs past the end of the GNSS data")
    gnss = gnss_all.select(~in_windows(tm, windows))
    imu = imu2body(imu_raw, MOUNTING_RPY_DEG)
    if imu_time_offset_s is None:
        est = estimate_imu_time_offset(imu, gnss, lever_arm_b_m=LEVER_ARM_B_M)
        imu = apply_time_offset(imu, est)
    lag = estimate_velocity_lag(gnss).lag_s if velocity_lag_s is None else velocity_lag_s
    return Drive(gnss_all, gnss, imu, windows, lag)


# --- scoring (08-trajectory.py, on arrays instead of a CSV) ----------------------------------


def _antenna_at(sol: Solution, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Antenna lat/lon (rad) of the solution interpolated at ``t_s``."""
    d = frames.rpy2dcm(sol.rpy_rad) @ np.asarray(LEVER_ARM_B_M, float)  # NED offset IMU -> antenna
    m, n = frames.radii_of_curvature(sol.lat_rad)
    lat_a = sol.lat_rad + d[:, 0] / (m + sol.h_m)
    lon_a = sol.lon_rad + d[:, 1] / ((n + sol.h_m) * np.cos(sol.lat_rad))
    return np.interp(t_s, sol.t_gps_s, lat_a), np.interp(t_s, sol.t_gps_s, lon_a)


def score_drift(sol: Solution, drive: Drive) -> DriftScore:
    """Per outage window the largest horizontal distance of the antenna to the removed
    RTK-fixed positions (infinite where the solution does not cover an epoch); RMS and max."""
    g = drive.gnss_all
    tm = t_ms(g.t_gps_s)
    t_s = tm / 1000.0
    fixed = g.quality == int(FixQuality.RTK_FIXED)
    span = (sol.t_gps_s[0], sol.t_gps_s[-1])
    per: list[float | None] = []
    for s, e in drive.windows_ms:
        sel = fixed & (tm >= s) & (tm < e)
        if not sel.any():
            per.append(None)
            continue
        la, lo = _antenna_at(sol, t_s[sel])
        m, n = frames.radii_of_curvature(g.lat_rad[sel])
        dn = (la - g.lat_rad[sel]) * (m + g.h_m[sel])
        de = (lo - g.lon_rad[sel]) * (n + g.h_m[sel]) * np.cos(g.lat_rad[sel])
        hd = np.hypot(dn, de)
        hd[(t_s[sel] < span[0]) | (t_s[sel] > span[1])] = math.inf
        per.append(float(hd.max()))
    mx = np.array([p for p in per if p is not None], float)
    rms = float(np.sqrt(np.mean(mx**2))) if mx.size else math.nan
    return DriftScore(per, rms, float(mx.max()) if mx.size else math.nan)


def print_line(name: str, value: float, unit: str) -> None:
    """One benchmark line, ``<name> <value> <unit>``."""
    print(f"{name} {value:.4g} {unit}")


# --- mobilemap ---------------------------------------------------------------------------------


def mobilemap_config(drive: Drive | None = None) -> EkfConfig:
    """The filter settings of the drive as the pipeline sets them: the car preset, the antenna
    lever arm and the velocity lag."""
    lag = drive.velocity_lag_s if drive is not None else 0.0
    return EkfConfig(
        **platform_preset("car").ekf, antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=lag
    )


def run_mobilemap(drive: Drive, cfg: EkfConfig | None = None) -> tuple[ForwardPass, ForwardPass]:
    """mobilemap's forward pass and its RTS smoothing on the drive."""
    fwd = ekf_forward(drive.gnss, drive.imu, config=cfg or mobilemap_config(drive))
    return fwd, rts_smooth(fwd)


def forward_solution(fp: ForwardPass) -> Solution:
    tr = fp.to_trajectory()
    return Solution(tr.t_gps_s, tr.lat_rad, tr.lon_rad, tr.h_m, tr.rpy_rad)


# --- pyins ---------------------------------------------------------------------------------------

_DEG = math.pi / 180.0
_MG = 9.80665e-3


def _pyins_measurements(pyins: Any) -> tuple[type, type, type, type]:
    """Measurement classes for pyins (its own ``Position`` / ``NedVelocity`` take one sd for
    all epochs; these take the sd of each fix), and the non-holonomic constraint."""
    from pyins import transform
    from pyins.util import LLA_COLS, RATE_COLS, RPH_COLS, VEL_COLS

    class GnssPosition(pyins.measurements.Measurement):  # type: ignore[misc,name-defined]
        """Antenna position with a diagonal NED covariance per epoch."""

        def __init__(self, data: Any, lever_b: np.ndarray) -> None:
            super().__init__(data)
            self.lever_b = lever_b
            # row lookup without pandas indexing (the filter asks at every epoch)
            self.row = {float(t): i for i, t in enumerate(data.index)}
            self.values = data.to_numpy(float)

        def compute_matrices(self, time: float, pva: Any, error_model: Any) -> Any:
            i = self.row.get(time)
            if i is None:
                return None
            z = transform.compute_lla_difference(pva[LLA_COLS], self.values[i, :3])
            z += transform.mat_from_rph(pva[RPH_COLS]) @ self.lever_b
            h = error_model.position_error_jacobian(pva, self.lever_b)
            return z, h, np.diag(self.values[i, 3:] ** 2)

    class GnssVelocity(pyins.measurements.Measurement):  # type: ignore[misc,name-defined]
        """Antenna velocity (with the lever-arm term) with a diagonal covariance per epoch."""

        def __init__(self, data: Any, lever_b: np.ndarray) -> None:
            super().__init__(data)
            self.lever_b = lever_b
            # row lookup without pandas indexing (the filter asks at every epoch)
            self.row = {float(t): i for i, t in enumerate(data.index)}
            self.values = data.to_numpy(float)

        def compute_matrices(self, time: float, pva: Any, error_model: Any) -> Any:
            i = self.row.get(time)
            if i is None:
                return None
            z = pva[VEL_COLS].to_numpy(float) - self.values[i, :3]
            mat_nb = transform.mat_from_rph(pva[RPH_COLS])
            z += mat_nb @ np.cross(pva[RATE_COLS].to_numpy(float), self.lever_b)
            h = error_model.ned_velocity_error_jacobian(pva, self.lever_b)
            return z, h, np.diag(self.values[i, 3:] ** 2)

    class BodyVelocityConstraint(pyins.measurements.Measurement):  # type: ignore[misc,name-defined]
        """Body-frame velocity components known to be zero: lateral and vertical on wheels
        (non-holonomic), all three at rest (zero-velocity update)."""

        def __init__(self, data: Any, axes: list[int], sd: float) -> None:
            super().__init__(data)
            self.axes = axes
            self.times = {float(t) for t in data.index}
            self.r = sd**2 * np.eye(len(axes))

        def compute_matrices(self, time: float, pva: Any, error_model: Any) -> Any:
            if time not in self.times:
                return None
            mat_nb = transform.mat_from_rph(pva[RPH_COLS])
            z = (mat_nb.T @ pva[VEL_COLS].to_numpy(float))[self.axes]
            h = error_model.body_velocity_error_jacobian(pva)[self.axes]
            return z, h, self.r

    class Nhc(BodyVelocityConstraint):
        """Non-holonomic constraint (pyins keys its innovations by class name)."""

    class Zupt(BodyVelocityConstraint):
        """Zero-velocity update."""

    return GnssPosition, GnssVelocity, Nhc, Zupt


@dataclass(frozen=True)
class PyinsInputs:
    """Everything :func:`run_pyins_filter` needs, prepared outside the timed part."""

    t_ref_s: float
    initial_pva: Any
    increments: Any
    gyro_model: Any
    accel_model: Any
    measurements: list[Any]
    sd0: tuple[float, float, float, float]  # position m, velocity m/s, level deg, azimuth deg
    n_imu: int


def prepare_pyins(
    drive: Drive, cfg: EkfConfig | None = None, velocity_lag_s: float | None = None
) -> PyinsInputs:
    """pyins inputs for the drive with mobilemap's noise figures (``cfg``).

    Start at the first GNSS epoch, as mobilemap: the position of the first fix moved to the IMU,
    roll and pitch levelled from the mean specific force of the initial static period, the gyro
    bias of that period subtracted from the rates (mobilemap's static estimate; its a priori sd
    is then ``init_gyro_bias_sd_dps``), the heading from the GNSS course when the car first
    exceeds 2 m/s (it pulls straight away from its parking spot). Measurements: each fix's
    position (sds times ``gnss_sd_scale``) and velocity (time-tagged ``velocity_lag_s`` earlier;
    the centre of its averaging window would be 0.125 s), the non-holonomic constraint at the
    receiver's 4 Hz epochs while moving and the zero-velocity update at those epochs at rest
    (rest as mobilemap detects it: the IMU windows, vetoed by a GNSS speed above 0.1 m/s).
    """
    import pandas as pd
    import pyins

    c = cfg or mobilemap_config(drive)
    if velocity_lag_s is None:
        velocity_lag_s = drive.velocity_lag_s
    g, imu = drive.gnss, drive.imu
    lever = np.asarray(c.antenna_lever_arm_b_m, float)
    t_imu = imu.t_gps_s
    ok = (g.t_gps_s >= t_imu[0]) & (g.t_gps_s <= t_imu[-1]) & np.isfinite(g.lat_rad)
    g = g.select(ok)
    t_ref = math.floor(float(g.t_gps_s[0]))
    stationary = detect_stationary(
        imu,
        window_s=c.zupt_window_s,
        gyro_factor=c.zupt_gyro_factor,
        accel_factor=c.zupt_accel_factor,
    )
    i0 = int(np.searchsorted(t_imu, g.t_gps_s[0]))
    n_st = 0
    while i0 + n_st < len(imu) and stationary[i0 + n_st]:
        n_st += 1
    sl = slice(i0, i0 + max(n_st, 100))
    roll0, pitch0 = level_from_accel(imu.accel_mps2[sl].mean(axis=0))
    speed = np.hypot(g.vel_ned_mps[:, 0], g.vel_ned_mps[:, 1])
    j_move = int(np.argmax(speed > 2.0))
    yaw0 = math.atan2(g.vel_ned_mps[j_move, 1], g.vel_ned_mps[j_move, 0])
    r0 = frames.rpy2dcm(np.array([roll0, pitch0, yaw0]))
    bg0 = imu.gyro_radps[sl].mean(axis=0) - r0.T @ frames.earth_rate_ned(float(g.lat_rad[0]))
    off = r0 @ lever
    m0, n0 = frames.radii_of_curvature(float(g.lat_rad[0]))
    lat0 = float(g.lat_rad[0]) - off[0] / (m0 + g.h_m[0])
    lon0 = float(g.lon_rad[0]) - off[1] / ((n0 + g.h_m[0]) * math.cos(lat0))
    h0 = float(g.h_m[0]) + off[2]
    cols = ["lat", "lon", "alt", "VN", "VE", "VD", "roll", "pitch", "heading"]
    t0 = float(t_imu[i0]) - t_ref
    pva0 = pd.Series(
        [math.degrees(lat0), math.degrees(lon0), h0, 0.0, 0.0, 0.0]
        + [math.degrees(roll0), math.degrees(pitch0), math.degrees(yaw0)],
        index=cols,
        name=t0,
    )
    imu_df = pd.DataFrame(
        np.hstack([imu.gyro_radps[i0:] - bg0, imu.accel_mps2[i0:]]),
        index=pd.Index(t_imu[i0:] - t_ref, name="time"),
        columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"],
    )
    increments = pyins.strapdown.compute_increments_from_imu(imu_df, "rate")

    # sensor models: mobilemap's figures (white noise, Gauss-Markov drivers as random walks)
    gyro_walk = c.gyro_bias_sd_dps * _DEG * math.sqrt(2.0 / c.gyro_bias_tau_s)
    accel_walk = c.accel_bias_sd_mg * _MG * math.sqrt(2.0 / c.accel_bias_tau_s)
    gyro_model = pyins.inertial_sensor.EstimationModel(
        bias_sd=c.init_gyro_bias_sd_dps * _DEG,
        noise=c.gyro_arw_dpsh / 60.0 * _DEG,
        bias_walk=gyro_walk,
        scale_misal_sd=np.diag(np.full(3, c.gyro_scale_sd)),
    )
    accel_model = pyins.inertial_sensor.EstimationModel(
        bias_sd=c.init_accel_bias_sd_mg * _MG,
        noise=c.accel_vrw_mpssqrth / 60.0,
        bias_walk=accel_walk,
    )

    pos_cls, vel_cls, nhc_cls, zupt_cls = _pyins_measurements(pyins)
    sd = c.gnss_sd_scale * np.column_stack([g.sd_n_m, g.sd_e_m, g.sd_d_m])
    # times on the receiver's millisecond clock, so that measurements of the same epoch
    # share one filter epoch (pyins iterates over every distinct measurement time)
    t_ref_ms = 1000 * t_ref
    t_fix = (t_ms(g.t_gps_s) - t_ref_ms) / 1000.0
    pos_df = pd.DataFrame(
        {
            "lat": np.degrees(g.lat_rad),
            "lon": np.degrees(g.lon_rad),
            "alt": g.h_m,
            "sd_n": sd[:, 0],
            "sd_e": sd[:, 1],
            "sd_d": sd[:, 2],
        },
        index=pd.Index(t_fix, name="time"),
    )
    okv = np.all(np.isfinite(g.vel_ned_mps), axis=1) & np.isfinite(g.sd_vel_mps)
    sdv = c.gnss_sd_scale * np.maximum(g.sd_vel_mps[okv], c.vel_sd_default_mps)
    vel_df = pd.DataFrame(
        {
            "VN": g.vel_ned_mps[okv, 0],
            "VE": g.vel_ned_mps[okv, 1],
            "VD": g.vel_ned_mps[okv, 2],
            "sd_vn": sdv,
            "sd_ve": sdv,
            "sd_vd": sdv * c.vel_sd_vertical_factor,
        },
        index=pd.Index(t_fix[okv] - round(1000 * velocity_lag_s) / 1000.0, name="time"),
    )
    # constraints at the receiver's 4 Hz epochs (those of the removed fixes too: only their
    # times); rest = IMU stationary and no GNSS speed above 0.1 m/s
    grid = (t_ms(drive.gnss_all.t_gps_s) - t_ref_ms) / 1000.0
    grid = grid[(grid > t0) & (grid < t_imu[-1] - t_ref)]
    j = np.clip(np.searchsorted(t_imu - t_ref, grid), 0, len(imu) - 1)
    g_speed = np.interp(grid, t_fix[okv], np.hypot(vel_df["VN"], vel_df["VE"]).to_numpy())
    rest = stationary[j] & (g_speed < 0.1)

    def zeros(t: np.ndarray, cols: list[str]) -> Any:  # the known values (pyins names its
        return pd.DataFrame(0.0, index=pd.Index(t, name="time"), columns=cols)  # innovations so)

    meas = [
        pos_cls(pos_df, lever),
        vel_cls(vel_df, lever),
        nhc_cls(zeros(grid[~rest], ["VY", "VZ"]), [1, 2], c.nhc_sd_mps),
        zupt_cls(zeros(grid[rest], ["VX", "VY", "VZ"]), [0, 1, 2], c.zupt_sd_mps),
    ]
    sd0 = (0.05, 0.01, 1.0, 3.0)
    return PyinsInputs(
        float(t_ref), pva0, increments, gyro_model, accel_model, meas, sd0, len(imu) - i0
    )


def run_pyins_filter(inp: PyinsInputs) -> Any:
    """pyins' feedback (extended) Kalman filter on the prepared inputs."""
    import copy

    import pyins

    return pyins.filters.run_feedback_filter(
        inp.initial_pva,
        *inp.sd0,
        inp.increments,
        copy.deepcopy(inp.gyro_model),
        copy.deepcopy(inp.accel_model),
        measurements=inp.measurements,
        time_step=0.25,  # above the spacing of the measurement epochs: one step per epoch
    )


def pyins_solution(inp: PyinsInputs, result: Any) -> Solution:
    tr = result.trajectory
    return Solution(
        tr.index.to_numpy(float) + inp.t_ref_s,
        np.radians(tr["lat"].to_numpy(float)),
        np.radians(tr["lon"].to_numpy(float)),
        tr["alt"].to_numpy(float),
        np.radians(tr[["roll", "pitch", "heading"]].to_numpy(float)),
    )


__all__ = [
    "Drive",
    "DriftScore",
    "Solution",
    "forward_solution",
    "load_drive",
    "mobilemap_config",
    "prepare_pyins",
    "print_line",
    "pyins_solution",
    "run_mobilemap",
    "run_pyins_filter",
    "score_drift",
]
