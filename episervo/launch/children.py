"""Child processes of a launch: start, watch, restart by policy, stop."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..runtime import EXIT_USAGE
from .spec import ProcessSpec, Restart

#: log lines that mean the program cannot run at all: restarting would not help
FATAL_MARKS = (
    "ModuleNotFoundError",
    "ImportError",
    "SyntaxError",
    "No module named",
    "error: unrecognized arguments",
    "error: argument",
    "can't open file",
)


#: run before the program, in its own process: ask Linux for SIGTERM when the launcher dies
#: (prctl PR_SET_PDEATHSIG, kept across exec), give up if it already has, then exec the
#: program. The child runs no Python code of the launcher's between fork and exec (a
#: preexec_fn can deadlock a child of a process with threads, e.g. in a library's cleanup).
DIE_WITH_PARENT = (
    "import ctypes, os, signal, sys\n"
    "try:\n"
    "    ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)\n"
    "except (OSError, AttributeError):\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit('launcher gone before start')\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def with_parent_guard(argv: list[str]) -> list[str]:
    """``argv`` started through :data:`DIE_WITH_PARENT` (Linux; elsewhere as it is)."""
    if not sys.platform.startswith("linux"):
        return argv
    exe = shutil.which(argv[0]) or argv[0]
    return [sys.executable, "-S", "-c", DIE_WITH_PARENT, str(os.getpid()), exe, *argv[1:]]


class Child:
    """One process of the launch file and its history (starts, exits at start)."""

    def __init__(self, spec: ProcessSpec, argv: list[str], run: Path, env: dict):
        self.spec, self.argv, self.run, self.env = spec, argv, run, env
        self.log_path = run / f"{spec.name}.log"
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.start_failures = 0
        self.started = 0.0
        self.restart_due: float | None = None
        self.reported = False
        self.exit_seen = False
        self.exited_at = 0.0

    @property
    def name(self) -> str:
        return self.spec.name

    def start(self) -> None:
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                with_parent_guard(self.argv),
                stdout=log,
                stderr=subprocess.STDOUT,
                env=self.env,
                start_new_session=True,
            )
        self.started = time.monotonic()
        self.reported = self.exit_seen = False

    def poll(self) -> int | None:
        """The exit status once the process has exited (``exited_at`` then says when)."""
        if self.proc is None:
            return None
        code = self.proc.poll()
        if code is not None and not self.exited_at > self.started:
            self.exited_at = time.monotonic()
        return code

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wants_restart(self, code: int) -> bool:
        pol = self.spec.restart
        return (
            pol == Restart.ALWAYS or (pol == Restart.ON_FAILURE and code != 0)
        ) and self.restarts < self.spec.max_restarts

    def fatal(self, code: int) -> str | None:
        """Why this exit means the program cannot run (a usage error, an import error), or
        None."""
        if code == EXIT_USAGE:
            return f"exit status {EXIT_USAGE} (bad arguments or configuration)"
        tail = self.tail(40)
        for mark in FATAL_MARKS:
            if any(mark in ln for ln in tail):
                return mark
        return None

    def tail(self, n: int = 15) -> list[str]:
        try:
            return self.log_path.read_text(errors="replace").splitlines()[-n:]
        except OSError:
            return []

    def stop(self, timeout: float = 5.0) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(2)
