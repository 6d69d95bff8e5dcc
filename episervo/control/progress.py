"""Stall detection for a quantity that should keep falling (xi in ROTATE, s in TRANSLATE).

Windows count processed frames, never seconds: a loaded machine that delivers fewer frames
per second gives the test the same evidence per window, at any frame rate.
"""

from __future__ import annotations

import math


class ProgressMonitor:
    """Compares the mean of a value over consecutive windows of ``window_frames`` frames.

    :meth:`update` returns True once a window's mean is not below ``ratio`` times the previous
    window's mean: the value has stopped falling (a noise floor, or no progress at all).
    Means rather than minima, so an overshoot that passes near zero does not count as progress.
    """

    def __init__(self, window_frames: int, ratio: float):
        self.window, self.ratio = max(1, int(window_frames)), ratio
        self.reset()

    def reset(self) -> None:
        self._sum = 0.0
        self._n = 0
        self._prev_mean = math.inf

    @property
    def last_mean(self) -> float:
        """The mean of the last complete window (inf before the first)."""
        return self._prev_mean

    def update(self, value: float) -> bool:
        self._sum += value
        self._n += 1
        if self._n < self.window:
            return False
        mean = self._sum / self._n
        stalled = mean >= self.ratio * self._prev_mean
        self._prev_mean = mean
        self._sum, self._n = 0.0, 0
        return stalled
