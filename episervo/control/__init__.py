"""The epipolar visual servoing controller (pure: numpy only)."""

from .config import ControllerConfig
from .controller import EpipolarController
from .limits import TwistLimits, apply_limits, clamp_twist, limit_rate
from .types import (
    PHASE_NAMES,
    PHASES,
    TERMINAL_PHASE_NAMES,
    TERMINAL_PHASES,
    ZERO_TWIST,
    ControllerState,
    Phase,
    Twist,
    phase_durations,
)

__all__ = [
    "ControllerConfig",
    "phase_durations",
    "EpipolarController",
    "TwistLimits",
    "apply_limits",
    "clamp_twist",
    "limit_rate",
    "ControllerState",
    "Phase",
    "PHASES",
    "PHASE_NAMES",
    "TERMINAL_PHASES",
    "TERMINAL_PHASE_NAMES",
    "Twist",
    "ZERO_TWIST",
]
