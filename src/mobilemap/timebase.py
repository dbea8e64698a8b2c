"""GPS time, UTC, leap seconds, week rollover and computer-clock models: the one place for time.

Inside mobilemap a time is GPS seconds since the GPS epoch (1980-01-06 00:00:00 UTC) as float64
unless its name says otherwise (``tow_s`` time of week, ``t_pc_s`` a computer clock, ``*_unix``
seconds since 1970-01-01 UTC as POSIX counts them, without leap seconds).

``GPS = UTC + leap_seconds``: 0 s at the GPS epoch, 15 s from 2009-01-01 to 2012-06-30, 18 s since
2017-01-01. The table below holds every leap second since 1980; a new one (none announced as of
2024) must be appended to :data:`LEAP_SECONDS`.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap.errors import ConfigError, EstimationError, ValidationError

__all__ = [
    "GPS_EPOCH",
    "GPS_EPOCH_UNIX_S",
    "LEAP_SECONDS",
    "SECONDS_PER_DAY",
    "SECONDS_PER_WEEK",
    "ClockModel",
    "datetime2gps",
    "gps2datetime",
    "gps2unix",
    "gps2utc",
    "gps2week_tow",
    "leap_seconds_at",
    "resolve_week_rollover",
    "unix2gps",
    "unwrap_tow",
    "utc_tod2gps",
    "utc_tod_sequence2gps",
    "week_tow2gps",
]

Float = NDArray[np.float64]
UTC = _dt.UTC

#: The GPS epoch, 1980-01-06 00:00:00 UTC.
GPS_EPOCH = _dt.datetime(1980, 1, 6, tzinfo=UTC)
_UNIX_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=UTC)
#: The GPS epoch in POSIX seconds (315964800).
GPS_EPOCH_UNIX_S = int((GPS_EPOCH - _UNIX_EPOCH).total_seconds())
SECONDS_PER_DAY = 86400
SECONDS_PER_WEEK = 604800

#: (UTC date from whose 00:00:00 the count applies, GPS - UTC in seconds).
LEAP_SECONDS: tuple[tuple[_dt.date, int], ...] = (
    (_dt.date(1981, 7, 1), 1),
    (_dt.date(1982, 7, 1), 2),
    (_dt.date(1983, 7, 1), 3),
    (_dt.date(1985, 7, 1), 4),
    (_dt.date(1988, 1, 1), 5),
    (_dt.date(1990, 1, 1), 6),
    (_dt.date(1991, 1, 1), 7),
    (_dt.date(1992, 7, 1), 8),
    (_dt.date(1993, 7, 1), 9),
    (_dt.date(1994, 7, 1), 10),
    (_dt.date(1996, 1, 1), 11),
    (_dt.date(1997, 7, 1), 12),
    (_dt.date(1999, 1, 1), 13),
    (_dt.date(2006, 1, 1), 14),
    (_dt.date(2009, 1, 1), 15),
    (_dt.date(2012, 7, 1), 16),
    (_dt.date(2015, 7, 1), 17),
    (_dt.date(2017, 1, 1), 18),
)


def _date_unix(d: _dt.date) -> int:
    return (d - _dt.date(1970, 1, 1)).days * SECONDS_PER_DAY


# POSIX second at which each count starts, and the GPS second of the same instant.
_LEAP_UNIX = np.array([_date_unix(d) for d, _ in LEAP_SECONDS], dtype=np.float64)
_LEAP_COUNT = np.array([0] + [n for _, n in LEAP_SECONDS], dtype=np.int64)
_LEAP_GPS = _LEAP_UNIX - GPS_EPOCH_UNIX_S + _LEAP_COUNT[1:]


def _f(a: ArrayLike) -> Float:
    return np.asarray(a, dtype=np.float64)


def _out(a: NDArray[Any]) -> Any:
    return a[()] if a.ndim == 0 else a


def _as_utc(dt: _dt.datetime) -> _dt.datetime:
    """Aware UTC datetime; a naive datetime is taken as UTC."""
    return dt.replace(tzinfo=UTC) if dt.tzinfo is None else dt.astimezone(UTC)


def _leap_utc_unix(t_unix: ArrayLike) -> NDArray[np.int64]:
    """GPS - UTC at POSIX times."""
    return _LEAP_COUNT[np.searchsorted(_LEAP_UNIX, _f(t_unix), side="right")]


def leap_seconds_at(t: ArrayLike | _dt.datetime) -> Any:
    """GPS - UTC (integer seconds) at a GPS time or a UTC datetime.

    Parameters
    ----------
    t : float or array_like of GPS seconds, or datetime
        A datetime is read as UTC (naive datetimes are taken as UTC).

    Returns
    -------
    int or ndarray of int64
        0 at the GPS epoch, 15 during 2009-01-01..2012-06-30, 18 since 2017-01-01.
    """
    if isinstance(t, _dt.datetime):
        u = (_as_utc(t) - _UNIX_EPOCH).total_seconds()
        return int(_leap_utc_unix(u))
    return _out(_LEAP_COUNT[np.searchsorted(_LEAP_GPS, _f(t), side="right")])


def gps2unix(t_gps_s: ArrayLike) -> Any:
    """GPS seconds to POSIX seconds (UTC, leap seconds not counted).

    The inserted leap second 23:59:60 has no POSIX representation; it maps onto the following
    00:00:00 (POSIX repeats that second), so :func:`unix2gps` returns the later GPS second.

    Parameters
    ----------
    t_gps_s : array_like, s

    Returns
    -------
    ndarray or float, s since 1970-01-01 UTC
    """
    t = _f(t_gps_s)
    leap = _LEAP_COUNT[np.searchsorted(_LEAP_GPS, t, side="right")]
    return _out(t + GPS_EPOCH_UNIX_S - leap)


def unix2gps(t_unix_s: ArrayLike) -> Any:
    """POSIX seconds (UTC) to GPS seconds; inverse of :func:`gps2unix`."""
    u = _f(t_unix_s)
    return _out(u - GPS_EPOCH_UNIX_S + _leap_utc_unix(u))


def gps2datetime(t_gps_s: float) -> _dt.datetime:
    """GPS seconds to an aware UTC datetime (microsecond resolution)."""
    t = float(t_gps_s)
    if not np.isfinite(t):
        raise ValidationError(f"GPS time must be finite, got {t!r}")
    whole = np.floor(t)
    leap = int(leap_seconds_at(whole))
    us = int(round((t - whole) * 1e6))
    return GPS_EPOCH + _dt.timedelta(seconds=int(whole) - leap, microseconds=us)


def datetime2gps(dt: _dt.datetime) -> float:
    """UTC datetime (naive taken as UTC) to GPS seconds; inverse of :func:`gps2datetime`."""
    d = _as_utc(dt)
    delta = d - GPS_EPOCH
    secs = delta.days * SECONDS_PER_DAY + delta.seconds
    return float(secs + int(_leap_utc_unix(secs + GPS_EPOCH_UNIX_S)) + delta.microseconds * 1e-6)


@overload
def gps2utc(t_gps_s: float) -> _dt.datetime: ...
@overload
def gps2utc(t_gps_s: NDArray[Any] | list[float]) -> NDArray[np.datetime64]: ...
def gps2utc(t_gps_s: Any) -> Any:
    """GPS seconds to UTC.

    Parameters
    ----------
    t_gps_s : float or array_like, s

    Returns
    -------
    datetime (aware, UTC) for a scalar; ndarray of ``datetime64[ns]`` (UTC) for an array.
    """
    if np.ndim(t_gps_s) == 0:
        return gps2datetime(float(t_gps_s))
    u = _f(gps2unix(t_gps_s))
    whole = np.floor(u)
    ns = np.round((u - whole) * 1e9).astype(np.int64)
    return (whole.astype(np.int64) * 10**9 + ns).astype("datetime64[ns]")


# --- weeks -------------------------------------------------------------------------------------


def week_tow2gps(week: ArrayLike, tow_s: ArrayLike) -> Any:
    """Full GPS week and time of week to GPS seconds: ``week * 604800 + tow``."""
    return _out(_f(week) * SECONDS_PER_WEEK + _f(tow_s))


def gps2week_tow(t_gps_s: ArrayLike) -> tuple[Any, Any]:
    """GPS seconds to (full week, time of week in [0, 604800)).

    Returns
    -------
    week : int or ndarray of int64
    tow_s : float or ndarray, s
    """
    t = _f(t_gps_s)
    week = np.floor(t / SECONDS_PER_WEEK)
    tow = t - week * SECONDS_PER_WEEK
    # Rounding of t / 604800 can leave tow one week off at the boundary; correct it.
    up = tow >= SECONDS_PER_WEEK
    week, tow = np.where(up, week + 1, week), np.where(up, tow - SECONDS_PER_WEEK, tow)
    down = tow < 0
    week, tow = np.where(down, week - 1, week), np.where(down, tow + SECONDS_PER_WEEK, tow)
    return _out(week.astype(np.int64)), _out(tow)


def resolve_week_rollover(week_mod1024: ArrayLike, reference_date: _dt.date | _dt.datetime) -> Any:
    """Full GPS week from a 10-bit week number, the one within 512 weeks of a reference date.

    Parameters
    ----------
    week_mod1024 : int or array_like of int in [0, 1024)
        Broadcast 10-bit week (e.g. from an old receiver, after the 1999 and 2019 rollovers).
    reference_date : date or datetime
        Roughly when the data were recorded (e.g. a file date), known to better than ~9.8 years.

    Returns
    -------
    int or ndarray of int64
        The full week ``w = week_mod1024 + 1024 k`` nearest the reference date's week.

    Raises
    ------
    ValidationError
        A week outside [0, 1024).
    """
    w = np.asarray(week_mod1024)
    if not np.issubdtype(w.dtype, np.integer):
        wf = _f(w)
        if not np.all(wf == np.round(wf)):
            raise ValidationError(f"10-bit week numbers must be integers, got {week_mod1024!r}")
        w = wf.astype(np.int64)
    if np.any((w < 0) | (w >= 1024)):
        raise ValidationError(f"10-bit week numbers must be in [0, 1024), got {week_mod1024!r}")
    if isinstance(reference_date, _dt.datetime):
        ref_gps = datetime2gps(reference_date)
    else:
        ref_gps = float((reference_date - GPS_EPOCH.date()).days * SECONDS_PER_DAY)
    ref_week = int(np.floor(ref_gps / SECONDS_PER_WEEK))
    # k such that w + 1024 k is nearest ref_week.
    k = np.round((ref_week - w) / 1024.0).astype(np.int64)
    return _out(w.astype(np.int64) + 1024 * k)


def unwrap_tow(tow_s: ArrayLike) -> Any:
    """Make a time-of-week sequence monotonic across end-of-week wraps.

    A step back by more than half a week (tow wrapping from ~604799 to ~0) adds one week to
    everything after it; a step forward by more than half a week (a record from before the
    wrap arriving after it) subtracts one.

    Parameters
    ----------
    tow_s : array_like of shape (N,), s

    Returns
    -------
    ndarray of shape (N,), s
        Seconds since the start of the first sample's week.
    """
    tow = _f(tow_s)
    if tow.ndim != 1:
        raise ValidationError(f"tow_s: expected a 1-D sequence, got shape {tow.shape}")
    if tow.size == 0:
        return tow.copy()
    step = np.diff(tow)
    k = np.zeros(tow.size, dtype=np.int64)
    # Whole weeks to add after each step, exact integers.
    k[1:] = np.cumsum(-np.round(step / SECONDS_PER_WEEK).astype(np.int64))
    return tow + k * SECONDS_PER_WEEK


# --- UTC time of day (NMEA) --------------------------------------------------------------------


def _day_gps(day: _dt.date) -> float:
    """GPS seconds of 00:00:00 UTC on ``day``."""
    u = _date_unix(day)
    return float(u - GPS_EPOCH_UNIX_S + int(_leap_utc_unix(u)))


def utc_tod2gps(date: _dt.date, seconds_of_day_utc: ArrayLike) -> Any:
    """UTC date plus seconds of day (e.g. NMEA hhmmss.ss) to GPS seconds.

    The leap count of the start of the day is used, so a leap second 23:59:60 (tod in
    [86400, 86401)) maps correctly to the GPS second before the next day's 00:00:00.

    Parameters
    ----------
    date : date
        UTC date.
    seconds_of_day_utc : array_like, s
        In [0, 86401).
    """
    tod = _f(seconds_of_day_utc)
    if isinstance(date, _dt.datetime):
        date = _as_utc(date).date()
    return _out(_day_gps(date) + tod)


def utc_tod_sequence2gps(date: _dt.date, tod_s: ArrayLike) -> Float:
    """A sequence of UTC times of day starting on ``date`` to GPS seconds, across midnights.

    The day is incremented each time the time of day goes back by more than 12 h (a midnight
    crossing); smaller backward steps are kept as they are (they are the data's own).

    Parameters
    ----------
    date : date
        UTC date of the first sample.
    tod_s : array_like of shape (N,), s

    Returns
    -------
    ndarray of shape (N,), GPS s
    """
    tod = _f(tod_s)
    if tod.ndim != 1:
        raise ValidationError(f"tod_s: expected a 1-D sequence, got shape {tod.shape}")
    if isinstance(date, _dt.datetime):
        date = _as_utc(date).date()
    day = np.zeros(tod.size, dtype=np.int64)
    if tod.size > 1:
        day[1:] = np.cumsum(np.diff(tod) < -SECONDS_PER_DAY / 2)
    out = np.empty(tod.size)
    for d in np.unique(day):
        sel = day == d
        out[sel] = _day_gps(date + _dt.timedelta(days=int(d))) + tod[sel]
    return out


# --- computer clock model ----------------------------------------------------------------------


@dataclass(frozen=True)
class ClockModel:
    """Affine model of a computer clock against GPS time.

    ``t_gps = t_pc + offset_s + drift * (t_pc - t_ref_pc_s)``

    Attributes
    ----------
    offset_s : float
        GPS - PC at the reference epoch, s.
    drift : float
        Rate of the clock error, dimensionless (s/s); :attr:`drift_ppm` in parts per million.
    t_ref_pc_s : float
        Reference epoch on the PC clock, s (the weighted mean of the fitted stamps, which makes
        offset and drift nearly uncorrelated).
    cov : ndarray of shape (2, 2)
        Covariance of (offset_s, drift), s^2, s, 1. Infinite when it cannot be estimated (two
        stamps and no ``sigma_s`` given).
    residual_rms_s : float
        Scatter of a stamp of unit weight about the fit (weights normalised to mean 1), s: the
        a-posteriori sigma ``sqrt(sum w r^2 / (n - 2))`` of the kept stamps (corrected for the
        clipped tails when ``robust``), or ``sigma_s`` when given.
    n_used, n_rejected : int
        Stamps kept and rejected as outliers.
    """

    offset_s: float
    drift: float
    t_ref_pc_s: float
    cov: Float = field(repr=False, compare=False)
    residual_rms_s: float
    n_used: int
    n_rejected: int

    @property
    def drift_ppm(self) -> float:
        """Drift in parts per million (us/s)."""
        return self.drift * 1e6

    @property
    def sd_offset_s(self) -> float:
        """Standard deviation of the offset, s."""
        return float(np.sqrt(self.cov[0, 0]))

    @property
    def sd_drift(self) -> float:
        """Standard deviation of the drift, dimensionless."""
        return float(np.sqrt(self.cov[1, 1]))

    @classmethod
    def fit(
        cls,
        t_pc_s: ArrayLike,
        t_gps_s: ArrayLike,
        weights: ArrayLike | None = None,
        robust: bool = True,
        *,
        sigma_s: float | None = None,
        reject_sigma: float = 3.0,
        max_iter: int = 20,
    ) -> ClockModel:
        """Fit offset and drift from paired stamps (weighted least squares, outlier rejection).

        Parameters
        ----------
        t_pc_s : array_like of shape (N,), s
            Computer-clock times.
        t_gps_s : array_like of shape (N,), s
            GPS times of the same events.
        weights : array_like of shape (N,), optional
            Relative inverse variances of the stamps (only their ratios matter).
        robust : bool
            Iterative rejection: stamps whose weighted residual exceeds ``reject_sigma`` times
            the robust scale ``1.4826 MAD`` (floored at 1 ns) are dropped and the fit redone,
            until the kept set no longer changes. Rejections are reported in ``n_rejected``;
            the scatter of the kept stamps is corrected for the clipped Gaussian tails.
        sigma_s : float, optional
            A-priori standard deviation of a unit-weight stamp; when given it replaces the
            a-posteriori scatter in the covariance (needed for a meaningful covariance from
            exactly two stamps).
        reject_sigma : float
            Rejection threshold in robust sigmas.
        max_iter : int
            Cap on rejection iterations.

        Raises
        ------
        EstimationError
            Fewer than 2 distinct PC stamps (before or after rejection), or no finite pair.
        ValidationError
            Mismatched shapes, non-finite values or non-positive weights.
        """
        tpc, tg = _f(t_pc_s), _f(t_gps_s)
        if tpc.ndim != 1 or tpc.shape != tg.shape:
            raise ValidationError(
                f"t_pc_s and t_gps_s must be 1-D of equal length, got {tpc.shape} and {tg.shape}"
            )
        w = np.ones_like(tpc) if weights is None else _f(weights)
        if w.shape != tpc.shape:
            raise ValidationError(f"weights: expected shape {tpc.shape}, got {w.shape}")
        bad = ~(np.isfinite(tpc) & np.isfinite(tg))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValidationError(
                f"non-finite stamp at index {i}: t_pc_s={tpc[i]!r}, t_gps_s={tg[i]!r}"
            )
        if np.any(~np.isfinite(w) | (w <= 0)):
            raise ValidationError("weights must be finite and positive")
        if np.unique(tpc).size < 2:
            raise EstimationError(
                f"clock fit needs at least 2 distinct PC stamps, got {np.unique(tpc).size} "
                f"(of {tpc.size} stamps)"
            )
        y = tg - tpc  # the clock error, small even when the clocks are far apart
        keep = np.ones(tpc.size, dtype=bool)
        for _ in range(max_iter if robust else 1):
            sol = _wls_line(tpc[keep], y[keep], w[keep])
            if not robust:
                break
            off, drift, tref = sol[:3]
            r = (y - off - drift * (tpc - tref)) * np.sqrt(w / np.mean(w[keep]))
            med = np.median(r[keep])
            scale = max(1.4826 * float(np.median(np.abs(r[keep] - med))), 1e-9)
            new = np.abs(r - med) <= reject_sigma * scale
            if np.unique(tpc[new]).size < 2:
                raise EstimationError(
                    f"outlier rejection left fewer than 2 distinct stamps of {tpc.size}"
                )
            if np.array_equal(new, keep):
                break
            keep = new
        off, drift, tref, ata_inv, s0 = _wls_line(tpc[keep], y[keep], w[keep])
        n = int(keep.sum())
        if robust:
            # Clipping at +/-c sigma removes genuine Gaussian tails too; scale the scatter back
            # by the variance ratio of a normal truncated at c (x1.0136 for c = 3).
            c = float(reject_sigma)
            pdf = math.exp(-0.5 * c * c) / math.sqrt(2.0 * math.pi)
            s0 /= math.sqrt(1.0 - 2.0 * c * pdf / math.erf(c / math.sqrt(2.0)))
        if sigma_s is not None:
            s0 = float(sigma_s)
        cov = (s0**2) * ata_inv if np.isfinite(s0) else np.diag([np.inf, np.inf])
        return cls(
            offset_s=off,
            drift=drift,
            t_ref_pc_s=tref,
            cov=cov,
            residual_rms_s=s0,
            n_used=n,
            n_rejected=int(tpc.size - n),
        )

    def pc2gps(self, t_pc_s: ArrayLike) -> Any:
        """GPS time of computer-clock stamps, s."""
        t = _f(t_pc_s)
        return _out(t + self.offset_s + self.drift * (t - self.t_ref_pc_s))

    def sd_at(self, t_pc_s: ArrayLike, *, include_scatter: bool = True) -> Any:
        """Standard deviation of :meth:`pc2gps` at computer-clock times, s.

        ``sqrt(J C J^T + s0^2)`` with ``J = [1, t_pc - t_ref]``, C the (offset, drift)
        covariance and s0 the unit-weight scatter: the uncertainty of the GPS time of a new
        event stamped on the PC clock with the same jitter as the fitted stamps. With
        ``include_scatter=False``, only the model part ``sqrt(J C J^T)`` (the uncertainty of the
        fitted clock line itself).
        """
        dt = _f(t_pc_s) - self.t_ref_pc_s
        c = np.asarray(self.cov)
        if not (np.all(np.isfinite(c)) and np.isfinite(self.residual_rms_s)):
            return _out(np.full(dt.shape, np.inf))  # uncertainty not estimable (two stamps)
        var = c[0, 0] + 2.0 * c[0, 1] * dt + c[1, 1] * dt * dt
        if include_scatter:
            var = var + self.residual_rms_s**2
        return _out(np.sqrt(var))

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for TOML (floats and ints only; covariance as a nested list)."""
        return {
            "offset_s": float(self.offset_s),
            "drift": float(self.drift),
            "drift_ppm": float(self.drift_ppm),
            "t_ref_pc_s": float(self.t_ref_pc_s),
            "cov": [[float(v) for v in row] for row in np.asarray(self.cov)],
            "residual_rms_s": float(self.residual_rms_s),
            "n_used": int(self.n_used),
            "n_rejected": int(self.n_rejected),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ClockModel:
        """Inverse of :meth:`to_dict` (``drift_ppm`` is informative and ignored)."""
        keys = ("offset_s", "drift", "t_ref_pc_s", "cov", "residual_rms_s", "n_used", "n_rejected")
        missing = [k for k in keys if k not in d]
        if missing:
            raise ConfigError(f"clock model: missing keys {missing}, found {sorted(d)}")
        cov = np.asarray(d["cov"], dtype=np.float64)
        if cov.shape != (2, 2):
            raise ConfigError(f"clock model: cov must be 2x2, got shape {cov.shape}")
        return cls(
            offset_s=float(d["offset_s"]),
            drift=float(d["drift"]),
            t_ref_pc_s=float(d["t_ref_pc_s"]),
            cov=cov,
            residual_rms_s=float(d["residual_rms_s"]),
            n_used=int(d["n_used"]),
            n_rejected=int(d["n_rejected"]),
        )


def _wls_line(x: Float, y: Float, w: Float) -> tuple[float, float, float, Float, float]:
    """Weighted line ``y = a + b (x - x_ref)``, x_ref the weighted mean of x.

    Returns a, b, x_ref, (A^T W A)^-1 with weights normalised to mean 1, and the a-posteriori
    unit-weight sigma (inf when there are no degrees of freedom).
    """
    wn = w / np.mean(w)
    xref = float(np.sum(wn * x) / np.sum(wn))
    dx = x - xref
    sw, swxx = float(np.sum(wn)), float(np.sum(wn * dx * dx))
    a = float(np.sum(wn * y) / sw)
    # centre y too: with a large clock offset, sum(dx) rounding times y swamps the slope
    b = float(np.sum(wn * dx * (y - a)) / swxx)
    # Centred design: A^T W A is diagonal.
    ata_inv = np.array([[1.0 / sw, 0.0], [0.0, 1.0 / swxx]])
    dof = x.size - 2
    r = y - a - b * dx
    s0 = float(np.sqrt(np.sum(wn * r * r) / dof)) if dof > 0 else float("inf")
    return a, b, xref, ata_inv, s0
