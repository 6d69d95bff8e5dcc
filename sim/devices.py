"""The simulated devices, as driver-SDK implementations: they run through the same
:class:`~episervo.drivers.CameraNode` / :class:`~episervo.drivers.BaseNode` as a user's
driver."""

from __future__ import annotations

import numpy as np

from episervo.control import Twist
from episervo.errors import ConfigError
from episervo.drivers.base import BaseDriver
from episervo.drivers.camera import CameraDriver
from episervo.frames import integrate_body_twist

from .scenario import Scenario
from .virtual_camera import VirtualCamera


class SimCamera(CameraDriver):
    """Renders the scenario's world at the ground-truth pose (the camera's optics included).
    cover: (first, count): the lens covered from frame ``first`` on for ``count`` frames
    (by the frame numbers :meth:`set_frame` gives: a step asked for again is the same
    frame), a person standing in front of it: a flat grey image."""

    wants_pose = True

    def __init__(
        self, scenario: Scenario, colour: bool = False, cover: tuple[int, int] | None = None
    ):
        self.vcam = VirtualCamera(scenario, colour=colour)
        self.calibration = self.vcam.camera
        self.mount_height = scenario.camera.height
        self._pose: tuple[float, float, float] | None = None
        if cover is not None and (cover[0] < 0 or cover[1] < 1):
            raise ConfigError(f"--cover: expected FRAME >= 0 and FRAMES >= 1, got {cover}")
        self.cover, self.seq = cover, 0

    def set_pose(self, pose_world_robot) -> None:
        self._pose = tuple(pose_world_robot)

    def grab(self) -> np.ndarray | None:
        if self._pose is None:
            return None
        img = self.vcam.image(self._pose)
        if self.cover is not None and 0 <= self.seq - self.cover[0] < self.cover[1]:
            return np.full_like(img, 90)  # a coat a hand's breadth from the mirror
        return img

    def set_frame(self, seq: int) -> None:
        self.seq = seq


class SimBase(BaseDriver):
    """A perfect holonomic base: the pose is the integral of what was applied; it is both
    the odometry and the ground truth."""

    def __init__(self, start: tuple[float, float, float]):
        self.pose = tuple(float(v) for v in start)

    def apply(self, twist: Twist, dt: float) -> None:
        self.pose = integrate_body_twist(self.pose, twist.vx, twist.vy, twist.omega, dt)

    def odometry(self):
        return self.pose

    def ground_truth(self):
        return self.pose
