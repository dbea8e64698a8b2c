"""What the report and the viewer read from a project: its settings, products and logs.

Every reader is one of :mod:`mobilemap.io` or :mod:`mobilemap.pipeline.products`; a product
that is missing is ``None`` (its section is left out), one that is damaged is a warning of the
report (:attr:`ProjectData.problems`), never a crash.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from mobilemap.errors import MobilemapError
from mobilemap.project import ProjectConfig, load_project
from mobilemap.records import GnssFixes, Trajectory

__all__ = ["ProjectData", "quality_at"]

T = TypeVar("T")
#: Trajectory methods in the order the report prefers them (the best first).
METHOD_ORDER = ("ekf-rts", "ekf", "polynomial", "ahrs")


@dataclass
class ProjectData:
    """Lazy access to a project's products (each read once)."""

    root: Path
    problems: list[str] = field(default_factory=list)

    @cached_property
    def cfg(self) -> ProjectConfig:
        return load_project(self.root)

    @property
    def products(self) -> Path:
        return self.root / "products"

    @property
    def truth(self) -> Path | None:
        t = self.root / "truth"
        return t if t.is_dir() else None

    def _try(self, what: str, fn: Callable[[], T]) -> T | None:
        try:
            return fn()
        except (MobilemapError, OSError, ValueError, KeyError) as exc:
            self.problems.append(f"{what}: {' '.join(str(exc).split())}")
            return None

    def product(self, name: str) -> Path | None:
        p = self.products / name
        return p if p.is_file() else None

    @cached_property
    def methods(self) -> list[str]:
        """Trajectory methods with a product, preferred first."""
        found = [p.stem.removeprefix("trajectory-") for p in self.products.glob("trajectory-*.npz")]
        return sorted(found, key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else 99, m))

    @cached_property
    def main_method(self) -> str | None:
        """The method of the last run (the run's method in cache.json), else the preferred."""
        import json

        cache = self.product("cache.json")
        if cache is not None:
            try:
                deps = json.loads(cache.read_text()).get("georeference", {}).get("deps", {})
                m = deps.get("arg:method")
                if isinstance(m, str) and m.strip('"') in self.methods:
                    return m.strip('"')
            except (OSError, ValueError, AttributeError):
                pass
        return self.methods[0] if self.methods else None

    def trajectory(self, method: str) -> Trajectory | None:
        from mobilemap.pipeline import products

        p = self.product(f"trajectory-{method}.npz")
        return None if p is None else self._try(p.name, lambda: products.read_trajectory(p))

    @cached_property
    def truth_trajectory(self) -> Trajectory | None:
        truth = self.truth
        if truth is None or not (truth / "trajectory.npz").is_file():
            return None
        from mobilemap.io.truth import truth_trajectory

        return self._try("truth/trajectory.npz", lambda: truth_trajectory(truth / "trajectory.npz"))

    @cached_property
    def outages(self) -> list[tuple[float, float]]:
        """GNSS outages: the simulator's when known, else the gaps and "none" runs of the fixes."""
        if self.truth is not None:
            from mobilemap.io.truth import truth_outages

            got = self._try("truth/clocks.toml", lambda: truth_outages(self.truth))  # type: ignore[arg-type]
            if got:
                return got
        g = self.gnss
        if g is None or len(g) < 2:
            return []
        from mobilemap.trajectory.plot import gnss_quality_class

        t = g.t_gps_s
        dt = np.diff(t)
        period = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 1.0
        out = [(float(t[i]), float(t[i + 1])) for i in np.flatnonzero(dt > 2.5 * period)]
        none = gnss_quality_class(g) == 3
        if none.any():
            edges = np.flatnonzero(np.diff(np.r_[0, none.astype(int), 0]))
            out += [(float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in edges.reshape(-1, 2)]
        return sorted(out)

    @cached_property
    def gnss(self) -> GnssFixes | None:
        """The RTK fixes of ``[raw] rtk`` (read again: no product keeps their quality)."""
        from mobilemap.pipeline.trajectory_logs import gnss_format, read_gnss

        cfg = self._try("project.toml", lambda: self.cfg)
        if cfg is None or not cfg.raw.rtk:
            return None
        path = cfg.resolve(cfg.raw.rtk, self.root)
        if not path.is_file():
            return None
        sensor = cfg.sensors.rtk
        fmt = gnss_format(path, sensor, "nmea")
        return self._try(
            str(cfg.raw.rtk), lambda: read_gnss(path, sensor, fmt, cfg.gps_week, "skip")
        )

    @cached_property
    def truth_shots(self) -> dict[str, np.ndarray] | None:
        truth = self.truth
        if truth is None or not (truth / "shots.csv.gz").is_file():
            return None
        from mobilemap.io.truth import read_truth_shots

        return self._try("truth/shots.csv.gz", lambda: read_truth_shots(truth / "shots.csv.gz"))

    def to_output(self, traj: Trajectory) -> np.ndarray | None:
        """Trajectory positions in the project's output frame (the cloud's), (N, 3)."""
        from mobilemap import frames
        from mobilemap.georef.output import ecef2output, resolve_output

        def conv() -> np.ndarray:
            frame = resolve_output(self.cfg.crs.output, self.cfg.crs.height)
            x, y, z = frames.geodetic2ecef(traj.lat_rad, traj.lon_rad, traj.h_m)
            xyz, _ = ecef2output(np.column_stack([x, y, z]), None, frame)
            return xyz

        return self._try("trajectory in the output CRS", conv)


def quality_at(t_gps_s: np.ndarray, gnss: GnssFixes | None) -> np.ndarray:
    """GNSS quality class (:data:`mobilemap.trajectory.plot.QUALITY_CLASSES`) at epochs ``t``.

    The class of the nearest fix when one lies within 2.5 fix periods, else 3 ("none").
    """
    from mobilemap.trajectory.plot import gnss_quality_class

    t = np.asarray(t_gps_s, dtype=np.float64)
    out = np.full(t.shape, 3, dtype=np.int8)
    if gnss is None or len(gnss) == 0:
        return out
    tg = gnss.t_gps_s
    cls = gnss_quality_class(gnss)
    dt = np.diff(tg)
    period = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 1.0
    j = np.clip(np.searchsorted(tg, t), 1, len(tg) - 1) if len(tg) > 1 else np.zeros(t.size, int)
    if len(tg) > 1:
        j = np.where(np.abs(tg[j - 1] - t) < np.abs(tg[j] - t), j - 1, j)
    near = np.abs(tg[j] - t) <= 2.5 * period
    out[near] = cls[j[near]]
    return out


def as_dict(x: Any) -> dict[str, Any]:
    return x if isinstance(x, dict) else {}
