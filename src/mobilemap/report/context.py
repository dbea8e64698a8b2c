"""What the sections share: the products read once, and what the report computes again.

:class:`ReportContext` reads lazily (each property once) and turns every failure into a line of
:attr:`ProjectData.problems` (shown in the report's accounting and printed by the CLI) so that a
damaged or missing product costs its section, never the report. What it computes again:

- the inventory of the raw logs (:func:`mobilemap.inspect.inspect_file`, as ``mobilemap inspect``);
- with ``reread``, the synchronisation in memory (:func:`mobilemap.pipeline.sync_step.run_sync`,
  nothing written) for the figure of its residuals and clock fit, which no product keeps;
- each error source's share of sigma_3d on a random subsample of the shots when the run did not
  write ``products/shares.npz`` (``mobilemap run --shares``);
- on a simulated project, :func:`mobilemap.pipeline.evaluate_step.evaluate_project`.
"""

from __future__ import annotations

import csv
import json
import tempfile
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import MobilemapError
from mobilemap.records import Calibration, ScanShots
from mobilemap.report.project_data import ProjectData
from mobilemap.report.viewer_data import ViewerPoints, read_viewer_points

__all__ = ["ReportContext"]

#: Points of the cloud read for the report's figures and statistics (a random sample beyond).
SAMPLE_POINTS = 400_000
#: Shots georeferenced again for the error sources' shares when no shares.npz exists.
SHARE_SHOTS = 20_000


class ReportContext:
    """Lazy, shared inputs of the report's sections."""

    def __init__(self, root: str | Path, *, reread: bool = True, inventory: bool = True) -> None:
        self.data = ProjectData(Path(root))
        self.reread = reread
        self.want_inventory = inventory

    @property
    def root(self) -> Path:
        return self.data.root

    @property
    def products(self) -> Path:
        return self.data.products

    def _try(self, what: str, fn: Any) -> Any:
        try:
            return fn()
        except (MobilemapError, OSError, ValueError, KeyError, IndexError) as exc:
            self.data.problems.append(f"{what}: {' '.join(str(exc).split())}")
            return None

    @cached_property
    def cfg(self) -> Any:
        return self._try("project.toml", lambda: self.data.cfg)

    def json_product(self, name: str) -> Any:
        p = self.data.product(name)
        if p is None:
            return None
        return self._try(f"products/{name}", lambda: json.loads(p.read_text(encoding="utf-8")))

    @cached_property
    def calibration(self) -> Calibration | None:
        from mobilemap.pipeline import products

        p = self.data.product("calibration.toml")
        return None if p is None else self._try(p.name, lambda: products.read_calibration(p))

    @cached_property
    def shots(self) -> ScanShots | None:
        from mobilemap.pipeline import products

        p = self.data.product("shots.npz")
        return None if p is None else self._try(p.name, lambda: products.read_shots(p))

    @cached_property
    def sync_doc(self) -> dict[str, Any] | None:
        return self.json_product("sync.json")

    @cached_property
    def inventory(self) -> list[list[Any]]:
        """One row per ``[raw]`` file: its reader's counts, span, rate and gaps."""
        from mobilemap.inspect import inspect_file

        cfg = self.cfg
        if cfg is None or not self.want_inventory:
            return []
        rows: list[list[Any]] = []
        for key, rel in cfg.raw:
            if not isinstance(rel, str) or not rel or key.endswith("_format"):
                continue
            path = cfg.resolve(rel, self.root)
            if path.is_dir():
                n = sum(1 for f in path.iterdir() if f.is_file())
                rows.append([key, rel, "folder", n, "-", "-", "-", "-", "-", f"{n} files"])
                continue
            if not path.is_file():
                rows.append([key, rel, "missing", "-", "-", "-", "-", "-", "-", "-"])
                continue
            try:
                s = inspect_file(path, week=cfg.gps_week)
            except (MobilemapError, OSError, ValueError) as exc:
                # a format without an inspector (arrival stamps, photo times): the run's readers
                # count its records (accounting section)
                why = " ".join(str(exc).split()).replace(str(path), rel)[:90]
                rows.append([key, rel, "-", f"not inspected: {why}", "-", "-", "-", "-", "-", "-"])
                continue
            r = s.report
            span = (s.t_end - s.t_start) if s.t_start is not None and s.t_end is not None else None
            gaps = s.gaps() if s.series else []
            n_gaps = len(gaps) if s.series else None
            longest = max((b - a for a, b in gaps), default=0.0) if s.series else None
            by_type = ", ".join(f"{k} {v}" for k, v in sorted(r.by_type.items()))
            rej = ", ".join(f"{k} {v}" for k, v in sorted(r.rejected_by_reason.items()))
            rows.append(
                [
                    key,
                    rel,
                    s.format,
                    int(r.records),
                    f"{r.rejected}" + (f" ({rej})" if rej else ""),
                    span,
                    s.rate_hz,
                    n_gaps,
                    longest,
                    by_type or "-",
                ]
            )
        return rows

    @cached_property
    def sync_plot(self) -> bytes | None:
        """The synchronisation figure (:func:`mobilemap.sync.plot.plot_sync`) recomputed."""
        if not self.reread or self.data.product("shots.npz") is None:
            return None

        def build() -> bytes:
            from mobilemap.pipeline.sync_step import run_sync
            from mobilemap.sync.plot import plot_sync

            res = run_sync(self.root, write=False, plot=False, on_error="skip")
            with tempfile.TemporaryDirectory() as tmp:
                png = Path(tmp) / "sync.png"
                plot_sync(res.timing, png, clock_fit=res.clock_fit)
                return png.read_bytes()

        return self._try("synchronisation figure", build)

    @cached_property
    def comparison_plot(self) -> bytes | None:
        """Every trajectory method against the truth (or the first): the project's figure."""
        d = self.data
        ests = {m: t for m in d.methods if (t := d.trajectory(m)) is not None and len(t)}
        if not ests or (len(ests) < 2 and d.truth_trajectory is None):
            return None

        def build() -> bytes:
            from mobilemap.trajectory.plot import plot_trajectory_comparison

            with tempfile.TemporaryDirectory() as tmp:
                png = Path(tmp) / "traj.png"
                plot_trajectory_comparison(
                    ests, d.truth_trajectory, outages=d.outages, gnss=d.gnss, path_png=png
                )
                return png.read_bytes()

        return self._try("trajectory comparison figure", build)

    @cached_property
    def cloud_sample(self) -> ViewerPoints | None:
        p = self.data.product("cloud.laz")
        if p is None:
            return None
        return self._try("cloud.laz", lambda: read_viewer_points(p, max_points=SAMPLE_POINTS))

    @cached_property
    def zero_neighbour_counts(self) -> dict[str, Any]:
        pts = self.cloud_sample
        if pts is None or "zero_neighbour" not in pts.cols:
            return {}
        z = np.asarray(pts.cols["zero_neighbour"]) > 0
        if len(pts) == pts.n_file:
            return {"zero_neighbour": int(z.sum())}
        return {"zero_neighbour": f"{100 * float(z.mean()):.2f} % of the sample"}

    @cached_property
    def evaluation(self) -> dict[str, Any] | None:
        if self.data.truth is None:
            return None
        from mobilemap.pipeline.evaluate_step import evaluate_project

        return self._try("evaluation against the truth", lambda: evaluate_project(self.root))

    @cached_property
    def true_errors(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(3D error, squared Mahalanobis distance) of the sampled points against the truth."""
        pts, ts = self.cloud_sample, self.data.truth_shots
        if pts is None or ts is None or "shot_id" not in pts.cols or "sigma_x" not in pts.cols:
            return None
        c = pts.cols
        sid = np.asarray(ts["shot_id"], np.int64)
        order = np.argsort(sid)
        sid, xyz = sid[order], np.asarray(ts["xyz_m"], float)[order]
        q = c["shot_id"].astype(np.int64)
        i = np.clip(np.searchsorted(sid, q), 0, len(sid) - 1)
        hit = sid[i] == q
        p = np.column_stack([c["x"], c["y"], c["z"]])
        e = np.full((len(q), 3), np.nan)
        e[hit] = p[hit] - xyz[i[hit]]
        sx, sy, sz = (np.asarray(c[k], float) for k in ("sigma_x", "sigma_y", "sigma_z"))
        cxy, cxz, cyz = (np.asarray(c[k], float) for k in ("cov_xy", "cov_xz", "cov_yz"))
        cov = np.stack(
            [
                np.stack([sx**2, cxy, cxz], -1),
                np.stack([cxy, sy**2, cyz], -1),
                np.stack([cxz, cyz, sz**2], -1),
            ],
            axis=1,
        )
        good = hit & np.all(np.isfinite(cov.reshape(-1, 9)), axis=1) & (np.linalg.det(cov) > 0)
        maha = np.full(len(q), np.nan)
        if good.any():
            sol = np.linalg.solve(cov[good], e[good][..., None])[..., 0]
            maha[good] = np.einsum("ni,ni->n", e[good], sol)
        return np.linalg.norm(e, axis=1), maha

    @cached_property
    def shares(self) -> tuple[list[str], np.ndarray, float, str] | None:
        """(source names, rms share per source (m), rms sigma_3d (m), how it was had)."""
        from mobilemap.georef.uncertainty import SHARE_NAMES

        p = self.data.product("shares.npz")
        if p is not None:

            def load() -> tuple[list[str], np.ndarray, float, str]:
                with np.load(p) as z:
                    names = [n for n in SHARE_NAMES if n in z.files]
                    rms = np.array([np.sqrt(np.nanmean(np.square(z[n]))) for n in names])
                tot = float(np.sqrt(np.sum(rms**2)))
                return names, rms, tot, "products/shares.npz (mobilemap run --shares), every point"

            return self._try("products/shares.npz", load)
        return self._try("error source shares", self._shares_again)

    def _shares_again(self) -> tuple[list[str], np.ndarray, float, str] | None:
        from mobilemap.georef import ScannerErrorModel, georeference_cloud
        from mobilemap.pipeline import products

        shots, cal, cfg, d = self.shots, self.calibration, self.cfg, self.data
        method = d.main_method
        if shots is None or cal is None or cfg is None or method is None:
            return None
        traj_p = d.product(f"trajectory-{method}.npz")
        if traj_p is None:
            return None
        traj = products.read_trajectory(traj_p)
        ok = np.flatnonzero(np.isfinite(shots.t_gps_s) & ~shots.is_zero)
        if ok.size == 0:
            return None
        rng = np.random.default_rng(0)
        pick = np.sort(rng.choice(ok, size=min(SHARE_SHOTS, ok.size), replace=False))
        # [options.georeference] holds the scanner error model's fields (validated by project.py)
        opts = cfg.stage_options("georeference")
        model = ScannerErrorModel(**{k: float(v) for k, v in opts.items()}) if opts else None
        cloud, rep = georeference_cloud(
            shots.select(pick),
            traj,
            cal,
            crs=cfg.crs.output,
            height=cfg.crs.height,
            scanner_errors=model,
            shares=True,
        )
        from mobilemap.georef.uncertainty import SHARE_NAMES

        names = [n for n in SHARE_NAMES if n in rep.shares]
        rms = np.array([np.sqrt(np.nanmean(np.square(rep.shares[n]))) for n in names])
        how = (
            f"computed by the report on {len(cloud)} random shots (no products/shares.npz:"
            " mobilemap run --shares writes it for every point)"
        )
        return names, rms, float(np.sqrt(np.sum(rms**2))), how

    @cached_property
    def truth_photos(self) -> dict[str, dict[str, float]] | None:
        if self.data.truth is None or not (self.data.truth / "photos.csv").is_file():
            return None

        def read() -> dict[str, dict[str, float]]:
            with (self.data.truth / "photos.csv").open(newline="") as fh:  # type: ignore[operator]
                return {
                    r["file"]: {k: float(r[k]) for k in ("x_m", "y_m", "z_m")}
                    for r in csv.DictReader(fh)
                }

        return self._try("truth/photos.csv", read)
