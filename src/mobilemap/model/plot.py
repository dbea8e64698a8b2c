"""Figures of the street model (:func:`plot_planes`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_planes"]


def plot_planes(folder: Path, xyz: np.ndarray, model: Any) -> str:
    """``folder/planes.png``: plan view of the planes (coloured by id) and of the LAS classes.

    Parameters
    ----------
    folder : path
    xyz : (N, 3) float array, m
        The cloud's coordinates in the output CRS.
    model : StreetModel
        Its ``segment_id`` (N,), ``classification`` (N,) and ``planes``.

    Returns
    -------
    str
        The PNG's path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    step = max(1, xyz.shape[0] // 300_000)
    p = xyz[::step] - xyz.min(axis=0)
    seg = model.segment_id[::step]
    fig, ax = plt.subplots(1, 2, figsize=(14, 6), sharex=True, sharey=True)
    ax[0].scatter(p[seg == 0, 0], p[seg == 0, 1], s=0.2, c="0.8")
    ax[0].scatter(p[seg > 0, 0], p[seg > 0, 1], s=0.2, c=seg[seg > 0] % 20, cmap="tab20")
    ax[0].set_title(f"{len(model.planes)} planes")
    ax[1].scatter(p[:, 0], p[:, 1], s=0.2, c=model.classification[::step], cmap="tab10", vmin=0,
                  vmax=9)  # fmt: skip
    ax[1].set_title("classes: 1 unclassified, 2 ground, 3-5 vegetation, 6 building")
    for a in ax:
        a.set_aspect("equal")
        a.set_xlabel("x - min, m")
    ax[0].set_ylabel("y - min, m")
    out = folder / "planes.png"
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return str(out)
