"""The base's e-stop latch on disk, fail safe.

The latch is kept in its own small file (a :class:`~episervo.drivers.state.RecordFile`:
allocated once, rewritten in place and synced at every change), by default
``$XDG_STATE_HOME/episervo/latch/<robot>.latch`` (``~/.local/state/...``): outside any run
folder, so a recording that fills the run's disk cannot take it, and it outlives launches
(the latch belongs to the robot; an operator releases it). The rules:

- a base comes up latched when the file says latched, when the file cannot be read as a
  latch (damaged, or empty) and when it cannot be made (no room, no right): released only
  when the file says released, or when there is none yet (the robot's first start: it is
  made then, whole or not at all, saying released);
- a change that cannot be saved leaves the base latched: a release that cannot be saved is
  refused; an engage holds in memory all the same. The reason says so
  (``e-stop state cannot be saved: No space left on device``), in the base's status and
  odometry.
"""

from __future__ import annotations

import os
from pathlib import Path

from .state import RecordFile

#: the reason's first words when a latch change cannot be saved
CANNOT_SAVE = "e-stop state cannot be saved"
#: the reason's first words when the latch file holds something unreadable
UNREADABLE = "e-stop state unreadable"
#: a reason longer than this is cut (the record has a fixed size)
MAX_REASON = 1000


def user_state_home() -> Path:
    """``$XDG_STATE_HOME``, default ``~/.local/state``."""
    return Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")


def default_latch_path(robot: str) -> Path:
    """Where robot ``robot`` keeps its latch unless told otherwise (``--latch``)."""
    return user_state_home() / "episervo" / "latch" / f"{robot}.latch"


def latch_option(arg: str | None, robot: str) -> str | None:
    """The latch file a ``--latch`` option names: None (not given) the robot's default one,
    ``none`` no file (the latch in memory only), else that file."""
    if arg is None:
        return str(default_latch_path(robot))
    return None if arg == "none" else arg


def _why(exc: BaseException) -> str:
    return (exc.strerror if isinstance(exc, OSError) and exc.strerror else None) or str(exc)


class Latch:
    """The latch file of one base. :meth:`restore` once at start, :meth:`save` at every
    change; ``error`` is the last save's failure (None once one succeeds)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.file: RecordFile | None = None
        self.error: str | None = None

    def _open(self) -> RecordFile:
        if self.file is None:
            self.file = RecordFile(self.path, {"estop": False, "reason": ""})
        return self.file

    def restore(self) -> tuple[bool, str]:
        """(engaged, reason) at start, by the rules in the module docstring."""
        try:
            rec = self._open().read()
        except OSError as exc:
            self.error = f"{CANNOT_SAVE}: {_why(exc)}"
            return True, f"{self.error} ({self.path})"
        except ValueError as exc:
            return True, f"{UNREADABLE} ({self.path}: {exc})"
        if rec is None:
            return True, f"{UNREADABLE} ({self.path}: empty)"
        engaged, reason = rec.get("estop"), rec.get("reason", "")
        if not isinstance(engaged, bool) or not isinstance(reason, str):
            return True, f"{UNREADABLE} ({self.path}: no estop flag)"
        return engaged, reason

    def save(self, engaged: bool, reason: str) -> str | None:
        """Write the latch, synced; None when saved, else the reason it was not."""
        try:
            self._open().write({"estop": engaged, "reason": reason[:MAX_REASON]}, sync=True)
        except (OSError, ValueError) as exc:
            self.error = f"{CANNOT_SAVE}: {_why(exc)}"
            return self.error
        self.error = None
        return None

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None
