"""The error of a recording that cannot be opened, read or written."""

from __future__ import annotations

from ..errors import EpiservoError


class RecordingError(EpiservoError):
    """A recording cannot be opened or read; ``path`` names it."""

    exit_status = 1  # documented: an unreadable recording exits 1 (docs/recording.md)

    def __init__(self, message: str, path: str | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)
