"""Process entry points of nodes: argument parsing, logging, signals, exit status.

Argument parsing happens only here; a node class takes its typed config."""

from __future__ import annotations

import argparse
import os
import logging
import signal
import sys
import threading
from typing import Callable

from ..argtypes import join_pose_values
from ..program.exits import EXIT_USAGE  # noqa: F401 (episervo.runtime exports it)
from ..program.exits import EXIT_FAILED, describe, guarded
from ..program.parser import Parser
from ..errors import ConfigError, EpiservoError
from .node import Node
from .options import ZenohOptions, add_zenoh_args, zenoh_options

#: EXIT_USAGE (2), the exit status of a node that could not start (bad arguments or
#: configuration): the launcher aborts the launch at once on it instead of restarting
#: the exit status of a process that had to exit without its clean close
EXIT_STOP_TIMEOUT = 124


#: after SIGINT/SIGTERM, a process still running this long exits at once (a session whose
#: close hangs must not outlive its launcher); a second signal exits at once too
STOP_GRACE_S = 15.0


def _exit_hard(why: str) -> None:
    try:
        sys.stderr.write(f"{why}: exiting without a clean close\n")
        sys.stderr.flush()
    except (OSError, ValueError):  # a full disk or a closed log: exit all the same
        pass
    os._exit(EXIT_STOP_TIMEOUT)


def install_signal_handlers(stop: threading.Event, grace_s: float | None = STOP_GRACE_S) -> None:
    """SIGINT and SIGTERM set ``stop``; the node then leaves its ``with`` block, which
    undeclares everything and closes the session. Bounded: if the process is still there
    ``grace_s`` after the first signal, or gets a second one, it exits at once (status 124).
    grace_s None: no time limit (the launcher, which stops its children one by one).

    Call it from the main thread. The signals are taken by a watcher thread, through
    Python's wakeup fd: Linux hands a process's signal to any of its threads (Zenoh's, the
    BLAS pool's), and a Python handler only runs once the main thread runs Python code again,
    which a main thread blocked in a wait or in Zenoh may never do."""
    received: list[int] = []
    lock = threading.Lock()

    def on_signal(signum: int) -> None:
        with lock:
            received.append(signum)
            n = len(received)
        name = signal.Signals(signum).name
        if n > 1:
            _exit_hard(f"second signal ({name})")
        stop.set()
        if grace_s is not None:
            t = threading.Timer(grace_s, _exit_hard, (f"still running {grace_s:g} s after {name}",))
            t.daemon = True
            t.start()

    r, w = os.pipe()
    os.set_blocking(w, False)
    # the C-level handler writes each signal's number to w, in whichever thread it landed;
    # the Python handlers are no-ops (the watcher does the work, once per signal)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: None)

    def watch() -> None:
        while True:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            for b in data:
                if b in (signal.SIGINT, signal.SIGTERM):
                    on_signal(b)

    threading.Thread(target=watch, name="signals", daemon=True).start()


def node_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser with the Zenoh flags, --log-level, --cv-threads and --param."""
    p = Parser(prog=prog, description=description)
    add_zenoh_args(p)
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.add_argument(
        "--cv-threads",
        type=int,
        default=0,
        metavar="N",
        help="OpenCV worker threads (default 0: OpenCV's own, one per core); 1 when several "
        "image nodes share few cores, as in the pipelined lockstep simulation",
    )
    p.add_argument(
        "--param",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="a parameter of the node (repeatable; docs/parameters.md): what a launch file's "
        "[process.params] becomes",
    )
    return p


def set_cv_threads(n: int) -> None:
    """OpenCV's worker threads for this process (0: leave OpenCV's default)."""
    if n < 0:
        raise ConfigError(f"--cv-threads must be >= 0, got {n}")
    if n:
        import cv2

        cv2.setNumThreads(n)


def setup_logging(level: str) -> None:
    """Log lines to stderr (the node's log file in a launch). A line that cannot be written
    (a full disk) is dropped without a word: logging never raises, and never writes the
    standard library's "--- Logging error ---" traceback instead."""
    logging.raiseExceptions = False
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )


def run_node(
    make: Callable[[argparse.Namespace, ZenohOptions, threading.Event], Node],
    parser: argparse.ArgumentParser,
    argv=None,
    grace_s: float = STOP_GRACE_S,
) -> int:
    """Parse ``argv``, set up logging and signals, build the node with ``make(args, opt,
    stop)``, run it. While it is built: a bad configuration or argument (an EpiservoError
    such as ConfigError or InputError: what every check raises) exits with its status, 2
    (:data:`EXIT_USAGE`: the launcher aborts the launch rather than restart it), and one
    line naming what was wrong; an OSError (a device or file not there yet, a full disk)
    exits 1, which the launcher may restart; anything else -- a bare ValueError included: a
    bug's -- ends in one line with exit status 70 (:func:`episervo.program.exits.guarded`: no
    traceback unless EPISERVO_DEBUG=1). An error while running (an EpiservoError, OSError,
    TimeoutError or ValueError) is logged in one line and exits 1 (no router, a full disk)
    or the EpiservoError's status; anything else ends as above."""
    return guarded(parser.prog, lambda: _run_node(make, parser, argv, grace_s))


def _run_node(make, parser, argv, grace_s: float) -> int:
    args = parser.parse_args(join_pose_values(list(sys.argv[1:] if argv is None else argv)))
    setup_logging(args.log_level)
    stop = threading.Event()
    install_signal_handlers(stop, grace_s)
    try:
        set_cv_threads(getattr(args, "cv_threads", 0))
        node = make(args, zenoh_options(args), stop)
    except (EpiservoError, OSError) as exc:
        if isinstance(exc, BrokenPipeError):
            raise
        line, status = describe(exc)  # EpiservoError: its own (2 for a check); OSError: 1
        print(f"{parser.prog}: error: {line}", file=sys.stderr)
        return status
    try:
        with node:
            return node.run()
    except (EpiservoError, TimeoutError, ValueError, OSError) as exc:  # e.g. no calibration came
        if isinstance(exc, BrokenPipeError):
            raise
        logging.getLogger("episervo").error("%s: %s", parser.prog, describe(exc)[0])
        # a bad configuration (its Zenoh file, say) is a usage error: the launcher aborts
        return exc.exit_status if isinstance(exc, EpiservoError) else EXIT_FAILED
