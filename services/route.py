"""Route node: repeats a taught route over Zenoh by giving the tracker each key image in turn
(issue 27; the in-process repeat is ``episervo_sim.route_repeat``).

At start it takes the camera's calibration (a query on ``camera/calibration``) and loads the
route folder with it (:func:`episervo.route.folder.load_route`): a route taught with another
calibration, a missing image, an unknown key are one line and exit status 2 -- nothing moves,
the tracker is never given a key. Then it gives the tracker key 0 on ``tracker/desired/set``
(an Image stamped with a stamp of its own, which the tracker's Matches and the controller's
states carry on as ``desired_stamp``) and follows ``controller/state``: only the states of the
key it gave count (those still in flight for the key before are passed over). At an
intermediate key it moves on once :func:`episervo.route.switch_due` holds on
``switch_frames`` consecutive states (at once on DONE); at the last key it gives nothing more
and the controller's own arrival test ends the run. A terminal phase other than DONE is the
route's outcome at that key, ``LOST at key k: PHASE: reason``, logged and published.

Its progress is on ``route/state`` (``episervo.RouteState``) at each change and twice a
second, and in its status. The key and its stamp are kept in ``--state FILE`` (written
atomically at each switch): a restarted node carries on from that key, giving the tracker
the same image with the same stamp, which changes nothing where it is still in use. A key
whose states do not come for ``--resend`` seconds (a tracker restarted, a first message
lost) is given again, the same way.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from episervo.control import Phase
from episervo.errors import ConfigError
from episervo.messages import CalibrationMsg, ControllerStateMsg, ImageMsg, RouteStateMsg
from episervo.route import SwitchPolicy
from episervo.route.folder import Route, load_route
from episervo.route.switching import SwitchHold, switch_distances
from episervo.runtime import Node, node_parser, run_node
from episervo.runtime.files import cannot_write, write_atomic

log = logging.getLogger("episervo")


@dataclass(frozen=True, kw_only=True)
class RouteOptions:
    """What a route node runs with (its entry function builds it from the command line).

    route: the route folder. state_path: where the key being servoed to is kept across
    restarts (None: nowhere). switch: when an intermediate key is left. resend_s: a key
    whose controller states have not come for this long is given again, s."""

    route: str
    state_path: str | None = None
    switch: SwitchPolicy = field(default_factory=SwitchPolicy)
    calibration_timeout_s: float = 30.0
    resend_s: float = 2.0


class Progress:
    """Where a repeat is on ``route`` (no I/O): the key being servoed to (``k``), the stamp
    it was given with (None: not given yet), the switches made, how it ended."""

    def __init__(self, route: Route, policy: SwitchPolicy):
        self.name, self.n, self.policy = route.name, len(route.keys), policy
        self.reach = switch_distances(np.array([k.pose_odom[:2] for k in route.keys]), policy)
        self.k, self.stamp = 0, None
        self.hold = SwitchHold(policy)
        self.switches: list[dict] = []
        self.lost: str | None = None
        self.done = False

    @property
    def finished(self) -> bool:
        return self.done or self.lost is not None

    @property
    def phase(self) -> str:
        if self.lost is not None:
            return "LOST"
        if self.done:
            return "ARRIVED"
        return "LAST_KEY" if self.k == self.n - 1 else "EN_ROUTE"

    def step(self, m: ControllerStateMsg) -> str | None:
        """One controller state: "switch" when the next key is due (``k`` has moved on and
        ``stamp`` is None: the caller gives it), "done" or "lost" when the route ends here,
        else None. A state of another desired image than the key's is passed over."""
        if self.finished or self.stamp is None or m.desired_stamp != self.stamp:
            return None
        phase = Phase(m.phase)
        if self.k < self.n - 1:
            st = SimpleNamespace(phase=phase, distance_estimate_m=m.distance_estimate)
            why = self.hold.update(st, float(self.reach[self.k]))
            if why:
                self.switches.append({"key": self.k, "seq": m.seq, "t": m.stamp, "reason": why})
                self.k, self.stamp = self.k + 1, None
                self.hold.reset()
                return "switch"
        if not phase.terminal:
            return None
        if phase is Phase.DONE:  # at the last key (an intermediate one switched above)
            self.done = True
            return "done"
        self.lost = f"LOST at key {self.k}: {m.phase}: {m.reason}"
        return "lost"

    def message(self) -> RouteStateMsg:
        return RouteStateMsg(
            stamp=time.time(),
            route=self.name,
            key=self.k,
            keys_total=self.n,
            phase=self.phase,
            desired_stamp=self.stamp if self.stamp is not None else 0.0,
            switches=len(self.switches),
            reason=self.switches[-1]["reason"] if self.switches else "",
            lost=self.lost,
        )

    def record(self) -> dict:
        """What the state file keeps (and the node's status shows)."""
        return {
            "route": self.name,
            "keys_total": self.n,
            "key": self.k,
            "desired_stamp": self.stamp,
            "phase": self.phase,
            "switches": self.switches,
            "lost": self.lost,
        }

    def resume(self, rec: dict) -> str | None:
        """Carry on from a state file's record; None when taken, else why it is not."""
        if rec.get("route") != self.name or rec.get("keys_total") != self.n:
            return f"of another route ({rec.get('route')!r}, {rec.get('keys_total')} keys)"
        k, stamp = rec.get("key"), rec.get("desired_stamp")
        if not isinstance(k, int) or not 0 <= k < self.n:
            return f"key {k!r} is not one of the route's"
        if stamp is not None and not isinstance(stamp, (int, float)):
            return f"desired_stamp {stamp!r} is not a number"
        self.k, self.stamp = k, None if stamp is None else float(stamp)
        self.switches = [s for s in rec.get("switches") or [] if isinstance(s, dict)]
        self.lost = rec.get("lost") if isinstance(rec.get("lost"), str) else None
        self.done = rec.get("phase") == "ARRIVED"
        return None


class RouteNode(Node):
    """Gives the tracker the route's keys in turn (the module docstring); ``options``, or its
    fields by name."""

    def __init__(self, opt, stop=None, options: RouteOptions | None = None, **fields):
        self.options = options or RouteOptions(**fields)
        super().__init__("route", opt, stop)
        self.lock = threading.Lock()
        self.route: Route | None = None
        self.progress: Progress | None = None
        self.given_at = self.heard_at = 0.0  # monotonic s: the key given, a state of it heard

    def setup(self) -> None:
        o = self.options
        cal = self.query_message(self.keys.calibration, CalibrationMsg, o.calibration_timeout_s)
        if cal is None:
            raise TimeoutError(
                f"no calibration on {self.keys.calibration} within {o.calibration_timeout_s:g} s"
            )
        self.route = load_route(o.route, cal.to_camera())  # another camera's: ConfigError
        self.progress = Progress(self.route, o.switch)
        resume_from(self.progress, o.state_path, self.counters)
        self.pub_desired = self.publisher(self.keys.desired_set, block=True)  # key images: no loss
        self.pub_state = self.publisher(self.keys.route_state)
        self.subscribe(self.keys.state, ControllerStateMsg, self.on_state)

    def run(self) -> int:
        self.wait_matched([self.pub_desired], 5.0)  # the tracker's subscription, bounded
        with self.lock:
            if not self.progress.finished:
                self.give()
        self.timer(0.5, self.tick, "watch")
        return super().run()

    def give(self) -> None:
        """Give the tracker the current key (under the lock); a new key gets a new stamp,
        kept in the state file before the image goes out."""
        p = self.progress
        if p.stamp is None:
            p.stamp = time.time()
            self.save()
            log.info("route: key %d/%d given", p.k, p.n - 1)
        self.pub_state.put(p.message())
        self.pub_desired.put(ImageMsg.from_array(self.route.images[p.k], p.stamp, -1))
        self.given_at = time.monotonic()
        self.counters.inc("keys_given")

    def on_state(self, m: ControllerStateMsg) -> None:
        with self.lock:
            p = self.progress
            if m.desired_stamp == p.stamp:
                self.heard_at = time.monotonic()
            what = p.step(m)
            if what == "switch":
                self.counters.inc("switches")
                log.info("route: at key %d: %s", p.k - 1, p.switches[-1]["reason"])
                self.give()
            elif what is not None:
                self.counters.inc("route_" + what)
                log.log(
                    logging.WARNING if p.lost else logging.INFO,
                    "route: %s",
                    p.lost or "arrived at the last key",
                )
                self.save()
                self.pub_state.put(p.message())

    def tick(self) -> None:
        """Twice a second: the progress again; a key not heard of for resend_s given again."""
        with self.lock:
            p, now = self.progress, time.monotonic()
            if not p.finished and now - max(self.given_at, self.heard_at) > self.options.resend_s:
                self.counters.inc("keys_resent")
                self.give()
            else:
                self.pub_state.put(p.message())

    def save(self) -> None:
        save_progress(self.progress, self.options.state_path, self.counters)

    def status(self) -> dict:
        with self.lock:
            return self.progress.record() if self.progress else {}


def resume_from(p: Progress, path: str | None, counters) -> None:
    """Carry ``p`` on from the state file at ``path`` if there is one of this route."""
    if not path or not Path(path).is_file():
        return
    try:
        rec = json.loads(Path(path).read_text())
        why = p.resume(rec) if isinstance(rec, dict) else "not a JSON object"
    except (OSError, ValueError) as exc:
        why = f"cannot be read: {exc}"
    if why:
        counters.warn("route", "state_ignored", "route: %s ignored: %s; from key 0", path, why)
        return
    counters.inc("resumed")
    log.info("route: resumed at key %d/%d from %s", p.k, p.n - 1, path)


def save_progress(p: Progress, path: str | None, counters) -> None:
    """Write ``p``'s record to ``path`` whole or not at all (a full disk: one line)."""
    if not path:
        return
    try:
        write_atomic(path, json.dumps(p.record(), indent=2) + "\n")
    except OSError as exc:
        counters.warn("route", "state_unwritten", "route: %s", cannot_write(path, exc))


def parser():
    p = node_parser("episervo-route", "Route node: repeats a taught route, key after key.")
    p.add_argument("--route", required=True, metavar="FOLDER", help="the route folder")
    p.add_argument(
        "--state",
        default=None,
        metavar="FILE",
        help="keep the key being servoed to here; a restart carries on from it",
    )
    p.add_argument(
        "--switch-frames",
        type=int,
        default=SwitchPolicy.switch_frames,
        metavar="N",
        help="an intermediate key is left after N states within reach (default %(default)s)",
    )
    p.add_argument(
        "--resend",
        type=float,
        default=2.0,
        metavar="S",
        help="give the key again when no controller state of it came for S s (default 2)",
    )
    return p


def options(a) -> RouteOptions:
    """The route node's options from its parsed command line."""
    try:
        switch = SwitchPolicy(switch_frames=a.switch_frames)
    except ValueError as exc:
        raise ConfigError(f"--switch-frames: {exc}") from None
    if not a.resend > 0:
        raise ConfigError(f"--resend must be > 0 s, got {a.resend}")
    return RouteOptions(route=a.route, state_path=a.state, switch=switch, resend_s=a.resend)


def entry(argv=None) -> int:
    return run_node(lambda a, opt, stop: RouteNode(opt, stop, options(a)), parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
