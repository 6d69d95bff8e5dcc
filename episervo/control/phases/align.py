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
    controller only.

    With the online calibration on (``selfcal.enabled``) and the image centre not yet known,
    the robot first turns in place, the way it will align, through up to
    ``selfcal.survey_deg`` at ``selfcal.survey_rate_deg_s`` (stopping as soon as the centre
    is known): the arcs the features sweep give the centre and aspect
    (episervo.selfcal.rotation_centre), which a start already near the goal heading would
    otherwise never show."""

    phase = Phase.ALIGN

    def step(self, ctx, m) -> Outcome:
        cfg, st = self.config, ctx.state
        st.l = m.l
        est = heading_from_rotation_scan(
            m.ud, m.ua, cfg.scan_steps, near=heading_from_azimuths(m.ud, m.ua)
        )
        st.heading_estimate = est
        survey = self._survey(ctx, est)
        if survey is not None:
            return survey
        if abs(est) < cfg.align_tolerance_rad:
            st.sigma_s = 1.0 if est >= 0 else -1.0
            return Outcome(
                Twist(), ALIGNED, f"aligned: heading estimate {math.degrees(est):.1f} deg"
            )
        st.reason = f"aligning: heading estimate {math.degrees(est):.1f} deg"
        gain = capped_gain(cfg.align_gain, cfg.max_step_fraction, ctx.dt)
        return Outcome(Twist(0.0, 0.0, -gain * est))

    def _survey(self, ctx, est: float) -> Outcome | None:
        """The survey turn's command while it is due, else None."""
        sc, run = self.config.selfcal, ctx.run
        known = ctx.state.selfcal is not None and ctx.state.selfcal.centre_settled
        total = math.radians(sc.survey_deg)
        if not sc.enabled or known or run.surveyed >= total:
            return None
        if run.survey_sign == 0.0:  # the way ALIGN will turn, on through the goal heading
            run.survey_sign = -1.0 if est >= 0 else 1.0
        omega = run.survey_sign * math.radians(sc.survey_rate_deg_s)
        run.surveyed += abs(omega) * ctx.dt
        ctx.state.reason = (
            f"surveying for the calibration: turned {math.degrees(run.surveyed):.0f} of "
            f"{sc.survey_deg:g} deg (heading estimate {math.degrees(est):.1f} deg)"
        )
        return Outcome(Twist(0.0, 0.0, omega))
