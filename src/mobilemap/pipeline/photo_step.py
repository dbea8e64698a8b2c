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

``products/photos.csv`` (:func:`write_photos_csv`, :func:`read_photos_csv`): one row per photo
in the order of the source (``times.csv`` rows, or file names sorted), header ``file, t_gps_s,
sd_t_s, source, resolution_s``; times with 6 decimals, sd with 7.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mobilemap.errors import ConfigError, ParseError
from mobilemap.io.exif import TIME_TAGS, list_photos, parse_offset_time, read_exif_times
from mobilemap.io.report import OnError, ReadReport, ReadResult, check_on_error
from mobilemap.project import ProjectConfig, number_option
from mobilemap.sync.camera import camera_times, exif2pc_s
from mobilemap.timebase import ClockModel

__all__ = [
    "DEFAULT_SD_CAMERA_CLOCK_S",
    "FILE_TIME_RESOLUTION_S",
    "PHOTOS_CSV",
    "PHOTOS_CSV_COLUMNS",
    "PhotoSource",
    "PhotoTimesResult",
    "photo_times_for_project",
    "project_has_photos",
    "read_file_times",
    "read_photos_csv",
    "write_photos_csv",
]

PhotoSource = Literal["auto", "file_time", "exif"]
_SOURCES = ("file_time", "exif")

#: Resolution of an operating system's file time as the thesis read it, s.
FILE_TIME_RESOLUTION_S = 0.001
#: Default sd of the camera clock against the laptop clock after synchronisation, s.
DEFAULT_SD_CAMERA_CLOCK_S = 0.001
#: Where the step writes, relative to the project folder.
PHOTOS_CSV = "products/photos.csv"
PHOTOS_CSV_COLUMNS = ("file", "t_gps_s", "sd_t_s", "source", "resolution_s")


@dataclass(frozen=True, eq=False)
class PhotoTimesResult:
    """GPS times of N photos.

    Attributes
    ----------
    names : tuple of str
        Photo file names (no folder), in the source's order.
    t_gps_s : ndarray of shape (N,), s
        Exposure GPS times.
    sd_t_s : ndarray of shape (N,), s
    source : tuple of str
        ``"file_time"`` or ``"exif"`` per photo.
    resolution_s : ndarray of shape (N,), s
        Resolution of each photo's stamp.
    t_pc_s : ndarray of shape (N,), s
        The laptop-clock stamps converted (EXIF: after removing the UTC and camera-clock
        offsets; NaN when read back from ``products/photos.csv``).
    report : ReadReport
        Of the file-time table or of the EXIF reading (``extra["rejected_files"]``,
        ``extra["ignored_files"]``: folder entries that are not photos by their suffix).
    delays : dict of str to float
        The delays applied, s: ``shutter_delay_s``, ``sd_shutter_delay_s`` and, for EXIF,
        ``camera_clock_offset_s``, ``sd_camera_clock_s``.
    warnings : list of str
        Problems that did not stop the step (photos without a time, times without a photo,
        rejected files).
    """

    names: tuple[str, ...]
    t_gps_s: np.ndarray
    sd_t_s: np.ndarray
    source: tuple[str, ...]
    resolution_s: np.ndarray
    t_pc_s: np.ndarray
    report: ReadReport
    delays: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.names)
        for k in ("t_gps_s", "sd_t_s", "resolution_s", "t_pc_s"):
            a = getattr(self, k)
            if np.shape(a) != (n,):
                raise ValueError(f"PhotoTimesResult.{k}: expected shape ({n},), got {np.shape(a)}")
        if len(self.source) != n or not set(self.source) <= set(_SOURCES):
            raise ValueError(f"PhotoTimesResult.source: expected {n} of {_SOURCES}")

    def __len__(self) -> int:
        return len(self.names)

    def summary_lines(self) -> list[str]:
        """Lines for the CLI (``mobilemap sync``)."""
        n = len(self)
        rep = self.report
        rej = f", {rep.rejected} rejected" if rep.rejected else ""
        if n == 0:
            lines = [f"photos: none timed{rej}"]
        else:
            by = Counter(self.source)
            src = ", ".join(f"{v} from {k}" for k, v in sorted(by.items()))
            res = ", ".join(f"{r * 1e3:g}" for r in np.unique(self.resolution_s))
            lines = [
                f"photos: {n} timed ({src}{rej}), stamp resolution {res} ms, time sd median"
                f" {np.median(self.sd_t_s) * 1e3:.3f} ms, max {np.max(self.sd_t_s) * 1e3:.3f} ms"
            ]
        return lines + [f"warning: {w}" for w in self.warnings]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (for ``--json``)."""
        return {
            "n_photos": len(self),
            "sources": dict(Counter(self.source)),
            "resolution_s": sorted({float(r) for r in self.resolution_s}),
            "median_sd_t_s": float(np.median(self.sd_t_s)) if len(self) else None,
            "max_sd_t_s": float(np.max(self.sd_t_s)) if len(self) else None,
            "delays": dict(self.delays),
            "report": self.report.to_dict(),
            "warnings": list(self.warnings),
        }


def project_has_photos(cfg: ProjectConfig) -> bool:
    """Whether the project names photos or photo file times."""
    return cfg.raw.photos is not None or cfg.raw.photo_times is not None


def read_file_times(path: str | Path, *, on_error: OnError = "raise") -> ReadResult[Any]:
    """The photos' file times, ``file, t_pc_s`` (header line; laptop clock, Unix seconds).

    Returns
    -------
    ReadResult of (tuple of str, ndarray of shape (N,))
        The names and the stamps, in file order; rows rejected as ``malformed`` (not two
        fields), ``non_numeric`` (a stamp that is not a finite number) or ``duplicate`` (a file
        already listed), each with its line number.

    Raises
    ------
    ParseError
        No such file, a header without ``file`` and ``t_pc_s``; any bad row under "raise".
    """
    policy = check_on_error(on_error)
    p = Path(path)
    report = ReadReport(source=str(p), format="photo-times-csv", on_error=policy)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParseError("no such photo-times file", source=str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParseError(f"cannot be read as UTF-8 text ({exc})", source=str(p)) from None
    report.bytes_read = len(text.encode("utf-8"))
    rows = list(csv.reader(text.splitlines()))
    if not rows or "file" not in rows[0] or "t_pc_s" not in rows[0]:
        head = rows[0] if rows else []
        raise ParseError(
            f"header {head} lacks columns file and t_pc_s; expected 'file,t_pc_s'",
            source=str(p),
            line=1,
        )
    i_f, i_t = rows[0].index("file"), rows[0].index("t_pc_s")
    names: list[str] = []
    stamps: list[float] = []
    seen: dict[str, int] = {}
    for ln, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(rows[0]):
            report.reject(
                "malformed",
                ParseError(
                    f"{len(row)} fields, expected {len(rows[0])} ({rows[0]})",
                    source=str(p),
                    line=ln,
                ),
            )
            continue
        name = row[i_f].strip()
        try:
            t = float(row[i_t])
            if not math.isfinite(t):
                raise ValueError(row[i_t])
        except ValueError:
            report.reject(
                "non_numeric",
                ParseError(
                    f"t_pc_s {row[i_t]!r} of {name} is not a finite number", source=str(p), line=ln
                ),
            )
            continue
        if name in seen:
            report.reject(
                "duplicate",
                ParseError(f"{name} already listed on line {seen[name]}", source=str(p), line=ln),
            )
            continue
        seen[name] = ln
        names.append(name)
        stamps.append(t)
        report.accept("file_time")
    return ReadResult((tuple(names), np.asarray(stamps, dtype=np.float64)), report)


def _folder_check(
    cfg: ProjectConfig, root: Path, names: tuple[str, ...], warnings: list[str]
) -> None:
    """Warn about photos of the folder without a file time and times of missing photos."""
    if cfg.raw.photos is None:
        return
    folder = cfg.resolve(cfg.raw.photos, root)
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
    """GPS time and its sd of every photo of a project (see the module docstring).

    Parameters
    ----------
    cfg : ProjectConfig
    root : path
        The project folder.
    clock : ClockModel
        Laptop clock against GPS time (``run_sync(...).clock_fit.model``).
    source : {"auto", "file_time", "exif"}
        Which stamp to use; "auto": the file times when ``[raw] photo_times`` is set, else EXIF.
    on_error : {"raise", "warn", "skip"}
        Policy for bad rows of the file-time table or unusable photo files; the rejected ones
        are counted in ``result.report`` and named in ``result.warnings``.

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
    policy = check_on_error(on_error)
    root = Path(root)
    if source not in ("auto", *_SOURCES):
        raise ValueError(f"source must be 'auto', 'file_time' or 'exif', got {source!r}")
    raw = cfg.raw
    if source == "auto":
        if raw.photo_times is not None:
            source = "file_time"
        elif raw.photos is not None:
            source = "exif"
        else:
            raise ConfigError(
                f"{root / 'project.toml'}: [raw] names neither photo_times nor photos"
            )
    opt = cfg.stage_options("sync")
    shutter = number_option(opt, "shutter_delay_s", 0.0, section="sync")
    sd_shutter = number_option(opt, "sd_shutter_delay_s", 0.0, section="sync", nonneg=True)
    delays = {"shutter_delay_s": shutter, "sd_shutter_delay_s": sd_shutter}
    warnings: list[str] = []
    if source == "file_time":
        if raw.photo_times is None:
            raise ConfigError(f"{root / 'project.toml'}: [raw] has no photo_times")
        res_ft = number_option(
            opt, "file_time_resolution_s", FILE_TIME_RESOLUTION_S, section="sync", nonneg=True
        )
        rd = read_file_times(cfg.resolve(raw.photo_times, root), on_error=policy)
        names, t_pc = rd.data
        report = rd.report
        _folder_check(cfg, root, names, warnings)
        resolution = np.full(len(names), res_ft)
        t_stamp = t_pc
        sd_delay = sd_shutter
    else:
        if raw.photos is None:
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
        photos, others = list_photos(cfg.resolve(raw.photos, root))
        ex = read_exif_times(photos, on_error=policy, require=require, source=raw.photos)
        report = ex.report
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


def write_photos_csv(path: str | Path, result: PhotoTimesResult) -> Path:
    """Write ``products/photos.csv`` (columns :data:`PHOTOS_CSV_COLUMNS`; see the module
    docstring). Creates the folder; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(PHOTOS_CSV_COLUMNS)
        for k in range(len(result)):
            w.writerow(
                [
                    result.names[k],
                    f"{result.t_gps_s[k]:.6f}",
                    f"{result.sd_t_s[k]:.7f}",
                    result.source[k],
                    f"{result.resolution_s[k]:.9g}",
                ]
            )
    return p


def read_photos_csv(path: str | Path, *, on_error: OnError = "raise") -> PhotoTimesResult:
    """Read :func:`write_photos_csv`'s file (``resolution_s`` optional: NaN when absent).

    Rows rejected as ``malformed`` (field count), ``non_numeric`` (a time or sd that is not a
    finite number, a negative sd) or ``bad_source`` (not ``file_time`` / ``exif``), with their
    line number, under ``on_error``.

    Raises
    ------
    ParseError
        No such file, a header lacking a required column; any bad row under "raise".
    """
    policy = check_on_error(on_error)
    p = Path(path)
    report = ReadReport(source=str(p), format="photos-csv", on_error=policy)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParseError("no such photos file", source=str(p)) from None
    report.bytes_read = len(text.encode("utf-8"))
    rows = list(csv.reader(text.splitlines()))
    head = rows[0] if rows else []
    need = PHOTOS_CSV_COLUMNS[:4]
    missing = [c for c in need if c not in head]
    if missing:
        raise ParseError(
            f"header {head} lacks columns {missing}; expected {','.join(PHOTOS_CSV_COLUMNS)}",
            source=str(p),
            line=1,
        )
    ix = {c: head.index(c) for c in PHOTOS_CSV_COLUMNS if c in head}
    cols: dict[str, list[Any]] = {c: [] for c in PHOTOS_CSV_COLUMNS}
    for ln, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(head):
            report.reject(
                "malformed",
                ParseError(f"{len(row)} fields, expected {len(head)}", source=str(p), line=ln),
            )
            continue
        src = row[ix["source"]].strip()
        if src not in _SOURCES:
            report.reject(
                "bad_source",
                ParseError(f"source {src!r}, expected one of {_SOURCES}", source=str(p), line=ln),
            )
            continue
        try:
            vals = [float(row[ix[c]]) for c in ("t_gps_s", "sd_t_s")]
            res = float(row[ix["resolution_s"]]) if "resolution_s" in ix else math.nan
            if not all(math.isfinite(v) for v in vals) or vals[1] < 0:
                raise ValueError(vals)
        except ValueError:
            report.reject(
                "non_numeric",
                ParseError(
                    f"t_gps_s, sd_t_s {row[ix['t_gps_s']]!r}, {row[ix['sd_t_s']]!r}: expected"
                    " finite numbers, sd >= 0",
                    source=str(p),
                    line=ln,
                ),
            )
            continue
        cols["file"].append(row[ix["file"]])
        cols["t_gps_s"].append(vals[0])
        cols["sd_t_s"].append(vals[1])
        cols["source"].append(src)
        cols["resolution_s"].append(res)
        report.accept(src)
    n = len(cols["file"])
    return PhotoTimesResult(
        names=tuple(cols["file"]),
        t_gps_s=np.asarray(cols["t_gps_s"], dtype=np.float64),
        sd_t_s=np.asarray(cols["sd_t_s"], dtype=np.float64),
        source=tuple(cols["source"]),
        resolution_s=np.asarray(cols["resolution_s"], dtype=np.float64),
        t_pc_s=np.full(n, np.nan),
        report=report,
    )
