"""Summary statistics of distances, the blocks of ``assessment.json``."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["distance_stats", "group_stats"]


def distance_stats(
    d: np.ndarray, *, h: np.ndarray | None = None, v: np.ndarray | None = None
) -> dict[str, Any]:
    """``n, mean_m, median_m, rms_m, p95_m, max_m`` of distances ``d`` (m), and the means of
    their horizontal ``h`` and vertical ``v`` components when given (``mean_h_m, mean_v_m``).

    Signed distances keep their sign in the mean and median; ``p95_m`` and ``max_m`` are of
    the values as given (of ``|d|`` only if the caller passes ``|d|``). An empty ``d`` gives
    ``n = 0`` and ``None`` elsewhere.
    """
    d = np.asarray(d, float)
    out: dict[str, Any] = {"n": int(d.size)}
    keys = ("mean_m", "median_m", "rms_m", "p95_m", "max_m", "mean_h_m", "mean_v_m")
    if d.size == 0:
        return out | dict.fromkeys(keys)
    out |= {
        "mean_m": float(d.mean()),
        "median_m": float(np.median(d)),
        "rms_m": float(np.sqrt(np.mean(d**2))),
        "p95_m": float(np.percentile(d, 95)),
        "max_m": float(d.max()),
        "sd_m": float(d.std(ddof=1)) if d.size > 1 else None,
    }
    if h is not None:
        out["mean_h_m"] = float(np.mean(h))
    if v is not None:
        out["mean_v_m"] = float(np.mean(v))
    return out


def group_stats(
    d: np.ndarray,
    labels: np.ndarray,
    names: dict[int, str],
    *,
    h: np.ndarray | None = None,
    v: np.ndarray | None = None,
) -> dict[str, dict[str, Any]]:
    """:func:`distance_stats` per group: ``labels`` (N,) int, ``names`` label -> group name."""
    out = {}
    for lab, name in names.items():
        m = labels == lab
        if m.any():
            out[name] = distance_stats(
                d[m], h=None if h is None else h[m], v=None if v is None else v[m]
            )
    return out
