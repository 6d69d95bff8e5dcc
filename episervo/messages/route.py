"""The route node's message: where a repeat is on its route (issue 27)."""

from __future__ import annotations

from typing import Annotated, Literal

from ..control.types import Phase
from .schema import Message, Stamp, meta, wire


@wire("episervo.RouteState", 2)
class RouteStateMsg(Message, frozen=True, kw_only=True):
    """Where a repeat is on its route: the key the tracker has been given, how many there
    are, the switches so far and why the last was made; when the route ended, how."""

    stamp: Stamp
    route: Annotated[str, meta("the route's name")]
    key: Annotated[int, meta("the key being servoed to, from 0")]
    keys_total: Annotated[int, meta("keys of the route")]
    phase: Annotated[
        Literal["JOINING", "EN_ROUTE", "LAST_KEY", "RECOVERING", "ARRIVED", "LOST"],
        meta(
            "JOINING: ranking the keys against the view at the start; EN_ROUTE: towards an "
            "intermediate key; LAST_KEY: towards the last (the controller's arrival test ends "
            "the run); RECOVERING: the key was lost, the robot stands and the keys near it "
            "are ranked until one is in view; ARRIVED: DONE at the last; LOST: a terminal "
            "phase other than DONE at a key, with no recovery left or none found"
        ),
    ]
    desired_stamp: Annotated[
        float,
        meta("the stamp the key's image was given with (the Matches' and states' for it)", "s"),
    ]
    switches: Annotated[
        int, meta("keys left so far by a switch (one left again after a recovery counts once)")
    ]
    reason: Annotated[str, meta("why the last switch was made (empty before the first)")]
    lost: Annotated[str | None, meta("LOST at key k: the controller's phase and reason")] = None
    switched: Annotated[
        bool,
        meta(
            "the key was reached by a switch from the key before (False: the first key, or "
            "one joined or recovered to, from any heading)"
        ),
    ] = False
    losses: Annotated[int, meta("keys lost so far (each a recovery, or the route's end)")] = 0
    recoveries: Annotated[int, meta("losses recovered from so far")] = 0
    recoveries_left: Annotated[
        int, meta("losses that will still be recovered from (0: the next one ends the run)")
    ] = 0

    def ends_run(self, phase: str, desired_stamp: float | None) -> bool:
        """Whether a controller state of terminal ``phase`` for the desired image stamped
        ``desired_stamp`` ends a run on this route: DONE only at the last key and for its
        image (at an intermediate key the route moves on; a DONE still in flight for the
        key before is not the end); another terminal phase for the key's image does unless
        the route will recover from it (``recoveries_left``): then the route's own LOST ends
        it (:meth:`ends_route`). While the keys are ranked (JOINING, RECOVERING) and for an
        image the route has left (the key before a switch or a recovery, still in flight),
        nothing ends it."""
        if self.phase in ("JOINING", "RECOVERING") or desired_stamp != self.desired_stamp:
            return False
        if phase != Phase.DONE.value:
            return self.recoveries_left == 0
        return self.key == self.keys_total - 1

    @property
    def ends_route(self) -> bool:
        """The route itself ended the run: LOST, no recovery left or none found."""
        return self.phase == "LOST"
