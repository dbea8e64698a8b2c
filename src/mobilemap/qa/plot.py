"""Figures of the accuracy assessment (matplotlib figures returned, never saved here).

Histogram of distances (like the thesis' fig. 11.18), plan view coloured by distance (like fig.
10.14), distance against the stated sigma, normalised distances against the standard normal,
ICP residuals.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "distance_histogram",
    "distance_vs_sigma",
    "normalised_histogram",
    "plan_view",
    "residual_histogram",
]


def _fig(size: tuple[float, float] = (7.0, 4.5)) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=size, constrained_layout=True)


def distance_histogram(d_m: np.ndarray, title: str, *, signed: bool = False) -> Any:
    """Histogram of distances (m shown in cm)."""
    fig, ax = _fig()
    d = np.asarray(d_m, float)
    d = d[np.isfinite(d)] * 100.0
    if d.size:
        lo, hi = np.percentile(d, [0.5, 99.5])
        ax.hist(d, bins=120, range=(min(lo, 0.0) if not signed else lo, hi), color="0.3")
        ax.axvline(np.median(d), color="C3", label=f"median {np.median(d):.2f} cm")
        ax.legend()
    ax.set_xlabel("distance, cm" + (" (signed)" if signed else ""))
    ax.set_ylabel("points")
    ax.set_title(f"{title} ({d.size} points)")
    return fig


def plan_view(xyz_m: np.ndarray, d_m: np.ndarray, title: str) -> Any:
    """Points in plan, coloured by distance (cm, clipped at the 2nd and 98th percentiles)."""
    fig, ax = _fig((7.0, 6.0))
    p = np.asarray(xyz_m, float)
    d = np.asarray(d_m, float)
    ok = np.isfinite(d)
    step = max(1, int(ok.sum() // 300_000))
    x0, y0 = np.median(p[ok, 0]) if ok.any() else 0.0, np.median(p[ok, 1]) if ok.any() else 0.0
    if ok.any():
        lo, hi = np.percentile(d[ok] * 100, [2, 98])
        sc = ax.scatter(
            p[ok, 0][::step] - x0,
            p[ok, 1][::step] - y0,
            c=d[ok][::step] * 100,
            s=0.5,
            cmap="RdYlBu_r",
            vmin=lo,
            vmax=hi,
        )
        fig.colorbar(sc, ax=ax, label="distance, cm")
    ax.set_aspect("equal")
    ax.set_xlabel(f"x - {x0:.0f}, m")
    ax.set_ylabel(f"y - {y0:.0f}, m")
    ax.set_title(title)
    return fig


def distance_vs_sigma(d_m: np.ndarray, sigma_m: np.ndarray, title: str) -> Any:
    """|distance| against the stated sigma along the same direction, with the 95 % line."""
    fig, ax = _fig()
    d = np.abs(np.asarray(d_m, float)) * 100
    s = np.asarray(sigma_m, float) * 100
    ok = np.isfinite(d) & np.isfinite(s)
    step = max(1, int(ok.sum() // 100_000))
    ax.scatter(s[ok][::step], d[ok][::step], s=0.5, color="0.3", alpha=0.4)
    if ok.any():
        top = float(np.percentile(s[ok], 99.5))
        ax.plot([0, top], [0, 1.96 * top], color="C3", label="1.96 sigma (95 %)")
        ax.legend()
    ax.set_xlabel("stated sigma along the direction (cloud + reference), cm")
    ax.set_ylabel("|distance|, cm")
    ax.set_title(title)
    return fig


def normalised_histogram(z: np.ndarray, title: str) -> Any:
    """Normalised distances against the standard normal density."""
    fig, ax = _fig()
    z = np.asarray(z, float)
    z = z[np.isfinite(z)]
    ax.hist(z, bins=100, range=(-5, 5), density=True, color="0.4", label="distance / sigma")
    x = np.linspace(-5, 5, 400)
    ax.plot(x, np.exp(-0.5 * x**2) / np.sqrt(2 * np.pi), color="C3", label="N(0, 1)")
    if z.size:
        ax.set_title(
            f"{title}: mean square {np.mean(z**2):.2f}, {100 * np.mean(np.abs(z) <= 1.96):.1f} %"
            " inside 95 %"
        )
    ax.set_xlabel("normalised distance")
    ax.legend()
    return fig


def residual_histogram(r_m: np.ndarray, title: str) -> Any:
    """ICP point-to-plane residuals (cm)."""
    return distance_histogram(r_m, title, signed=True)
