"""ROTATE: eq. (7), omega = -alpha * sigma_s * Psi, until the views are auto-epipolar."""

from __future__ import annotations

import math

from ...biconic import heading_from_rotation_scan
from ..progress import ProgressMonitor
from ..types import Phase, Twist
from ..transitions import AUTO_EPIPOLAR, OUT_OF_BASIN, RE_ALIGNED, XI_NOT_DECREASING
from .base import Outcome, PhaseHandler


class Rotate(PhaseHandler):
    """Drives Psi (the rotation law's error) to zero; hands over once xi (or, for a law in
    radians, the heading estimate) is below its entry threshold on enter_frames frames, or
    once Psi stops falling over two windows of rotate_window_frames (its noise floor)."""

    phase = Phase.ROTATE

    def enter(self, ctx, m) -> None:
        self.count = 0
        self.rotated = 0.0
        self.progress = ProgressMonitor(self.config.rotate_window_frames, 0.9)
        ctx.rotation.reset(ctx.state.sigma_s)

    def step(self, ctx, m) -> Outcome:
        cfg, st, run = self.config, ctx.state, ctx.run
        st.l = m.l
        st.phi = m.phi(ctx.camera)
        law = ctx.rotation
        e = law.error(m, ctx.last_dtheta)
        psi = e.psi
        st.sigma_s = e.sigma_s
        if e.heading is not None:
            st.heading_estimate = e.heading
        self.rotated += abs(ctx.last_dtheta)
        if self.rotated > cfg.max_rotation_rad:
            return Outcome(
                Twist(),
                XI_NOT_DECREASING,
                f"xi not decreasing: rotated {math.degrees(self.rotated):.0f} deg, xi={m.xi:.3g}",
            )
        close = m.xi < cfg.xi_enter or (law.radians and psi < cfg.heading_enter_rad)
        self.count = self.count + 1 if close else 0
        handover = None
        if self.count >= cfg.enter_frames:
            handover = (
                f"heading estimate {math.degrees(psi):.4f} deg, xi={m.xi:.3g}"
                if law.radians
                else f"xi={m.xi:.3g} < {cfg.xi_enter:g}"
            )
        elif self.progress.update(psi):
            handover = f"xi={m.xi:.3g} at its noise floor"
            # the re-check thresholds rise to 3x the floor (a window's mean, not one frame),
            # never past half the alignment tolerance (the derotation stops there)
            floor = self.progress.last_mean
            run.xi_exit = max(cfg.xi_exit, 3.0 * m.xi)
            run.heading_exit = min(
                max(cfg.heading_exit_rad, 3.0 * floor), 0.5 * cfg.align_tolerance_rad
            )
        if handover is not None:
            # a local minimum of xi (near +/-180 deg) is no place to hand over: the paper's
            # laws know it by xi above xi_floor_max. A radian law, whose floor under noise can
            # be higher, asks the full-circle scan where the global minimum is -- on its first
            # rotation without ALIGN only: ALIGN already brought it into the basin, and near
            # the goal a half turn about the axis is auto-epipolar too (t ~ 0), so the scan
            # cannot tell the two apart there
            if law.radians:
                local = False
                if run.c is None and not cfg.initial_alignment:
                    h = heading_from_rotation_scan(m.ud, m.ua, cfg.scan_steps)
                    local = abs(h) > cfg.align_tolerance_rad
                    what = f"the full-circle minimum of xi is {math.degrees(h):.0f} deg away"
                    if local and not run.realigned:
                        # a turn at a route's key wider than the law's basin: the scan
                        # knows where the minimum is, so ALIGN turns there, once
                        run.realigned = True
                        return Outcome(Twist(), OUT_OF_BASIN, f"{what}: aligning")
            else:
                local = m.xi > cfg.xi_floor_max
                what = f"stuck at xi={m.xi:.3g} > {cfg.xi_floor_max:g}"
            if local:
                return Outcome(
                    Twist(),
                    XI_NOT_DECREASING,
                    f"xi not decreasing: {what}, a local minimum (heading outside "
                    f"the basin of eq. 7)",
                )
        if handover is not None:
            if run.c is None:
                return Outcome(Twist(), AUTO_EPIPOLAR, handover + "; probing the guessed epipole")
            return Outcome(Twist(), RE_ALIGNED, handover + "; translating")
        st.reason = f"rotating: xi={m.xi:.3g}"
        # Before any rotation the commanded-sign laws guess sigma_s; the next frame's change of
        # Psi corrects it.
        return Outcome(Twist(0.0, 0.0, law.omega(e, ctx.dt)))
