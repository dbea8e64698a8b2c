"""Simulation of the AHRS's embedded filter for its attitude covariance (thesis 9.4.1, 10.1.2).

When only the AHRS solution is recorded, its attitude comes without any accuracy (9.4: the
AHRS440 outputs none). The thesis keeps the embedded solution and reconstructs an equivalent
filter fed by the same sensors: the rates, accelerations and magnetic field of the A1 packets
and the high-sensitivity GNSS receiver that aids the AHRS, as a cascade of a GPS/IMU filter
(9.4.1.1) and a Mag/IMU filter (9.4.1.2). When the reconstructed attitude agrees with the
AHRS's (the thesis found < 0.25 deg, 10.1.2), the reconstructed covariance is attached to the
AHRS attitude.

Here the reconstruction is the forward (causal: the embedded filter runs in real time, it is
never smoothed) pass of :func:`mobilemap.trajectory.ekf.ekf_forward`, with

- the high-sensitivity fixes as its only GNSS input (the embedded filter never sees the RTK
  receiver), positions and velocities;
- the magnetic heading aid always on (``mag_aid_after_s = 0``: 10.1.2, "les corrections
  magnétiques sont appliquées même quand le HSGPS capte un signal"), with its bias state;
- no non-holonomic constraint and no zero-velocity update by default: a generic AHRS knows
  nothing of the wheeled platform it is mounted on;
- the compass calibration of the AHRS: the A1 field is already corrected for the AHRS's own
  hard/soft-iron calibration, and the AHRS adds its declination table to the magnetic heading.
  The declination it applied (plus the mean residual of its iron calibration) is read from the
  data as the circular median of ``AHRS yaw - tilt-compensated magnetic heading`` (eq. 4.5 with
  the AHRS's roll and pitch, smoothed over ``EkfConfig.mag_smooth_s``), and the magnetic bias
  state starts with the accuracy of that calibration (``mag_bias_sd_deg`` = 1 deg: declination
  table 0.2 deg, iron residual about 0.5 deg) rather than the uncalibrated 8.5 deg: the
  simulation reproduces the AHRS's compass, whose error is then part of its covariance.

The two-stage cascade of the thesis is one joint filter here (the heading aid is a measurement
of the same error state); both give the same attitude covariance to first order, the joint one
without the cascade's neglected cross-correlations.

Covariance: the attitude block of the a posteriori covariance, mapped from the navigation-frame
attitude error to (roll, pitch, yaw) with :func:`mobilemap.trajectory.ekf.psi2rpy_jacobian`,
i.e. ``P_k^+(i, i)`` of eq. 10.2 in rad^2. Eq. 10.2 also divides the sigma by the norm of the
diagonal of ``P``; that normalisation makes the figure unitless and is not applied: a covariance
in rad^2 is what the uncertainty propagation (9.17) needs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import AhrsSolution, GnssFixes, ImuSamples
from mobilemap.trajectory.ekf import EkfConfig, ekf_forward, mag_heading, psi2rpy_jacobian
from mobilemap.trajectory.mechanization import ATT

__all__ = [
    "DEFAULT_AGREEMENT_THRESHOLD_DEG",
    "DEFAULT_YAW_THRESHOLD_DEG",
    "EmbeddedFilterConfig",
    "EmbeddedFilterResult",
    "compass_offset",
    "default_ekf_config",
    "simulate_embedded_filter",
]

#: Largest per-axis RMS difference (deg) between the simulated and the AHRS roll and pitch for
#: which the simulated covariance is taken as the AHRS's: twice the thesis' largest difference
#: (0.25 deg, 10.1.2), since the simulation differs from the black-box filter in its tuning and
#: transients (the largest differences are where GNSS corrections resume).
DEFAULT_AGREEMENT_THRESHOLD_DEG = 0.5
#: The same for yaw. Both filters take their heading from a compass with ~1 deg errors processed
#: differently (the AHRS's smoothing, gates and course aiding are unknown), so two faithful
#: reconstructions differ by more in yaw than in tilt: on simulated surveys the yaw RMS
#: difference is 0.6-0.8 deg for a yaw sigma of 1.2 deg.
DEFAULT_YAW_THRESHOLD_DEG = 1.0


@dataclass(frozen=True, kw_only=True)
class EmbeddedFilterConfig:
    """Settings of the simulated embedded filter.

    Attributes
    ----------
    ekf : EkfConfig, optional
        Filter settings (default: :func:`default_ekf_config`, i.e. the data-sheet defaults of
        :class:`~mobilemap.trajectory.ekf.EkfConfig` with the embedded filter's aiding:
        magnetometer always, no NHC, no ZUPT, no separate HS velocity aid).
    threshold_rpy_deg : (3,) float
        Agreement thresholds of the per-axis RMS difference to the AHRS roll, pitch and yaw,
        deg (default 0.5, 0.5, 1.0: :data:`DEFAULT_AGREEMENT_THRESHOLD_DEG`,
        :data:`DEFAULT_YAW_THRESHOLD_DEG`).
    skip_initial_s : float
        Time after the first output epoch excluded from the agreement statistics: both filters
        converge from their own alignment (the AHRS's heading starts from its compass, ours from
        the static levelling), and the thesis compares converged solutions.
    estimate_declination : bool
        Read the AHRS's declination (and mean iron residual) from the data and give it to the
        filter as ``mag_declination_rad`` (module docstring); otherwise use the ``ekf``'s.
    """

    ekf: EkfConfig | None = None
    threshold_rpy_deg: tuple[float, float, float] = (
        DEFAULT_AGREEMENT_THRESHOLD_DEG,
        DEFAULT_AGREEMENT_THRESHOLD_DEG,
        DEFAULT_YAW_THRESHOLD_DEG,
    )
    skip_initial_s: float = 10.0
    estimate_declination: bool = True


def default_ekf_config(**overrides: object) -> EkfConfig:
    """The :class:`EkfConfig` of the embedded-filter simulation (see the module docstring).

    ``mag_declination_rad`` is replaced by the offset read from the data unless
    :attr:`EmbeddedFilterConfig.estimate_declination` is False.
    """
    base = EkfConfig(
        mag_aid=True,
        mag_aid_after_s=0.0,
        mag_bias_sd_deg=1.0,
        mag_bias_per_turn_deg=1.0,
        nhc=False,
        zupt=False,
        hs_vel=False,
        use_ahrs_attitude=False,
    )
    return replace(base, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False, kw_only=True)
class EmbeddedFilterResult:
    """The simulated embedded filter at the AHRS epochs (N of them).

    Attributes
    ----------
    t_gps_s : (N,) s, the AHRS epochs inside the filter's span
    index : (N,) int, index of each epoch in the AHRS solution given
    rpy_rad : (N, 3) rad, the simulated attitude
    cov_rpy_rad2 : (N, 3, 3) rad^2, forward (causal) attitude covariance of roll, pitch, yaw
    diff_rpy_rad : (N, 3) rad, simulated minus AHRS attitude, wrapped to [-pi, pi)
    rms_diff_deg, max_diff_deg : (3,) deg, per-axis RMS and maximum of ``|diff|`` over the
        compared epochs (after ``skip_initial_s``)
    compared : (N,) bool, epochs in the statistics
    threshold_rpy_deg : (3,) deg
    agrees : bool, every per-axis RMS difference is within its threshold
    n_updates : dict, updates of each kind in the simulated filter
    mag_offset_rad : float, compass offset (declination) given to the filter, rad
    """

    t_gps_s: np.ndarray
    index: np.ndarray
    rpy_rad: np.ndarray
    cov_rpy_rad2: np.ndarray
    diff_rpy_rad: np.ndarray
    rms_diff_deg: np.ndarray
    max_diff_deg: np.ndarray
    compared: np.ndarray
    threshold_rpy_deg: np.ndarray
    agrees: bool
    n_updates: dict[str, int]
    mag_offset_rad: float

    def summary(self) -> str:
        """One line: the agreement statistics."""
        r, m = self.rms_diff_deg, self.max_diff_deg
        return (
            f"embedded filter vs AHRS attitude: rms roll/pitch/yaw {r[0]:.3f}/{r[1]:.3f}/"
            f"{r[2]:.3f} deg, max {m[0]:.3f}/{m[1]:.3f}/{m[2]:.3f} deg "
            f"(rms thresholds {'/'.join(f'{v:g}' for v in self.threshold_rpy_deg)} deg)"
        )


def compass_offset(imu: ImuSamples, ahrs: AhrsSolution, *, smooth_s: float = 5.0) -> float | None:
    """Offset the AHRS adds to the tilt-compensated magnetic heading (declination table), rad.

    Circular median of ``AHRS yaw - psi_mag`` over the epochs where the field is finite, with
    ``psi_mag`` from the field smoothed over ``smooth_s`` (10.1.2) and levelled with the AHRS's
    roll and pitch interpolated onto the inertial epochs.

    Returns
    -------
    float or None
        None without a finite magnetic field or without overlap of the two series.
    """
    mag = imu.mag_gauss
    t = imu.t_gps_s
    ok = np.all(np.isfinite(mag), axis=1) & (t >= ahrs.t_gps_s[0]) & (t <= ahrs.t_gps_s[-1])
    if ok.sum() < 3 or len(ahrs) < 2:
        return None
    dt = float(np.median(np.diff(t)))
    w = max(int(round(smooth_s / dt)), 1)
    kern = np.ones(w) / w
    m = mag[ok]
    m_s = np.stack([np.convolve(m[:, k], kern, mode="same") for k in range(3)], axis=-1)
    rpy = frames.slerp_rpy(t[ok], ahrs.t_gps_s, ahrs.rpy_rad)
    psi = mag_heading(m_s, rpy[:, 0], rpy[:, 1])
    d = np.asarray(frames.wrap_angle(rpy[:, 2] - psi))
    c = float(np.arctan2(np.mean(np.sin(d)), np.mean(np.cos(d))))
    return float(frames.wrap_angle(c + np.median(frames.wrap_angle(d - c))))


def simulate_embedded_filter(
    imu: ImuSamples,
    hs: GnssFixes,
    ahrs: AhrsSolution,
    *,
    config: EmbeddedFilterConfig | None = None,
) -> EmbeddedFilterResult:
    """Reconstruct the AHRS's embedded GNSS/INS + INS/Mag filter (9.4.1) at the AHRS epochs.

    Parameters
    ----------
    imu : ImuSamples
        The AHRS's corrected rates, accelerations and magnetic field (A1 packets); without a
        finite ``mag_gauss`` the heading is aided by GNSS alone.
    hs : GnssFixes
        Fixes of the high-sensitivity receiver that feeds the AHRS (positions, velocities).
    ahrs : AhrsSolution
        The recorded solution: its epochs are the output epochs and its attitude the reference
        of the agreement check.
    config : EmbeddedFilterConfig

    Returns
    -------
    EmbeddedFilterResult
        Warns (``UserWarning``) when the difference exceeds the threshold: the covariance then
        describes a filter that does not reproduce the AHRS.

    Raises
    ------
    EstimationError
        No AHRS epoch inside the inertial span, or the filter cannot run (no HS fix inside the
        inertial span, too few samples).
    """
    cfg = config or EmbeddedFilterConfig()
    ekf_cfg = cfg.ekf or default_ekf_config()
    t_imu = imu.t_gps_s
    if len(imu) == 0 or len(ahrs) == 0:
        raise EstimationError(
            f"embedded filter: {len(imu)} inertial samples and {len(ahrs)} AHRS epochs, "
            "expected both non-empty"
        )
    ok_hs = np.isfinite(hs.lat_rad) & np.isfinite(hs.h_m) & (hs.quality != 0)
    t_hs0 = float(hs.t_gps_s[ok_hs][0]) if ok_hs.any() else np.inf
    # the filter starts at the first fix (or at the start of the static period before it)
    sel = (ahrs.t_gps_s >= t_imu[0]) & (ahrs.t_gps_s <= t_imu[-1])
    if not sel.any():
        raise EstimationError(
            f"embedded filter: no AHRS epoch inside the inertial span [{t_imu[0]:.3f}, "
            f"{t_imu[-1]:.3f}] s"
        )
    idx_all = np.flatnonzero(sel)
    mag_offset = float(ekf_cfg.mag_declination_rad)
    if cfg.estimate_declination:
        est = compass_offset(imu, ahrs, smooth_s=ekf_cfg.mag_smooth_s)
        if est is not None:
            mag_offset = est
            ekf_cfg = replace(ekf_cfg, mag_declination_rad=mag_offset)
    fwd = ekf_forward(hs, imu, output_times_s=ahrs.t_gps_s[idx_all], config=ekf_cfg)
    out = fwd.is_output
    t_out = fwd.t_gps_s[out]
    # epochs of the AHRS the filter reached (it starts at its alignment, not before)
    pos = np.searchsorted(ahrs.t_gps_s, t_out)
    pos = np.clip(pos, 0, len(ahrs) - 1)
    exact = np.abs(ahrs.t_gps_s[pos] - t_out) < 1e-6
    if not exact.any():
        raise EstimationError("embedded filter: no output epoch matches an AHRS epoch")
    t_out, idx = t_out[exact], pos[exact]
    r_b_n = fwd.r_b_n[out][exact]
    p_att = fwd.p_post[out][exact][:, ATT, ATT]
    rpy = frames.dcm2rpy(r_b_n)
    jac = psi2rpy_jacobian(rpy)
    cov = jac @ p_att @ np.transpose(jac, (0, 2, 1))
    cov = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    diff = np.asarray(frames.wrap_angle(rpy - ahrs.rpy_rad[idx]))
    compared = t_out >= max(float(t_out[0]), t_hs0) + cfg.skip_initial_s
    if not compared.any():
        compared = np.ones(t_out.shape, dtype=bool)
    d = np.degrees(diff[compared])
    rms = np.sqrt(np.mean(d**2, axis=0))
    mx = np.max(np.abs(d), axis=0)
    thr = np.asarray(cfg.threshold_rpy_deg, dtype=float)
    agrees = bool(np.all(rms <= thr))
    res = EmbeddedFilterResult(
        t_gps_s=t_out,
        index=idx,
        rpy_rad=rpy,
        cov_rpy_rad2=cov,
        diff_rpy_rad=diff,
        rms_diff_deg=rms,
        max_diff_deg=mx,
        compared=compared,
        threshold_rpy_deg=thr,
        agrees=agrees,
        n_updates=dict(fwd.n_updates),
        mag_offset_rad=mag_offset,
    )
    if not agrees:
        warnings.warn(
            f"{res.summary()}: the simulated filter does not reproduce the AHRS; its "
            "covariance may not describe the AHRS attitude",
            UserWarning,
            stacklevel=2,
        )
    return res
