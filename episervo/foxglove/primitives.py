"""Foxglove building blocks the scene and the image annotations share: timestamps,
rotations about z, and the colours of the view."""

from __future__ import annotations

import math

from foxglove import messages as fg

RED = fg.Color(r=0.95, g=0.2, b=0.2, a=1.0)
GREEN = fg.Color(r=0.2, g=0.9, b=0.3, a=1.0)
BLUE = fg.Color(r=0.3, g=0.6, b=1.0, a=0.55)
GREY = fg.Color(r=0.8, g=0.8, b=0.8, a=0.6)
YELLOW = fg.Color(r=1.0, g=0.85, b=0.1, a=1.0)
PATH = fg.Color(r=0.2, g=0.7, b=1.0, a=1.0)
TRUTH = fg.Color(r=1.0, g=0.6, b=0.1, a=0.8)


def stamp(t: float) -> fg.Timestamp:
    """A Foxglove timestamp of ``t`` seconds (nanoseconds truncated, never a full second)."""
    sec = int(math.floor(t))
    return fg.Timestamp(sec, min(int((t - sec) * 1e9), 999_999_999))


def quat_z(theta: float) -> fg.Quaternion:
    """The rotation by ``theta`` radians about z (counter-clockwise seen from above)."""
    return fg.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))
