"""A u-blox receiver log (``.ubx``): its UBX navigation messages, or else its NMEA sentences.

u-blox receivers interleave UBX frames and NMEA sentences on one port. A log whose positions
are UBX NAV messages is read by :func:`mobilemap.io.ubx.read_ubx`; a receiver set to output
NMEA, its UBX traffic being configuration (CFG-VALSET, ACK), writes a ``.ubx`` whose positions
are NMEA GGA sentences. :func:`read_gnss_log` reads either, so that such a file never reads as
"0 records, 0 rejected".
"""

from __future__ import annotations

import datetime as _dt
import io
from collections import Counter
from pathlib import Path
from typing import BinaryIO

from mobilemap.io.nmea import read_nmea_data
from mobilemap.io.report import OnError, ReadResult, check_on_error, source_name
from mobilemap.io.ubx import UBX_DAMAGED_KEY, read_source, read_ubx
from mobilemap.records import GnssFixes

__all__ = ["read_gnss_log"]


def read_gnss_log(
    source: str | Path | bytes | BinaryIO,
    *,
    on_error: OnError = "raise",
    week: int | None = None,
    date: _dt.date | None = None,
) -> ReadResult[GnssFixes]:
    """GNSS fixes of a u-blox log: from its UBX messages, or its NMEA sentences if none has one.

    Parameters
    ----------
    source : path, bytes or binary file
    on_error : {"raise", "warn", "skip"}
    week : int, optional
        GPS week for UBX logs without a message that gives it (see :func:`read_ubx`).
    date : datetime.date, optional
        UTC date for NMEA sentences without RMC/ZDA (see :func:`~mobilemap.io.nmea.read_nmea`).

    Returns
    -------
    ReadResult of GnssFixes
        The report of :func:`read_ubx`; or, when the UBX frames give no position and the log
        holds GGA sentences, that of the NMEA reader with ``format == "ubx"``,
        ``extra["fixes_from"] == "nmea"``, every complete UBX frame counted by name in
        ``extra["ignored_by_type"]`` and the damaged ones rejected (``"checksum"``,
        ``"truncated"``), as :func:`read_ubx` rejects them.
    """
    pol = check_on_error(on_error)
    name = source_name(source)
    data = read_source(source)
    named = io.BytesIO(data)
    named.name = name  # type: ignore[misc]  # the messages name the file, not "<stream>"
    res = read_ubx(named, on_error=pol, week=week)
    ubx_report = res.report
    ignored = ubx_report.extra.get("ignored_by_type", {})
    if len(res.data) or not ignored.get("NMEA-GGA"):
        return res
    nm = read_nmea_data(data, name, pol, date)
    rep = nm.report
    rep.format = "ubx"
    rep.extra["fixes_from"] = "nmea"
    # damaged UBX frames are rejections of a .ubx file; the NMEA reader only counted them
    kept = Counter(rep.extra.get("ignored_by_type", {}))
    kept.pop(UBX_DAMAGED_KEY, None)
    rep.extra["ignored_by_type"] = dict(kept)
    for reason in ("checksum", "truncated"):
        n = ubx_report.rejected_by_reason.get(reason, 0)
        if n:
            rep.rejected_by_reason[reason] += n
    rep.issues.extend(i for i in ubx_report.issues if "UBX" in i and "neither" not in i)
    return ReadResult(nm.data, rep)
