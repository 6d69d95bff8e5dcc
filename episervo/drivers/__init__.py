"""Driver SDK: plug real cameras and bases into episervo (see docs/protocol.md)."""

from .safety import BaseSafety, SafetyConfig

__all__ = [
    "BaseSafety",
    "SafetyConfig",
    "BaseDriver",
    "BaseNode",
    "CameraDriver",
    "CameraNode",
    "run_base",
    "run_camera",
]


def __getattr__(name):  # the Zenoh part loads on first use
    if name in ("BaseDriver", "BaseNode", "run_base"):
        from . import base

        return getattr(base, name)
    if name in ("CameraDriver", "CameraNode", "run_camera"):
        from . import camera

        return getattr(camera, name)
    raise AttributeError(name)
