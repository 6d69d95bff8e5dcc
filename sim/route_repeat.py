"""Repeating a route in process (issue 27): the in-process loop of :mod:`.runner`, whose
desired view is the current key's.

- **Joining.** The repeat starts at the key that best matches the view where the robot
  stands (``join="best"``, the default), ranked by :class:`KeyRanker`: the pairs the view
  shares with each key (ideal features: the scene points both see; rendered: the tracker's
  verified pairs against each key image), and among the keys with at least 80 % of the most,
  the one whose pairs' rays are nearest once the best rotation about the mirror axis is taken
  out. A panorama turns freely in azimuth, so both rank keys whatever the heading.
  ``join="first"`` starts at key 0.
- **Switching.** At an intermediate key the controller restarts on the next key once
  :func:`episervo.route.switch_due` says it is in reach; towards an intermediate key it runs
  with :func:`episervo.route.switching.en_route_config`, the last key ends with the arrival
  test of the scenario's controller (DONE only when the image says so).
- **Recovery.** A terminal phase other than DONE (the view hidden, the key not found) stops
  the robot: it stands, ranks the keys near the lost one every ``RERANK_FRAMES`` frames (those
  within ``episervo.route.ranking.RECOVER_WINDOW`` of it), and once a key shares
  at least ``min_rank_pairs`` pairs it servoes to it and carries on (at most
  ``max_recoveries`` times; after ``recover_wait_s`` of standing, or past the limit, the repeat
  ends LOST at that key with the reason). Each loss and each recovery is in the metrics.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from episervo.control import Phase, Twist
from episervo.errors import ConfigError
from episervo.route import SwitchPolicy, ranking
from episervo.route.folder import Route
from episervo.route.switching import SwitchHold, en_route_config, switch_distances

from episervo.route.folder import load_truth_path

from .route_run import lateral_deviation, path_length
from .runner import ClosedLoop
from .scenario import Scenario

#: while lost, rank the keys every this many frames (those within
#: episervo.route.ranking.RECOVER_WINDOW of the lost one)
RERANK_FRAMES = 15


@dataclass(frozen=True, kw_only=True)
class RepeatOptions:
    """join: "best" (rank the keys at the start) or "first". min_rank_pairs: a key joined or
    recovered to must share this many pairs with the view. max_recoveries, recover_wait_s:
    how often and how long (simulated s) a lost repeat may stand and look for its route."""

    join: str = "best"
    min_rank_pairs: int = 40
    max_recoveries: int = 3
    recover_wait_s: float = 20.0
    switch: SwitchPolicy = field(default_factory=SwitchPolicy)

    def __post_init__(self):
        if self.join not in ("best", "first"):
            raise ConfigError(f"join must be best or first, got {self.join!r}", key="join")


@dataclass
class RouteRepeat:
    """A repeat's result: metrics (the single-goal fields for the last key, plus ``route``),
    the (T, 3) ground-truth path and the key switches."""

    metrics: dict
    path: np.ndarray
    switches: list[dict]


class KeyRanker:
    """Scores keys of ``route`` against the loop's last frame
    (:mod:`episervo.route.ranking`): rendered features by the tracker's pairs against each
    key image, ideal ones by the scene points both see; the residual with the camera the
    robot believes (the ranking uses no truth)."""

    def __init__(self, loop: ClosedLoop, route: Route):
        self.loop, self.route = loop, route
        self.camera = loop.ctrl.camera
        eye = loop.eye
        if eye.kind == "ideal":
            self.key_px = [eye.observe(_truth(route, k)) for k in range(len(route.keys))]
        else:
            t = eye.tracker
            self.ranker = ranking.KeyRanker(t.camera, route.images, t.config)

    def scores(self, keys) -> tuple[np.ndarray, np.ndarray]:
        """(K,) pairs each key shares with the loop's last frame and (K,) their residual,
        radians; 0 pairs and inf for the keys not in ``keys`` (indices)."""
        eye = self.loop.eye
        n = len(self.route.keys)
        pairs, resid = np.zeros(n, np.int64), np.full(n, np.inf)
        for k in keys:
            if eye.kind == "ideal":
                cur = self.loop.ma_all
                both = np.isfinite(cur[:, 0]) & np.isfinite(self.key_px[k][:, 0])
                d, a = self.key_px[k][both], cur[both]
            else:
                d, a = self.ranker.pairs_of(k, eye.last_image)
            pairs[k] = len(d)
            if len(d):
                resid[k] = ranking.derotated_residual(self.camera, d, a)
        return pairs, resid


def _truth(route: Route, k: int):
    truth = route.keys[k].pose_truth
    if truth is None:
        raise ConfigError(f"key {k} has no pose_truth: ideal features need one")
    return truth


class _Repeat:
    """One repeat: the loop, the key being servoed to, switches, losses and recoveries."""

    def __init__(self, sc: Scenario, route: Route, opt: RepeatOptions, progress):
        self.sc, self.route, self.opt, self.progress = sc, route, opt, progress
        self.loop = ClosedLoop(sc, None, 10**9)
        self.final = self.loop.ctrl.config
        #: towards an intermediate key: joined or recovered to (False), or after a switch
        self.en_route = {sw: en_route_config(self.final, opt.switch, sw) for sw in (False, True)}
        self.reach = switch_distances(
            np.array([key.pose_odom[:2] for key in route.keys]), opt.switch
        )
        self.ranker: KeyRanker | None = None
        self.k, self.lost = 0, None
        self.hold = SwitchHold(opt.switch)
        self.path = [sc.start]
        self.switches: list[dict] = []
        self.events: list[dict] = []  # joins, losses, recoveries
        self.lost_since: float | None = None

    # -------------------------------------------------------------- keys
    def set_key(self, k: int, switched: bool = False) -> None:
        """Servo to key k from here: its desired view; the controller restarted on it
        (``switched``: from the key before, with its heading)."""
        eye, route, loop = self.loop.eye, self.route, self.loop
        if eye.kind == "ideal":
            eye.desired_px = eye.observe(_truth(route, k))
        else:
            from episervo.tracking import PanoramicTracker

            old = eye.tracker
            eye.tracker = PanoramicTracker(old.camera, route.images[k], old.config)
            eye.desired_px = eye.tracker.desired_kp.copy()
        loop.md_all = eye.desired_px
        loop.ctrl.config = self.final if k == len(route.keys) - 1 else self.en_route[switched]
        loop.ctrl.reset()
        self.k = k
        self.hold.reset()
        # a key joined or recovered to is reached to max_cut_m: the way in is not the route's
        cut = self.opt.switch.max_cut_m
        self.reach_k = float(self.reach[k]) if switched else min(float(self.reach[k]), cut)

    def rank(self, around: int | None = None) -> tuple[int, int, np.ndarray]:
        """The best key for the last frame's view: (key, its pairs, every score); among all
        keys, or within RECOVER_WINDOW keys of ``around``."""
        if self.ranker is None:
            self.ranker = KeyRanker(self.loop, self.route)
        pairs, resid = self.ranker.scores(ranking.window(len(self.route.keys), around))
        best = ranking.pick(pairs, resid, self.opt.min_rank_pairs)
        return best, int(pairs[best]), pairs

    def event(self, what: str, **kw) -> None:
        self.events.append({"t": round(self.loop.t, 4), "event": what, "key": self.k, **kw})

    # -------------------------------------------------------------- the loop
    def run(self, t_max: float) -> None:
        loop = self.loop
        first = True
        while loop.t < t_max:
            ended = loop.frame()
            if first:
                first = False
                if self.opt.join == "best" and self._join():
                    loop.cmd = Twist()  # the frame's command was towards key 0
                    ended = False
            if self.lost_since is not None:
                if self._look(loop):
                    break
            elif self._after_frame(ended):
                break
            if loop.drive(False):  # collided: the base stopped at the contact (COLLIDED)
                self.path.append(loop.pose)
                break
            self.path.append(loop.pose)
            self._report()

    def _join(self) -> bool:
        """At the first frame: start at the best key (True when it is not key 0)."""
        best, pairs, s = self.rank()
        self.event("join", best=best, pairs=pairs, key0_pairs=int(s[0]))
        if best != 0 and pairs >= self.opt.min_rank_pairs:
            self.set_key(best)
            return True
        return False

    def _after_frame(self, ended: bool) -> bool:
        """Switch, lose or end after a frame; True when the repeat ends."""
        st, n = self.loop.ctrl.state, len(self.route.keys)
        if self.k < n - 1:
            why = self.hold.update(st, self.reach_k)
            if why:
                x, y, th = (float(c) for c in self.loop.pose)
                self.switches.append(
                    {
                        "key": self.k,
                        "t": round(self.loop.t, 4),
                        "step": len(self.path) - 1,
                        "reason": why,
                        "pose": [x, y, th],
                    }
                )
                self.set_key(self.k + 1, switched=True)
                return False
        if st.phase.terminal and st.phase is not Phase.DONE:
            return self._lose(f"{st.phase.value}: {st.reason}")
        return ended or self.loop.stopped_by is not None

    def _lose(self, why: str) -> bool:
        """The key is lost: stand and look (True when no recovery is left)."""
        self.event("lost", reason=why)
        recoveries = sum(e["event"] == "recovered" for e in self.events)
        if recoveries >= self.opt.max_recoveries:
            self.lost = f"LOST at key {self.k}: {why} (after {recoveries} recoveries)"
            return True
        self.lost_since, self.lost_why = self.loop.t, why
        self.loop.cmd = Twist()
        return False

    def _look(self, loop: ClosedLoop) -> bool:
        """Lost: stand still and rank the keys; servo on once one is found."""
        loop.cmd = Twist()
        if loop.processed % RERANK_FRAMES == 0:
            best, pairs, _ = self.rank(around=self.k)
            if pairs >= self.opt.min_rank_pairs:
                self.event("recovered", best=best, pairs=pairs, after_s=loop.t - self.lost_since)
                self.lost_since = None
                self.set_key(best)
                return False
        if loop.t - self.lost_since > self.opt.recover_wait_s:
            self.lost = (
                f"LOST at key {self.k}: {self.lost_why}; no key in view for "
                f"{self.opt.recover_wait_s:g} s"
            )
            return True
        return False

    def _report(self) -> None:
        if self.progress:
            st = self.loop.ctrl.state
            self.progress(
                f"repeat: t={self.loop.t:6.1f}s key {self.k}/{len(self.route.keys) - 1} "
                f"{st.phase.value:<12} pairs={st.n_pairs}"
            )


def repeat_route(
    scenario: Scenario,
    route: Route,
    *,
    start=None,
    options: RepeatOptions | None = None,
    progress: Callable[[str], None] | None = None,
) -> RouteRepeat:
    """Repeat ``route`` in ``scenario``'s world from ``start`` (default: the first key's
    pose), with the scenario's features and realism. The run may last 4x the teach time
    plus a minute (or the scenario's max_time_s if longer)."""
    opt = options or RepeatOptions()
    last = route.keys[-1].pose_truth
    if last is None:
        raise ConfigError(
            "the route has no ground truth (taught on a robot): it cannot be judged here"
        )
    t_max = max(scenario.run.max_time_s, 4 * route.teach_time_s + 60)
    sc = dataclasses.replace(
        scenario,
        goal=last,
        start=tuple(start) if start is not None else route.keys[0].pose_truth,
    ).with_run(max_time_s=t_max)
    t0 = time.perf_counter()
    rep = _Repeat(sc, route, opt, progress)
    rep.set_key(0)
    rep.run(t_max)
    res = rep.loop.result(t0)
    path = np.array(rep.path)
    return RouteRepeat(_metrics(res.metrics, rep, path), path, rep.switches)


def _metrics(m: dict, rep: _Repeat, path: np.ndarray) -> dict:
    """The run's metrics for the last key plus the route's: keys reached, lateral deviation
    from the teach run's path once on the route (from the first key on; None before it is
    reached), the mean speed against the teach run's, joins, losses and recoveries."""
    route, switches = rep.route, rep.switches
    if rep.lost:
        m.update(verdict="LOST", reason=rep.lost, converged=False, false_done=False)
    # the keys left (one recovered to behind the lost one is left again: counted once)
    reached = len({s["key"] for s in switches}) + (1 if m["verdict"] == Phase.DONE.value else 0)
    truth = load_truth_path(route.folder) if route.folder else None
    # on the route: from the first key on (the way from a start off the route to its first
    # key is the approach, not a deviation from the taught path)
    on = path[switches[0]["step"] :, :2] if switches else path[:0, :2]
    lat = lateral_deviation(on, truth[:, 1:3]) if truth is not None and len(on) else None
    teach_speed = route.length_m / max(route.teach_time_s, 1e-9)
    speed = path_length(path) / m["sim_time_s"] if m["sim_time_s"] > 0 else 0.0
    joined = next((e for e in rep.events if e["event"] == "join"), None)
    m["route"] = {
        "name": route.name,
        "keys_total": len(route.keys),
        "keys_reached": reached,
        "key_at_end": rep.k,
        "joined_at": switches[0]["key"] if switches else rep.k,
        "join": joined,
        "lateral_rms_m": None if lat is None else float(np.sqrt(np.mean(lat**2))),
        "lateral_max_m": None if lat is None else float(lat.max()),
        "collisions": int(m.get("collisions", 0) or 0),
        "length_m": path_length(path),
        "mean_speed_ratio": speed / teach_speed if teach_speed > 0 else None,
        "losses": sum(e["event"] == "lost" for e in rep.events),
        "recoveries": sum(e["event"] == "recovered" for e in rep.events),
        "events": rep.events,
        "switches": switches,
    }
    return m
