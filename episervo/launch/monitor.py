"""The launcher's own node: follows the controller's state for the progress line and the end
of the run (no ground truth: that is the judge's, in ``sim``)."""

from __future__ import annotations

import sys
import threading
import time

from ..control.types import TERMINAL_PHASE_NAMES
from ..messages import ControllerStateMsg, OdometryMsg, RouteStateMsg
from ..route.progress import RouteWatch
from ..runtime import Node, ZenohOptions, as_tool

#: the controller's terminal phases, by name (declared in episervo.control.types)
TERMINAL = TERMINAL_PHASE_NAMES


class MonitorNode(Node):
    """``state``: the newest ControllerState; ``terminal``: set at the first terminal phase
    (``final`` holds that state) -- on a route (a route node's ``route/state``), the first
    that ends it (:class:`~episervo.route.progress.RouteWatch`: a DONE at an intermediate
    key does not, nor a loss the route recovers from), or the route's own LOST."""

    def __init__(self, opt: ZenohOptions):
        super().__init__("launch", as_tool(opt), liveliness=False)
        self.state: ControllerStateMsg | None = None
        self.final: ControllerStateMsg | None = None
        self.terminal = threading.Event()
        self.t0 = time.monotonic()
        #: the base's e-stop as its odometry last said: None (no odometry yet) or the reason
        #: ("" when released)
        self.estop: str | None = None
        self.watch = RouteWatch()  # the route node's newest state, if there is one

    def setup(self) -> None:
        self.subscribe(self.keys.state, ControllerStateMsg, self._on_state)
        self.subscribe(self.keys.odom, OdometryMsg, self._on_odom)
        self.subscribe(self.keys.route_state, RouteStateMsg, self._on_route)

    def _on_route(self, m: RouteStateMsg) -> None:
        if self.watch.on_route(m) and not self.terminal.is_set():  # its own LOST
            self.final = self.state
            self.terminal.set()

    def _on_odom(self, m: OdometryMsg) -> None:
        self.estop = (m.estop_reason or "engaged") if m.estop else ""

    def _on_state(self, m: ControllerStateMsg) -> None:
        self.state = m
        ends = self.watch.ends_run(m.phase, m.desired_stamp, m.phase in TERMINAL)
        if ends and not self.terminal.is_set():
            self.final = m
            self.terminal.set()

    def progress(self) -> str:
        """One line: phase, distance estimate, xi, s, pairs, elapsed wall time."""
        m = self.state
        t = time.monotonic() - self.t0
        if self.estop:  # a latch from an earlier run outlives it: say so, and the way out
            return (
                f"E-STOP latched ({self.estop}): the base will not move; "
                f"`episervo estop release` to drive  {t:5.0f} s"
            )
        if m is None:
            return f"waiting for the controller's state ({t:.0f} s)"
        d = f"{m.distance_estimate:.3f} m" if m.distance_estimate is not None else "-"
        s = f"{m.s:.2f} px" if m.s == m.s else "-"
        r = self.watch.route
        at = f"key {r.key}/{r.keys_total - 1} " if r is not None else ""
        return (
            f"{at}{m.phase:<11} distance {d:>9}  xi {m.xi:9.3g}  s {s:>9}  pairs {m.n_pairs:4d}"
            f"  frame {m.seq:6d}  {t:5.0f} s"
        )


class ProgressLine:
    """A live status line on a terminal (rewritten in place at most ``hz`` times a second),
    or a plain line every ``every_s`` seconds when stderr is a file or pipe. A console that
    cannot be written (a detached launch's log on a full disk) loses its lines: the launch
    goes on."""

    def __init__(self, quiet: bool, hz: float = 2.0, every_s: float = 5.0):
        self.quiet, self.tty = quiet, sys.stderr.isatty()
        self.period = 1.0 / hz if self.tty else every_s
        self.last = 0.0
        self.shown = False

    def update(self, text: str) -> None:
        if self.quiet or time.monotonic() - self.last < self.period:
            return
        self.last = time.monotonic()
        if self.tty:
            self._write("\r\033[K[launch] " + text)
            self.shown = True
        else:
            self._write("[launch] " + text + "\n")

    def say(self, msg: str) -> None:
        """A message on its own line (the live line is redrawn after it)."""
        if self.quiet:
            return
        if self.shown:
            self._write("\r\033[K")
            self.shown = False
        self._write(f"[launch] {msg}\n")
        self.last = 0.0

    @staticmethod
    def _write(text: str) -> None:
        try:
            sys.stderr.write(text)
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
