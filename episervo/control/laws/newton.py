"""The default rotation law: sign and Psi from virtual rotations of the current view."""

from __future__ import annotations

from .base import RotationError, RotationLaw


class NewtonLaw(RotationLaw):
    """sigma_s = sign(xi(+d) - xi(-d)) and Psi = |xi' / xi''|, the Newton step to the minimum
    of xi, for virtual rotations of the current view by +/- virtual_step_rad. Needs no motion
    to know the sign, so it does not chatter at xi's noise floor; Psi is in radians, so the
    commanded rotation per frame is capped at ``max_step_fraction`` of it."""

    name = "newton"
    radians = True

    def error(self, m, last_dtheta: float) -> RotationError:
        sign, step = m.newton_heading(self.config.virtual_step_rad)
        self.sigma_s = sign
        return RotationError(step, sign, sign * step)
