"""What every phase shares: a step's outcome, the run's memory, the handler interface."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..transitions import Transition, out_of
from ..types import Phase, Twist

if TYPE_CHECKING:
    from ...camera.model import Camera
    from ..arrival import ArrivalEstimator
    from ..config import ControllerConfig
    from ..laws import RotationLaw
    from ..measurement import Measurement
    from ..types import ControllerState


@dataclass(frozen=True)
class Outcome:
    """A phase's answer to one frame: the twist it wants and, optionally, the transition it
    takes (a constant of :mod:`episervo.control.transitions`, never its name)."""

    twist: Twist
    transition: Transition | None = None
    reason: str = ""


@dataclass(kw_only=True)
class RunMemory:
    """What survives phase changes within one run.

    c: (3,) chosen epipole, None until DISAMBIGUATE chose (robot frame; in TRANSLATE, the frame
    of the derotated view, i.e. the goal's axes). xi_exit, heading_exit: TRANSLATE's
    re-rotation thresholds (raised to the floor found by ROTATE). final_rotations: final
    heading checks done; drift_rotations: re-rotations because the heading drifted. carry: what
    a translation law keeps across re-rotations.
    arrival: the arrival estimator (its kappa is learnt from the run's motion).
    surveyed: rotation commanded by ALIGN's survey turn for the online calibration, radians;
    survey_sign: its direction (+1 or -1, chosen on its first frame; 0 before).
    realigned: ROTATE, run without ALIGN, found itself in a local minimum and handed over to
    ALIGN (once a run).
    """

    c: np.ndarray | None = None
    xi_exit: float = math.inf
    heading_exit: float = math.inf
    final_rotations: int = 0
    drift_rotations: int = 0
    carry: dict = field(default_factory=dict)
    arrival: "ArrivalEstimator | None" = None
    surveyed: float = 0.0
    survey_sign: float = 0.0
    realigned: bool = False


@dataclass(kw_only=True)
class Context:
    """Everything a phase reads besides the frame's measurement.

    dt: seconds since the previous processed frame. last_dtheta: rotation commanded over that
    interval, radians; prev_cmd: the command then in force. phase_travel: commanded travel
    since the phase was entered, metres. ids: (N,) integer track ids of this frame's pairs,
    or None.
    """

    config: "ControllerConfig"
    camera: "Camera"
    state: "ControllerState"
    run: RunMemory
    rotation: "RotationLaw"
    ids: np.ndarray | None = None
    dt: float = 0.0
    last_dtheta: float = 0.0
    prev_cmd: Twist = Twist()
    phase_travel: float = 0.0


class PhaseHandler:
    """One phase of the machine (one module of this package each).

    phase: the Phase it runs; its outgoing edges are the table's rows out of it
    (:meth:`transitions`). :meth:`enter` is called on every entry (fresh per-visit trackers);
    :meth:`step` once per frame.
    """

    phase: ClassVar[Phase]

    @classmethod
    def transitions(cls) -> tuple[Transition, ...]:
        """The transitions this phase may return: the table's rows out of it."""
        return out_of(cls.phase)

    def __init__(self, config: "ControllerConfig"):
        self.config = config

    def needs_common_line(self) -> bool:
        """Whether this phase reads the frame's common line l (else only xi is computed)."""
        return True

    def virtual_step(self) -> float | None:
        """The virtual rotation, radians, at which this phase reads the frame's
        :meth:`~episervo.control.measurement.Measurement.newton_heading` when it does not read
        l (the measurement then computes both in one call), else None."""
        return None

    def enter(self, ctx: Context, m: "Measurement | None") -> None:
        pass

    def step(self, ctx: Context, m: "Measurement") -> Outcome:
        raise NotImplementedError


def horizontal(l: np.ndarray) -> np.ndarray:
    """The common line projected on the floor plane, unit (planar motion: l_z ~ 0)."""
    x, y = float(l[0]), float(l[1])
    n = math.hypot(x, y)
    return np.array([x / n, y / n, 0.0]) if n > 0 else np.array([1.0, 0.0, 0.0])
