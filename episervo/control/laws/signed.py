"""The default translation law: proportional to the signed distance estimate along c."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arrival import arrival_test
from ..floor_average import FloorAverage
from .base import TranslationLaw, TranslationStep, capped_gain


@dataclass(kw_only=True)
class _Progress:
    """What the law keeps across re-rotations (in the run's carry): window sums of |offset|
    (radians) and commanded travel (m), the last window's mean, the windows without progress,
    the lowest window mean and the windows since it, frames with no estimate."""

    n: int = 0
    sum: float = 0.0
    travel: float = 0.0
    prev_mean: float | None = None
    no_progress: int = 0
    best: float = math.inf
    since_best: int = 0
    blind: int = 0


class SignedLaw(TranslationLaw):
    """v = -g * d * c, d the signed distance estimate along the baseline
    (:mod:`episervo.control.arrival`) and g = min(translate_gain, max_step_fraction / dt);
    below planar_blend_m it blends into the planar fit (which needs no epipole) and servoes
    the residual heading the fit measures.

    eq. (8) drives s, a sum of distances, to zero; at the noise floor s no longer falls and its
    minimum along the baseline is flat, so it stops short. The signed estimate crosses zero at
    the goal, has no floor bias, and its sign says which way the goal is (a wrong epipole
    choice only flips it).

    Verdicts it proposes: "arrived" once the estimate, averaged over the frames at the floor
    (:class:`FloorAverage`), passes the arrival test after enter_frames frames at least;
    "stalled" after 2 x translate_window_frames frames at the floor without that, after four
    windows of almost no motion (< 2 cm) in which the offset found no new low (by 10 %: a bias
    of the tracker that servoing cannot remove), or after a window of frames with no estimate;
    "diverging" after three windows in which 5 cm or more of commanded travel did not bring the
    offset down by a tenth of what kappa predicts.
    """

    name = "signed"

    def __init__(self, config, carry):
        super().__init__(config, carry)
        self.floor = FloorAverage()
        self.p: _Progress = carry.setdefault("signed_progress", _Progress())

    def step(self, ctx, m, view) -> TranslationStep:
        cfg, p = self.config, self.p
        est = view.arrival
        d, se = est.distance_m, est.distance_se_m
        zero = np.zeros(2)
        if not (math.isfinite(d) and math.isfinite(est.along_m) and view.heading is not None):
            p.blind += 1
            if p.blind >= cfg.translate_window_frames:
                return TranslationStep(
                    zero, "stalled", f"no distance estimate for {p.blind} frames"
                )
            return TranslationStep(zero, None, "translating: no distance estimate")
        p.blind = 0
        consistent = d <= max(cfg.done_z * se, cfg.done_distance_m)
        text = f"distance estimate {d * 100:.2f} +/- {se * 100:.2f} cm"
        if consistent:
            # what the command in force did since the last frame, in the goal's axes, so the
            # average's frame-to-frame changes hold noise rather than motion
            c, s = math.cos(view.heading), math.sin(view.heading)
            q = ctx.prev_cmd
            moved = np.array([c * q.vx - s * q.vy, s * q.vx + c * q.vy]) * ctx.dt
            avg, heading = self.floor.update(est, view.heading, moved, q.omega * ctx.dt)
            verdict = arrival_test(avg, view.s_mean, heading, cfg)
            view.verdict_inputs, view.verdict = (avg, heading), verdict
            if self.floor.k >= cfg.enter_frames and verdict.ok:
                return TranslationStep(zero, "arrived", f"at the goal over {self.floor.k} frames")
            if self.floor.k >= 2 * cfg.translate_window_frames:
                return TranslationStep(
                    zero, "stalled", f"at the image's floor for {self.floor.k} frames"
                )
        elif self.floor.k:  # (an average with no frame in it is already reset)
            self.floor.reset()
        step = self._progress(ctx, est, consistent, text)
        if step is not None:
            return step
        g = capped_gain(cfg.translate_gain, cfg.max_step_fraction, ctx.dt)
        # along the baseline (eq. 8's direction) by the signed offset; near the goal, where the
        # common line is lost in the noise, by the planar fit, blended in below planar_blend_m:
        # v = -g ((1 - w) along c + w planar_m), on each axis's floats
        w = min(max(1.0 - abs(est.along_m) / cfg.planar_blend_m, 0.0), 1.0)
        a, k = (1.0 - w) * est.along_m, est.kappa
        (cx, cy), (px, py) = view.c[:2].tolist(), est.planar_rad.tolist()
        v = np.array([-g * (a * cx + w * (px / k)), -g * (a * cy + w * (py / k))])
        omega = -g * w * view.heading
        return TranslationStep(v, None, "translating: " + text, omega)

    def _progress(self, ctx, est, consistent: bool, text: str) -> TranslationStep | None:
        """Window tests on the image offset itself (radians), against the travel commanded
        meanwhile times the current kappa: a kappa still being learnt does not make the
        distance in metres look as if it grew."""
        cfg, p = self.config, self.p
        p.n += 1
        p.sum += abs(est.offset_rad)
        p.travel += ctx.prev_cmd.speed * ctx.dt
        if p.n < cfg.translate_window_frames:
            return None
        mean, travel, before = p.sum / p.n, p.travel, p.prev_mean
        if (
            before is not None
            and travel >= 0.05
            and not consistent
            and before - mean < 0.1 * est.kappa * travel
        ):
            p.no_progress += 1
        else:
            p.no_progress = 0
        p.prev_mean, p.n, p.sum, p.travel = mean, 0, 0.0, 0.0
        if mean < 0.9 * p.best:
            p.best, p.since_best = mean, 0
        elif travel < 0.02:  # holding still, off the floor, no new low
            p.since_best += 1
        zero = np.zeros(2)
        if p.since_best >= 4:
            return TranslationStep(
                zero,
                "stalled",
                f"the distance estimate has not fallen "
                f"for {4 * cfg.translate_window_frames} "
                f"frames: " + text,
            )
        if p.no_progress >= 3:
            k = est.kappa
            return TranslationStep(
                zero,
                "diverging",
                f"no progress: {travel:.2f} m of commanded travel in "
                f"{cfg.translate_window_frames} frames, distance estimate "
                f"{mean / k:.2f} m (was {before / k:.2f} m a window before)",
            )
        return None
