"""The "AHRS solution only" trajectory (thesis 8.1.1.1, 10.1.2): attitude from the embedded filter.

Attitude is the AHRS's own solution (slerp onto the output epochs when they differ); the position
is the GNSS antenna track interpolated onto the AHRS epochs (linearly, or with a cubic Hermite
when the fixes carry velocities) and moved to the navigation centre with the antenna lever arm.

Covariances:

- position: propagation of the two bracketing fixes' covariances through the interpolation
  weights, plus the interpolation model error ``(a (1 - a) dt^2 sigma_acc / 2)^2`` (linear) for
  an unknown acceleration of sd ``sigma_acc`` between fixes;
- attitude, ``attitude_cov="model"``: a documented model of the embedded filter's accuracy
  (10.1.2: roll and pitch about 0.5 deg, yaw about 1 deg with GNSS aiding), inflated linearly
  with the time since the last aiding fix (the AHRS drifts without GNSS, 8.1.1) up to a cap;
- attitude, ``attitude_cov="embedded"`` (9.4.1, 10.1.2): the forward covariance of a simulation
  of the embedded filter fed by the AHRS's own rates, accelerations and field and by the
  high-sensitivity receiver (:func:`mobilemap.trajectory.embedded.simulate_embedded_filter`);
  epochs before the simulated filter's alignment keep the model's covariance;
- ``attitude_cov="auto"`` (default): "embedded" when the raw rates and the high-sensitivity
  fixes are given, else "model" (logged).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError, ValidationError
from mobilemap.records import AhrsSolution, FixQuality, GnssFixes, ImuSamples, Trajectory
from mobilemap.trajectory.embedded import EmbeddedFilterConfig, simulate_embedded_filter

__all__ = [
    "ATTITUDE_COV_SOURCES",
    "AhrsModel",
    "ahrs_attitude_cov",
    "ahrs_trajectory",
    "interpolate_positions",
]

_log = logging.getLogger(__name__)

AttitudeCov = Literal["auto", "model", "embedded"]
ATTITUDE_COV_SOURCES: tuple[str, ...] = ("auto", "model", "embedded")


@dataclass(frozen=True, kw_only=True)
class AhrsModel:
    """Accuracy model of the AHRS's embedded filter (one sigma, degrees).

    Attributes
    ----------
    sd_rpy_deg : with GNSS aiding (10.1.2).
    drift_rpy_dps : growth of the sigma per second without aiding.
    cap_rpy_deg : the sigma never exceeds this (magnetometer and gravity aiding bound it).
    aiding_timeout_s : fixes closer than this count as continuous aiding.
    sigma_acc_mps2 : acceleration sd between fixes for the interpolation error.
    """

    sd_rpy_deg: tuple[float, float, float] = (0.5, 0.5, 1.0)
    drift_rpy_dps: tuple[float, float, float] = (0.02, 0.02, 0.05)
    cap_rpy_deg: tuple[float, float, float] = (2.0, 2.0, 5.0)
    aiding_timeout_s: float = 1.0
    sigma_acc_mps2: float = 0.5


def ahrs_attitude_cov(
    t_gps_s: np.ndarray, aiding_t_gps_s: np.ndarray, model: AhrsModel | None = None
) -> np.ndarray:
    """Diagonal attitude covariance (N, 3, 3) rad^2 of the AHRS solution at ``t_gps_s``."""
    mdl = model or AhrsModel()
    t = np.asarray(t_gps_s, dtype=float)
    ta = np.sort(np.asarray(aiding_t_gps_s, dtype=float))
    if ta.size:
        j = np.searchsorted(ta, t, side="right") - 1
        since = np.where(j >= 0, t - ta[np.clip(j, 0, None)], np.inf)
    else:
        since = np.full(t.shape, np.inf)
    gap = np.maximum(since - mdl.aiding_timeout_s, 0.0)
    sd0, drift, cap = (
        np.radians(np.asarray(v)) for v in (mdl.sd_rpy_deg, mdl.drift_rpy_dps, mdl.cap_rpy_deg)
    )
    with np.errstate(invalid="ignore"):
        sd = np.minimum(sd0[None, :] + drift[None, :] * gap[:, None], cap[None, :])
    sd = np.where(np.isfinite(sd), sd, cap[None, :])
    cov = np.zeros((t.size, 3, 3))
    idx = np.arange(3)
    cov[:, idx, idx] = sd**2
    return cov


def _fix_var(g: GnssFixes) -> np.ndarray:
    sd = np.stack([g.sd_n_m, g.sd_e_m, g.sd_d_m], axis=-1).astype(float)
    dflt = {int(FixQuality.RTK_FIXED): (0.02, 0.04), int(FixQuality.RTK_FLOAT): (0.3, 0.5)}
    for k in range(len(g)):
        h, v = dflt.get(int(g.quality[k]), (3.0, 5.0))
        for c, d in enumerate((h, h, v)):
            if not (np.isfinite(sd[k, c]) and sd[k, c] > 0):
                sd[k, c] = d
    return sd**2


def interpolate_positions(
    t_query: np.ndarray,
    t_fix: np.ndarray,
    pos_ned_m: np.ndarray,
    var_ned_m2: np.ndarray,
    *,
    vel_ned_mps: np.ndarray | None = None,
    var_vel_m2ps2: np.ndarray | None = None,
    sigma_acc_mps2: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate a track and its per-axis variance onto ``t_query`` (inside the fixes' span).

    Linear interpolation, or cubic Hermite when velocities are given (finite) at both ends.

    Returns
    -------
    pos : (M, 3) m
    var : (M, 3) m^2
    """
    tq = np.asarray(t_query, dtype=float)
    j = np.clip(np.searchsorted(t_fix, tq, side="right") - 1, 0, len(t_fix) - 2)
    dt = t_fix[j + 1] - t_fix[j]
    a = np.clip((tq - t_fix[j]) / dt, 0.0, 1.0)[:, None]
    p0, p1 = pos_ned_m[j], pos_ned_m[j + 1]
    v0v, v1v = var_ned_m2[j], var_ned_m2[j + 1]
    pos = (1 - a) * p0 + a * p1
    var = (
        (1 - a) ** 2 * v0v
        + a**2 * v1v
        + (0.5 * a * (1 - a) * dt[:, None] ** 2 * sigma_acc_mps2) ** 2
    )
    if vel_ned_mps is not None:
        vv = vel_ned_mps
        vvar = var_vel_m2ps2 if var_vel_m2ps2 is not None else np.full(vv.shape, 0.05**2)
        ok = np.all(np.isfinite(vv[j]), axis=1) & np.all(np.isfinite(vv[j + 1]), axis=1)
        if ok.any():
            s = a[ok]
            d = dt[ok][:, None]
            h00 = 2 * s**3 - 3 * s**2 + 1
            h10 = s**3 - 2 * s**2 + s
            h01 = -2 * s**3 + 3 * s**2
            h11 = s**3 - s**2
            jo = j[ok]
            pos[ok] = h00 * p0[ok] + h10 * d * vv[jo] + h01 * p1[ok] + h11 * d * vv[jo + 1]
            # the Hermite residual error is third order; the jerk term is negligible at 10 Hz
            var[ok] = (
                h00**2 * v0v[ok]
                + (h10 * d) ** 2 * vvar[jo]
                + h01**2 * v1v[ok]
                + (h11 * d) ** 2 * vvar[jo + 1]
            )
    return pos, var


def ahrs_trajectory(
    gnss: GnssFixes,
    ahrs: AhrsSolution,
    *,
    antenna_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    aiding_t_gps_s: np.ndarray | None = None,
    model: AhrsModel | None = None,
    use_velocity: bool = True,
    imu: ImuSamples | None = None,
    hs: GnssFixes | None = None,
    attitude_cov: AttitudeCov = "auto",
    embedded_config: EmbeddedFilterConfig | None = None,
) -> Trajectory:
    """Method "ahrs": AHRS attitude plus interpolated GNSS positions at the AHRS epochs.

    Parameters
    ----------
    gnss : GnssFixes
        Position fixes (the precise receiver); invalid or NaN fixes are skipped.
    ahrs : AhrsSolution
        The embedded filter's attitude; its epochs inside the GNSS span are the output epochs.
    antenna_lever_arm_b_m : antenna phase centre in the body frame, m.
    aiding_t_gps_s : times of the fixes that aided the AHRS (default: ``gnss``'s).
    model : AhrsModel
    use_velocity : Hermite interpolation with the fixes' velocities when present.
    imu : ImuSamples, optional
        The AHRS's corrected rates, accelerations and field (A1 packets), for "embedded".
    hs : GnssFixes, optional
        Fixes of the high-sensitivity receiver feeding the AHRS, for "embedded".
    attitude_cov : {"auto", "model", "embedded"}
        Source of the attitude covariance (module docstring).
    embedded_config : EmbeddedFilterConfig, optional

    Raises
    ------
    EstimationError
        Fewer than two valid fixes, or no AHRS epoch inside their span; "embedded" without
        ``imu`` and ``hs``.
    ValidationError
        Unknown ``attitude_cov``.
    """
    if attitude_cov not in ATTITUDE_COV_SOURCES:
        raise ValidationError(
            f"attitude_cov: found {attitude_cov!r}, expected one of "
            f"{', '.join(ATTITUDE_COV_SOURCES)}"
        )
    have_raw = imu is not None and len(imu) >= 10 and hs is not None and len(hs) > 0
    if attitude_cov == "embedded" and not have_raw:
        raise EstimationError(
            "ahrs method: attitude_cov='embedded' needs the AHRS's raw rates (imu) and the "
            "high-sensitivity fixes (hs); found "
            f"{'no' if imu is None else len(imu)} inertial samples and "
            f"{'no' if hs is None else len(hs)} HS fixes"
        )
    if attitude_cov == "auto" and not have_raw:
        _log.info(
            "ahrs method: no raw rates or no high-sensitivity fixes, attitude covariance "
            "from the accuracy model"
        )
    use_embedded = attitude_cov == "embedded" or (attitude_cov == "auto" and have_raw)
    mdl = model or AhrsModel()
    ok = np.isfinite(gnss.lat_rad) & np.isfinite(gnss.h_m) & (gnss.quality != 0)
    g = gnss.select(ok)
    if len(g) < 2:
        raise EstimationError(f"ahrs method: {len(g)} valid GNSS fixes, expected at least 2")
    inside = (ahrs.t_gps_s >= g.t_gps_s[0]) & (ahrs.t_gps_s <= g.t_gps_s[-1])
    if not inside.any():
        raise EstimationError("ahrs method: no AHRS epoch inside the GNSS span")
    a = ahrs.select(inside)
    t = a.t_gps_s
    lat0, lon0, h0 = g.lat_rad[0], g.lon_rad[0], g.h_m[0]
    ned = np.stack(frames.geodetic2ned(g.lat_rad, g.lon_rad, g.h_m, lat0, lon0, h0), axis=-1)
    var = _fix_var(g)
    vel = g.vel_ned_mps if use_velocity else None
    vvar = np.repeat(g.sd_vel_mps[:, None] ** 2, 3, axis=1) if use_velocity else None
    if vvar is not None:
        vvar = np.where(np.isfinite(vvar), vvar, 0.05**2)
    pos_ant, var_ant = interpolate_positions(
        t,
        g.t_gps_s,
        ned,
        var,
        vel_ned_mps=vel,
        var_vel_m2ps2=vvar,
        sigma_acc_mps2=mdl.sigma_acc_mps2,
    )
    r = frames.rpy2dcm(a.rpy_rad)
    lever = np.asarray(antenna_lever_arm_b_m, dtype=float)
    pos = pos_ant - r @ lever
    lat, lon, h = frames.ned2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], lat0, lon0, h0)
    cov_rpy = ahrs_attitude_cov(t, g.t_gps_s if aiding_t_gps_s is None else aiding_t_gps_s, mdl)
    if use_embedded:
        assert imu is not None and hs is not None
        emb = simulate_embedded_filter(imu, hs, a, config=embedded_config)
        # emb.index indexes ``a``: the epochs the simulated filter reached
        cov_rpy[emb.index] = emb.cov_rpy_rad2
        _log.info("ahrs method: %s", emb.summary())
    cov_pos = np.zeros((t.size, 3, 3))
    idx = np.arange(3)
    cov_pos[:, idx, idx] = var_ant
    # the lever arm rotated with an uncertain attitude adds |a| sigma_att (small-angle)
    cov_pos[:, idx, idx] += (np.linalg.norm(lever) ** 2) * cov_rpy[:, [0, 1, 2], [0, 1, 2]].mean(
        axis=1, keepdims=True
    )
    vel_out = a.vel_ned_mps if np.all(np.isfinite(a.vel_ned_mps)) else None
    return Trajectory(
        t_gps_s=t,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        rpy_rad=a.rpy_rad,
        vel_ned_mps=vel_out,  # type: ignore[arg-type]
        cov_pos_ned_m2=cov_pos,
        cov_rpy_rad2=cov_rpy,
        method="ahrs",
    )
