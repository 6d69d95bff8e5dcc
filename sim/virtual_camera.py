"""The rendering virtual camera of a scenario: the renderer and the camera's optics, built once."""

from __future__ import annotations

import numpy as np

from .render import CatadioptricRenderer, build_scene
from .render.optics import optics_for
from .scenario import Scenario
from .world import hall_scene


class VirtualCamera:
    """camera: the true calibration; renderer: the hall seen through it; optics: its body,
    blur and sensor noise. :meth:`image` is what the sensor delivers at a pose."""

    def __init__(
        self, scenario: Scenario, colour: bool = False, rng: np.random.Generator | None = None
    ):
        self.camera = scenario.camera.build(scenario.base_dir)
        self.renderer = CatadioptricRenderer(
            self.camera,
            build_scene(hall_scene(scenario.world)),
            scenario.camera.height,
            colour=colour,
        )
        self.optics = optics_for(
            scenario.camera,
            self.camera,
            rng if rng is not None else np.random.default_rng(scenario.run.seed + 13),
        )

    def image(self, pose_world_robot) -> np.ndarray:
        """(H, W) uint8 (or BGR) image at (x m, y m, theta rad)."""
        return self.optics.apply(self.renderer.render(pose_world_robot))
