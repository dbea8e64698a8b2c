"""Readers and writers, one module per format.

Every reader takes ``on_error`` (``"raise"``, ``"warn"`` or ``"skip"``) and returns a
:class:`~mobilemap.io.report.ReadResult`: the data and a :class:`~mobilemap.io.report.ReadReport`
counting records read, rejected by reason, and bytes skipped.
"""

from mobilemap.io.report import OnError, ReadReport, ReadResult

__all__ = ["OnError", "ReadReport", "ReadResult"]
