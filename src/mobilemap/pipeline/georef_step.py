"""The georeferencing step: shots + trajectory + calibration -> ``products/cloud.laz``, by chunks.

The shots are read from ``products/shots.npz`` by blocks and georeferenced in time chunks
(:mod:`mobilemap.georef.chunks`), and each chunk's points are appended to the LAZ file as soon
as it is done, so neither the shots nor the cloud are held whole: the memory is that of the
trajectory plus a few blocks and chunks, whatever the survey's length. The chunks run in this
process or on a dask.distributed cluster (:mod:`mobilemap.pipeline.cluster`); the file is the
same either way (same chunks, same order, same numbers). The LAS scales and offsets come from
the box that holds every point (the trajectory widened by the longest range), fixed before the
first chunk.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.georef import GeorefReport
from mobilemap.georef.chunks import CHUNK_POINTS, ShotBlocks, plan_chunks, run_chunk
from mobilemap.io.las import LasChunkWriter, scales_offsets_for
from mobilemap.pipeline import products
from mobilemap.pipeline.cluster import chunk_runner
from mobilemap.records import Calibration, ScanShots, Trajectory

__all__ = ["scanner_errors", "write_georeferenced"]

_SCANNER_KEYS = ("range_sd_const_m", "range_sd_per_m", "h_angle_sd_rad", "v_angle_sd_rad")


def scanner_errors(opts: dict[str, Any]) -> Any:
    """The scanner error model of ``[options.georeference]`` (thesis defaults when absent)."""
    from mobilemap.georef import ScannerErrorModel

    given = {k: float(opts[k]) for k in _SCANNER_KEYS if k in opts}
    unknown = set(opts) - set(_SCANNER_KEYS)
    if unknown:
        raise ConfigError(
            f"project.toml [options.georeference]: unknown keys {sorted(unknown)};"
            f" expected some of {list(_SCANNER_KEYS)}"
        )
    return ScannerErrorModel(**given) if given else None


def write_georeferenced(
    shots: ScanShots | ShotBlocks,
    traj: Trajectory,
    cal: Calibration,
    cloud_path: Path,
    *,
    crs: str,
    height: Any = "ellipsoidal",
    scanner_errors: Any = None,
    shares_path: Path | None = None,
    chunk_points: int = CHUNK_POINTS,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Any = None,
) -> GeorefReport:
    """Georeference every shot with its covariance and write the cloud chunk by chunk.

    Parameters
    ----------
    shots, traj, cal : the sync, trajectory and calibration products (the shots in memory, or
        read by blocks: :func:`mobilemap.pipeline.products.open_shots`).
    cloud_path : path of ``cloud.laz`` (written under a temporary name, renamed when complete).
    crs, height, scanner_errors : as :func:`mobilemap.georef.georeference_cloud`.
    shares_path : path, optional
        Also compute each error source's share and write them there (``shares.npz``).
    chunk_points : int
        Points per chunk.
    workers, scheduler : optional
        A local dask cluster of ``workers`` processes, or the scheduler at ``scheduler``.
    progress : callable(stage, fraction), optional

    Returns
    -------
    GeorefReport
        ``elapsed_s``: "plan" (trajectory table, frame fit, selection), "georeference" (waiting
        for the chunks), "write" (LAZ), "total".
    """
    t_all = time.perf_counter()
    plan = plan_chunks(
        shots, traj, cal, crs=crs, height=height, scanner_errors=scanner_errors,
        shares=shares_path is not None, chunk_points=chunk_points,
    )  # fmt: skip
    lo, hi = plan.extent()
    scales, offsets = scales_offsets_for(lo, hi)
    el = {"plan": time.perf_counter() - t_all, "georeference": 0.0, "write": 0.0}
    share_parts: list[np.ndarray] = []
    share_ids: list[np.ndarray] = []
    with (
        chunk_runner(workers, scheduler) as run_map,
        LasChunkWriter(
            cloud_path, crs_wkt=plan.frame.wkt(), scales=scales, offsets=offsets
        ) as writer,
    ):
        for res in run_map(run_chunk, plan.chunks()):
            t1 = time.perf_counter()
            cloud = plan.cloud(res)
            writer.write(cloud)
            if res.shares is not None:
                share_parts.append(res.shares)
                share_ids.append(cloud.shot_id)
            el["write"] += time.perf_counter() - t1
            if progress is not None:
                progress("georeference", res.b / max(plan.n_points, 1))
    el["total"] = time.perf_counter() - t_all
    el["georeference"] = el["total"] - el["plan"] - el["write"]
    parts = plan.report_parts()
    shares: dict[str, np.ndarray] = {}
    if shares_path is not None:
        from mobilemap.georef import SHARE_NAMES

        arr = np.concatenate(share_parts) if share_parts else np.zeros((0, len(SHARE_NAMES)))
        shares = {name: arr[:, k] for k, name in enumerate(SHARE_NAMES)}
        ids = np.concatenate(share_ids) if share_ids else np.zeros(0, np.uint32)
        products.write_arrays(shares_path, {"shot_id": ids, **shares})
    return GeorefReport(**parts, elapsed_s=el, shares=shares)  # type: ignore[arg-type]
