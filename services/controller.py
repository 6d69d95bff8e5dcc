"""Epipolar controller node: matched pairs + calibration -> velocity commands and state.

Never imports ``sim``. Pairs are sorted by track id before each step, so the result does not
depend on the tracker's order. With ``--dt`` the controller uses that fixed period
(lockstep); otherwise the difference of the frames' stamps (at most 1 s). When no pairs
arrive for ``--stale`` s -- or for three recent frame intervals, if frames come slower on a
loaded machine, at most 1 s -- it commands zero (10 Hz) until they come back. While the
base's odometry reports its e-stop latched, or a fault of its device (a ROS 2 robot's
odometry silent), the controller pauses: it answers each frame with a zero command and a
state whose reason says so, without stepping, and resumes where it was once the e-stop is
released or the fault clears. Each Matches says which desired image its pairs are against
(``desired_stamp``): a new one (a teach, the route node's next key) restarts the controller
on it, from its first phase (``desired_changes``); each state carries it on.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from episervo.control import ControllerConfig, EpipolarController, Twist
from episervo.messages import ControllerStateMsg, MatchesMsg, OdometryMsg, RouteStateMsg, TwistMsg
from episervo.route import SwitchPolicy
from episervo.route.switching import en_route_config
from episervo.runtime import AnswerCache, Stage, node_parser, run_node
from episervo.runtime.lockstep import IdlePace
from episervo.runtime.params import configured


class FrameClock:
    """The control period from the frames' stamps (at most 1 s; 1/30 s for the first frame or
    a stamp that went back), and when frames count as stale: after ``stale_s``, or three
    recent frame intervals when frames come slower (a loaded machine), at most 1 s."""

    def __init__(self, stale_s: float):
        self.stale_s = stale_s
        self.last_stamp: float | None = None
        self.last_wall = time.monotonic()
        self.intervals: deque[float] = deque(maxlen=30)

    def dt(self, stamp: float) -> float:
        dt = stamp - self.last_stamp if self.last_stamp is not None else 1 / 30
        dt = min(dt, 1.0) if dt > 0 else 1 / 30
        self.intervals.append(dt)
        return dt

    def seen(self, stamp: float) -> None:
        self.last_stamp, self.last_wall = stamp, time.monotonic()

    def stale(self) -> bool:
        after = self.stale_s
        if self.intervals:
            after = min(1.0, max(self.stale_s, 3.0 * statistics.median(self.intervals)))
        return time.monotonic() - self.last_wall > after


@dataclass(frozen=True, kw_only=True)
class ControllerOptions:
    """What a controller runs with (its entry function builds it from the command line).

    config: the controller's parameters (default: the default preset). dt_s: a fixed control
    period, s (lockstep; None: from the frames' stamps). stale_s: pairs older than this, s,
    and the controller commands zero (realtime)."""

    config: ControllerConfig = field(default_factory=ControllerConfig.default)
    dt_s: float | None = None
    stale_s: float = 0.3
    calibration_timeout_s: float = 30.0


class ControllerNode(Stage):
    """Pairs to commands and state (the module docstring); ``options``, or its fields by
    name."""

    def __init__(self, opt, stop=None, options: ControllerOptions | None = None, **fields):
        o = self.options = options or ControllerOptions(**fields)
        super().__init__("controller", opt, stop, calibration_timeout_s=o.calibration_timeout_s)
        self.lockstep = o.dt_s is not None
        # a retry answered as before, a frame from before a restart with the last command
        self.answers = AnswerCache(self.counters, retries=self.lockstep, reuse_last=self.lockstep)
        # its parameters, served and changed live (gains, limits) at the next frame
        self.declare_params(o.config, self._reconfigure)
        self.lock = threading.Lock()
        self.estop = False
        self.fault: str | None = None  # the base's device fault, from its odometry
        self.clock = FrameClock(o.stale_s)
        self.ctrl: EpipolarController | None = None
        self.desired_stamp: float | None = None  # of the Matches last stepped on
        self.route = self.key_route = None  # a route node's last state; the one of this key
        self.idle = IdlePace(o.dt_s) if self.lockstep else None

    def setup(self) -> None:
        self.pub_cmd = self.publisher(self.keys.cmd_vel)
        self.pub_state = self.publisher(self.keys.state)
        self.ctrl = EpipolarController(self.follow_calibration(), self.params)
        self.subscribe(self.keys.odom, OdometryMsg, self.on_odom)
        self.subscribe(self.keys.matches, MatchesMsg, self.on_matches)
        self.subscribe(self.keys.route_state, RouteStateMsg, lambda m: setattr(self, "route", m))
        if not self.lockstep:
            self.timer(0.1, self.check_stale, "stale")

    def _reconfigure(self, config: ControllerConfig) -> int | None:
        with self.lock:  # between frames: the next one runs with it
            self.ctrl.reconfigure(route_config(config, self.key_route, self.desired_stamp))
            return self.answers.newest if self.answers.newest >= 0 else None

    def stage_status(self) -> dict:
        st = self.ctrl.state if self.ctrl else None
        a = st.arrival if st else None
        return {
            "phase": st.phase.value if st else None,
            "reason": st.reason if st else "",
            "distance_m": float(a.distance_m) if a is not None else None,
        }

    def check_stale(self) -> None:
        if self.clock.stale():
            self.counters.inc("stale_zero_commands")
            self.pub_cmd.put(TwistMsg(time.time(), -1, 0.0, 0.0, 0.0))

    def on_odom(self, m: OdometryMsg) -> None:
        if m.estop != self.estop:
            what = "engaged: pausing" if m.estop else "released: resuming"
            self.warn_counted("estop_changes", "base e-stop %s", what)
        self.estop = m.estop
        if m.fault != self.fault:
            what = f"{m.fault}: pausing" if m.fault else "cleared: resuming"
            self.warn_counted("fault_changes", "base fault %s", what)
        self.fault = m.fault

    def on_matches(self, m: MatchesMsg) -> None:
        why = paused_why(self.estop, self.fault)
        if self.idle and (why or self.ctrl.state.phase.terminal):
            self.idle.wait(self.stop)  # lockstep with nothing to do: at the control period
        if why:
            with self.lock:
                self._seen(m)
                st = self.ctrl.state
            self.counters.inc("paused_frames")
            self._publish(m, Twist(), st, f"paused: {why}", None)
            return
        with self.lock:  # a lockstep retry is answered as before
            if not self.lockstep:
                self.times.age(m.stamp)
            self.answer(m.seq, m.stamp, lambda: self._step(m), lambda c, s: self._answer(m, c, s))

    def _step(self, m: MatchesMsg) -> Twist:
        """The command for a frame not seen before (pairs in track id order)."""
        self.desired_stamp = restart_on_new_desired(self, m.desired_stamp)
        dt = self.options.dt_s if self.lockstep else self.clock.dt(m.stamp)
        order = np.argsort(m.ids, kind="stable")
        desired, current, ids = m.desired_px[order], m.current_px[order], m.ids[order]
        return self.timed(self.ctrl.step, desired, current, dt, ids=ids)[0]

    def _answer(self, m: MatchesMsg, cmd: Twist, step: float | None) -> None:
        self._seen(m)
        st = self.ctrl.state
        self._publish(m, cmd, st, st.reason, step)
        if st.phase.terminal:
            self.counters.inc("terminal_" + st.phase.value)

    def _seen(self, m: MatchesMsg) -> None:
        self.clock.seen(m.stamp)
        self.answers.seen(m.seq)

    def _publish(self, m: MatchesMsg, cmd: Twist, st, reason: str, step: float | None) -> None:
        """Publish the command for frame ``m``, then the state (``step``: compute, ms)."""
        self.pub_cmd.put(TwistMsg(m.stamp, m.seq, cmd.vx, cmd.vy, cmd.omega))
        self.pub_state.put(state_msg(m, cmd, st, reason, step))


def paused_why(estop: bool, fault: str | None) -> str | None:
    """Why the controller pauses (the base's e-stop, or its device fault), or None."""
    if estop:
        return "base e-stop engaged"
    return f"base fault: {fault}" if fault else None


def restart_on_new_desired(node: ControllerNode, stamp: float | None) -> float | None:
    """A frame against the desired image stamped ``stamp``: if it is another than the last
    frame's, the controller restarts on it from its first phase (counted once it has
    stepped), with :func:`route_config`'s configuration. Returns the stamp to remember."""
    if stamp != node.desired_stamp:
        frames = node.ctrl.state.frames
        node.key_route = node.route
        node.ctrl.config = route_config(node.params, node.route, stamp)
        node.ctrl.reset()  # a new desired image (a teach, a route's next key): servo to it
        if frames > 0:
            node.counters.inc("desired_changes")
    return stamp


def route_config(config: ControllerConfig, route: RouteStateMsg | None, stamp: float | None):
    """The configuration towards the desired image stamped ``stamp``: ``config``, but on a
    route whose node gave that image (its state comes before the image) towards an
    intermediate key :func:`~episervo.route.switching.en_route_config` -- as the in-process
    repeat: ROTATE hands over sooner, and after a switch no ALIGN (the robot comes with the
    key before's heading; a key joined or recovered to, from any heading, keeps it). The
    last key, and anything else, has ``config`` as it is."""
    if route is None or route.desired_stamp != stamp or route.phase != "EN_ROUTE":
        return config
    return en_route_config(config, SwitchPolicy(), switched=route.switched)


def state_msg(m: MatchesMsg, cmd: Twist, st, reason: str, step: float | None):
    """The wire message of the controller's state ``st`` after frame ``m``."""
    return ControllerStateMsg.from_state(
        st,
        cmd,
        stamp=m.stamp,
        seq=m.seq,
        reason=reason,
        compute_ms=step,
        desired_stamp=m.desired_stamp,
    )


def parser():
    p = node_parser("episervo-controller", "Epipolar visual servoing controller.")
    p.add_argument(
        "--controller",
        choices=("default", "paper"),
        default="default",
        help="the preset; --param KEY=VALUE changes any of its parameters (docs/parameters.md)",
    )
    p.add_argument("--dt", type=float, default=None, help="fixed control period (lockstep), s")
    p.add_argument("--stale", type=float, default=0.3, help="pairs older than this: zero, s")
    return p


def options(a) -> ControllerOptions:
    """The controller's options from its parsed command line."""
    config = configured(ControllerConfig.preset(a.controller), a.param)
    return ControllerOptions(config=config, dt_s=a.dt, stale_s=a.stale)


def entry(argv=None) -> int:
    return run_node(lambda a, opt, stop: ControllerNode(opt, stop, options(a)), parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
