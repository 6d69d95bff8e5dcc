"""The interfaces of the control laws (see the package docstring)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from ..config import ControllerConfig
    from ..measurement import Measurement


@dataclass(frozen=True)
class RotationError:
    """What a rotation law reads of one frame.

    psi: the rotation error Psi of eq. (7), >= 0 (units of the law: xi, sigma_3, or radians).
    sigma_s: the sign of d xi / d theta in use. heading: estimate of the heading error
    theta - theta_goal, radians, or None if the law has none.
    """

    psi: float
    sigma_s: float
    heading: float | None = None


class RotationLaw:
    """eq. (7): omega = -alpha * sigma_s * Psi. One instance per run; :meth:`reset` on each
    entry into ROTATE.

    radians: Psi is an angle, so the command can be capped to a fraction of it per frame (a
    gain that stays stable under frames of actuation delay at any frame rate).
    """

    name: str = ""
    radians: bool = False

    def __init__(self, config: "ControllerConfig"):
        self.config = config
        self.reset(1.0)

    def reset(self, sigma_s: float) -> None:
        self.sigma_s = sigma_s

    def error(self, m: "Measurement", last_dtheta: float) -> RotationError:
        """The rotation error of frame ``m``; ``last_dtheta``: the rotation commanded over the
        previous frame, radians."""
        raise NotImplementedError

    def omega(self, e: RotationError, dt: float) -> float:
        """The commanded rate, rad/s."""
        alpha = self.config.alpha
        if self.radians:
            alpha = capped_gain(alpha, self.config.max_step_fraction, dt)
        return -alpha * e.sigma_s * e.psi


class CommandedSignLaw(RotationLaw):
    """Laws whose sign sigma_s comes from the change of Psi over the last commanded rotation
    (the paper's sigma_s = sign(d xi / dt) read with the known sign of the rotation)."""

    def reset(self, sigma_s: float) -> None:
        super().reset(sigma_s)
        self._prev: float | None = None

    def psi(self, m: "Measurement") -> float:
        raise NotImplementedError

    def error(self, m: "Measurement", last_dtheta: float) -> RotationError:
        psi = self.psi(m)
        if self._prev is not None and abs(last_dtheta) > 0.0:
            dpsi = psi - self._prev
            if dpsi != 0.0:
                self.sigma_s = 1.0 if dpsi * last_dtheta > 0 else -1.0
        self._prev = psi
        return RotationError(psi, self.sigma_s)


#: what a translation law may propose (the TRANSLATE phase maps it to a transition)
Verdict = Literal["arrived", "stalled", "diverging"]


@dataclass(frozen=True)
class TranslationStep:
    """What a translation law decides on one frame.

    velocity: (2,) commanded (vx, vy), m/s, in the frame of the view the law read (the goal's
    axes once derotated; the phase turns it into the robot frame); omega: rad/s (a law may
    correct the residual heading near the goal). verdict: None to go on, else one of
    "arrived" (the law believes the robot is at the goal: the arrival test decides), "stalled"
    (no progress, s near its floor), "diverging" (no progress, s far from its floor).
    reason: text for people.
    """

    velocity: np.ndarray
    verdict: Verdict | None
    reason: str
    omega: float = 0.0


class TranslationLaw:
    """eq. (8) and its variants: the velocity along the baseline. One instance per entry into
    TRANSLATE (``carry`` hands over what must survive a re-rotation)."""

    name: str = ""

    def __init__(self, config: "ControllerConfig", carry: dict):
        self.config = config
        self.carry = carry

    def step(self, ctx, m: "Measurement", view) -> TranslationStep:
        raise NotImplementedError


def capped_gain(gain: float, fraction: float, dt: float) -> float:
    """A proportional gain, 1/s, capped so one frame moves at most ``fraction`` of the error:
    with d frames of actuation delay the loop stays stable while fraction * (d + 1) < ~1.5."""
    return min(gain, fraction / dt) if dt > 0 else gain
