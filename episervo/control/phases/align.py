"""ALIGN: coarse rotation into the basin of eq. (7), from a virtual-rotation scan."""

from __future__ import annotations

import math

from ...biconic import heading_from_azimuths, heading_from_rotation_scan
from ..laws.base import capped_gain
from ..types import Phase, Twist
from ..transitions import ALIGNED
from .base import Outcome, PhaseHandler


class Align(PhaseHandler):
    """omega = -align_gain * h, h the virtual rotation of the current view that minimises xi
    over the half circle about the heading the features' azimuths give (xi has further
    minima near +/-180 deg that eq. 7 alone would descend into, and with a wrong calibration
    one of them can be the deepest; the azimuths cannot be half a turn off). Default
    controller only."""

    phase = Phase.ALIGN

    def step(self, ctx, m) -> Outcome:
        cfg, st = self.config, ctx.state
        st.l = m.l
        est = heading_from_rotation_scan(
            m.ud, m.ua, cfg.scan_steps, near=heading_from_azimuths(m.ud, m.ua)
        )
        st.heading_estimate = est
        if abs(est) < cfg.align_tolerance_rad:
            st.sigma_s = 1.0 if est >= 0 else -1.0
            return Outcome(
                Twist(), ALIGNED, f"aligned: heading estimate {math.degrees(est):.1f} deg"
            )
        st.reason = f"aligning: heading estimate {math.degrees(est):.1f} deg"
        gain = capped_gain(cfg.align_gain, cfg.max_step_fraction, ctx.dt)
        return Outcome(Twist(0.0, 0.0, -gain * est))
