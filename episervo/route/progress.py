"""Where a repeat is on its route (no I/O): the key being servoed to, the switches made, the
losses and the recoveries, and how the route ended. The route node over Zenoh
(``episervo_services.route``) steps it with each controller state; its record is what the
node keeps across restarts."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from ..control import Phase
from ..messages import ControllerStateMsg, RouteStateMsg
from .folder import Route
from .switching import SwitchHold, SwitchPolicy, switch_distances


class Progress:
    """Where a repeat is on ``route`` (no I/O): the key being servoed to (``k``), the stamp
    it was given with (None: not given yet), the switches made, how it ended."""

    def __init__(self, route: Route, policy: SwitchPolicy, max_recoveries: int = 0):
        self.name, self.n, self.policy = route.name, len(route.keys), policy
        self.reach = switch_distances(np.array([k.pose_odom[:2] for k in route.keys]), policy)
        self.k, self.stamp = 0, None
        self.reach_k = float(self.reach[0])  # the current key's switch distance, m
        self.hold = SwitchHold(policy)
        self.switches: list[dict] = []
        self.lost: str | None = None
        self.done = False
        #: ranking the keys: at the start (joining), after a loss (recovering: why)
        self.joining = False
        self.recovering: str | None = None
        self.switched = False  # the key was reached by a switch from the one before
        self.max_recoveries = max_recoveries
        self.events: list[dict] = []  # joins, losses, recoveries ("t": wall time, s)

    @property
    def finished(self) -> bool:
        return self.done or self.lost is not None

    @property
    def recoveries(self) -> int:
        return sum(e["event"] == "recovered" for e in self.events)

    @property
    def recoveries_left(self) -> int:
        return 0 if self.finished else max(0, self.max_recoveries - self.recoveries)

    @property
    def phase(self) -> str:
        if self.lost is not None:
            return "LOST"
        if self.done:
            return "ARRIVED"
        if self.joining:
            return "JOINING"
        if self.recovering is not None:
            return "RECOVERING"
        return "LAST_KEY" if self.k == self.n - 1 else "EN_ROUTE"

    def found(self, k: int, pairs: int) -> None:
        """Servo to key k from here, found by ranking (``pairs`` shared with the view): the
        route's start once joining, a recovery once recovering. The caller gives it."""
        what = "joined" if self.joining else "recovered"
        self.events.append({"event": what, "key": k, "pairs": pairs, "t": time.time()})
        self.k, self.stamp, self.switched = k, None, False
        self.joining, self.recovering = False, None
        self._set_reach()
        self.hold.reset()

    def _set_reach(self) -> None:
        """The current key's switch distance: a key joined or recovered to is reached to
        ``max_cut_m`` (the way in, from anywhere near, is not the route's), as in process."""
        d = float(self.reach[self.k])
        self.reach_k = d if self.switched else min(d, self.policy.max_cut_m)

    def give_up(self, why: str) -> None:
        """No key came in view after a loss: the route ends LOST at its key."""
        self.lost = f"LOST at key {self.k}: {self.recovering}; {why}"
        self.recovering = None

    def step(self, m: ControllerStateMsg) -> str | None:
        """One controller state: "switch" when the next key is due (``k`` has moved on and
        ``stamp`` is None: the caller gives it), "done" or "lost" when the route ends here,
        else None. A state of another desired image than the key's is passed over."""
        if self.finished or self.stamp is None or m.desired_stamp != self.stamp:
            return None
        phase = Phase(m.phase)
        if self.k < self.n - 1:
            st = SimpleNamespace(phase=phase, distance_estimate_m=m.distance_estimate)
            why = self.hold.update(st, self.reach_k)
            if why:
                self.switches.append({"key": self.k, "seq": m.seq, "t": m.stamp, "reason": why})
                self.k, self.stamp, self.switched = self.k + 1, None, True
                self._set_reach()
                self.hold.reset()
                return "switch"
        if not phase.terminal:
            return None
        if phase is Phase.DONE:  # at the last key (an intermediate one switched above)
            self.done = True
            return "done"
        why = f"{m.phase}: {m.reason}"
        lost = {"event": "lost", "key": self.k, "reason": why, "seq": m.seq, "t": time.time()}
        self.events.append(lost)
        if self.recoveries_left > 0:  # stand and rank the keys near this one
            self.recovering, self.stamp = why, None
            return "recover"
        after = f" (after {self.recoveries} recoveries)" if self.max_recoveries else ""
        self.lost = f"LOST at key {self.k}: {why}{after}"
        return "lost"

    def message(self) -> RouteStateMsg:
        return RouteStateMsg(
            stamp=time.time(),
            route=self.name,
            key=self.k,
            keys_total=self.n,
            phase=self.phase,
            desired_stamp=self.stamp if self.stamp is not None else 0.0,
            switches=len({sw["key"] for sw in self.switches}),  # a key left twice is one
            reason=self.switches[-1]["reason"] if self.switches else "",
            lost=self.lost,
            switched=self.switched,
            losses=sum(e["event"] == "lost" for e in self.events),
            recoveries=self.recoveries,
            recoveries_left=self.recoveries_left,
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
            "recovering": self.recovering,
            "switched": self.switched,
            "events": self.events,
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
        why = rec.get("recovering")
        self.recovering = why if isinstance(why, str) and not self.finished else None
        self.switched = rec.get("switched") is True
        self.events = [e for e in rec.get("events") or [] if isinstance(e, dict)]
        self._set_reach()
        return None


class RouteWatch:
    """A follower's view of the route node (the launcher's monitor, the judge): its newest
    ``RouteState`` and whether a controller state ends the run (:meth:`ends_run`). A route
    node that has said nothing for ``stale_states`` controller states and ``stale_s``
    seconds (it speaks twice a second) is taken as gone, killed and not restarted: its last
    word (a recovery coming, a key being ranked) no longer holds, and a terminal state ends
    the run as it does without a route."""

    def __init__(self, stale_states: int = 300, stale_s: float = 10.0):
        self.route: RouteStateMsg | None = None
        self.stale_states, self.stale_s = stale_states, stale_s
        self._at, self._states = 0.0, 0

    def on_route(self, m: RouteStateMsg) -> bool:
        """A route state: True when the route itself ends the run (its LOST)."""
        self.route, self._at, self._states = m, time.monotonic(), 0
        return m.ends_route

    def ends_run(self, phase: str, desired_stamp: float | None, terminal: bool) -> bool:
        """Each controller state (its ``phase``, ``desired_stamp``, whether the phase is
        terminal): whether it ends the run."""
        self._states += 1
        if not terminal:
            return False
        r = self.route
        if r is None or self.gone:
            return True
        return r.ends_run(phase, desired_stamp)

    @property
    def gone(self) -> bool:
        return self._states >= self.stale_states and time.monotonic() - self._at >= self.stale_s
