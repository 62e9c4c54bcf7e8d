"""Typed errors of the motion core."""

from __future__ import annotations


class MotionFormatError(ValueError):
    """A motion-capture file (BVH, ASF, AMC) that cannot be read as written.

    Carries the file name and the 1-based line number of the offending text (``line`` is None
    when the problem is not tied to one line, e.g. a missing section), and formats them into the
    message as ``file:line: message`` so that a user can jump to the spot.
    """

    def __init__(self, message: str, file: str | None = None, line: int | None = None):
        self.file = file
        self.line = line
        self.reason = message
        where = file or "<text>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


class BodyMapError(ValueError):
    """A skeleton on which some canonical body points could not be found.

    ``missing`` lists the canonical point names that no joint matched.
    """

    def __init__(self, message: str, missing: list[str] | None = None):
        self.missing = list(missing or [])
        super().__init__(message)
