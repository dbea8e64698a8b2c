"""Reality against the stated uncertainty (thesis 9.5, 10.4): normalised distances.

The thesis compared its propagated precision with the distances to references only by eye
(10.4: "reality is more optimistic than the theoretical estimate"). Here every distance ``d``
measured along a unit direction ``u`` (the reference surface's normal, a plan edge's normal) is
divided by the standard deviation that the cloud's own covariance ``C`` and the reference's
noise ``var_ref`` predict along ``u``:

    z = d / sqrt(u^T C u + var_ref)

For an honest covariance ``z`` is standard normal: ``mean_square`` near 1 and ``coverage_95``
(the share with ``|z| <= 1.96``) near 0.95. A mean square well above 1 says the cloud is worse
than its covariance claims; well below 1, that the covariance is over-cautious.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Z95", "normalised_distances", "normalised_summary", "sigma2_along"]

#: Two-sided 95 % quantile of the standard normal.
Z95 = 1.959963984540054


def sigma2_along(cov6_m2: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``u^T C u`` for covariances (N, 6) as (xx, yy, zz, xy, xz, yz) and directions (N, 3)."""
    c = np.asarray(cov6_m2, float)
    u = np.asarray(u, float)
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    return (
        c[:, 0] * x * x
        + c[:, 1] * y * y
        + c[:, 2] * z * z
        + 2.0 * (c[:, 3] * x * y + c[:, 4] * x * z + c[:, 5] * y * z)
    )


def normalised_distances(
    d_m: np.ndarray, cov6_m2: np.ndarray, u: np.ndarray, var_ref_m2: np.ndarray | float = 0.0
) -> np.ndarray:
    """``z = d / sqrt(u^T C u + var_ref)`` (NaN where the variance is unknown or not positive).

    Parameters
    ----------
    d_m : ndarray of shape (N,), m
    cov6_m2 : ndarray of shape (N, 6), m^2
    u : ndarray of shape (N, 3)
        Unit direction along which ``d_m`` was measured.
    var_ref_m2 : float or ndarray of shape (N,), m^2
    """
    s2 = sigma2_along(cov6_m2, u) + np.asarray(var_ref_m2, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s2 > 0, np.asarray(d_m, float) / np.sqrt(s2), np.nan)


def normalised_summary(z: np.ndarray) -> dict[str, Any]:
    """``mean_square``, ``coverage_95``, ``n`` (finite values), ``rms`` and ``median_abs``."""
    z = np.asarray(z, float)
    z = z[np.isfinite(z)]
    if z.size == 0:
        return {"n": 0, "mean_square": None, "coverage_95": None, "rms": None, "median_abs": None}
    ms = float(np.mean(z**2))
    return {
        "n": int(z.size),
        "mean_square": ms,
        "coverage_95": float(np.mean(np.abs(z) <= Z95)),
        "rms": float(np.sqrt(ms)),
        "median_abs": float(np.median(np.abs(z))),
        "expected": {"mean_square": 1.0, "coverage_95": 0.95, "median_abs": 0.674},
    }
