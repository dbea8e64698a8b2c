"""What the photo-time step returns: :class:`PhotoTimesResult` (thesis 11.2)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobilemap.io.photos_csv import PHOTO_SOURCES
from mobilemap.io.report import ReadReport
from mobilemap.records import PhotoTimes

__all__ = ["PhotoTimesResult"]

_SOURCES = PHOTO_SOURCES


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

    @property
    def times(self) -> PhotoTimes:
        """The product ``products/photos.csv`` holds."""
        return PhotoTimes(self.names, self.t_gps_s, self.sd_t_s, self.source, self.resolution_s)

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
