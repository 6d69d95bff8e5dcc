"""Stall detection for a quantity that should keep falling (xi in ROTATE, s in TRANSLATE)."""

from __future__ import annotations

import math


class ProgressMonitor:
    """Compares the mean of a value over consecutive windows of ``window_s`` seconds.

    :meth:`update` returns True once a window's mean is not below ``ratio`` times the previous
    window's mean: the value has stopped falling (a noise floor, or no progress at all).
    Means rather than minima, so an overshoot that passes near zero does not count as progress.
    """

    def __init__(self, window_s: float, ratio: float):
        self.window_s, self.ratio = window_s, ratio
        self.reset()

    def reset(self) -> None:
        self._t = 0.0
        self._sum = 0.0
        self._n = 0
        self._prev_mean = math.inf

    def update(self, value: float, dt: float) -> bool:
        self._t += dt
        self._sum += value
        self._n += 1
        if self._t < self.window_s:
            return False
        mean = self._sum / self._n
        stalled = mean >= self.ratio * self._prev_mean
        self._prev_mean = mean
        self._t, self._sum, self._n = 0.0, 0.0, 0
        return stalled
