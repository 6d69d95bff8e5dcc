"""The line search along the baseline: pass the minimum of s, turn round, halve the gain."""

from __future__ import annotations

import math


class LineSearch:
    """Watches the tracked s along the baseline. Once s rises 10 % + ``rise_px`` + 4 x its
    frame-to-frame jitter above its lowest value, the robot has passed the minimum (noise makes
    the epipole unreliable near the goal): :meth:`update` returns "reverse", and after
    ``max_reversals`` reversals "done". One object per entry into TRANSLATE, so a re-rotation
    (a final heading check) starts a fresh search; the gain scale it left is the caller's.
    """

    def __init__(self, rise_px: float, max_reversals: int):
        self.rise_px, self.max_reversals = rise_px, int(max_reversals)
        self.reversals = 0
        self.restart(math.inf)
        self._jitter = 0.0

    def restart(self, s: float) -> None:
        """Forget the lowest s (after a turn: measure from here)."""
        self.low = s
        self._hist: list[float] = []

    def update(self, s: float) -> str | None:
        self.low = min(self.low, s)
        self._hist.append(s)
        if len(self._hist) >= 3:
            a, b, c = self._hist[-3:]
            # second difference: removes the smooth trend; white noise of deviation sd gives
            # |.| of mean about 1.95 sd
            self._jitter = 0.9 * self._jitter + 0.1 * abs(a - 2 * b + c) / 1.95
            del self._hist[:-3]
        if s > 1.1 * self.low + self.rise_px + 4.0 * self._jitter:
            self.reversals += 1
            if self.reversals > self.max_reversals:
                return "done"
            self.restart(s)
            return "reverse"
        return None
