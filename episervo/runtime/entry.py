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

from ..cli.args import join_pose_values
from ..errors import EpiservoError
from .node import Node
from .options import ZenohOptions, add_zenoh_args, zenoh_options

#: exit status of a node that could not start (bad arguments or configuration): the
#: launcher aborts the launch at once on it instead of restarting
EXIT_USAGE = 2
#: the exit status of a process that had to exit without its clean close
EXIT_STOP_TIMEOUT = 124


#: after SIGINT/SIGTERM, a process still running this long exits at once (a session whose
#: close hangs must not outlive its launcher); a second signal exits at once too
STOP_GRACE_S = 15.0


def _exit_hard(why: str) -> None:
    sys.stderr.write(f"{why}: exiting without a clean close\n")
    sys.stderr.flush()
    os._exit(EXIT_STOP_TIMEOUT)


def install_signal_handlers(stop: threading.Event, grace_s: float | None = STOP_GRACE_S) -> None:
    """SIGINT and SIGTERM set ``stop``; the node then leaves its ``with`` block, which
    undeclares everything and closes the session. Bounded: if the process is still there
    ``grace_s`` after the first signal, or gets a second one, it exits at once (status 124).
    grace_s None: no time limit (the launcher, which stops its children one by one)."""
    received: list[int] = []

    def handler(signum, frame):
        received.append(signum)
        name = signal.Signals(signum).name
        if len(received) > 1:
            _exit_hard(f"second signal ({name})")
        stop.set()
        if grace_s is not None:
            t = threading.Timer(grace_s, _exit_hard, (f"still running {grace_s:g} s after {name}",))
            t.daemon = True
            t.start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def node_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser with the Zenoh flags and --log-level."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    add_zenoh_args(p)
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    return p


def setup_logging(level: str) -> None:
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
    stop)``, run it. A configuration error (EpiservoError, ValueError from a check) exits
    with :data:`EXIT_USAGE` and one line naming what was wrong."""
    args = parser.parse_args(join_pose_values(list(sys.argv[1:] if argv is None else argv)))
    setup_logging(args.log_level)
    stop = threading.Event()
    install_signal_handlers(stop, grace_s)
    try:
        node = make(args, zenoh_options(args), stop)
    except (EpiservoError, ValueError, OSError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        with node:
            return node.run()
    except (EpiservoError, TimeoutError) as exc:  # e.g. no calibration came
        logging.getLogger("episervo").error("%s: %s", parser.prog, exc)
        return 1
