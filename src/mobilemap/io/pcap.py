"""Network captures (pcap, pcapng) of the scanner link: the public entry points.

- :func:`read_scanner_capture` finds the ``.bin`` announcements (the PSH commands that time-stamp
  each pair of scanned columns, thesis 7.5.2), rebuilds the files carried by the FTP data
  connections (7.5.3.1) and matches them; see :mod:`mobilemap.io.scannerlink` for the protocol.
- :func:`read_tcp_streams` is the lower level: every TCP stream of a capture, reassembled, with its
  holes; see :mod:`mobilemap.io.tcpstream`.
- :class:`ScannerLinkWriter` writes a capture of the link (used by ``mobilemap.sim`` and the tests).
"""

from mobilemap.io.scannerlink import (
    Announcements,
    ScannerCapture,
    ScannerLinkWriter,
    TransferredFile,
    read_scanner_capture,
)
from mobilemap.io.tcpstream import (
    TcpCapture,
    TcpGap,
    TcpOverlap,
    TcpStream,
    read_tcp_streams,
    reassemble_capture,
)

__all__ = [
    "Announcements",
    "ScannerCapture",
    "ScannerLinkWriter",
    "TransferredFile",
    "read_scanner_capture",
    "TcpCapture",
    "TcpGap",
    "TcpOverlap",
    "TcpStream",
    "read_tcp_streams",
    "reassemble_capture",
]
