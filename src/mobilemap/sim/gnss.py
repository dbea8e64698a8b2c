"""GNSS receivers of the platform: the RTK receiver (Leica TP1200) and the high-sensitivity one.

RTK receiver (thesis 3.6, 3.10.3, 3.11, 7.1):

- epochs at exact multiples of ``1 / rate_hz`` (up to 20 Hz) in GPS time;
- a quality state machine: while buildings mask the sky there is no fix at all (the receiver
  writes nothing); when the mask ends the receiver reacquires single -> float -> fixed over
  tens of seconds (ambiguity resolution, 3.10.3);
- a simulated GDOP that rises near masks (fewer satellites, worse geometry); the receiver
  drops the positions whose GDOP is above its cut (7.1: "un contrôle qui élimine les points
  acquis en dessous d'un certain GDOP");
- noise per quality (fixed 1-3 cm, float 10-30 cm, single 1.5-3 m), scaled with the GDOP,
  made of a first-order Gauss-Markov part (multipath, correlation time of a few seconds) and a
  white part;
- GST sigmas: what the receiver reports, ``gst_factor`` (0.8 by default: receivers are
  optimistic by some 20 %) times the true sigma, with a small epoch-to-epoch jitter;
- VTG velocity with 2-5 cm/s noise.

High-sensitivity receiver (3.8, 7.1, u-blox EVK-5 at 4 Hz, "2.5 m"): white noise plus a slowly
varying bias (Gauss-Markov, correlation time of minutes), hAcc/vAcc/sAcc/cAcc reported, rare
interruptions, 3D fixes (2D for a moment after an interruption).

The antenna position is ``r_nav + R_b^n a_ant^b`` (eq. 7.14 applied to the antenna); every
error is added in the local NED frame at the antenna, so ``truth_error_ned_m`` is exactly the
recorded minus the true antenna position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from mobilemap.errors import ConfigError, ValidationError
from mobilemap.frames import (
    dcm_ecef2ned,
    ecef2geodetic,
    geodetic2ecef,
    rpy2dcm,
    slerp_rpy,
)
from mobilemap.records import FixQuality, GnssFixes, Motion
from mobilemap.sim.imu import _interp_rows, epoch_grid, gauss_markov

__all__ = [
    "GnssSim",
    "HsConfig",
    "RtkConfig",
    "antenna_truth",
    "simulate_hs",
    "simulate_rtk",
]


@dataclass(frozen=True, kw_only=True)
class RtkConfig:
    """Error and behaviour model of the RTK receiver.

    Attributes
    ----------
    sd_fixed_h_m, sd_fixed_v_m : true one-sigma noise per horizontal axis / vertical, fixed.
    sd_float_h_m, sd_float_v_m : the same for float solutions.
    sd_single_h_m, sd_single_v_m : the same for single (autonomous) solutions.
    tau_fixed_s, tau_float_s, tau_single_s : correlation time of the Gauss-Markov part, s.
    correlated_fraction : share of the noise variance in the Gauss-Markov part (the rest is
        white).
    sd_vel_h_mps, sd_vel_v_mps : velocity noise (Doppler), m/s.
    single_s : (min, max) duration of the single phase after a mask ends, s (drawn uniformly
        per reacquisition).
    float_s : (min, max) duration of the float phase that follows, s.
    start_fixed : whether the receiver is already fixed at the start (the thesis' long static
        initialisation, 7.2); otherwise it starts as after a mask.
    gdop_open : GDOP under open sky; gdop_open_sd, gdop_open_tau_s : its slow variation.
    gdop_rise : GDOP added right at the edge of a mask, decaying with ``gdop_rise_tau_s``
        (seconds of travel time from the mask).
    gdop_cut : the receiver does not output positions with a GDOP above this.
    hdop_ratio : HDOP / GDOP.
    n_sats_open : satellites used under open sky (fewer as the GDOP rises).
    gst_factor : reported sigma / true sigma (below 1: the receiver is optimistic).
    gst_jitter : relative sd of the epoch-to-epoch jitter of the reported sigmas.
    undulation_m : geoid height the receiver reports (GGA field 11); Strasbourg ~ 49.5 m.
    """

    sd_fixed_h_m: float = 0.015
    sd_fixed_v_m: float = 0.025
    sd_float_h_m: float = 0.20
    sd_float_v_m: float = 0.30
    sd_single_h_m: float = 1.8
    sd_single_v_m: float = 3.0
    tau_fixed_s: float = 2.0
    tau_float_s: float = 10.0
    tau_single_s: float = 30.0
    correlated_fraction: float = 0.7
    sd_vel_h_mps: float = 0.03
    sd_vel_v_mps: float = 0.05
    single_s: tuple[float, float] = (3.0, 8.0)
    float_s: tuple[float, float] = (15.0, 45.0)
    start_fixed: bool = True
    gdop_open: float = 2.2
    gdop_open_sd: float = 0.15
    gdop_open_tau_s: float = 120.0
    gdop_rise: float = 6.0
    gdop_rise_tau_s: float = 3.0
    gdop_cut: float = 6.0
    hdop_ratio: float = 0.55
    n_sats_open: int = 9
    gst_factor: float = 0.8
    gst_jitter: float = 0.05
    undulation_m: float = 49.5

    def __post_init__(self) -> None:
        _check_positive(
            self,
            (
                "tau_fixed_s",
                "tau_float_s",
                "tau_single_s",
                "gdop_open",
                "gdop_open_tau_s",
                "gdop_rise_tau_s",
                "gdop_cut",
                "gst_factor",
            ),
        )
        if not 0.0 <= self.correlated_fraction <= 1.0:
            raise ConfigError(
                f"RtkConfig.correlated_fraction: expected a value in [0, 1], "
                f"found {self.correlated_fraction}"
            )
        for name in ("single_s", "float_s"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ConfigError(f"RtkConfig.{name}: expected 0 <= min <= max, found {lo, hi}")


@dataclass(frozen=True, kw_only=True)
class HsConfig:
    """Error and behaviour model of the high-sensitivity receiver (u-blox-like).

    Attributes
    ----------
    sd_white_h_m, sd_white_v_m : white position noise per horizontal axis / vertical.
    sd_bias_h_m, sd_bias_v_m : sd of the slowly varying bias (Gauss-Markov).
    bias_tau_s : its correlation time.
    sd_vel_white_mps, sd_vel_corr_mps, vel_tau_s : velocity noise, white and correlated parts.
    sd_vel_v_factor : vertical velocity noise / horizontal.
    acc_factor : reported hAcc/vAcc / true sigma (u-blox estimates are close to honest in open
        sky; 1.0 by default).
    sacc_factor : reported sAcc / true velocity sigma (u-blox speed accuracies are pessimistic).
    reacq_s : time without any output after an interruption ends (hot start, 3.7: 1-10 s).
    twod_s : duration of the 2D fixes (height held) that follow the reacquisition.
    n_sats_open, hdop_open : reported satellite count and HDOP.
    undulation_m : geoid height reported.
    """

    sd_white_h_m: float = 0.7
    sd_white_v_m: float = 1.2
    sd_bias_h_m: float = 2.0
    sd_bias_v_m: float = 3.5
    bias_tau_s: float = 200.0
    sd_vel_white_mps: float = 0.05
    sd_vel_corr_mps: float = 0.03
    vel_tau_s: float = 5.0
    sd_vel_v_factor: float = 1.6
    acc_factor: float = 1.0
    sacc_factor: float = 1.5
    reacq_s: float = 2.0
    twod_s: float = 1.0
    n_sats_open: int = 8
    hdop_open: float = 1.3
    undulation_m: float = 49.5

    def __post_init__(self) -> None:
        _check_positive(self, ("bias_tau_s", "vel_tau_s", "acc_factor", "sacc_factor"))
        for name in ("reacq_s", "twod_s"):
            if getattr(self, name) < 0:
                raise ConfigError(f"HsConfig.{name}: expected a non-negative time")


def _check_positive(cfg: object, names: tuple[str, ...]) -> None:
    for name in names:
        val = getattr(cfg, name)
        if not (np.isfinite(val) and val > 0):
            raise ConfigError(
                f"{type(cfg).__name__}.{name}: expected a positive value, found {val!r}"
            )


@dataclass(frozen=True, eq=False, kw_only=True)
class GnssSim:
    """A simulated receiver log and its truth.

    Attributes
    ----------
    fixes : GnssFixes
        What the receiver records (quality per :class:`FixQuality`; ``sd_*`` what it reports:
        GST sigmas for the RTK receiver, hAcc/sqrt(2) (north, east) and vAcc (down) for the
        high-sensitivity one; ``sd_vel_mps`` its speed accuracy).
    truth_error_ned_m : (N, 3) m, recorded minus true antenna position, local NED.
    truth_sd_ned_m : (N, 3) m, the true one-sigma of the noise of each fix (the model's).
    truth_vel_error_ned_mps : (N, 3) m/s, recorded minus true antenna velocity.
    truth_bias_ned_m : (N, 3) m, the slowly varying bias part of the error (HS; zeros for RTK).
    gdop : (N,) the GDOP of each output fix.
    fix_type : (N,) uint8, u-blox fix type of each fix (3 = 3D, 2 = 2D).
    cacc_rad : (N,) rad, reported course accuracy (NaN when not reported).
    antenna_lever_arm_b_m : (3,) the lever arm used.
    """

    fixes: GnssFixes
    truth_error_ned_m: np.ndarray
    truth_sd_ned_m: np.ndarray
    truth_vel_error_ned_mps: np.ndarray
    truth_bias_ned_m: np.ndarray
    gdop: np.ndarray
    fix_type: np.ndarray
    cacc_rad: np.ndarray
    antenna_lever_arm_b_m: np.ndarray


def antenna_truth(
    motion: Motion, t_gps_s: np.ndarray, antenna_lever_arm_b_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """True antenna position (ECEF) and velocity (NED) at the epochs ``t_gps_s``.

    ``r_ant = r_nav + R_b^n a^b``; ``v_ant = v_nav + R_b^n (omega_nb^b x a^b)`` with
    ``omega_nb^b`` approximated by ``omega_ib^b`` (the Earth and transport rates change the
    antenna velocity by < 1e-4 m/s for a 1 m lever arm).

    Returns
    -------
    ecef_m : (M, 3) m; r_ne : (M, 3, 3) ``R_e^n`` at the epochs; vel_ned_mps : (M, 3);
    lat_rad : (M,) latitude of the navigation centre.
    """
    t = motion.t_gps_s
    lever = np.asarray(antenna_lever_arm_b_m, dtype=np.float64).reshape(3)
    lat = np.interp(t_gps_s, t, motion.lat_rad)
    lon = np.interp(t_gps_s, t, motion.lon_rad)
    h = np.interp(t_gps_s, t, motion.h_m)
    r_bn = rpy2dcm(slerp_rpy(t_gps_s, t, motion.rpy_rad))
    r_ne = dcm_ecef2ned(lat, lon)
    lever_n = r_bn @ lever
    x, y, z = geodetic2ecef(lat, lon, h)
    ecef = np.stack([x, y, z], axis=1) + np.einsum("nji,nj->ni", r_ne, lever_n)
    omega = _interp_rows(t_gps_s, t, motion.omega_ib_b_radps)
    vel = _interp_rows(t_gps_s, t, motion.vel_ned_mps) + np.einsum(
        "nij,nj->ni", r_bn, np.cross(omega, lever)
    )
    return ecef, r_ne, vel, lat


def _offset2geodetic(
    ecef: np.ndarray, r_ne: np.ndarray, offset_ned: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic coordinates of ``ecef + R_n^e offset_ned`` (offset in the local NED frame)."""
    p = ecef + np.einsum("nji,nj->ni", r_ne, offset_ned)
    lat, lon, h = ecef2geodetic(p[:, 0], p[:, 1], p[:, 2])
    return np.asarray(lat), np.asarray(lon), np.asarray(h)


def _mask_at(motion: Motion, t: np.ndarray, masked: np.ndarray | None) -> np.ndarray:
    """Whether each epoch is masked: any masked motion sample in ``(t - dt, t]``, dt the step."""
    n = len(motion)
    if masked is None:
        return np.zeros(t.size, dtype=bool)
    m = np.asarray(masked, dtype=bool)
    if m.shape != (n,):
        raise ValidationError(
            f"masked: expected a bool array of shape ({n},) (one per motion "
            f"sample), found shape {m.shape}"
        )
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    # cumulative count of masked samples; an epoch is masked when its window holds one
    c = np.concatenate([[0], np.cumsum(m)])
    hi = np.searchsorted(motion.t_gps_s, t, side="right")
    lo = np.searchsorted(motion.t_gps_s, t - dt + 1e-9, side="left")
    lo = np.minimum(lo, hi - 1).clip(0)
    return np.asarray(c[hi] - c[lo] > 0)


def _rtk_quality(
    t: np.ndarray, masked: np.ndarray, cfg: RtkConfig, rng: np.random.Generator
) -> np.ndarray:
    """Quality state machine: INVALID while masked, then single -> float -> fixed."""
    q = np.empty(t.size, dtype=np.int8)
    end_time = -np.inf if cfg.start_fixed else (t[0] if t.size else 0.0)
    d1 = rng.uniform(*cfg.single_s)
    d2 = rng.uniform(*cfg.float_s)
    prev_masked = False
    for k in range(t.size):
        if masked[k]:
            q[k] = FixQuality.INVALID
            prev_masked = True
            continue
        if prev_masked:
            # the mask just ended: a new reacquisition, with its own durations
            end_time = t[k]
            d1 = rng.uniform(*cfg.single_s)
            d2 = rng.uniform(*cfg.float_s)
            prev_masked = False
        since = t[k] - end_time
        if since < d1:
            q[k] = FixQuality.SINGLE
        elif since < d1 + d2:
            q[k] = FixQuality.RTK_FLOAT
        else:
            q[k] = FixQuality.RTK_FIXED
    return q


def simulate_rtk(
    motion: Motion,
    rng: np.random.Generator,
    *,
    rate_hz: float = 10.0,
    masked: np.ndarray | None = None,
    antenna_lever_arm_b_m: np.ndarray | None = None,
    config: RtkConfig | None = None,
) -> GnssSim:
    """Simulate the RTK receiver's log.

    Parameters
    ----------
    motion : Motion
    rng : numpy.random.Generator
    rate_hz : float
        Output rate, at most 20 Hz (7.1).
    masked : (N,) bool, one per motion sample, or None (open sky)
        True where buildings mask the sky: no fix at all.
    antenna_lever_arm_b_m : (3,) m, antenna phase centre in the body frame (default zero).
    config : RtkConfig

    Returns
    -------
    GnssSim
        Only the epochs the receiver writes: no row while masked or with GDOP above the cut.
    """
    cfg = config if config is not None else RtkConfig()
    if not 0 < rate_hz <= 20.0:
        raise ConfigError(f"rate_hz: the RTK receiver outputs at most 20 Hz, found {rate_hz!r}")
    lever = (
        np.zeros(3)
        if antenna_lever_arm_b_m is None
        else np.asarray(antenna_lever_arm_b_m, dtype=np.float64).reshape(3)
    )
    g_state, g_dop, g_pos, g_vel, g_gst = rng.spawn(5)
    t = epoch_grid(float(motion.t_gps_s[0]), float(motion.t_gps_s[-1]), rate_hz)
    n = t.size
    dt = 1.0 / rate_hz
    m = _mask_at(motion, t, masked)
    quality = _rtk_quality(t, m, cfg, g_state)

    # GDOP: slow open-sky variation plus a rise near masks (distance in time to a mask)
    if m.any():
        dist_s = distance_transform_edt(~m) * dt
    else:
        dist_s = np.full(n, np.inf)
    gdop = (
        cfg.gdop_open
        + gauss_markov(g_dop, n, dt, cfg.gdop_open_tau_s, cfg.gdop_open_sd, dims=1)[:, 0]
    )
    gdop = np.maximum(gdop, 1.0) + cfg.gdop_rise * np.exp(-dist_s / cfg.gdop_rise_tau_s)
    scale = gdop / cfg.gdop_open

    # noise: unit processes per quality, the one of the current quality is used
    sd_qual = {
        FixQuality.RTK_FIXED: (cfg.sd_fixed_h_m, cfg.sd_fixed_v_m, cfg.tau_fixed_s),
        FixQuality.RTK_FLOAT: (cfg.sd_float_h_m, cfg.sd_float_v_m, cfg.tau_float_s),
        FixQuality.SINGLE: (cfg.sd_single_h_m, cfg.sd_single_v_m, cfg.tau_single_s),
    }
    err = np.zeros((n, 3))
    sd_true = np.zeros((n, 3))
    a, b = np.sqrt(cfg.correlated_fraction), np.sqrt(1.0 - cfg.correlated_fraction)
    for qv, (sh, sv, tau) in sd_qual.items():
        unit = a * gauss_markov(g_pos, n, dt, tau, 1.0) + b * g_pos.standard_normal((n, 3))
        sel = quality == qv
        sd = np.array([sh, sh, sv])[None, :] * scale[sel, None]
        sd_true[sel] = sd
        err[sel] = unit[sel] * sd
    vel_sd = (
        np.array([cfg.sd_vel_h_mps, cfg.sd_vel_h_mps, cfg.sd_vel_v_mps])[None, :] * scale[:, None]
    )
    vel_err = g_vel.standard_normal((n, 3)) * vel_sd
    jitter = np.exp(cfg.gst_jitter * g_gst.standard_normal((n, 3)))
    sd_rep = sd_true * cfg.gst_factor * jitter

    keep = (quality != FixQuality.INVALID) & (gdop <= cfg.gdop_cut)
    tk = t[keep]
    ecef, r_ne, vel_true, _ = antenna_truth(motion, tk, lever)
    lat, lon, h = _offset2geodetic(ecef, r_ne, err[keep])
    hdop = gdop[keep] * cfg.hdop_ratio
    n_sats = np.clip(np.round(cfg.n_sats_open * cfg.gdop_open / gdop[keep]), 4, None)
    fixes = GnssFixes(
        t_gps_s=tk,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        quality=quality[keep],
        n_sats=n_sats,
        hdop=hdop,
        sd_n_m=sd_rep[keep, 0],
        sd_e_m=sd_rep[keep, 1],
        sd_d_m=sd_rep[keep, 2],
        vel_ned_mps=vel_true + vel_err[keep],
        sd_vel_mps=cfg.gst_factor * vel_sd[keep, 0],
        undulation_m=np.full(tk.size, cfg.undulation_m),
        source="sim:rtk",
    )
    return GnssSim(
        fixes=fixes,
        truth_error_ned_m=err[keep],
        truth_sd_ned_m=sd_true[keep],
        truth_vel_error_ned_mps=vel_err[keep],
        truth_bias_ned_m=np.zeros((tk.size, 3)),
        gdop=gdop[keep],
        fix_type=np.full(tk.size, 3, dtype=np.uint8),
        cacc_rad=np.full(tk.size, np.nan),
        antenna_lever_arm_b_m=lever,
    )


def simulate_hs(
    motion: Motion,
    rng: np.random.Generator,
    *,
    rate_hz: float = 4.0,
    masked_hs: np.ndarray | None = None,
    antenna_lever_arm_b_m: np.ndarray | None = None,
    config: HsConfig | None = None,
) -> GnssSim:
    """Simulate the high-sensitivity receiver's log (u-blox EVK-5 at 4 Hz, 7.1).

    Parameters
    ----------
    masked_hs : (N,) bool per motion sample, or None
        True where even this receiver loses the signal (rare): no output, then ``reacq_s`` of
        silence and ``twod_s`` of 2D fixes.

    Returns
    -------
    GnssSim
        ``fixes.sd_n_m = sd_e_m = hAcc / sqrt(2)``, ``sd_d_m = vAcc``, ``sd_vel_mps = sAcc``;
        ``cacc_rad`` is cAcc; ``fix_type`` the NAV-STATUS gpsFix (3 or 2).
    """
    cfg = config if config is not None else HsConfig()
    lever = (
        np.zeros(3)
        if antenna_lever_arm_b_m is None
        else np.asarray(antenna_lever_arm_b_m, dtype=np.float64).reshape(3)
    )
    g_pos, g_bias, g_vel = rng.spawn(3)
    t = epoch_grid(float(motion.t_gps_s[0]), float(motion.t_gps_s[-1]), rate_hz)
    n = t.size
    dt = 1.0 / rate_hz
    m = _mask_at(motion, t, masked_hs)

    # after each interruption: reacq_s of silence, then twod_s of 2D fixes
    silent = m.copy()
    twod = np.zeros(n, dtype=bool)
    ends = np.flatnonzero(m[:-1] & ~m[1:]) + 1 if n > 1 else np.zeros(0, dtype=int)
    for k in ends:
        t_end = t[k]
        silent |= (t >= t_end) & (t < t_end + cfg.reacq_s)
        twod |= (t >= t_end + cfg.reacq_s) & (t < t_end + cfg.reacq_s + cfg.twod_s)
    twod &= ~silent

    sd_w = np.array([cfg.sd_white_h_m, cfg.sd_white_h_m, cfg.sd_white_v_m])
    sd_b = np.array([cfg.sd_bias_h_m, cfg.sd_bias_h_m, cfg.sd_bias_v_m])
    bias = gauss_markov(g_bias, n, dt, cfg.bias_tau_s, sd_b)
    err = bias + g_pos.standard_normal((n, 3)) * sd_w
    sd_true = np.broadcast_to(np.sqrt(sd_w**2 + sd_b**2), (n, 3)).copy()
    vfac = np.array([1.0, 1.0, cfg.sd_vel_v_factor])
    vel_err = (
        gauss_markov(g_vel, n, dt, cfg.vel_tau_s, cfg.sd_vel_corr_mps)
        + g_vel.standard_normal((n, 3)) * cfg.sd_vel_white_mps
    ) * vfac
    sd_vel_true = np.hypot(cfg.sd_vel_white_mps, cfg.sd_vel_corr_mps)

    keep = ~silent
    tk = t[keep]
    ecef, r_ne, vel_true, _ = antenna_truth(motion, tk, lever)
    lat, lon, h = _offset2geodetic(ecef, r_ne, err[keep])
    # 2D fixes hold the height of the last 3D fix
    tw = twod[keep]
    if tw.any():
        idx = np.arange(tk.size)
        last3d = np.maximum.accumulate(np.where(~tw, idx, -1))
        held = tw & (last3d >= 0)
        h = h.copy()
        h[held] = h[last3d[held]]
    vel = vel_true + vel_err[keep]
    speed = np.hypot(vel[:, 0], vel[:, 1])
    sacc = cfg.sacc_factor * sd_vel_true
    cacc = np.minimum(np.arctan2(sacc, speed), np.pi)
    sd_rep = sd_true[keep] * cfg.acc_factor
    sd_rep[tw, 2] *= 5.0  # a 2D fix reports a poor vertical accuracy
    fixes = GnssFixes(
        t_gps_s=tk,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        quality=np.full(tk.size, FixQuality.SINGLE, dtype=np.int8),
        n_sats=np.where(tw, 3, cfg.n_sats_open),
        hdop=np.full(tk.size, cfg.hdop_open),
        sd_n_m=sd_rep[:, 0],
        sd_e_m=sd_rep[:, 1],
        sd_d_m=sd_rep[:, 2],
        vel_ned_mps=vel,
        sd_vel_mps=np.full(tk.size, sacc),
        undulation_m=np.full(tk.size, cfg.undulation_m),
        source="sim:hs",
    )
    truth_err = err[keep].copy()
    if tw.any():
        # the held height's error is whatever the held value misses the true height by
        h0 = _offset2geodetic(ecef, r_ne, np.zeros((tk.size, 3)))[2]
        truth_err[tw, 2] = -(h[tw] - h0[tw])
    return GnssSim(
        fixes=fixes,
        truth_error_ned_m=truth_err,
        truth_sd_ned_m=sd_true[keep],
        truth_vel_error_ned_mps=vel_err[keep],
        truth_bias_ned_m=bias[keep],
        gdop=np.full(tk.size, cfg.hdop_open / 0.55),
        fix_type=np.where(tw, 2, 3).astype(np.uint8),
        cacc_rad=cacc,
        antenna_lever_arm_b_m=lever,
    )
