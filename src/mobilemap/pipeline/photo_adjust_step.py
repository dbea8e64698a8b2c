"""The photo step: ``mobilemap photo PROJECT`` (thesis 11), wiring files to :mod:`mobilemap.photo`.

Reads ``products/photos.csv`` (the sync step), the trajectory, the calibration, ``[raw] camera``,
the photos of ``[raw] photos`` and ``products/cloud.laz``; writes ``products/photo-eo.csv``,
``products/photo-report.md``, ``products/trajectory-<method>-photo.csv/.npz`` and, re-georeferenced
from the fused trajectory, ``products/cloud-photo.laz`` (``products/cloud.laz`` is left as it is).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mobilemap.errors import ConfigError, MissingInputError, ParseError
from mobilemap.io.camera_toml import read_camera_toml
from mobilemap.io.exif import list_photos
from mobilemap.io.images import read_grey
from mobilemap.io.photo_eo_csv import write_photo_eo_csv
from mobilemap.io.photo_ties_csv import read_ties_csv
from mobilemap.photo.report import report_markdown
from mobilemap.photo.strip import StripResult, photo_strip
from mobilemap.pipeline import products
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.runlog import StageRun

__all__ = ["PHOTO_CLOUD", "PHOTO_EO", "PHOTO_REPORT", "PhotoRun", "photo_stage", "run_photo"]

PHOTO_EO = "photo-eo.csv"
PHOTO_REPORT = "photo-report.md"
PHOTO_CLOUD = "cloud-photo.laz"


@dataclass(eq=False)
class PhotoRun:
    """What :func:`run_photo` wrote and found."""

    result: StripResult
    method: str
    written: list[Path] = field(default_factory=list)

    def summary_lines(self) -> list[str]:
        r = self.result
        n_adj = sum(s == "adjusted" for s in r.eo.source)
        lines = [f"photos: {len(r.names)} oriented directly, {n_adj} adjusted"]
        b = r.bundle
        if b is not None:
            lines.append(
                f"strip adjustment: {b.n_points} tie points, {b.n_obs} image observations, sigma0"
                f" {b.sigma0:.3f} (dof {b.dof}), image sd {b.sigma_px:.2f} px,"
                f" {len(b.rejected)} blunders rejected"
            )
        lines += [f"skipped {n}: {why}" for n, why in r.skipped]
        lines += [f"warning: {w}" for w in r.warnings]
        lines += [f"wrote {p}" for p in self.written]
        return lines


def run_photo(
    root: str | Path,
    *,
    method: str | None = None,
    plot: bool = False,
    progress: Callable[[str, float], None] | None = None,
) -> PhotoRun:
    """Run the photo step of a project (see the module docstring).

    Raises
    ------
    MissingInputError
        No photo times, trajectory or calibration product (run ``mobilemap run`` first).
    ConfigError
        No ``[raw] camera``/``photos``, a camera file without ``[interior]``.
    """
    root = Path(root)
    inputs = ProjectInputs.load(root)
    opts = inputs.cfg.stage_options("photo")
    chosen = method or inputs.cfg.stage_options("trajectory").get("method", "ekf-rts")
    if not inputs.has("camera"):
        raise MissingInputError(
            f"{root / 'project.toml'}: [raw] names no camera file (camera.toml)"
        )
    cam = read_camera_toml(inputs.path("camera"))
    out = root / "products"
    traj_npz = out / products.trajectory_names(chosen)[0]
    for p in (out / products.PHOTOS, traj_npz, out / products.CALIBRATION):
        if not p.exists():
            raise MissingInputError(
                f"{p}: not found; run `mobilemap run {root}` first", source=str(p)
            )
    times = products.read_photos(out / products.PHOTOS)
    traj = products.read_trajectory(traj_npz)
    cal = products.read_calibration(out / products.CALIBRATION)
    folder = inputs.path("photos") if inputs.has("photos") else None
    images: dict = {}
    errors: dict[str, str] = {}
    for n in times.names:
        if folder is None:
            images[n], errors[n] = None, "[raw] names no photos folder"
            continue
        try:
            images[n] = read_grey(folder / n)
        except ParseError as exc:
            images[n], errors[n] = None, str(exc)
    cloud_path = out / products.CLOUD
    cloud = products.read_cloud(cloud_path) if cloud_path.exists() else None
    crs = inputs.setting("crs")
    ties = None
    if opts.get("ties"):
        tie_path = (root / opts["ties"]).resolve()
        if not tie_path.is_relative_to(root.resolve()):
            raise ConfigError(
                f"{root / 'project.toml'}: [options.photo] ties = {opts['ties']!r} is outside"
                " the project folder"
            )
        ties = read_ties_csv(tie_path)
    res = photo_strip(
        traj,
        times,
        cal,
        cam,
        images,
        cloud,
        crs.output,
        opts,
        ties=ties,
        image_errors=errors,
        progress=progress,
    )
    if cloud is None:
        res.warnings.append(f"{cloud_path} not found: tie points without laser coordinates")
    if folder is not None and folder.is_dir():
        # photos of the folder the sync step gave no time (no file time row, no EXIF time)
        listed = set(times.names)
        res.skipped += [
            (p.name, f"no time in {products.PHOTOS}: not oriented")
            for p in list_photos(folder)[0]
            if p.name not in listed
        ]
    run = PhotoRun(res, chosen)
    eo_path = out / PHOTO_EO
    with products.atomic(eo_path) as tmp:
        write_photo_eo_csv(tmp, res.eo)
    run.written.append(eo_path)
    if res.fused is not None:
        run.written += list(products.write_trajectory(out, res.fused, f"{chosen}-photo"))
        if opts["cloud"] and (out / products.SHOTS).exists():
            from mobilemap.georef import georeference_cloud
            from mobilemap.pipeline.georef_step import scanner_errors as _scanner_errors

            shots = products.read_shots(out / products.SHOTS)
            pc, _ = georeference_cloud(
                shots,
                res.fused,
                cal,
                crs=crs.output,
                height=crs.height,
                scanner_errors=_scanner_errors(inputs.options("georeference")),
            )
            run.written.append(products.write_cloud(out / PHOTO_CLOUD, pc))
    figures: list[str] = []
    if plot:
        from mobilemap.photo.plot import photo_figures

        for name, fig in photo_figures(res, traj).items():
            p = out / f"photo-{name}.png"
            fig.savefig(p, dpi=110)
            figures.append(p.name)
            run.written.append(p)
    text = report_markdown(res, method=chosen, figures=figures)
    run.written.append(products.write_text(out / PHOTO_REPORT, text))
    return run


def photo_stage(root: str | Path, method: str) -> StageRun:
    """The photo step as a stage of ``mobilemap run`` (``[options.run] photo = true``)."""
    t0 = time.perf_counter()
    ph = run_photo(root, method=method)
    run = StageRun("photo", False, time.perf_counter() - t0, ph.summary_lines()[0], ph.written)
    run.warnings = [f"{n}: skipped, {why}" for n, why in ph.result.skipped] + ph.result.warnings
    return run
