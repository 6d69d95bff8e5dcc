"""Driver SDK: plug real cameras and bases into episervo (see docs/protocol.md)."""

from .safety import BaseSafety, SafetyConfig

__all__ = ["BaseSafety", "SafetyConfig"]
