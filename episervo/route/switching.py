"""When a repeat moves on from one key image to the next.

At an intermediate key the robot does not stop: it moves on as soon as the controller,
translating towards the key, estimates the key within ``switch_distance_m`` (its image-based
distance estimate: the planar fit of the arrival test). The next key was taken while the
pairs it shares with this one were still many (:mod:`.keys`), so from within that distance of
this key the next is in reach. Moving on early cuts the corner where the route turns at the
key: from ``d`` before a key where the route turns by ``phi``, the robot passes the key about
``d sin(phi)`` to its inside, so the distance at each key is held to ``max_cut_m / sin(phi)``
(:func:`switch_distances`), and to half the next leg. The last key ends with the
controller's own arrival test: DONE only when the image says so. Any terminal phase at an
intermediate key other than DONE is a loss at that key: a recovery (the keys ranked again,
:mod:`.ranking`; it may go on from a key before or after), or the route's outcome there
(``LOST at key 7: ...``); nothing skips a key silently.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..checks import check_positive
from ..control.config import ControllerConfig
from ..control.types import ControllerState, Phase


@dataclass(frozen=True, kw_only=True)
class SwitchPolicy:
    """switch_distance_m: at an intermediate key, move on once the controller's distance
    estimate to it is below this, metres (at most; see :func:`switch_distances`).
    max_cut_m: the corner a switch may cut where the route turns, metres. switch_frames:
    consecutive frames the estimate must hold. en_route_heading_rad: at an intermediate
    key, ROTATE hands over to translation once the heading estimate is within this, radians
    (the end game's precision is for the last key; translation reads the derotated view)."""

    switch_distance_m: float = 0.35
    max_cut_m: float = 0.03
    switch_frames: int = 2
    en_route_heading_rad: float = 0.02

    def __post_init__(self):
        check_positive(self.switch_distance_m, "switch_distance_m")
        check_positive(self.max_cut_m, "max_cut_m")
        if self.switch_frames < 1:
            raise ValueError(f"switch_frames must be >= 1, got {self.switch_frames!r}")


def switch_distances(xy: np.ndarray, policy: SwitchPolicy) -> np.ndarray:
    """(K,) the switch distance at each of K keys, metres, from their (K, 2) taught positions
    (odometry, metres): ``switch_distance_m``, held to ``max_cut_m / sin(phi)`` where the
    route turns by phi at the key and to half the leg to the next key; ``max_cut_m`` at the
    first key (the way in, from a start anywhere near, is not the route's); 0 at the last key
    (it is not switched from, it is arrived at)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(xy))
    for i in range(len(xy) - 1):
        d = policy.switch_distance_m
        nxt = xy[i + 1] - xy[i]
        d = min(d, 0.5 * float(np.hypot(*nxt)))
        if i == 0:  # the way in is a start anywhere near: reach the first key
            d = min(d, policy.max_cut_m)
        else:
            prev = xy[i] - xy[i - 1]
            a = math.atan2(prev[0] * nxt[1] - prev[1] * nxt[0], float(prev @ nxt))
            if abs(math.sin(a)) > 1e-9 and abs(a) < math.pi / 2:
                d = min(d, policy.max_cut_m / abs(math.sin(a)))
            elif abs(a) >= math.pi / 2:  # turning back: reach the key
                d = min(d, policy.max_cut_m)
        out[i] = d
    return out


def en_route_config(
    final: ControllerConfig, policy: SwitchPolicy, switched: bool
) -> ControllerConfig:
    """The controller's configuration towards an intermediate key: ``final`` (the last
    key's) with ROTATE handing over at ``en_route_heading_rad``. ``switched``: the key is
    the next after a switch, so the robot comes with the heading of the key before, within
    the turn between two keys of the basin of the rotation law: no ALIGN then (its
    full-circle scan could lock onto a wrong minimum between two keys close together at a
    turn and turn for good: 5 of 20 warehouse repeats timed out so at one key before this).
    A key joined or recovered to, from any heading, keeps ALIGN."""
    return dataclasses.replace(
        final,
        heading_enter_rad=max(final.heading_enter_rad, policy.en_route_heading_rad),
        initial_alignment=final.initial_alignment and not switched,
    )


def switch_due(st: ControllerState, distance_m: float) -> str | None:
    """At an intermediate key: the reason to move on to the next one now, or None, with
    ``distance_m`` the key's switch distance (:func:`switch_distances`). Call once per frame;
    the caller counts the consecutive frames (``switch_frames``)."""
    if st.phase is Phase.DONE:
        return "reached: the arrival test passed"
    if st.phase is not Phase.TRANSLATE:
        return None
    d = st.distance_estimate_m
    if d is not None and d <= distance_m:
        return f"in reach: {100 * d:.1f} cm estimated (< {100 * distance_m:.1f} cm)"
    return None


class SwitchHold:
    """The switch rule over consecutive frames, for one key at a time: :meth:`update` gives
    the reason to move on once :func:`switch_due` has held for ``switch_frames`` frames (at
    once on DONE), else None; :meth:`reset` at each new key. The in-process repeat and the
    route node both decide by it."""

    def __init__(self, policy: SwitchPolicy):
        self.policy, self.held = policy, 0

    def reset(self) -> None:
        self.held = 0

    def update(self, st, distance_m: float) -> str | None:
        """``st``: the frame's state (its ``phase`` and ``distance_estimate_m``)."""
        why = switch_due(st, distance_m)
        self.held = self.held + 1 if why else 0
        if why and (self.held >= self.policy.switch_frames or st.phase is Phase.DONE):
            return why
        return None
