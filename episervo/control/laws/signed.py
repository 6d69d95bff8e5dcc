"""The default translation law: proportional to the signed distance estimate along c."""

from __future__ import annotations

import math

import numpy as np

from ..arrival import FloorAverage, arrival_test
from .base import TranslationLaw, TranslationStep, capped_gain


class SignedLaw(TranslationLaw):
    """v = -g * d * c, d the signed distance estimate along the baseline
    (:mod:`episervo.control.arrival`) and g = min(translate_gain, max_step_fraction / dt).

    eq. (8) drives s, a sum of distances, to zero; at the noise floor s no longer falls and its
    minimum along the baseline is flat, so it stops short. The signed estimate crosses zero at
    the goal, has no floor bias, and its sign says which way the goal is (a wrong epipole
    choice only flips it). While the estimate is consistent with zero it is averaged
    (:class:`FloorAverage`); arrival is proposed once that average passes the arrival test,
    after enter_frames frames at least; "stalled" after 2 x translate_window_frames frames at
    the floor without that; "diverging" after three windows in which
    the commanded travel toward the goal (>= 5 cm) did not bring the estimate down by a tenth
    of it; "stalled" also after four windows of almost no motion (< 2 cm) in which the estimate
    found no new low (by 10 %): a bias of the tracker that servoing cannot remove. Below planar_blend_m it also servoes the residual heading of the planar fit.
    """

    name = "signed"

    def __init__(self, config, carry):
        super().__init__(config, carry)
        self.floor = FloorAverage()
        self._n, self._sum, self._travel = 0, 0.0, 0.0
        self._prev_mean: float | None = None
        self.no_progress = 0
        self._best = math.inf           # lowest window mean of |d| so far
        self._since_best = 0            # windows since it last fell by 10 %

    def step(self, ctx, m, view) -> TranslationStep:
        cfg = self.config
        est = view.arrival
        d, se = est.distance_m, est.distance_se_m
        zero = np.zeros(2)
        if not (math.isfinite(d) and math.isfinite(est.along_m)):
            return TranslationStep(zero, None, "translating: no distance estimate")
        consistent = d <= max(cfg.done_z * se, cfg.done_distance_m)
        text = f"distance estimate {d * 100:.2f} +/- {se * 100:.2f} cm"
        if consistent and view.heading is not None:
            avg, heading = self.floor.update(est, view.heading)
            view.verdict_inputs = (avg, heading)
            if self.floor.k >= cfg.enter_frames and arrival_test(avg, view.s_mean, heading,
                                                                 cfg).ok:
                return TranslationStep(zero, "arrived", f"at the goal over {self.floor.k} "
                                                        f"frames")
            if self.floor.k >= 2 * cfg.translate_window_frames:
                return TranslationStep(zero, "stalled", f"at the image's floor for "
                                                        f"{self.floor.k} frames")
        else:
            self.floor.reset()
        # progress is judged on the image offset itself (radians), against the travel
        # commanded meanwhile times the current kappa: a kappa that is still being learnt does
        # not make the distance in metres look as if it grew
        self._n += 1
        self._sum += abs(est.offset_rad)
        self._travel += ctx.prev_cmd.speed * ctx.dt
        if self._n >= cfg.translate_window_frames:
            mean = self._sum / self._n
            if (self._prev_mean is not None and self._travel >= 0.05 and not consistent
                    and self._prev_mean - mean < 0.1 * est.kappa * self._travel):
                self.no_progress += 1
            else:
                self.no_progress = 0
            travel, before = self._travel, self._prev_mean
            self._prev_mean, self._n, self._sum, self._travel = mean, 0, 0.0, 0.0
            if mean < 0.9 * self._best:          # (means of the offset, radians)
                self._best, self._since_best = mean, 0
            elif travel < 0.02:         # holding still, off the floor, no new low
                self._since_best += 1
            if self._since_best >= 4:
                return TranslationStep(zero, "stalled", f"the distance estimate has not fallen "
                                                        f"for {4 * cfg.translate_window_frames} "
                                                        f"frames: " + text)
            if self.no_progress >= 3:
                k = est.kappa
                return TranslationStep(zero, "diverging",
                                       f"no progress: {travel:.2f} m commanded toward the "
                                       f"goal in {cfg.translate_window_frames} frames, "
                                       f"distance estimate {mean / k:.2f} m (was "
                                       f"{before / k:.2f} m a window before)")
        g = capped_gain(cfg.translate_gain, cfg.max_step_fraction, ctx.dt)
        c = view.c[:2]
        c_perp = np.array([-c[1], c[0]])
        # along the baseline (eq. 8's direction) by the signed offset; near the goal, where the
        # common line is lost in the noise, by the planar fit (which needs no epipole), blended
        # in linearly below planar_blend_m
        w = min(max(1.0 - abs(est.along_m) / cfg.planar_blend_m, 0.0), 1.0)
        v = -g * ((1.0 - w) * est.along_m * c + w * est.planar_m)
        # and, there, the residual heading (the planar fit's estimate is at its best there)
        omega = -g * w * view.heading if view.heading is not None else 0.0
        return TranslationStep(v, None, "translating: " + text, omega)
