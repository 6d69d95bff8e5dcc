"""How the catadioptric head sits on the robot: a real mount is tilted and off the axis.

The controller and every calibration assume the mirror's axis vertical and on the robot's
rotation axis. :class:`Mount` is how far the simulated head is from that, applied to the
camera itself (the rendered images and the ideal features are those of the misaligned head),
not to anyone's belief: a tilt (the head's axis leans by ``tilt_deg`` towards an azimuth) and
an offset of the mirror's focus from the rotation axis (``offset_m`` in the robot frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from episervo.frames import axis_rotation


@dataclass(frozen=True)
class Mount:
    """R_robot_sensor: (3, 3) rotation from the head's mirror frame to the robot frame
    (identity: the axis vertical). offset_m: (dx, dy) of the mirror's focus from the
    robot's rotation axis, robot frame, metres."""

    R_robot_sensor: np.ndarray = field(default_factory=lambda: np.eye(3))
    offset_m: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def drawn(cls, tilt_deg: float, offset_mm: float, rng: np.random.Generator) -> "Mount":
        """A mount tilted by ``tilt_deg`` and offset by ``offset_mm``, each towards an azimuth
        drawn uniformly from ``rng`` (the size is given, the direction is chance)."""
        lean, away = rng.uniform(0.0, 2.0 * math.pi, 2)
        # leaning towards azimuth `lean` is a rotation about the horizontal axis across it
        axis = np.array([-math.sin(lean), math.cos(lean), 0.0])
        r = offset_mm * 1e-3
        return cls(
            axis_rotation(axis, math.radians(tilt_deg)),
            (r * math.cos(away), r * math.sin(away)),
        )

    @property
    def ideal(self) -> bool:
        return self.offset_m == (0.0, 0.0) and bool(np.array_equal(self.R_robot_sensor, np.eye(3)))

    def sensor_pose(self, pose_world_robot) -> tuple[float, float, float]:
        """(x, y, theta) of the mirror's focus for the robot at ``pose_world_robot``."""
        x, y, th = (float(v) for v in pose_world_robot)
        dx, dy = self.offset_m
        c, s = math.cos(th), math.sin(th)
        return (x + c * dx - s * dy, y + s * dx + c * dy, th)

    def to_sensor(self, v: np.ndarray) -> np.ndarray:
        """(N, 3) vectors in the robot's axes at the focus -> the same in the mirror frame."""
        return v @ self.R_robot_sensor

    def to_robot(self, v: np.ndarray) -> np.ndarray:
        """(N, 3) vectors in the mirror frame -> the same in the robot's axes."""
        return v @ self.R_robot_sensor.T


def mount_for(tilt_deg: float, offset_mm: float, seed: int) -> Mount | None:
    """The run's mount (its directions from ``seed``), or None for a perfect one."""
    if tilt_deg == 0.0 and offset_mm == 0.0:
        return None
    return Mount.drawn(tilt_deg, offset_mm, np.random.default_rng(seed + 19))
