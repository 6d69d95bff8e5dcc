"""The arrival estimate averaged over consecutive frames at the noise floor (the signed law's
arrival test reads the average)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .arrival import ArrivalEstimate


class FloorAverage:
    """Averages the arrival estimate over consecutive frames at the floor.

    Only the current view's noise averages out; the desired view's is one draw, the same every
    frame. The current share is measured from frame-to-frame changes of the estimate (the
    desired noise cancels in them; the robot barely moves at the floor), the desired share is
    the rest, so the averaged standard error is sqrt(var_desired + var_current / K).
    """

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self._sum = np.zeros(3)  # tau x, tau y (m), heading (rad)
        self._dsq = np.zeros(3)
        self._last: np.ndarray | None = None

    def update(
        self,
        est: ArrivalEstimate,
        heading: float,
        moved_m: np.ndarray | None = None,
        turned_rad: float = 0.0,
    ) -> tuple[ArrivalEstimate, float]:
        """Add one frame; returns the averaged estimate and heading (radians).

        moved_m: (2,) the commanded motion since the last frame, metres, in the frame of the
        planar estimate; turned_rad: the commanded rotation. They are taken out of the
        frame-to-frame changes, which should hold the current view's noise alone."""
        x = np.array([*est.planar_m, heading])
        if self._last is not None:
            step = x - self._last
            if moved_m is not None:
                step[:2] -= moved_m
            step[2] -= turned_rad
            self._dsq += step**2
        self._last = x
        self.k += 1
        self._sum += x
        mean = self._sum / self.k
        var = np.array([*est.planar_var_m2, est.heading_se_rad**2])
        if self.k >= 3 and np.all(var > 0):
            # the current view's share of the variance, pooled over the three axes (each
            # measured against its own single-frame variance), at most all of it -- taken at
            # the low end of its own uncertainty (a variance from K - 1 differences is known to
            # about sqrt(2 / (K - 1))), so a few frames cannot shrink the error bars: over 9
            # frames a share read as 1 let a 2.2 cm error pass as 0.8 +/- 0.3 cm
            share = min(1.0, float(np.mean(self._dsq / (2.0 * (self.k - 1)) / var)))
            share *= max(0.0, 1.0 - 2.0 * math.sqrt(2.0 / (self.k - 1)))
            var = var * (1.0 - share + share / self.k)
        avg = dataclasses.replace(
            est,
            distance_m=float(np.hypot(mean[0], mean[1])),
            distance_se_m=float(np.sqrt(max(var[0], var[1]))),
            planar_var_m2=var[:2],
            heading_se_rad=float(np.sqrt(var[2])),
        )
        return avg, float(mean[2])
