"""When a repeat moves on from one key image to the next.

At an intermediate key the robot does not stop: it moves on as soon as the controller,
translating towards the key, estimates the key within ``switch_distance_m`` (its image-based
distance estimate: the planar fit of the arrival test). The next key was taken while the
pairs it shares with this one were still many (:mod:`.keys`), so from within that distance of
this key the next is in reach. The last key ends with the controller's own arrival test:
DONE only when the image says so. Any terminal phase at an intermediate key other than DONE
is the route's outcome at that key (``LOST at key 7: ...``); nothing skips a key.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..checks import check_positive
from ..control.types import ControllerState, Phase


@dataclass(frozen=True, kw_only=True)
class SwitchPolicy:
    """switch_distance_m: at an intermediate key, move on once the controller's distance
    estimate to it is below this, metres. switch_frames: consecutive frames it must hold."""

    switch_distance_m: float = 0.35
    switch_frames: int = 2

    def __post_init__(self):
        check_positive(self.switch_distance_m, "switch_distance_m")
        if self.switch_frames < 1:
            raise ValueError(f"switch_frames must be >= 1, got {self.switch_frames!r}")


def switch_due(st: ControllerState, policy: SwitchPolicy) -> str | None:
    """At an intermediate key: the reason to move on to the next one now, or None. Call once
    per frame; the caller counts the consecutive frames (``switch_frames``)."""
    if st.phase is Phase.DONE:
        return "reached: the arrival test passed"
    if st.phase is not Phase.TRANSLATE:
        return None
    d = st.distance_estimate_m
    if d is not None and d <= policy.switch_distance_m:
        return f"in reach: {100 * d:.0f} cm estimated (< {100 * policy.switch_distance_m:.0f} cm)"
    return None
