"""The files a run leaves (metrics, summary, counters, pids, launch records): each written
whole or not at all, and, on a full disk, one line saying which one could not be."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Callable


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it, renamed over it: a
    reader sees the old file or the new one, never an empty or half one. Raises OSError as
    the disk says, after removing the temporary file (the old file, if any, is kept)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def _stderr(line: str) -> None:
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):  # stderr on the same full disk: nothing more to do
        pass


def cannot_write(path: str | Path, exc: OSError) -> str:
    """The one line for a file that could not be written."""
    return f"could not write {path}: {exc.strerror or exc}"


def save_json(
    path: str | Path,
    obj: Any,
    say: Callable[[str], None] = _stderr,
    indent: int | None = 2,
) -> bool:
    """``obj`` as JSON in ``path`` (:func:`write_atomic`); True when written. When the disk
    refuses (no space, no folder, no right), ``say`` gets one line, ``could not write PATH:
    No space left on device``, and False comes back: the caller goes on."""
    text = json.dumps(obj, indent=indent, default=float) + "\n"
    try:
        write_atomic(path, text)
    except OSError as exc:
        say(cannot_write(path, exc))
        return False
    return True
