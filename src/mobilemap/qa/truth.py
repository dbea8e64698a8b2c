"""Errors of products against ground truth: calibration, shot times, clouds.

These functions take containers and arrays (no files); :mod:`mobilemap.pipeline.evaluate_step`
feeds them a simulated project's ``products/`` and ``truth/``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mobilemap.errors import EstimationError
from mobilemap.records import Calibration, Cloud

#: Range bands of the cloud assessment, m (upper bound exclusive; the last is open).
RANGE_BANDS_M: tuple[tuple[float, float], ...] = (
    (0.0, 10.0),
    (10.0, 20.0),
    (20.0, 40.0),
    (40.0, 60.0),
    (60.0, np.inf),
)
#: 95 % quantile of chi-square with 3 degrees of freedom.
CHI2_3_95 = 7.814727903251178


def calibration_errors(est: Calibration, truth: Calibration) -> dict[str, Any]:
    """Boresight (deg) and lever-arm (mm) errors, estimate minus truth, and errors / sigma."""
    out: dict[str, Any] = {}
    pairs = {
        "boresight": (est.boresight_rad, est.sd_boresight_rad, truth.boresight_rad, 180 / np.pi),
        "lever_arm": (est.lever_arm_m, est.sd_lever_arm_m, truth.lever_arm_m, 1000.0),
        "antenna_lever_arm": (
            est.antenna_lever_arm_m,
            est.sd_antenna_lever_arm_m,
            truth.antenna_lever_arm_m,
            1000.0,
        ),
    }
    for name, (v, sd, t, scale) in pairs.items():
        e = np.asarray(v, float) - np.asarray(t, float)
        if name == "boresight":
            e = (e + np.pi) % (2 * np.pi) - np.pi
        sdv = np.asarray(sd, float)
        unit = "deg" if name == "boresight" else "mm"
        out[name] = {
            f"error_{unit}": (e * scale).tolist(),
            f"rms_{unit}": float(np.sqrt(np.mean(e**2)) * scale),
            "normalised": np.where(sdv > 0, e / np.where(sdv > 0, sdv, 1), np.nan).tolist(),
        }
    out["latency"] = {
        "error_ms": (est.scanner_latency_s - truth.scanner_latency_s) * 1e3,
        "sd_ms": est.sd_scanner_latency_s * 1e3,
    }
    return out


def _join(ids_a: np.ndarray, ids_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of the ids present in both arrays (ids unique in each)."""
    common, ia, ib = np.intersect1d(ids_a, ids_b, assume_unique=False, return_indices=True)
    return ia, ib


def shot_time_errors(
    shot_id: np.ndarray,
    t_gps_s: np.ndarray,
    sd_t_s: np.ndarray,
    truth_shot_id: np.ndarray,
    truth_t_gps_s: np.ndarray,
) -> dict[str, Any]:
    """Shot-time errors joined on ``shot_id``, with the bijection check of DESIGN.md section 7."""
    shot_id = np.asarray(shot_id)
    truth_shot_id = np.asarray(truth_shot_id)
    ia, ib = _join(shot_id, truth_shot_id)
    e = np.asarray(t_gps_s, float)[ia] - np.asarray(truth_t_gps_s, float)[ib]
    sd = np.asarray(sd_t_s, float)[ia]
    ok = np.isfinite(e)
    z = e[ok] / np.where(sd[ok] > 0, sd[ok], np.nan)
    return {
        "n_estimated": int(shot_id.size),
        "n_truth": int(truth_shot_id.size),
        "n_joined": int(ia.size),
        "bijection": bool(
            ia.size == shot_id.size == truth_shot_id.size and np.unique(shot_id).size == ia.size
        ),
        "rms_ms": float(np.sqrt(np.mean(e[ok] ** 2)) * 1e3) if ok.any() else None,
        "max_abs_ms": float(np.max(np.abs(e[ok])) * 1e3) if ok.any() else None,
        "mean_ms": float(np.mean(e[ok]) * 1e3) if ok.any() else None,
        "normalised_rms": float(np.sqrt(np.nanmean(z**2))) if np.isfinite(z).any() else None,
    }


def cov6_to_matrix(cov6: np.ndarray) -> np.ndarray:
    """(N, 6) (xx, yy, zz, xy, xz, yz) -> (N, 3, 3)."""
    c = np.asarray(cov6, float)
    m = np.empty((c.shape[0], 3, 3))
    m[:, 0, 0], m[:, 1, 1], m[:, 2, 2] = c[:, 0], c[:, 1], c[:, 2]
    m[:, 0, 1] = m[:, 1, 0] = c[:, 3]
    m[:, 0, 2] = m[:, 2, 0] = c[:, 4]
    m[:, 1, 2] = m[:, 2, 1] = c[:, 5]
    return m


def _band_stats(err: np.ndarray, maha: np.ndarray) -> dict[str, Any]:
    norm = np.linalg.norm(err, axis=1)
    finite = np.isfinite(maha)
    return {
        "n": int(err.shape[0]),
        "rmse_x_m": float(np.sqrt(np.mean(err[:, 0] ** 2))),
        "rmse_y_m": float(np.sqrt(np.mean(err[:, 1] ** 2))),
        "rmse_z_m": float(np.sqrt(np.mean(err[:, 2] ** 2))),
        "rmse_3d_m": float(np.sqrt(np.mean(norm**2))),
        "p50_3d_m": float(np.percentile(norm, 50)),
        "p95_3d_m": float(np.percentile(norm, 95)),
        "p99_3d_m": float(np.percentile(norm, 99)),
        "mean_mahalanobis2": float(np.mean(maha[finite])) if finite.any() else None,
        "coverage_95": float(np.mean(maha[finite] <= CHI2_3_95)) if finite.any() else None,
    }


def cloud_errors(
    cloud: Cloud,
    truth_shot_id: np.ndarray,
    truth_xyz_m: np.ndarray,
    *,
    range_by_shot: tuple[np.ndarray, np.ndarray] | None = None,
    bands: tuple[tuple[float, float], ...] = RANGE_BANDS_M,
) -> dict[str, Any]:
    """Cloud errors against true coordinates joined on ``shot_id``.

    Parameters
    ----------
    cloud : Cloud
        Estimated points with ``shot_id`` and ``cov6_m2`` (same CRS as the truth).
    truth_shot_id : (M,) ids; truth_xyz_m : (M, 3) m, true coordinates (NaN for zero shots).
    range_by_shot : (shot_id (K,), range_m (K,)), optional
        Measured range per shot, for the range bands.

    Returns
    -------
    dict
        ``all`` and per-band statistics: RMSE per axis and 3D, 3D percentiles, mean squared
        Mahalanobis distance (3 expected when the covariance is honest) and the fraction inside
        the 95 % ellipsoid (0.95 expected).
    """
    if len(cloud) == 0:
        raise EstimationError("cloud has no points to compare with the truth")
    ia, ib = _join(cloud.shot_id.astype(np.int64), np.asarray(truth_shot_id, np.int64))
    if ia.size == 0:
        raise EstimationError("no cloud point shares a shot_id with the truth")
    truth = np.asarray(truth_xyz_m, float)[ib]
    ok = np.all(np.isfinite(truth), axis=1)
    ia, truth = ia[ok], truth[ok]
    err = cloud.xyz_m[ia] - truth
    cov = cov6_to_matrix(cloud.cov6_m2[ia])
    good = np.all(np.isfinite(cov), axis=(1, 2))
    maha = np.full(err.shape[0], np.nan)
    if good.any():
        sol = np.linalg.solve(cov[good], err[good][..., None])[..., 0]
        maha[good] = np.einsum("ni,ni->n", err[good], sol)
    out: dict[str, Any] = {
        "n_points": len(cloud),
        "n_joined": int(ia.size),
        "all": _band_stats(err, maha),
    }
    if range_by_shot is not None:
        sid, rng = (np.asarray(a) for a in range_by_shot)
        ja, jb = _join(cloud.shot_id[ia].astype(np.int64), sid.astype(np.int64))
        r = np.full(ia.size, np.nan)
        r[ja] = np.asarray(rng, float)[jb]
        out["bands"] = {}
        for lo, hi in bands:
            m = (r >= lo) & (r < hi)
            if m.any():
                label = f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">{lo:g} m"
                out["bands"][label] = _band_stats(err[m], maha[m])
    return out
