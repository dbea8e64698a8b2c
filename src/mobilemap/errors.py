"""The one root exception of mobilemap and its specific subclasses.

Every error says what was found, what was expected and where (file, line or byte offset).
"""

from __future__ import annotations

from pathlib import Path


class MobilemapError(Exception):
    """Root of every error mobilemap raises on purpose."""


def _where(source: str | Path | None, offset: int | None, line: int | None) -> str:
    parts = []
    if source is not None:
        parts.append(str(source))
    if line is not None:
        parts.append(f"line {line}")
    if offset is not None:
        parts.append(f"byte {offset}")
    return ", ".join(parts)


class ParseError(MobilemapError):
    """Input that does not follow its format.

    Parameters
    ----------
    message : str
        What was found and what was expected.
    source : str or Path, optional
        The file (or stream name) being read.
    offset : int, optional
        Byte offset of the offending record from the start of the source.
    line : int, optional
        1-based line number for text formats.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | Path | None = None,
        offset: int | None = None,
        line: int | None = None,
    ) -> None:
        self.message = message
        self.source = None if source is None else str(source)
        self.offset = offset
        self.line = line
        where = _where(source, offset, line)
        super().__init__(f"{where}: {message}" if where else message)


class ChecksumError(ParseError):
    """A record whose checksum or CRC does not match its content."""


class TruncatedRecordError(ParseError):
    """A record cut short, usually at the end of a file."""


class CaptureGapError(ParseError):
    """Bytes missing from a reassembled TCP stream (a segment was never captured)."""


class FormatNotSupported(MobilemapError):
    """A file whose format is not recognised, or a format variant not implemented."""


class ConfigError(MobilemapError):
    """A project file, calibration file or option that is missing or inconsistent."""


class ValidationError(MobilemapError):
    """A container whose content breaks its contract (shape, units, monotonic time, finiteness)."""


class EstimationError(MobilemapError):
    """An estimator that cannot produce a meaningful result (degenerate or insufficient data)."""


class EmptyFileError(ParseError):
    """An input file of zero bytes (named, so the blame never falls on a file read with it)."""


class DamagedProductError(MobilemapError):
    """A product file that is truncated or unreadable, usually left by an interrupted run.

    Parameters
    ----------
    path : str or Path
        The product file.
    detail : str
        What was found (the underlying library's message).
    remedy : str
        What to do about it.
    """

    def __init__(
        self, path: str | Path, detail: str, remedy: str = "rerun mobilemap run to rewrite it"
    ) -> None:
        self.path = str(path)
        self.detail = detail
        super().__init__(f"{path} is truncated or damaged ({detail}): {remedy}")


class MissingInputError(ConfigError):
    """A file the project names (or a product a step needs) that does not exist.

    Parameters
    ----------
    message : str
        The file, the ``project.toml`` key naming it, what to do.
    source : str, optional
        The missing path.
    """

    def __init__(self, message: str, *, source: str | None = None) -> None:
        self.source = source
        super().__init__(message)
