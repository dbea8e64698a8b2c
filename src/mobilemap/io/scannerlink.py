"""The scanner link: `.bin` file announcements and FTP transfers in a capture (thesis 7.5.2-7.5.3).

The Trimble GX scanner writes one ``.bin`` file per pair of scanned columns and, as soon as the file
exists, sends on a TCP connection a command (a segment with the PSH flag) that holds the file name;
the file then travels on an FTP data connection (Wireshark's "FTP-DATA"). The capture time of the
announcing segment is what time-stamps the shots of the two columns (7.5.2). This module finds the
announcements, rebuilds the transferred files from the reassembled TCP streams
(:mod:`mobilemap.io.tcpstream`) and matches each announcement with its transfer.

Layout: :mod:`~mobilemap.io.scannerlink_reader` (:func:`read_scanner_capture`, its containers and
what it accepts) and :mod:`~mobilemap.io.scannerlink_writer` (:class:`ScannerLinkWriter` and the
protocol variant it writes); this module re-exports them.

Time stamps are the capture computer's clock (``t_pc_s``); ``mobilemap.sync`` relates them to GPS
time.
"""

from __future__ import annotations

from mobilemap.io.scannerlink_reader import (
    FTP_CONTROL_PORT,
    Announcements,
    ScannerCapture,
    TransferredFile,
    read_scanner_capture,
)
from mobilemap.io.scannerlink_reader import FTP_DATA_PORT as FTP_DATA_PORT  # importable as before
from mobilemap.io.scannerlink_reader import (
    GENERIC_MAX_BINARY_SEGMENT as GENERIC_MAX_BINARY_SEGMENT,
)
from mobilemap.io.scannerlink_writer import ScannerLinkWriter

__all__ = [
    "Announcements",
    "TransferredFile",
    "ScannerCapture",
    "read_scanner_capture",
    "ScannerLinkWriter",
    "FTP_CONTROL_PORT",
]
