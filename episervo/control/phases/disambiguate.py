"""DISAMBIGUATE: probe toward a guessed epipole and watch phi (paper Sec. IV, Fig. 6b)."""

from __future__ import annotations

import numpy as np

from ..types import Phase, Twist
from ..transitions import EPIPOLE_CHOSEN
from .base import Outcome, PhaseHandler, horizontal


class Disambiguate(PhaseHandler):
    """Moves probe_distance at probe_speed toward the guessed epipole (the guess from the
    features' motion); keeps it if the summed azimuth difference phi fell, else takes the
    other."""

    phase = Phase.DISAMBIGUATE

    def enter(self, ctx, m) -> None:
        l = horizontal(m.l)
        # seen from the current position, displaced by +t from the goal, features sit
        # farther from +t than in the desired view
        score = float(np.sum((m.ud - m.ua) @ l))
        self.guess = l if score >= 0 else -l
        self.phi0 = ctx.state.phi

    def step(self, ctx, m) -> Outcome:
        cfg, st = self.config, ctx.state
        st.l = m.l
        st.phi = m.phi(ctx.camera)
        if ctx.phase_travel >= cfg.probe_distance:
            dphi = st.phi - self.phi0
            keep = dphi < 0
            ctx.run.c = self.guess if keep else -self.guess
            return Outcome(
                Twist(),
                EPIPOLE_CHOSEN,
                f"epipole chosen: phi changed by {dphi:+.3g} rad, "
                f"{'kept' if keep else 'flipped'} the guess",
            )
        st.epipole = self.guess
        st.epipole_px = ctx.camera.pixel_from_direction(self.guess)
        st.reason = f"probing: {ctx.phase_travel * 100:.1f}/{cfg.probe_distance * 100:.1f} cm"
        g = self.guess
        return Outcome(Twist(-cfg.probe_speed * g[0], -cfg.probe_speed * g[1], 0.0))
