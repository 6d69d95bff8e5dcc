"""The ideal virtual camera: projects scene points with the true calibration, plus pixel noise."""

from __future__ import annotations

import numpy as np

from episervo.camera import Camera
from episervo.frames import world_to_mirror

from .floorplan import FloorPlan, normals_at, occluded
from .mount import Mount


class IdealCamera:
    """Projects world points seen from a robot pose to pixels.

    camera: the true calibration. points_world: (N, 3) metres. height: mirror focus above the
    floor, metres. noise_px: standard deviation of Gaussian pixel noise added to every
    observation (u and v independently). rng: numpy Generator for the noise. plan: the
    world's floor plan (episervo_sim.floorplan): a point is seen only if no face of a wall or
    box, and no pillar, stands between the mirror and it (all of them floor to ceiling);
    None, or a plan without obstacles, sees every point in the mirror's view. mount: the
    head's tilt and offset on the robot (episervo_sim.mount), None for a perfect mount.
    """

    def __init__(
        self,
        camera: Camera,
        points_world: np.ndarray,
        height: float,
        noise_px: float = 0.0,
        rng: np.random.Generator | None = None,
        plan: FloorPlan | None = None,
        mount: Mount | None = None,
    ):
        self.camera = camera
        self.mount = mount
        self.points_world = np.asarray(points_world, dtype=np.float64)
        self.height = float(height)
        self.noise_px = float(noise_px)
        self.rng = rng or np.random.default_rng(0)
        self.plan = plan if plan is not None and plan.has_obstacles else None
        if self.plan is not None:  # each point's face, so those turned away skip the test
            self._normals = normals_at(self.plan, self.points_world[:, :2])

    def observe(self, pose_world_robot) -> np.ndarray:
        """(N, 2) pixels of every scene point from ``pose_world_robot`` (NaN where unseen);
        row i is always point i, so rows are the track ids."""
        eye = pose_world_robot
        if self.mount is None:
            p = world_to_mirror(self.points_world, eye, self.height)
        else:
            eye = self.mount.sensor_pose(eye)
            p = self.mount.to_sensor(world_to_mirror(self.points_world, eye, self.height))
        m = self.camera.project(p)
        if self.noise_px > 0:
            m = m + self.rng.normal(0.0, self.noise_px, m.shape)
            m[~self.camera._inside_rim_pixels(m)] = np.nan
        if self.plan is not None:
            m[occluded(self.plan, eye, self.points_world[:, :2], self._normals)] = np.nan
        return m
