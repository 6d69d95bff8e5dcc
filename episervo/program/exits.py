"""Exit statuses of every entry point, and the handler that ends each one with one line.

Every entry point -- the ``episervo`` command, each ``python -m episervo_services.X`` node, the
launcher (``episervo launch``) -- runs its work in :func:`guarded`: a bad input, a full disk,
a closed pipe or a missing folder ends the program with one line on stderr,
``PROG: error: WHAT``, never a traceback. An exception nobody expected (a bug) prints
``PROG: error: internal error: ... (run with EPISERVO_DEBUG=1 for the traceback)``; with
``EPISERVO_DEBUG=1`` in the environment every exception goes through with its traceback.

Exit statuses (README, "Exit status"): 0 done; 1 the work did not succeed (not converged,
nothing answered, a recording that cannot be read, a file that cannot be written, a full
disk); 2 a usage error (a bad argument, a bad or unreadable input file or configuration);
3, 4, 5 the launcher's (docs/launch.md); 70 an internal error; 130 interrupted (Ctrl-C);
141 stdout closed early (``episervo info F | head``): quiet, as a Unix tool killed by SIGPIPE.
"""

from __future__ import annotations

import errno
import json
import os
import sys
import threading
import tomllib
from collections.abc import Callable

from ..errors import EpiservoError

EXIT_OK = 0
#: the work did not succeed (and a file could not be read or written, a disk is full)
EXIT_FAILED = 1
#: a usage error: bad arguments, or a bad input file or configuration
EXIT_USAGE = 2
#: an exception nobody expected: a bug (sysexits' EX_SOFTWARE)
EXIT_INTERNAL = 70
#: Ctrl-C (128 + SIGINT)
EXIT_INTERRUPTED = 130
#: stdout was closed before the output was written (128 + SIGPIPE), e.g. ``| head``
EXIT_BROKEN_PIPE = 141

#: set to 1 to get the traceback of any exception instead of its one line
DEBUG_ENV = "EPISERVO_DEBUG"

#: what to do about an OS error, by errno (strerror says what happened)
_ERRNO_HINTS = {
    errno.ENOSPC: "the disk is full: free some space, or write elsewhere",
    errno.EDQUOT: "the disk quota is used up: free some space, or write elsewhere",
    errno.EACCES: "check the file's owner and mode, or use another path",
    errno.EPERM: "check the file's owner and mode, or use another path",
    errno.EROFS: "write elsewhere",
    errno.EISDIR: "expected a file, got a folder",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
}


def debug() -> bool:
    """True when ``EPISERVO_DEBUG`` asks for tracebacks."""
    return os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")


def one_line(text: object, limit: int = 400) -> str:
    """``text`` on one line (whitespace runs collapsed), cut to ``limit`` characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def os_error_text(exc: OSError) -> str:
    """``PATH: what happened (what to do)`` for an OS error."""
    if exc.errno is None or exc.strerror is None:  # raised by hand, e.g. OSError("cannot ...")
        return one_line(exc) or type(exc).__name__
    what = exc.strerror
    hint = _ERRNO_HINTS.get(exc.errno)
    if hint:
        what += f" ({hint})"
    if exc.filename is None:
        return what
    where = str(exc.filename)
    if getattr(exc, "filename2", None) is not None:
        where += f" -> {exc.filename2}"
    return f"{where}: {what}"


#: layers above that know an error of their own register how to say it in one line: a
#: function of an exception giving an EpiservoError, or None for an exception not its own
#: (the runtime registers Zenoh's errors, episervo.runtime.zenoh_errors); this module stays
#: below them
EXPLAINERS: list[Callable[[BaseException], EpiservoError | None]] = []


def describe(exc: BaseException) -> tuple[str, int]:
    """The one line (without the program's name) and the exit status for ``exc``."""
    if isinstance(exc, EpiservoError):
        return one_line(exc), getattr(exc, "exit_status", EXIT_USAGE)
    if isinstance(exc, UnicodeDecodeError):
        return (
            f"the input is not UTF-8 text (a binary file?): {exc.reason} at byte {exc.start}",
            EXIT_USAGE,
        )
    if isinstance(exc, OSError):
        return os_error_text(exc), EXIT_FAILED
    for explain in EXPLAINERS:
        mapped = explain(exc)
        if mapped is not None:
            return one_line(mapped), getattr(mapped, "exit_status", EXIT_FAILED)
    if isinstance(exc, (json.JSONDecodeError, tomllib.TOMLDecodeError)):  # an ill-formed input
        return one_line(exc), EXIT_USAGE
    # any other ValueError is a bug's (a check of an input raises an EpiservoError: ConfigError,
    # InputError, ...): an internal error, not a usage error
    text = one_line(exc)
    return (
        f"internal error: {type(exc).__name__}{': ' + text if text else ''} "
        f"(run with {DEBUG_ENV}=1 for the traceback)",
        EXIT_INTERNAL,
    )


def say(prog: str, line: str) -> None:
    """``PROG: error: LINE`` on stderr (nothing if stderr itself is gone)."""
    try:
        sys.stderr.write(f"{prog}: error: {line}\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


def silence_stdout() -> None:
    """Point stdout at /dev/null: after a broken pipe, the interpreter's last flush at exit
    would otherwise fail again and print an 'Exception ignored' warning."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _thread_hook(prog: str):
    def hook(args: threading.ExceptHookArgs) -> None:
        if debug() or args.exc_value is None:
            threading.__excepthook__(args)
            return
        if isinstance(args.exc_value, BrokenPipeError):
            silence_stdout()
            return
        name = args.thread.name if args.thread is not None else "?"
        say(f"{prog} (thread {name})", describe(args.exc_value)[0])

    return hook


def guarded(prog: str, work: Callable[[], int]) -> int:
    """Run ``work()`` and return its exit status; any exception ends in one line on stderr
    and the exit status of :func:`describe` (the module docstring). Exceptions in other
    threads while ``work`` runs are reported in one line too. SystemExit goes through
    (argparse's own exits)."""
    previous, threading.excepthook = threading.excepthook, _thread_hook(prog)
    try:
        return work()
    except SystemExit:
        raise
    except KeyboardInterrupt:
        if debug():
            raise
        try:
            sys.stderr.write(f"\n{prog}: interrupted\n")
        except (OSError, ValueError):
            pass
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        if debug():
            raise
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except Exception as exc:
        if debug():
            raise
        line, status = describe(exc)
        say(prog, line)
        return status
    finally:
        threading.excepthook = previous
