"""The epipolar visual servoing controller (pure: numpy only)."""

from .config import ControllerConfig
from .controller import EpipolarController
from .limits import TwistLimits, apply_limits, clamp_twist, limit_rate
from .types import ZERO_TWIST, ControllerState, Phase, Twist

__all__ = [
    "ControllerConfig",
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
