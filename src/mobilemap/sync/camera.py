"""GPS times of photos (thesis 11.2).

The camera's driving software keeps the camera clock synchronised with the laptop's, and the
operating system creates each photo's file when the shot is ordered, with a time to the
millisecond: that creation time (or the EXIF ``DateTimeOriginal`` with ``SubSecTimeOriginal``)
is a laptop-clock stamp of the exposure. This module converts such stamps to GPS time with the
laptop clock model; the uncertainty combines the clock model's, the stamp resolution (uniform
over one resolution step) and an optional constant shutter delay's uncertainty.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobilemap.errors import ValidationError
from mobilemap.timebase import ClockModel

__all__ = ["CameraTimes", "camera_times", "exif2pc_s"]


@dataclass(frozen=True, eq=False)
class CameraTimes:
    """Photo times.

    Attributes
    ----------
    t_gps_s : ndarray of shape (N,), s
    sd_t_s : ndarray of shape (N,), s
    """

    t_gps_s: np.ndarray
    sd_t_s: np.ndarray


def exif2pc_s(
    datetime_original: Sequence[str],
    subsec: Sequence[str | None] | None = None,
    *,
    utc_offset_s: float | ArrayLike = 0.0,
) -> np.ndarray:
    """Laptop-clock seconds (Unix scale) from EXIF ``DateTimeOriginal`` and ``SubSecTime...``.

    Parameters
    ----------
    datetime_original : sequence of str
        ``"YYYY:MM:DD HH:MM:SS"`` (EXIF), the camera's local time.
    subsec : sequence of str or None, optional
        EXIF sub-second digits (``"123"`` = 0.123 s, ``"5"`` = 0.5 s); None or "" for none.
    utc_offset_s : float or array_like of shape (N,)
        Local time minus UTC of the camera clock, s (EXIF ``OffsetTimeOriginal``), one for all
        photos or one per photo.

    Raises
    ------
    ValidationError
        A date or sub-second field that does not parse (its index named).
    """
    out = np.empty(len(datetime_original))
    subs = list(subsec) if subsec is not None else [None] * len(datetime_original)
    if len(subs) != len(datetime_original):
        raise ValidationError(
            f"{len(datetime_original)} datetimes but {len(subs)} sub-second fields"
        )
    off = np.broadcast_to(np.asarray(utc_offset_s, dtype=np.float64), (len(datetime_original),))
    if not np.all(np.isfinite(off)):
        i = int(np.flatnonzero(~np.isfinite(off))[0])
        raise ValidationError(f"photo {i}: UTC offset {off[i]!r} is not finite")
    for i, (d, ss) in enumerate(zip(datetime_original, subs, strict=True)):
        try:
            t = _dt.datetime.strptime(d.strip().rstrip("\0"), "%Y:%m:%d %H:%M:%S")
        except ValueError as exc:
            raise ValidationError(
                f"photo {i}: DateTimeOriginal {d!r} is not 'YYYY:MM:DD HH:MM:SS'"
            ) from exc
        frac = 0.0
        if ss:
            digits = ss.strip().rstrip("\0")
            if not digits.isdigit():
                raise ValidationError(f"photo {i}: SubSecTimeOriginal {ss!r} is not digits")
            frac = int(digits) / 10 ** len(digits)
        out[i] = t.replace(tzinfo=_dt.UTC).timestamp() - float(off[i]) + frac
    return out


def camera_times(
    t_pc_s: np.ndarray,
    clock: ClockModel,
    *,
    resolution_s: float | ArrayLike = 0.001,
    delay_s: float = 0.0,
    sd_delay_s: float = 0.0,
) -> CameraTimes:
    """GPS times of photos stamped on the laptop clock.

    Parameters
    ----------
    t_pc_s : ndarray of shape (N,), s
        Photo stamps on the laptop clock (file creation times to the ms, 11.2, or
        :func:`exif2pc_s`).
    clock : ClockModel
        Laptop clock against GPS time.
    resolution_s : float or array_like of shape (N,)
        Resolution of the stamps, s, one for all or one per photo (truncation: the exposure
        lies in ``[t, t + resolution)``, so half a step is added and ``resolution / sqrt(12)``
        enters the sd).
    delay_s, sd_delay_s : float, s
        Delay from the exposure to the stamp (subtracted) and its uncertainty.

    Returns
    -------
    CameraTimes
    """
    t = np.asarray(t_pc_s, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise ValidationError("camera_times: non-finite photo stamp")
    res = np.asarray(resolution_s, dtype=np.float64)
    if not np.all(np.isfinite(res) & (res >= 0)):
        raise ValidationError("camera_times: resolution_s must be finite and >= 0")
    resolution_s = np.broadcast_to(res, t.shape)
    t_gps = np.asarray(clock.pc2gps(t + 0.5 * resolution_s)) - float(delay_s)
    var = (
        np.asarray(clock.sd_at(t, include_scatter=False)) ** 2
        + resolution_s**2 / 12.0
        + float(sd_delay_s) ** 2
    )
    return CameraTimes(t_gps_s=np.atleast_1d(t_gps), sd_t_s=np.atleast_1d(np.sqrt(var)))
