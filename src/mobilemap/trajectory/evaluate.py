"""Errors of an estimated trajectory against a truth: RMSE per component and NEES (10.1, 13.1).

The truth is any :class:`~mobilemap.records.Trajectory` (e.g. the simulator's, without
covariances); it is interpolated onto the estimate's epochs (positions linearly in NED, attitude
on SO(3)). Errors are estimate minus truth, position in the NED frame at the truth's first epoch
(exact to < 1 mm over a few km), attitude as (roll, pitch, yaw) differences wrapped to
[-pi, pi). Statistics are given over all epochs and separately inside and outside the outage
intervals given by the caller (GNSS masked spans).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.records import Trajectory

__all__ = ["TrajectoryErrors", "compare_trajectories", "errors_vs_truth", "outage_mask"]


@dataclass(frozen=True)
class TrajectoryErrors:
    """Per-epoch errors of an estimate (N epochs).

    Attributes
    ----------
    t_gps_s : (N,) s
    pos_ned_m : (N, 3) m, estimate minus truth
    rpy_rad : (N, 3) rad, estimate minus truth, wrapped
    nees_pos, nees_att : (N,) normalised estimation error squared (3 dof; NaN without
        covariance)
    """

    t_gps_s: np.ndarray
    pos_ned_m: np.ndarray
    rpy_rad: np.ndarray
    nees_pos: np.ndarray
    nees_att: np.ndarray


def outage_mask(t_gps_s: np.ndarray, intervals: Sequence[tuple[float, float]]) -> np.ndarray:
    """Boolean mask (N,) of the epochs inside any of the ``[start, end]`` intervals (s)."""
    t = np.asarray(t_gps_s, dtype=float)
    m = np.zeros(t.shape, dtype=bool)
    for a, b in intervals:
        m |= (t >= a) & (t <= b)
    return m


def _nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    out = np.full(err.shape[0], np.nan)
    ok = np.all(np.isfinite(cov), axis=(1, 2))
    if ok.any():
        sol = np.linalg.solve(cov[ok], err[ok][..., None])[..., 0]
        out[ok] = np.einsum("ni,ni->n", err[ok], sol)
    return out


def errors_vs_truth(estimate: Trajectory, truth: Trajectory) -> TrajectoryErrors:
    """Errors of ``estimate`` at its epochs inside the truth's span.

    Raises
    ------
    ValidationError
        No estimate epoch inside the truth's time span.
    """
    t = estimate.t_gps_s
    inside = (t >= truth.t_gps_s[0]) & (t <= truth.t_gps_s[-1])
    if not inside.any():
        raise ValidationError(
            f"estimate epochs [{t[0]:.3f}, {t[-1]:.3f}] s do not overlap the truth"
            f" [{truth.t_gps_s[0]:.3f}, {truth.t_gps_s[-1]:.3f}] s"
        )
    est = estimate.select(inside)
    t = est.t_gps_s
    lat0, lon0, h0 = truth.lat_rad[0], truth.lon_rad[0], truth.h_m[0]
    tn = np.stack(frames.geodetic2ned(truth.lat_rad, truth.lon_rad, truth.h_m, lat0, lon0, h0), -1)
    en = np.stack(frames.geodetic2ned(est.lat_rad, est.lon_rad, est.h_m, lat0, lon0, h0), -1)
    tq = np.stack([np.interp(t, truth.t_gps_s, tn[:, k]) for k in range(3)], axis=-1)
    dp = en - tq
    rq = frames.slerp_rpy(t, truth.t_gps_s, truth.rpy_rad)
    drpy = np.asarray(frames.wrap_angle(est.rpy_rad - rq))
    return TrajectoryErrors(
        t_gps_s=t,
        pos_ned_m=dp,
        rpy_rad=drpy,
        nees_pos=_nees(dp, est.cov_pos_ned_m2),
        nees_att=_nees(drpy, est.cov_rpy_rad2),
    )


def _stats(e: TrajectoryErrors, sel: np.ndarray) -> dict[str, float]:
    if not sel.any():
        nan = float("nan")
        keys = (
            "n",
            "rmse_h_m",
            "rmse_v_m",
            "rmse_roll_deg",
            "rmse_pitch_deg",
            "rmse_yaw_deg",
            "max_h_m",
            "nees_pos",
            "nees_att",
        )
        return {k: (0.0 if k == "n" else nan) for k in keys}
    p = e.pos_ned_m[sel]
    a = np.degrees(e.rpy_rad[sel])
    return {
        "n": float(sel.sum()),
        "rmse_h_m": float(np.sqrt(np.mean(p[:, 0] ** 2 + p[:, 1] ** 2))),
        "rmse_v_m": float(np.sqrt(np.mean(p[:, 2] ** 2))),
        "rmse_roll_deg": float(np.sqrt(np.mean(a[:, 0] ** 2))),
        "rmse_pitch_deg": float(np.sqrt(np.mean(a[:, 1] ** 2))),
        "rmse_yaw_deg": float(np.sqrt(np.mean(a[:, 2] ** 2))),
        "max_h_m": float(np.max(np.hypot(p[:, 0], p[:, 1]))),
        # mean NEES per degree of freedom (1 for a consistent estimator)
        "nees_pos": float(np.nanmean(e.nees_pos[sel]) / 3.0),
        "nees_att": float(np.nanmean(e.nees_att[sel]) / 3.0),
    }


def compare_trajectories(
    estimate: Trajectory,
    truth: Trajectory,
    *,
    intervals: Sequence[tuple[float, float]] = (),
    outage_mask_fn: object = None,
) -> dict[str, dict[str, float]]:
    """Table of errors of ``estimate`` against ``truth``.

    Parameters
    ----------
    estimate, truth : Trajectory
    intervals : sequence of (start, end) GPS times, s
        GNSS outage spans.
    outage_mask_fn : callable (t_gps_s (N,)) -> (N,) bool, optional
        Alternative to ``intervals``.

    Returns
    -------
    dict
        ``{"all": {...}, "inside": {...}, "outside": {...}}``, each with ``n``, ``rmse_h_m``
        (horizontal), ``rmse_v_m``, ``rmse_roll_deg``, ``rmse_pitch_deg``, ``rmse_yaw_deg``,
        ``max_h_m``, ``nees_pos`` and ``nees_att`` (mean NEES divided by the 3 dof).
    """
    e = errors_vs_truth(estimate, truth)
    if callable(outage_mask_fn):
        inside = np.asarray(outage_mask_fn(e.t_gps_s), dtype=bool)
    else:
        inside = outage_mask(e.t_gps_s, intervals)
    return {
        "all": _stats(e, np.ones(inside.shape, dtype=bool)),
        "inside": _stats(e, inside),
        "outside": _stats(e, ~inside),
    }
