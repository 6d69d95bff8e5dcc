"""The epipolar visual servoing controller (pure: numpy only)."""

from .config import ControllerConfig
from .controller import EpipolarController
from .limits import TwistLimits, apply_limits, clamp_twist, limit_rate
from .types import ZERO_TWIST, ControllerState, Phase, Twist, phase_durations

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
    "Twist",
    "ZERO_TWIST",
]
