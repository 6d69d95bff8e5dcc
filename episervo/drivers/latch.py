"""The base's e-stop latch on disk, fail safe, and the e-stop that keeps it.

The latch is kept in its own small file (a :class:`~episervo.drivers.state.RecordFile`:
allocated once, rewritten in place and synced at every change), by default
``<state folder>/latch/<robot>.latch``, this checkout's state folder
(:func:`episervo.runtime.runs.state_root`: ``$XDG_STATE_HOME/episervo/<checkout>/``,
``~/.local/state/...``): outside any run folder, so a recording that fills the run's disk
cannot take it, and it outlives launches (the latch belongs to the robot; an operator
releases it). One base at a time holds it (an exclusive ``flock`` for the base's lifetime):
a second base of the same robot in the same checkout refuses to start. The rules:

- a base comes up latched when the file says latched, when the file cannot be read as a
  latch (damaged, or empty) and when it cannot be made (no room, no right): released only
  when the file says released, or when there is none yet (the robot's first start: it is
  made then, whole or not at all, saying released);
- a file made later (by a save, when it could not be made at start) is made holding the
  record being saved, never "released" first;
- the reason is cut, by its encoded size, so that the record always fits: ``estop`` is
  always written, whatever the reason;
- a change that cannot be saved leaves the base latched: a release that cannot be saved is
  refused (and the latched record is written back in place at once, so the page cache
  never keeps "released"); an engage holds in memory all the same. The reason says so
  (``e-stop state cannot be saved: No space left on device``), in the base's status and
  odometry.

:class:`Estop` applies these to a base's :class:`~episervo.drivers.safety.BaseSafety`
without making its control loop wait for the disk.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Callable

from ..errors import ConfigError
from ..runtime.runs import state_root
from .safety import BaseSafety
from .state import RECORD_BYTES, RecordFile, fits, lock_holder

#: the reason's first words when a latch change cannot be saved
CANNOT_SAVE = "e-stop state cannot be saved"
#: the reason's first words when the latch file holds something unreadable
UNREADABLE = "e-stop state unreadable"
#: the ``--latch`` value that keeps the latch in memory only
NO_LATCH = "none"


def default_latch_path(robot: str, endpoint: str | None = None) -> Path:
    """Where robot ``robot`` keeps its latch unless told otherwise (``--latch``): in this
    checkout's state folder, named for the robot on its router. A robot is its name on a
    router: a real robot's router keeps its endpoint from one launch to the next, and so its
    latch; two simulations named ``sim`` on two routers (each launch takes a free port) are
    two robots with two latches. endpoint: the router the base connects to (None: a base
    given only a Zenoh config, named for the robot alone)."""
    if not endpoint:
        return state_root() / "latch" / f"{robot}.latch"
    where = "".join(c if c.isalnum() or c in ".-" else "-" for c in endpoint.split("/", 1)[-1])
    return state_root() / "latch" / f"{robot}@{where}.latch"


def latch_option(arg: str | Path | None, robot: str, endpoint: str | None = None) -> Path | None:
    """The latch file a ``--latch`` option (or ``BaseNode(latch_path=...)``) names: None
    (not given) the robot's default one on ``endpoint``, ``none`` no file (the latch in
    memory only), else that file."""
    if arg is None:
        return default_latch_path(robot, endpoint)
    return None if str(arg) == NO_LATCH else Path(arg)


def latch_record(engaged: bool, reason: str) -> dict:
    """The record saved: the reason cut (by its encoded size: JSON escapes of non-ASCII and
    control characters included) to the longest start that fits a record file."""
    reason = reason[:RECORD_BYTES]  # a character is at least one byte
    if fits({"estop": engaged, "reason": reason}):
        return {"estop": engaged, "reason": reason}
    lo, hi = 0, len(reason)  # reason[:lo] fits, reason[:hi] does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fits({"estop": engaged, "reason": reason[:mid]}) else (lo, mid)
    return {"estop": engaged, "reason": reason[:lo]}


def _why(exc: BaseException) -> str:
    return (exc.strerror if isinstance(exc, OSError) and exc.strerror else None) or str(exc)


class Latch:
    """The latch file of one base. :meth:`restore` once at start, :meth:`save` at every
    change; ``error`` is the last save's failure (None once one succeeds); ``saved`` the
    (engaged, reason) the file holds as far as this base knows (None: unknown, after a
    failed save or an unreadable file)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.file: RecordFile | None = None
        self.error: str | None = None
        self.saved: tuple[bool, str] | None = None

    def _open(self, initial: dict) -> RecordFile:
        """The file, open and locked (made holding ``initial`` if there is none). ConfigError
        when another base holds it."""
        if self.file is None:
            try:
                self.file = RecordFile(self.path, initial, exclusive=True)
            except BlockingIOError:
                pid = lock_holder(self.path)
                raise ConfigError(
                    f"the e-stop latch {self.path} is held by another base of this robot"
                    f"{f' (pid {pid})' if pid else ''}; stop that one first, or give "
                    "--robot NAME (or --latch FILE)"
                ) from None
        return self.file

    def restore(self) -> tuple[bool, str]:
        """(engaged, reason) at start, by the rules in the module docstring. ConfigError
        when another base holds the file."""
        try:
            rec = self._open(latch_record(False, "")).read()
        except ConfigError:  # held by another base (a ValueError too: not "unreadable")
            raise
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
        self.saved = (engaged, reason)
        return engaged, reason

    def holds(self, engaged: bool, reason: str) -> bool:
        """The file already holds this (saving it again would change nothing)."""
        rec = latch_record(engaged, reason)
        return self.saved == (rec["estop"], rec["reason"])

    def save(self, engaged: bool, reason: str, held: str | None = None) -> str | None:
        """Write the latch, synced; None when saved, else the reason it was not. A release
        (``engaged`` False) that fails is undone in place at once: the latched record
        (reason ``held``; default the one saved before) written back over it, same block."""
        rec = latch_record(engaged, reason)
        before, self.saved = self.saved, None
        try:
            fresh = self.file is None
            f = self._open(rec)
            if not (fresh and f.created):  # made just now holding rec, synced
                f.write(rec, sync=True)
        except (OSError, ValueError, ConfigError) as exc:
            self.error = f"{CANNOT_SAVE}: {_why(exc)}"
            if not engaged:
                self._relatch(held if held is not None else self._held(before))
            return self.error
        self.error = None
        self.saved = (rec["estop"], rec["reason"])
        return None

    def _held(self, before: tuple[bool, str] | None) -> str:
        return before[1] if before is not None and before[0] else str(self.error)

    def _relatch(self, reason: str) -> None:
        """After a release that failed: "released" may sit in the page cache (a failed
        fdatasync leaves it there, marked clean): write the latched record over it."""
        if self.file is None or self.file.fd is None:
            return  # never opened: nothing of it was written
        try:
            self.file.write(latch_record(True, reason), sync=False)
            os.fdatasync(self.file.fd)
        except (OSError, ValueError):
            pass  # the write is in the cache (or the disk refuses all): nothing more to do

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None


class Estop:
    """The e-stop of one base: ``guard``'s latch (changed under ``lock``, the lock the
    control loop takes for ``guard.output()``) and its file ``latch`` (None: in memory
    only). Saves are serialised under a lock of their own, never under ``lock``, so a slow
    disk never stalls the loop: an engage is in force at once and saved after; a release is
    saved first and in force only once saved (an engage meanwhile wins). A repeat that
    changes nothing (``episervo estop`` resends every 0.1 s) saves nothing. ``warn(counter,
    fmt, *args)`` counts and logs a save that failed."""

    def __init__(
        self,
        guard: BaseSafety,
        lock,
        latch: Latch | None,
        warn: Callable[..., None],
    ):
        self.guard, self.lock, self.latch, self.warn = guard, lock, latch, warn
        self.save_lock = threading.Lock()
        self.cause = ""  # the reason of the engage in force (the guard's may add why not saved)
        self._engages = 0  # engages so far: a release saved meanwhile does not undo one

    def latched_at_start(self, reason: str) -> None:
        """Latch without saving (what the file said, or why it could not say)."""
        with self.lock:
            self.guard.engage_estop(reason)
            self.cause = self.guard.estop_reason

    def set(self, engage: bool, reason: str = "") -> str | None:
        """Engage (with ``reason``) or release; None when in force, else why a release was
        refused (the base stays latched)."""
        if engage:
            self.engage(reason)
            return None
        return self.release()

    def engage(self, reason: str = "") -> None:
        """Latch at once; then save (an engage that cannot be saved holds all the same, its
        reason extended by why)."""
        g = self.guard
        with self.lock:
            self._engages += 1
            if not (g.estopped and self.cause == (reason or "engaged")):
                g.engage_estop(reason)
                self.cause = g.estop_reason
        if self.latch is None:
            return
        with self.save_lock:
            with self.lock:
                if not g.estopped:
                    return  # released since (and saved so)
                cause = self.cause
            if self.latch.holds(True, cause):
                return
            err = self.latch.save(True, cause)
            with self.lock:
                if g.estopped and self.cause == cause:
                    g.estop_reason = cause if err is None else f"{cause}; {err}"
        if err is not None:
            self.warn("latch_write_errors", "%s (%s)", err, self.latch.path)

    def release(self) -> str | None:
        """Save "released", then release; None when released, else why not (the latch
        holds: the reason says so)."""
        g = self.guard
        with self.save_lock:
            with self.lock:
                if not g.estopped:
                    return None  # nothing to change
                engages, cause = self._engages, self.cause
            err = None if self.latch is None else self.latch.save(False, "", held=cause)
            with self.lock:
                if err is not None:
                    g.estop_reason = err
                elif self._engages != engages:
                    return f"engaged again meanwhile: {g.estop_reason}"
                else:
                    g.release_estop()
                    self.cause = ""
                    return None
        assert self.latch is not None
        self.warn("latch_write_errors", "%s (%s)", err, self.latch.path)
        return err

    def close(self) -> None:
        """Close the file (and give up its lock); a save waiting or running ends first."""
        if self.latch is not None:
            with self.save_lock:
                self.latch.close()
