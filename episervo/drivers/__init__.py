"""Driver SDK: plug real cameras and bases into episervo (see docs/protocol.md)."""

from .safety import BaseSafety, SafetyConfig

__all__ = ["BaseSafety", "SafetyConfig", "BaseDriver", "CameraDriver", "run_base",
           "run_camera"]


def __getattr__(name):  # the Zenoh part loads on first use
    if name in ("BaseDriver", "CameraDriver", "run_base", "run_camera"):
        from . import sdk

        return getattr(sdk, name)
    raise AttributeError(name)
