"""The photo-time step: project files -> a GPS time for every photo, ``products/photos.csv``.

Thesis 11.2: the camera's driving software keeps the camera clock on the laptop's, so a photo's
time is a laptop-clock stamp, turned into GPS time with the laptop clock model that the
synchronisation step fits (:func:`mobilemap.pipeline.sync_step.run_sync`, ``clock_fit.model``).
Two stamps exist:

- ``"file_time"``: the file-creation time the operating system gives to the millisecond (the
  thesis' ``GetFileTime``), listed in the file the project names as ``[raw] photo_times``
  (``file, t_pc_s``: laptop clock, Unix seconds; resolution 1 ms, or ``[options.sync]
  file_time_resolution_s``);
- ``"exif"``: the camera's ``DateTimeOriginal`` + ``SubSecTimeOriginal`` - ``OffsetTimeOriginal``
  (:mod:`mobilemap.io.exif`), read from every photo of the ``[raw] photos`` folder (resolution
  ``10**-digits`` s; 2 digits: 10 ms). A camera without ``OffsetTimeOriginal`` (EXIF < 2.31)
  needs ``[options.sync] camera_utc_offset = "+01:00"``, used for the photos lacking the tag.

``source="auto"`` takes the file times when the project names them, else the EXIF.

The sd of a photo's time (:func:`mobilemap.sync.camera.camera_times`) combines the clock model's
(offset and drift covariance, without the arrival jitter), the stamp's resolution (truncation:
uniform over one step, ``step / sqrt(12)``) and the delays, from ``[options.sync]``:

- ``shutter_delay_s``, ``sd_shutter_delay_s``: time from the stamp to the exposure (the stamp is
  taken when the shot is ordered; default 0 and 0: the thesis found the file time "assez
  similaire" to the exposure), both sources;
- ``camera_clock_offset_s``, ``sd_camera_clock_s``: camera clock minus laptop clock left after
  the driving software's synchronisation, EXIF only (default 0 and
  :data:`DEFAULT_SD_CAMERA_CLOCK_S`, the camera clock's millisecond).

``products/photos.csv`` (:mod:`mobilemap.io.photos_csv`): one row per photo in the order of the
source (``times.csv`` rows, or file names sorted).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np

from mobilemap.errors import ConfigError
from mobilemap.io.exif import TIME_TAGS, list_photos, parse_offset_time, read_exif_times
from mobilemap.io.photos_csv import PHOTO_SOURCES, read_file_times
from mobilemap.io.report import OnError
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.pipeline.photo_result import PhotoTimesResult
from mobilemap.project import ProjectConfig, number_option
from mobilemap.sync.camera import camera_times, exif2pc_s
from mobilemap.timebase import ClockModel

__all__ = [
    "DEFAULT_SD_CAMERA_CLOCK_S",
    "FILE_TIME_RESOLUTION_S",
    "PHOTOS_CSV",
    "PhotoSource",
    "PhotoTimesResult",
    "photo_times",
    "photo_times_for_project",
    "project_has_photos",
]

PhotoSource = Literal["auto", "file_time", "exif"]
_SOURCES = PHOTO_SOURCES

#: Resolution of an operating system's file time as the thesis read it, s.
FILE_TIME_RESOLUTION_S = 0.001
#: Default sd of the camera clock against the laptop clock after synchronisation, s.
DEFAULT_SD_CAMERA_CLOCK_S = 0.001
#: Where the step writes, relative to the project folder.
PHOTOS_CSV = "products/photos.csv"


def project_has_photos(cfg: ProjectConfig) -> bool:
    """Whether the project names photos or photo file times."""
    return cfg.raw.photos is not None or cfg.raw.photo_times is not None


def _folder_check(inputs: ProjectInputs, names: tuple[str, ...], warnings: list[str]) -> None:
    """Warn about photos of the folder without a file time and times of missing photos."""
    cfg = inputs.cfg
    if not inputs.has("photos"):
        return
    folder = inputs.paths["photos"]
    if not folder.is_dir():
        warnings.append(f"photo folder {cfg.raw.photos} not found: file times not checked")
        return
    photos, _ = list_photos(folder)
    have = {p.name for p in photos}
    untimed = sorted(have - set(names))
    missing = [n for n in names if n not in have]
    if untimed:
        warnings.append(
            f"{len(untimed)} photos of {cfg.raw.photos} have no file time (first: {untimed[0]})"
        )
    if missing:
        warnings.append(
            f"{len(missing)} file times name no photo of {cfg.raw.photos} (first: {missing[0]})"
        )


def photo_times_for_project(
    cfg: ProjectConfig,
    root: str | Path,
    clock: ClockModel,
    *,
    source: PhotoSource = "auto",
    on_error: OnError = "raise",
) -> PhotoTimesResult:
    """:func:`photo_times` of a loaded project (its folder ``root``, the policy ``on_error``)."""
    return photo_times(ProjectInputs(cfg, root, on_error), clock, source=source)


def photo_times(
    inputs: ProjectInputs, clock: ClockModel, *, source: PhotoSource = "auto"
) -> PhotoTimesResult:
    """GPS time and its sd of every photo of a project (see the module docstring).

    Parameters
    ----------
    inputs : ProjectInputs
        The project (its policy for bad rows of the file-time table or unusable photo files:
        the rejected ones are counted in ``result.report`` and named in ``result.warnings``).
    clock : ClockModel
        Laptop clock against GPS time (``run_sync(...).clock_fit.model``).
    source : {"auto", "file_time", "exif"}
        Which stamp to use; "auto": the file times when ``[raw] photo_times`` is set, else EXIF.

    Returns
    -------
    PhotoTimesResult

    Raises
    ------
    ConfigError
        The project names no photos (or not the ones ``source`` needs), a bad option.
    ParseError
        Missing or damaged file-time table or photo folder; under "raise" the first bad row
        or photo (file and tag named).
    """
    policy = inputs.on_error
    root = inputs.root
    if source not in ("auto", *_SOURCES):
        raise ValueError(f"source must be 'auto', 'file_time' or 'exif', got {source!r}")
    raw = inputs.cfg.raw
    if source == "auto":
        if inputs.has("photo_times"):
            source = "file_time"
        elif inputs.has("photos"):
            source = "exif"
        else:
            raise ConfigError(
                f"{root / 'project.toml'}: [raw] names neither photo_times nor photos"
            )
    opt = inputs.options("sync")
    shutter = number_option(opt, "shutter_delay_s", 0.0, section="sync")
    sd_shutter = number_option(opt, "sd_shutter_delay_s", 0.0, section="sync", nonneg=True)
    delays = {"shutter_delay_s": shutter, "sd_shutter_delay_s": sd_shutter}
    warnings: list[str] = []
    if source == "file_time":
        if not inputs.has("photo_times"):
            raise ConfigError(f"{root / 'project.toml'}: [raw] has no photo_times")
        res_ft = number_option(
            opt, "file_time_resolution_s", FILE_TIME_RESOLUTION_S, section="sync", nonneg=True
        )
        names, t_pc = inputs.read("photo_times", read_file_times)
        report = inputs.reports["photo_times"]
        _folder_check(inputs, names, warnings)
        resolution = np.full(len(names), res_ft)
        t_stamp = t_pc
        sd_delay = sd_shutter
    else:
        if not inputs.has("photos"):
            raise ConfigError(f"{root / 'project.toml'}: [raw] has no photos folder")
        cam_off = number_option(opt, "camera_clock_offset_s", 0.0, section="sync")
        sd_cam = number_option(
            opt, "sd_camera_clock_s", DEFAULT_SD_CAMERA_CLOCK_S, section="sync", nonneg=True
        )
        delays.update(camera_clock_offset_s=cam_off, sd_camera_clock_s=sd_cam)
        utc_opt = opt.get("camera_utc_offset")
        fallback_utc: float | None = None
        if utc_opt is not None:
            try:
                fallback_utc = parse_offset_time(str(utc_opt))
            except ValueError as exc:
                raise ConfigError(
                    f"project.toml: [options.sync] camera_utc_offset: {exc}"
                ) from None
        require = tuple(t for t in TIME_TAGS if t != "OffsetTimeOriginal" or fallback_utc is None)
        photos, others = list_photos(inputs.path("photos"))
        ex = read_exif_times(photos, on_error=policy, require=require, source=raw.photos)
        report = ex.report
        inputs.keep("photos", report)
        report.extra["ignored_files"] = [p.name for p in others]
        d = ex.data
        names = d.names
        # OffsetTimeOriginal when the photo has it (required when no fallback is configured)
        fill = np.nan if fallback_utc is None else fallback_utc
        utc = np.where(np.isfinite(d.utc_offset_s), d.utc_offset_s, fill)
        t_cam = exif2pc_s(d.datetime_original, d.subsec_time_original, utc_offset_s=utc)
        resolution = d.resolution_s
        # the camera stamps on its own clock: back to the laptop's
        t_stamp = t_cam - cam_off
        sd_delay = math.hypot(sd_shutter, sd_cam)
    if report.rejected:
        warnings.append(
            f"{report.rejected} {'rows' if source == 'file_time' else 'photos'} rejected"
            f" {dict(report.rejected_by_reason)}: their photos have no time"
        )
    if len(names):
        ct = camera_times(
            t_stamp, clock, resolution_s=resolution, delay_s=-shutter, sd_delay_s=sd_delay
        )
        t_gps, sd_t = ct.t_gps_s, ct.sd_t_s
    else:
        t_gps, sd_t = np.zeros(0), np.zeros(0)
    return PhotoTimesResult(
        names=tuple(names),
        t_gps_s=np.asarray(t_gps, dtype=np.float64),
        sd_t_s=np.asarray(sd_t, dtype=np.float64),
        source=(source,) * len(names),
        resolution_s=np.asarray(resolution, dtype=np.float64),
        t_pc_s=np.asarray(t_stamp, dtype=np.float64),
        report=report,
        delays=delays,
        warnings=warnings,
    )
