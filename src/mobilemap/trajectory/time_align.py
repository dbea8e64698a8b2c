"""IMU-to-GNSS time offset (and drift) from the data: the IMU's turns matched to the track's.

A logger that stamps IMU samples on arrival (an RTKLIB tag, a laptop clock) leaves them late by
a transport delay of tens to hundreds of milliseconds. The turns date them: the heading change
the gyros integrate between two instants must equal the change of the course of the GNSS track
between the same instants. With chords of about ``chord_s`` between fixes, the course of chord
``k`` is the track's course at its mid-time ``m_k`` (to second order), so ``wrap(c_k - c_{k-1})``
of two chords meeting at a fix is the heading change over ``[m_{k-1}, m_k]``. It uses the
positions only, not the receiver's velocities (which some receivers average over the last
epoch, a lag of their own).

The IMU yaw rate is the body rate about the down direction, levelled with a 10 s moving mean of
the specific force (``r = omega . u_down``). For a trial offset ``delta`` the IMU heading change
is ``Psi(m_k - delta) - Psi(m_{k-1} - delta)``, ``Psi`` the integrated yaw rate on the IMU's
stamps, minus a constant gyro bias fitted with it. The offset minimises the sum of squared
differences on a grid (the matched-filter form of a cross-correlation of yaw rate with course
rate), refined by a parabola through the three grid values around the minimum. Its sd is a
block bootstrap over blocks of ``block_s`` (the residuals of neighbouring intervals are
correlated, which a curvature formula would ignore). A drift (IMU clock rate error) is the
slope of the offsets of windows of ``drift_window_s``, applied when it exceeds three sds.

The antenna's course differs from the heading by the lever arm's crab (``omega l_x / v``), which
looks like a time shift of ``l_x / v``: the fixes are moved back to the IMU with the given lever
arm first. What remains is the crab of the IMU point itself (on a car, its distance ahead of
the rear axle over the speed; none on the simulated platforms), and the tilt of the levelled
vertical in turns, which scales the yaw rate by well under 1 % and does not move the match.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from mobilemap import frames
from mobilemap.errors import EstimationError
from mobilemap.records import FixQuality, GnssFixes, ImuSamples

UNKNOWN_SD_M = 0.05  # horizontal sd of a fix that carries none, m
MAX_SD_RAD = np.radians(5.0)  # heading changes noisier than this are not used

__all__ = [
    "TimeOffsetEstimate",
    "VelocityLagEstimate",
    "apply_time_offset",
    "estimate_imu_time_offset",
    "estimate_velocity_lag",
]


@dataclass(frozen=True)
class TimeOffsetEstimate:
    """The time correction of the IMU stamps: ``t_gps = t + offset_s + drift (t - t_ref_s)``.

    Attributes
    ----------
    offset_s, sd_s : offset added to the IMU times at ``t_ref_s`` and its one-sigma, s
    drift, sd_drift : rate of the offset (s/s) and its sd (NaN with fewer than three windows);
        used by :meth:`correct` only when ``drift_applied``
    drift_applied : the drift exceeded three sds over at least three windows
    t_ref_s : reference epoch (mean time of the matched intervals), GPS s
    n_intervals : heading-change intervals matched
    correlation : correlation of GNSS and IMU heading changes at the optimum
    turned_rad : total absolute heading change of the matched intervals, rad
    windows : (K, 3) per-window ``t_mid_s, offset_s, sd_s`` of the drift fit (K may be 0)
    """

    offset_s: float
    sd_s: float
    drift: float
    sd_drift: float
    drift_applied: bool
    t_ref_s: float
    n_intervals: int
    correlation: float
    turned_rad: float
    windows: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def correct(self, t_s: np.ndarray) -> np.ndarray:
        """Corrected GPS times of IMU stamps ``t_s``."""
        t = np.asarray(t_s, dtype=np.float64)
        rate = self.drift if self.drift_applied else 0.0
        return t + self.offset_s + rate * (t - self.t_ref_s)

    def summary(self) -> str:
        """One line for logs: offset, sd, drift."""
        s = (
            f"IMU time offset {self.offset_s * 1e3:+.1f} ms (sd {self.sd_s * 1e3:.1f} ms) from"
            f" {self.n_intervals} heading changes (correlation {self.correlation:.3f})"
        )
        if self.drift_applied:
            s += f", drift {self.drift * 1e6:+.1f} ppm (sd {self.sd_drift * 1e6:.1f}) applied"
        elif np.isfinite(self.sd_drift):
            ppm, sd = self.drift * 1e6, self.sd_drift * 1e6
            s += f", drift {ppm:+.1f} ppm not significant (sd {sd:.1f})"
        return s


def apply_time_offset(imu: ImuSamples, est: TimeOffsetEstimate) -> ImuSamples:
    """The samples with their times corrected by ``est``."""
    return dataclasses.replace(imu, t_gps_s=est.correct(imu.t_gps_s))


@dataclass(frozen=True)
class _Intervals:
    """Heading changes of the GNSS track over ``[t0, t1]`` and the IMU's integrated yaw."""

    t0: np.ndarray
    t1: np.ndarray
    dpsi: np.ndarray
    w: np.ndarray  # 1 / variance of dpsi, 1/rad^2
    t_imu: np.ndarray
    psi_imu: np.ndarray


def _moving_mean(a: np.ndarray, n: int) -> np.ndarray:
    n = max(1, min(n, len(a)))
    c = np.cumsum(np.vstack([np.zeros((1, a.shape[1])), a]), axis=0)
    lo = np.clip(np.arange(len(a)) - n // 2, 0, len(a))
    hi = np.clip(lo + n, 0, len(a))
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _intervals(
    imu: ImuSamples,
    gnss: GnssFixes,
    min_speed_mps: float,
    span: int = 1,
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> _Intervals:
    t = imu.t_gps_s
    dt = float(np.median(np.diff(t)))
    f_low = _moving_mean(imu.accel_mps2, int(round(10.0 / dt)))
    u_down = -f_low / np.linalg.norm(f_low, axis=1, keepdims=True)
    rate = np.einsum("ij,ij->i", imu.gyro_radps, u_down)
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])

    ok = np.isfinite(gnss.lat_rad) & np.isfinite(gnss.lon_rad)
    tg, lat, lon = gnss.t_gps_s[ok], gnss.lat_rad[ok], gnss.lon_rad[ok]
    # horizontal position variance per fix (unknown sigmas: 5 cm)
    var_h = np.full(tg.size, UNKNOWN_SD_M**2)
    if gnss.sd_n_m is not None and gnss.sd_e_m is not None:
        v = 0.5 * (gnss.sd_n_m[ok] ** 2 + gnss.sd_e_m[ok] ** 2)
        var_h = np.where(np.isfinite(v), v, var_h)
    if tg.size < 3:
        raise EstimationError(f"IMU time offset: {tg.size} GNSS fixes, at least 3 needed")
    rm, rn = frames.radii_of_curvature(float(np.median(lat)))
    north = (lat - lat[0]) * rm
    east = (lon - lon[0]) * rn * np.cos(lat[0])
    lx, ly = float(lever_arm_b_m[0]), float(lever_arm_b_m[1])
    if lx or ly:
        # the antenna back to the IMU with the track's course as heading: without this a
        # lever arm along x turns the course late or early by l_x / v (0.1 s for 0.2 m at 2 m/s)
        hdg = np.arctan2(np.gradient(east, tg), np.gradient(north, tg))
        north = north - (np.cos(hdg) * lx - np.sin(hdg) * ly)
        east = east - (np.sin(hdg) * lx + np.cos(hdg) * ly)
    # chords over ``span`` fix intervals: a longer chord has a less noisy course
    s = span
    dtg = tg[s:] - tg[:-s]
    dn, de = north[s:] - north[:-s], east[s:] - east[:-s]
    nominal = float(np.median(np.diff(tg))) * s
    length = np.hypot(dn, de)
    speed = length / dtg
    # variance of a chord's course: the across-track errors of its two ends over its length
    var_c = (var_h[s:] + var_h[:-s]) / np.maximum(length, 1e-3) ** 2
    good = (dtg <= 1.5 * nominal) & (speed >= min_speed_mps)
    course = np.arctan2(de, dn)
    mid = 0.5 * (tg[s:] + tg[:-s])
    var_d = var_c[s:] + var_c[:-s]
    pair = good[s:] & good[:-s] & (var_d < MAX_SD_RAD**2)
    t0, t1 = mid[:-s][pair], mid[s:][pair]
    dpsi = frames.wrap_angle(course[s:][pair] - course[:-s][pair])
    # a floor for what the course does not follow (vibration, crab): 0.1 deg
    w = 1.0 / (var_d[pair] + np.radians(0.1) ** 2)
    return _Intervals(t0, t1, np.asarray(dpsi, dtype=np.float64), w, t, psi)


def _sse(iv: _Intervals, deltas: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """(n_sel, n_delta) squared residuals, a common gyro bias fitted for each delta."""
    t0, t1, d, w = iv.t0[sel], iv.t1[sel], iv.dpsi[sel], iv.w[sel]
    dur = t1 - t0
    p0 = np.interp(t0[:, None] - deltas[None, :], iv.t_imu, iv.psi_imu)
    p1 = np.interp(t1[:, None] - deltas[None, :], iv.t_imu, iv.psi_imu)
    e = d[:, None] - (p1 - p0)
    b = (w[:, None] * e * dur[:, None]).sum(axis=0) / max(float((w * dur**2).sum()), 1e-30)
    return w[:, None] * (e - b[None, :] * dur[:, None]) ** 2


def _not_outliers(iv: _Intervals, sel: np.ndarray, search_s: float, step_s: float) -> np.ndarray:
    """False for the intervals whose residual at the first estimate exceeds 4 sigma (a cycle
    slip, a wrong fix), judged by their own weight."""
    keep = np.ones(iv.t0.size, dtype=bool)
    if not sel.any():
        return keep
    deltas = np.arange(-search_s, search_s + 0.5 * step_s, step_s)
    sq = _sse(iv, deltas, sel)
    k = int(np.argmin(sq.sum(axis=0)))
    keep[np.flatnonzero(sel)] = sq[:, k] <= 16.0 * max(float(np.median(sq[:, k])) / 0.455, 1.0)
    return keep


def _argmin_parabola(cost: np.ndarray, deltas: np.ndarray) -> float:
    k = int(np.argmin(cost))
    if k == 0 or k == len(cost) - 1:
        return float(deltas[k])
    y0, y1, y2 = cost[k - 1], cost[k], cost[k + 1]
    den = y0 - 2.0 * y1 + y2
    h = float(deltas[1] - deltas[0])
    return float(deltas[k] + (0.5 * (y0 - y2) / den * h if den > 0 else 0.0))


def _fit(
    iv: _Intervals,
    sel: np.ndarray,
    deltas: np.ndarray,
    block_s: float,
    n_boot: int,
    rng: np.random.Generator,
) -> tuple[float, float, float]:
    """Offset, bootstrap sd and correlation over the intervals ``sel``."""
    sq = _sse(iv, deltas, sel)
    cost = sq.sum(axis=0)
    k = int(np.argmin(cost))
    if k == 0 or k == len(deltas) - 1:
        raise EstimationError(
            f"IMU time offset: the best match lies at the edge of the search range"
            f" ({deltas[0]:+.2f} .. {deltas[-1]:+.2f} s); the offset is larger, or the turns do"
            " not match (a wrong mounting?)"
        )
    best = _argmin_parabola(cost, deltas)
    tm = 0.5 * (iv.t0[sel] + iv.t1[sel])
    block = np.floor((tm - tm[0]) / block_s).astype(np.int64)
    _, inv = np.unique(block, return_inverse=True)
    per_block = np.zeros((int(inv.max()) + 1, len(deltas)))
    np.add.at(per_block, inv, sq)
    nb = per_block.shape[0]
    boots = np.empty(n_boot)
    for i in range(n_boot):
        w = np.bincount(rng.integers(0, nb, nb), minlength=nb).astype(np.float64)
        boots[i] = _argmin_parabola(w @ per_block, deltas)
    sd = float(np.std(boots, ddof=1)) if nb > 1 else float("nan")
    d = iv.dpsi[sel]
    dur = iv.t1[sel] - iv.t0[sel]
    p0 = np.interp(iv.t0[sel] - best, iv.t_imu, iv.psi_imu)
    p1 = np.interp(iv.t1[sel] - best, iv.t_imu, iv.psi_imu)
    imu_d = p1 - p0
    w = iv.w[sel]
    b = float((w * (d - imu_d) * dur).sum() / max(float((w * dur**2).sum()), 1e-30))
    x, y = d, imu_d + b * dur
    xm, ym = np.average(x, weights=w), np.average(y, weights=w)
    cxy = np.average((x - xm) * (y - ym), weights=w)
    cxx, cyy = np.average((x - xm) ** 2, weights=w), np.average((y - ym) ** 2, weights=w)
    corr = float(cxy / np.sqrt(cxx * cyy)) if cxx > 0 and cyy > 0 else float("nan")
    return best, sd, corr


def estimate_imu_time_offset(
    imu: ImuSamples,
    gnss: GnssFixes,
    *,
    search_s: float = 1.0,
    step_s: float = 0.005,
    min_speed_mps: float = 1.5,
    block_s: float = 10.0,
    n_boot: int = 200,
    drift_window_s: float = 120.0,
    min_turn_rad: float = 1.0,
    chord_s: float = 0.75,
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> TimeOffsetEstimate:
    """Estimate the offset to add to the IMU times from the turns of the GNSS track.

    Parameters
    ----------
    imu : ImuSamples
        Samples in the body frame (after :func:`mobilemap.trajectory.mounting.imu2body`), any
        rate; times as stamped.
    gnss : GnssFixes
        Position fixes (RTK: centimetre noise makes the course of a 1 m chord good to 1 deg).
    search_s, step_s : the offset is searched in ``[-search_s, search_s]`` on a ``step_s`` grid
    min_speed_mps : chords slower than this are not used (the course of a short chord is noise)
    chord_s : chord duration, rounded to whole fix intervals: 0.75 s is 3 intervals at 4 Hz
        (on the realdata drive one interval gives -0.20 +/- 0.03 s, 2-6 intervals agree on
        -0.26 +/- 0.005 s, which the filter's residuals confirm)
    block_s, n_boot : bootstrap blocks (s) and resamples of the sd
    drift_window_s : window length of the per-window offsets of the drift fit, s
    lever_arm_b_m : (3,) m, the antenna relative to the IMU in the body (its horizontal part is
        removed from the fixes with the track's course as heading)
    min_turn_rad : least total absolute heading change needed
    seed : seed of the bootstrap's generator (the estimate itself is deterministic)

    Returns
    -------
    TimeOffsetEstimate

    Raises
    ------
    EstimationError
        Too few moving intervals, too little turning, or a best match at the edge of the range.
    """
    if len(imu) < 10:
        raise EstimationError(f"IMU time offset: {len(imu)} IMU samples, at least 10 needed")
    ok = np.isfinite(gnss.t_gps_s)
    dt_gnss = float(np.median(np.diff(gnss.t_gps_s[ok]))) if ok.sum() > 1 else 1.0
    span = max(1, int(round(chord_s / dt_gnss)))
    iv = _intervals(imu, gnss, min_speed_mps, span, lever_arm_b_m)
    inside = (iv.t0 - search_s >= imu.t_gps_s[0]) & (iv.t1 + search_s <= imu.t_gps_s[-1])
    n = int(inside.sum())
    turned = float(np.abs(iv.dpsi[inside]).sum())
    inside &= _not_outliers(iv, inside, search_s, step_s)
    n = int(inside.sum())
    if n < 20 or turned < min_turn_rad:
        raise EstimationError(
            f"IMU time offset: {n} heading-change intervals faster than {min_speed_mps} m/s inside"
            f" the IMU span, turning {np.degrees(turned):.0f} deg in all; at least 20 and"
            f" {np.degrees(min_turn_rad):.0f} deg needed (give time_offset_s as a number)"
        )
    deltas = np.arange(-search_s, search_s + 0.5 * step_s, step_s)
    rng = np.random.default_rng(seed)
    offset, sd, corr = _fit(iv, inside, deltas, block_s, n_boot, rng)
    tm = 0.5 * (iv.t0 + iv.t1)
    t_ref = float(tm[inside].mean())

    # drift: offsets of windows, straight-line fit weighted by their bootstrap variances
    rows = []
    edges = np.arange(tm[inside].min(), tm[inside].max() + drift_window_s, drift_window_s)
    for a, b in zip(edges[:-1], edges[1:], strict=False):
        sel = inside & (tm >= a) & (tm < b)
        if sel.sum() < 20 or np.abs(iv.dpsi[sel]).sum() < min_turn_rad:
            continue
        try:
            o, s, _ = _fit(iv, sel, deltas, block_s, n_boot, rng)
        except EstimationError:
            continue
        if np.isfinite(s) and s > 0:
            rows.append((float(tm[sel].mean()), o, s))
    windows = np.array(rows, dtype=np.float64).reshape(-1, 3)
    drift, sd_drift, applied = 0.0, float("nan"), False
    if len(windows) >= 3:
        w = 1.0 / windows[:, 2] ** 2
        x = windows[:, 0] - t_ref
        a_mat = np.column_stack([np.ones_like(x), x])
        cov = np.linalg.inv(a_mat.T @ (a_mat * w[:, None]))
        coef = cov @ (a_mat.T @ (w * windows[:, 1]))
        # scale by the fit's own scatter when the window sds are optimistic
        chi2 = float(np.sum(w * (windows[:, 1] - a_mat @ coef) ** 2)) / (len(windows) - 2)
        cov = cov * max(chi2, 1.0)
        drift, sd_drift = float(coef[1]), float(np.sqrt(cov[1, 1]))
        if abs(drift) > 3.0 * sd_drift:
            applied = True
            offset = float(coef[0])
    return TimeOffsetEstimate(
        offset_s=offset,
        sd_s=sd,
        drift=drift,
        sd_drift=sd_drift,
        drift_applied=applied,
        t_ref_s=t_ref,
        n_intervals=n,
        correlation=corr,
        turned_rad=turned,
        windows=windows,
    )


@dataclass(frozen=True)
class VelocityLagEstimate:
    """Lag of a receiver's velocities behind its positions.

    Attributes
    ----------
    lag_s, sd_s : the reported velocity at ``t`` is the velocity at ``t - lag_s``; one-sigma, s
    n : velocity epochs compared
    rms_mps : RMS horizontal difference at the optimum, m/s
    """

    lag_s: float
    sd_s: float
    n: int
    rms_mps: float

    def significant(self) -> bool:
        """The lag is more than three sds from zero."""
        return bool(self.lag_s > 3.0 * self.sd_s)

    def summary(self) -> str:
        """One line for logs."""
        return (
            f"GNSS velocity lag {self.lag_s * 1e3:.1f} ms (sd {self.sd_s * 1e3:.1f} ms) from"
            f" {self.n} epochs (residual {self.rms_mps * 1e3:.0f} mm/s)"
        )


def _cumulative(t: np.ndarray, v: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Integral from ``t[0]`` to ``tq`` of the piecewise-linear interpolant of ``v`` on ``t``."""
    h = np.diff(t)[:, None]
    c = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(0.5 * h * (v[1:] + v[:-1]), axis=0)])
    j = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    d = (tq - t[j])[:, None]
    slope = (v[j + 1] - v[j]) / h[j]
    return c[j] + v[j] * d + 0.5 * slope * d**2


def estimate_velocity_lag(
    gnss: GnssFixes,
    *,
    window_s: float = 2.0,
    max_lag_s: float = 0.5,
    step_s: float = 0.005,
    min_speed_mps: float = 1.0,
    block_s: float = 20.0,
    n_boot: int = 100,
    seed: int = 0,
) -> VelocityLagEstimate:
    """How late a receiver's velocities are, from its own positions.

    A receiver that reports the mean velocity of its last ``2 L`` seconds reports at ``t`` the
    velocity of ``t - L``, so the displacement between fixes ``a`` and ``b`` is the integral of
    the reported velocities over ``[t_a + L, t_b + L]``. The lag minimises the mean squared
    horizontal difference between the displacements of windows of ``window_s`` and those
    integrals (piecewise-linear velocities), on a grid of ``step_s`` refined by a parabola;
    ``d/dL`` of the integral is the velocity change over the window, so turns and speed changes
    date the velocities. Integrating, rather than comparing velocities with interpolated
    position differences, keeps the noise of the comparison nearly the same for every trial lag
    (an interpolated noisy value has less variance half-way between samples, which would pull
    the estimate there). The sd is a block bootstrap over blocks of ``block_s`` (overlapping
    windows share fixes).

    Parameters
    ----------
    gnss : fixes with horizontal velocities (``vel_ned_mps``), m/s
    window_s : length of the displacement windows, s
    max_lag_s : largest lag searched, s (the search is over ``[0, max_lag_s]``)
    min_speed_mps : windows slower than this on average are left out

    Raises
    ------
    EstimationError
        Fewer than 20 usable moving windows.
    """
    t = np.asarray(gnss.t_gps_s, dtype=np.float64)
    vel = gnss.vel_ned_mps
    ok = np.isfinite(gnss.lat_rad) & np.isfinite(gnss.lon_rad)
    if vel is not None:
        ok &= np.all(np.isfinite(vel[:, :2]), axis=1)
    # metre-level fixes (single, DGPS) would drown the centimetre displacements: RTK only,
    # when the log has enough of it
    rtk = np.isin(gnss.quality, (int(FixQuality.RTK_FIXED), int(FixQuality.RTK_FLOAT)))
    if (ok & rtk).sum() >= 20:
        ok &= rtk
    if vel is None or ok.sum() < 20:
        raise EstimationError(
            "GNSS velocity lag: fewer than 20 fixes with positions and velocities"
        )
    t, v = t[ok], vel[ok, :2]
    lat0 = float(np.median(gnss.lat_rad[ok]))
    m, n = frames.radii_of_curvature(lat0)
    p = np.column_stack(
        [
            (gnss.lat_rad[ok] - lat0) * (m + gnss.h_m[ok]),
            (gnss.lon_rad[ok] - float(np.median(gnss.lon_rad[ok])))
            * (n + gnss.h_m[ok])
            * np.cos(lat0),
        ]
    )
    nominal = float(np.median(np.diff(t)))
    k = max(int(round(window_s / nominal)), 1)
    # a window [a, b] and the lagged integration interval stay on evenly spaced fixes: no gap
    # from a to b + the largest lag
    reach = k + int(np.ceil(max_lag_s / nominal)) + 1
    a = np.arange(max(t.size - reach, 0))
    b = a + k
    gap = np.concatenate([(np.diff(t) > 1.5 * nominal).astype(int), [0]])
    cum = np.concatenate([[0], np.cumsum(gap)])
    even = cum[a + reach] - cum[a] == 0
    disp = p[b] - p[a]
    speed = np.hypot(disp[:, 0], disp[:, 1]) / (t[b] - t[a])
    cols = np.flatnonzero(even & (speed > min_speed_mps))
    if cols.size < 20:
        raise EstimationError(
            f"GNSS velocity lag: {cols.size} moving windows of {window_s:g} s (faster than"
            f" {min_speed_mps:g} m/s, no gap); at least 20 are needed"
        )
    lags = np.arange(0.0, max_lag_s + 0.5 * step_s, step_s)
    # every trial lag at once (the same values as one lag at a time: elementwise)
    tb = (t[b[cols]][None, :] + lags[:, None]).ravel()
    ta = (t[a[cols]][None, :] + lags[:, None]).ravel()
    pred = (_cumulative(t, v, tb) - _cumulative(t, v, ta)).reshape(lags.size, cols.size, 2)
    d2 = np.sum((disp[cols][None] - pred) ** 2, axis=2)

    def best(sel: np.ndarray) -> float:
        return _argmin_parabola(d2[:, sel].mean(axis=1), lags)

    lag = best(np.arange(cols.size))
    blocks = np.floor((t[a[cols]] - t[a[cols[0]]]) / block_s).astype(int)
    ids = np.unique(blocks)
    rng = np.random.default_rng(seed)
    members = {int(q): np.flatnonzero(blocks == q) for q in ids}
    boot = []
    for _ in range(n_boot):
        pick = rng.choice(ids, size=ids.size, replace=True)
        boot.append(best(np.concatenate([members[int(q)] for q in pick])))
    i_best = int(np.clip(np.round(lag / step_s), 0, lags.size - 1))
    return VelocityLagEstimate(
        lag_s=float(lag),
        sd_s=float(np.std(boot, ddof=1)) if ids.size > 1 else float("inf"),
        n=int(cols.size),
        rms_mps=float(np.sqrt(d2[i_best].mean())) / (k * nominal),
    )
