"""Value types of the controller: phases, the velocity command and the inspectable state."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..selfcal.refiner import RefinerSummary
    from .arrival import ArrivalEstimate


class Phase(str, enum.Enum):
    """Controller phases, in the order a run goes through them.

    ALIGN: coarse rotation into the basin of the paper's law (default controller only).
    ROTATE: eq. (7), drive xi to zero. DISAMBIGUATE: probe motion to pick the epipole.
    TRANSLATE: eq. (8) along the common line. Terminal: DONE, the image says the robot is at
    the goal (the arrival test passed); STALLED, stopped before the image could say so (the
    reason gives the residual and the estimated remaining distance); FAILED, the method broke
    down (no pairs, xi or s not decreasing).
    """

    ALIGN = "ALIGN"
    ROTATE = "ROTATE"
    DISAMBIGUATE = "DISAMBIGUATE"
    TRANSLATE = "TRANSLATE"
    DONE = "DONE"
    STALLED = "STALLED"
    FAILED = "FAILED"

    @property
    def terminal(self) -> bool:
        return self in TERMINAL_PHASES


#: the phase vocabulary, declared once: every phase, in run order, and the terminal ones (the
#: run ends there). The wire's ControllerState.phase, the launcher's and the judge's terminal
#: sets are these names (tests/test_controller_machine.py ties them).
PHASES: tuple[Phase, ...] = tuple(Phase)
TERMINAL_PHASES: frozenset[Phase] = frozenset({Phase.DONE, Phase.STALLED, Phase.FAILED})
PHASE_NAMES: tuple[str, ...] = tuple(p.value for p in PHASES)
TERMINAL_PHASE_NAMES: tuple[str, ...] = tuple(p.value for p in PHASES if p in TERMINAL_PHASES)


@dataclass(frozen=True)
class Twist:
    """Velocity command in the robot frame: vx forward and vy left, m/s; omega about +z, rad/s."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0

    @property
    def speed(self) -> float:
        return float(np.hypot(self.vx, self.vy))

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.omega])


ZERO_TWIST = Twist()


@dataclass(kw_only=True)
class ControllerState:
    """What the controller saw and decided at its last step.

    phase, reason: current phase and what it is doing (text for people); entered_because: why
    the controller entered the current phase. xi: auto-epipolar
    measure (see ``ControllerConfig.xi_on``). s: the paper's s(t), summed bi-conic arc lengths,
    pixels; s_mean = s / n_pairs (the controller's thresholds and gain use s_mean so they do
    not depend on how many features are tracked). sigma_s: sign of d xi / d theta in use.
    sigma: (3,) singular values of M. l: (3,) unit common line, overlaid mirror frame.
    epipole: (3,) chosen epipole direction c_d (pointing at the current position as seen from
    the goal), or None before DISAMBIGUATE has chosen. epipole_px: (2,) its image point.
    heading_estimate: image-based heading error estimate, radians (ALIGN: rotation scan;
    ROTATE and TRANSLATE with the "newton" law: virtual rotations; on the frame of a verdict:
    the planar fit's, which the arrival test judges), else None.
    phi: summed azimuth difference, radians (updated in ROTATE and DISAMBIGUATE).
    n_pairs: usable pairs; n_rejected: pairs dropped
    (non-finite or outside the mirror). arrival: the last TRANSLATE frame's
    :class:`~episervo.control.arrival.ArrivalEstimate` (noise floor, distance estimate), or
    None before translation. frames: frames processed; time_s, phase_time_s: seconds of the
    caller's dt since the start and since the phase was entered. selfcal: the online
    refiner's :class:`~episervo.selfcal.refiner.RefinerSummary` (what it estimated, how sure,
    applied or why not), or None when ``selfcal.enabled`` is off.
    """

    phase: Phase = Phase.ROTATE
    reason: str = "starting"
    entered_because: str = "starting"
    xi: float = float("nan")
    s: float = float("nan")
    s_mean: float = float("nan")
    sigma_s: float = 1.0
    sigma: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    l: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    epipole: np.ndarray | None = None
    epipole_px: np.ndarray | None = None
    heading_estimate: float | None = None
    phi: float = float("nan")
    n_pairs: int = 0
    n_rejected: int = 0
    arrival: ArrivalEstimate | None = None
    frames: int = 0
    time_s: float = 0.0
    phase_time_s: float = 0.0
    selfcal: RefinerSummary | None = None

    @property
    def distance_estimate_m(self) -> float | None:
        """Estimated distance to the goal, metres, from the image (None before TRANSLATE)."""
        a = self.arrival
        return None if a is None else float(a.distance_m)


def phase_durations(changes, t_end: float, ndigits: int = 6) -> dict[str, float]:
    """Seconds spent in each non-terminal phase. changes: (t s, phase name, ...) at every
    phase change, in time order; t_end: the end of the run, s. A phase entered more than
    once adds up."""
    out: dict[str, float] = {}
    bounds = [float(c[0]) for c in changes[1:]] + [float(t_end)]
    for c, t_b in zip(changes, bounds):
        name = str(c[1])
        if not Phase(name).terminal:
            out[name] = out.get(name, 0.0) + t_b - float(c[0])
    return {k: round(v, ndigits) for k, v in out.items()}
