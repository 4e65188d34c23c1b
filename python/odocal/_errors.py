"""Exceptions raised by odocal: one class per kind of failure, all subclasses of
:class:`odocal.Error`, carrying the message the command line prints and the diagnosis codes."""

from typing import Any, List, Optional


class Error(Exception):
    """A failure of an odocal call.

    Attributes:
        message: the whole message, as ``odocal`` prints it after ``error:``.
        kind: ``"bad-input"``, ``"damaged"``, ``"nothing-estimable"`` or ``"io"``.
        codes: diagnosis codes (docs/diagnoses.md) that explain the failure.
        file, topic, offset: where it happened, when known.
        report: for :class:`NothingEstimableError`, the ``calibrate`` document produced.
    """

    def __init__(
        self,
        message: str,
        *,
        kind: str = "bad-input",
        codes: Optional[List[str]] = None,
        file: Optional[str] = None,
        topic: Optional[str] = None,
        offset: Optional[int] = None,
        report: Optional[Any] = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.kind = kind
        self.codes = list(codes or [])
        self.file = file
        self.topic = topic
        self.offset = offset
        self.report = report


class BadInputError(Error, ValueError):
    """The input cannot be used as given: unknown format, missing or ambiguous topic, bad
    config or option. The message says what to change."""


class DamagedFileError(Error):
    """A recording is damaged beyond what odocal recovers from."""


class NothingEstimableError(Error):
    """The recordings were read but no method could estimate anything; ``report`` holds the
    document with the warnings that say what was found and what each method needs."""


class FileIOError(Error, OSError):
    """A file could not be opened, read or written."""

    def __init__(self, message: str, **kw: Any) -> None:
        Error.__init__(self, message, **kw)

    def __str__(self) -> str:
        return self.message
