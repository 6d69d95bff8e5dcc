"""The paper's translation law, eq. (8): v = -k * s(t) * c_d, with its stall tests."""

from __future__ import annotations

import math

import numpy as np

from ..line_search import LineSearch
from ..progress import ProgressMonitor
from .base import TranslationLaw, TranslationStep


class Eq8Law(TranslationLaw):
    """v = -k * s_mean * c (s_mean: s / n, so the gain does not depend on how many features
    are tracked). Proposes arrival when s_mean < s_stop_px, or when the mean of the tracked s
    over a window of translate_window_frames is not 2 % below the window before while below
    stall_fraction of its value when translation began (its noise floor). If s stalls above
    its start value the chosen epipole was the wrong one: turn round (at most max_reversals
    times). Otherwise a stall is "diverging". With ``line_search`` it also turns round at the
    minimum of s along the baseline, halving the gain.
    """

    name = "s"

    def __init__(self, config, carry):
        super().__init__(config, carry)
        carry.setdefault("s_start", None)
        carry.setdefault("frames", 0)
        carry.setdefault("reversal_frame", -math.inf)
        carry.setdefault("reversals", 0)
        carry.setdefault("gain_scale", 1.0)
        self.progress = ProgressMonitor(config.translate_window_frames, 0.98)
        self.s_peak = -math.inf  # highest tracked s since translation or its turn
        self.holds = 0  # stall verdicts passed over while s came back
        self.search = (
            LineSearch(config.s_rise_px, config.max_reversals) if config.line_search else None
        )

    def _along(self, ctx, c: np.ndarray, s_mean: float, reason: str) -> TranslationStep:
        g = self.config.k * self.carry["gain_scale"] * s_mean
        return TranslationStep(np.array([-g * c[0], -g * c[1]]), None, reason)

    def step(self, ctx, m, view) -> TranslationStep:
        cfg, carry, run = self.config, self.carry, ctx.run
        s_track, s_mean = view.s_track, view.s_mean
        if carry["s_start"] is None:
            carry["s_start"] = s_track
        s_start = carry["s_start"]
        self.s_peak = max(self.s_peak, s_track)
        carry["frames"] += 1
        zero = np.zeros(2)
        if s_mean < cfg.s_stop_px:
            return TranslationStep(zero, "arrived", f"s_mean={s_mean:.3g} px < {cfg.s_stop_px:g}")
        if self.progress.update(s_track):
            if s_track < cfg.stall_fraction * s_start:
                return TranslationStep(
                    zero, "stalled", f"s_mean={s_mean:.3g} px at its noise floor"
                )
            if s_track > s_start and carry["reversals"] < cfg.max_reversals:
                # farther from the goal than when translation began: the epipole chosen after
                # the probe was the wrong one (or the robot was pushed). Turn round, unless
                # - s is already well below its peak since the last turn: the robot is coming
                #   back. Its windows straddle the turn, so they look stalled. With actuation
                #   delay, turning again here would oscillate. Passed over at most twice per
                #   turn, so a real stall still ends;
                # - the line search has just turned.
                if s_track < self.progress.ratio * self.s_peak and self.holds < 2:
                    self.holds += 1
                    reason = (
                        f"s {s_track:.3g} px, down from {self.s_peak:.3g} since the "
                        f"turn: keeping the direction"
                    )
                elif carry["frames"] - carry["reversal_frame"] > 2 * cfg.translate_window_frames:
                    carry["reversals"] += 1
                    carry["reversal_frame"] = carry["frames"]
                    run.c = -run.c
                    if self.search is not None:
                        self.search.restart(s_track)
                    self.s_peak, self.holds = s_track, 0
                    reason = (
                        f"s grew from {s_start:.3g} to {s_track:.3g} px: reversed "
                        f"along the baseline"
                    )
                else:
                    reason = (
                        f"s grew from {s_start:.3g} to {s_track:.3g} px, just after a "
                        f"turn: waiting for it to take effect"
                    )
                self.progress.reset()
                return self._along(ctx, run.c, s_mean, reason)
            return TranslationStep(
                zero,
                "diverging",
                f"s not decreasing: s_mean={s_mean:.3g} px over "
                f"{2 * cfg.translate_window_frames} frames (tracked s "
                f"{s_track:.3g} px vs {s_start:.3g} at the start of "
                f"translation)",
            )
        if self.search is not None:
            r = self.search.update(s_track)
            if r == "done":
                return TranslationStep(
                    zero,
                    "arrived",
                    f"s_mean={s_mean:.3g} px: at its minimum along the "
                    f"baseline after {cfg.max_reversals} reversals",
                )
            if r == "reverse":
                carry["gain_scale"] = max(0.25, 0.5 * carry["gain_scale"])
                carry["reversal_frame"] = carry["frames"]
                run.c = -run.c
                self.s_peak, self.holds = s_track, 0
        return self._along(ctx, run.c, s_mean, f"translating: s_mean={s_mean:.3g} px")
