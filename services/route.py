"""Route node: repeats a taught route over Zenoh by giving the tracker each key image in turn
(issue 27; the in-process repeat is ``episervo_sim.route_repeat``).

At start it takes the camera's calibration (a query on ``camera/calibration``) and loads the
route folder with it (:func:`episervo.route.folder.load_route`): a route taught with another
calibration, a missing image, an unknown key are one line and exit status 2 -- nothing moves,
the tracker is never given a key. Then it gives the tracker its first key (key 0, or the one
it joined at, below) on ``tracker/desired/set``
(an Image stamped with a stamp of its own, which the tracker's Matches and the controller's
states carry on as ``desired_stamp``) and follows ``controller/state``: only the states of the
key it gave count (those still in flight for the key before are passed over). At an
intermediate key it moves on once :func:`episervo.route.switch_due` holds on
``switch_frames`` consecutive states (at once on DONE); at the last key it gives nothing more
and the controller's own arrival test ends the run. A terminal phase other than DONE is the
route's outcome at that key, ``LOST at key k: PHASE: reason``, logged and published -- unless
recoveries are left: then the robot stands (the controller has stopped) and the node ranks
the keys near the lost one against the newest camera image (:mod:`episervo.route.ranking`)
until one shares ``min_rank_pairs`` pairs with the view, and servoes on from it; after
``recover_frames`` images with none in view the route ends LOST. At the start it ranks every
key the same way and joins the route at the best (``--join first``: key 0).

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

import numpy as np

from episervo.argtypes import int_at_least, positive_arg
from episervo.messages import CalibrationMsg, ControllerStateMsg, ImageMsg
from episervo.route import SwitchPolicy
from episervo.route import ranking
from episervo.route.folder import Route, load_route
from episervo.route.progress import Progress
from episervo.route.ranking import KeyRanker
from episervo.runtime import Node, node_parser, run_node
from episervo.runtime.files import cannot_write, write_atomic


log = logging.getLogger("episervo")


@dataclass(frozen=True, kw_only=True)
class RouteOptions:
    """What a route node runs with (its entry function builds it from the command line).

    route: the route folder. state_path: where the key being servoed to is kept across
    restarts (None: nowhere). switch: when an intermediate key is left. resend_s: a key
    whose controller states have not come for this long is given again, s. join: "best"
    (rank the keys against the first camera image and start at the best) or "first".
    min_rank_pairs: a key joined or recovered to shares this many pairs with the view.
    max_recoveries: losses recovered from before one ends the route. recover_frames: camera
    images a loss may stand and look for a key before it ends the route."""

    route: str
    state_path: str | None = None
    switch: SwitchPolicy = field(default_factory=SwitchPolicy)
    calibration_timeout_s: float = 30.0
    resend_s: float = 2.0
    join: str = "best"
    min_rank_pairs: int = 40
    max_recoveries: int = 3
    recover_frames: int = 600


class RouteNode(Node):
    """Gives the tracker the route's keys in turn (the module docstring); ``options``, or its
    fields by name."""

    def __init__(self, opt, stop=None, options: RouteOptions | None = None, **fields):
        self.options = options or RouteOptions(**fields)
        super().__init__("route", opt, stop)
        self.lock = threading.Condition()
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
        self.progress = Progress(self.route, o.switch, o.max_recoveries)
        resumed = resume_from(self.progress, o.state_path, self.counters)
        self.progress.joining = o.join == "best" and not resumed and self.progress.n > 1
        self.ranker = KeyRanker(self.route.camera, self.route.images)
        self.views = Views(self)
        self.notify_on_stop(self.lock)
        self.pub_desired = self.publisher(self.keys.desired_set, block=True)  # key images: no loss
        self.pub_state = self.publisher(self.keys.route_state)
        self.subscribe(self.keys.state, ControllerStateMsg, self.on_state)

    def run(self) -> int:
        self.wait_matched([self.pub_desired], 5.0)  # the tracker's subscription, bounded
        p = self.progress
        with self.lock:
            if not (p.finished or p.joining or p.recovering):
                self.give()
        self.timer(0.5, self.tick, "watch")
        while not self.stop.is_set():  # ranking the keys: at the start, after each loss
            if p.joining or p.recovering:
                find_key(self, None if p.joining else p.k)
            with self.lock:
                self.lock.wait_for(lambda: p.recovering is not None or self.stop.is_set())
        return 0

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
            if m.desired_stamp == self.progress.stamp:
                self.heard_at = time.monotonic()
            what = self.progress.step(m)
            if what is not None:
                after_step(self, what)

    def tick(self) -> None:
        """Twice a second: the progress again; a key not heard of for resend_s given again
        (not while the keys are being ranked: none is given then)."""
        with self.lock:
            p, now = self.progress, time.monotonic()
            idle = p.finished or p.joining or p.recovering
            if not idle and now - max(self.given_at, self.heard_at) > self.options.resend_s:
                self.counters.inc("keys_resent")
                self.give()
            else:
                self.pub_state.put(p.message())

    def save(self) -> None:
        save_progress(self.progress, self.options.state_path, self.counters)

    def status(self) -> dict:
        with self.lock:
            return self.progress.record() if self.progress else {}


def after_step(node: RouteNode, what: str) -> None:
    """Under the node's lock: what a controller state made of the route (Progress.step's
    "switch", "recover", "done" or "lost"), logged, counted, published and kept."""
    p = node.progress
    if what == "switch":
        node.counters.inc("switches")
        log.info("route: at key %d: %s", p.k - 1, p.switches[-1]["reason"])
        node.give()
        return
    if what == "recover":
        node.counters.inc("losses")
        log.warning(
            "route: key %d lost (%s): standing, looking for the route (%d recoveries left)",
            p.k,
            p.recovering,
            p.recoveries_left,
        )
        node.lock.notify_all()  # the main thread ranks the keys near it
    else:
        node.counters.inc("route_" + what)
        log.log(logging.WARNING if p.lost else logging.INFO, "route: %s", p.lost or "arrived")
    node.save()
    node.pub_state.put(p.message())


def found(node: RouteNode, k: int, pairs: int, why: str) -> None:
    """Under the node's lock: servo on from key k, found by ranking."""
    joining = node.progress.joining
    node.progress.found(k, pairs)
    node.counters.inc("joins" if joining else "recoveries")
    what = "joined the route" if joining else "recovered"
    log.info("route: %s at key %d/%d: %s", what, k, node.progress.n - 1, why)
    node.give()


def lost_view(node: RouteNode, why: str) -> None:
    """Under the node's lock: no key came in view after a loss; the route ends LOST."""
    node.progress.give_up(why)
    after_step(node, "lost")


class Views:
    """The camera's newest image while the keys are ranked (:meth:`watch` to
    :meth:`unwatch`: the rest of the time the node takes none), kept as it came (400 KB;
    decoded only when asked for) and counted: ``count`` images so far."""

    def __init__(self, node: Node):
        self.node = node
        self.cond = threading.Condition()
        node.notify_on_stop(self.cond)
        self.raw: bytes | None = None
        self.count = 0
        self.counter = node.malformed_counter(node.keys.image)
        self.sub = None

    def watch(self) -> None:
        if self.sub is None:
            self.sub = self.node.subscribe_bytes(self.node.keys.image, self._on_image)

    def unwatch(self) -> None:
        if self.sub is not None:
            self.node.unsubscribe(self.sub)
            self.sub = None
        with self.cond:
            self.raw = None  # an image from before is not the view the next ranking wants

    def _on_image(self, _key: str, payload: bytes, _t_ns: int) -> None:
        with self.cond:
            self.raw, self.count = payload, self.count + 1
            self.cond.notify_all()

    def newer(self, than: int, timeout_s: float) -> tuple[np.ndarray, int] | None:
        """The newest image after the ``than``-th (its array and count), waiting up to
        ``timeout_s`` for one; None on a stop or when none came. A malformed one is counted
        and waited past."""
        deadline = time.monotonic() + timeout_s
        node = self.node
        while True:
            with self.cond:
                left = deadline - time.monotonic()
                came = self.cond.wait_for(lambda: self.count > than or node.stop.is_set(), left)
                if not came or node.stop.is_set() or self.raw is None:
                    return None
                raw, n = self.raw, self.count
            msg = node.decode(raw, node.keys.image, ImageMsg, self.counter, ImageMsg.MAX_BYTES)
            if msg is not None:
                return msg.to_array(), n
            than = n


def find_key(node, around: int | None) -> None:
    """Rank ``node``'s route keys (all, or those near key ``around`` after a loss) on each
    newest camera image until one shares ``min_rank_pairs`` with the view: the node's
    progress then goes on from that key, which it gives the tracker. Joining, the first
    image decides: no key in view starts at key 0, as taught. Recovering, after
    ``recover_frames`` camera images with none in view the route ends LOST."""
    node.views.watch()
    try:
        _rank_until_found(node, around)
    finally:
        node.views.unwatch()


def _rank_until_found(node, around: int | None) -> None:
    o, p = node.options, node.progress
    keys = ranking.window(p.n, around)
    seen, first = node.views.count, None
    while not node.stop.is_set():
        got = node.views.newer(seen, o.calibration_timeout_s)
        if got is None:
            if node.stop.is_set():
                return
            with node.lock:
                why = f"no camera image on {node.keys.image} for {o.calibration_timeout_s:g} s"
                lost_view(node, why) if around is not None else found(node, 0, 0, why)
            return
        img, seen = got
        first = seen if first is None else first
        pairs, resid = node.ranker.scores(img, keys)
        best = ranking.pick(pairs, resid, o.min_rank_pairs)
        with node.lock:
            if pairs[best] >= o.min_rank_pairs:
                found(node, best, int(pairs[best]), f"{pairs[best]} pairs with the view")
                return
            if around is None:  # no key in view at the start: from the first, as taught
                found(node, 0, int(pairs[0]), f"no key shares {o.min_rank_pairs} pairs")
                return
            if seen - first >= o.recover_frames:
                lost_view(node, f"no key in view for {seen - first} camera images")
                return


def resume_from(p: Progress, path: str | None, counters) -> bool:
    """Carry ``p`` on from the state file at ``path`` if there is one of this route (True)."""
    if not path or not Path(path).is_file():
        return False
    try:
        rec = json.loads(Path(path).read_text())
        why = p.resume(rec) if isinstance(rec, dict) else "not a JSON object"
    except (OSError, ValueError) as exc:
        why = f"cannot be read: {exc}"
    if why:
        counters.warn("route", "state_ignored", "route: %s ignored: %s; from key 0", path, why)
        return False
    counters.inc("resumed")
    log.info("route: resumed at key %d/%d from %s", p.k, p.n - 1, path)
    return True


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
        type=int_at_least(1, "a number of states"),
        default=SwitchPolicy.switch_frames,
        metavar="N",
        help="an intermediate key is left after N states within reach (default %(default)s)",
    )
    p.add_argument(
        "--join",
        choices=("best", "first"),
        default=RouteOptions.join,
        help="best: start at the key that best matches the first camera image; first: at "
        "key 0 (default %(default)s)",
    )
    p.add_argument(
        "--min-rank-pairs",
        type=int_at_least(8, "a number of pairs"),
        default=RouteOptions.min_rank_pairs,
        metavar="N",
        help="a key joined or recovered to shares at least N pairs with the view "
        "(default %(default)s)",
    )
    p.add_argument(
        "--max-recoveries",
        type=int_at_least(0, "a number of recoveries"),
        default=RouteOptions.max_recoveries,
        metavar="N",
        help="losses recovered from (the robot stands, ranks the keys near the lost one "
        "and servoes on to one in view) before one ends the route (default %(default)s)",
    )
    p.add_argument(
        "--recover-frames",
        type=int_at_least(1, "a number of camera images"),
        default=RouteOptions.recover_frames,
        metavar="N",
        help="camera images a loss stands and looks for a key before the route ends LOST "
        "(default %(default)s: 20 s at 30 Hz)",
    )
    p.add_argument(
        "--resend",
        type=positive_arg,
        default=2.0,
        metavar="S",
        help="give the key again when no controller state of it came for S s (default 2)",
    )
    return p


def options(a) -> RouteOptions:
    """The route node's options from its parsed command line."""
    return RouteOptions(
        route=a.route,
        state_path=a.state,
        switch=SwitchPolicy(switch_frames=a.switch_frames),
        resend_s=a.resend,
        join=a.join,
        min_rank_pairs=a.min_rank_pairs,
        max_recoveries=a.max_recoveries,
        recover_frames=a.recover_frames,
    )


def entry(argv=None) -> int:
    return run_node(lambda a, opt, stop: RouteNode(opt, stop, options(a)), parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
