"""The rendering virtual camera of a scenario: the renderer, the camera's optics and its
imperfections (episervo_sim.render.realism), built once."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from .mount import mount_for
from .render import CatadioptricRenderer, build_scene
from .render.optics import optics_for
from .render.realism import People, Sensor, run_lighting
from .scenario import Scenario
from .world import hall_scene

#: image azimuth of the mast (degrees from +u towards +v): behind the robot
MAST_AZIMUTH_DEG = 180.0


class VirtualCamera:
    """camera: the true calibration (with the body and mast of the realism in its mask);
    renderer: the hall seen through it; optics: the scenario's body, blur and noise.
    :meth:`image` is what the sensor delivers at a pose during the run,
    :meth:`desired_image` what it delivered when the goal was taught (the taught lighting,
    nobody in the hall)."""

    def __init__(
        self, scenario: Scenario, colour: bool = False, rng: np.random.Generator | None = None
    ):
        self.realism = r = scenario.realism
        cam = scenario.camera.build(scenario.base_dir)
        if r.body_radius_px or r.mast_deg:
            sectors = cam.sectors_deg
            if r.mast_deg:
                half = 0.5 * r.mast_deg
                sectors = sectors + ((MAST_AZIMUTH_DEG - half, MAST_AZIMUTH_DEG + half),)
            cam = cam.with_changes(
                inner_px=max(cam.inner_px, r.body_radius_px), sectors_deg=sectors
            )
        self.camera = cam
        self.height = scenario.camera.height
        self.rate_hz = scenario.run.rate_hz
        atlas = build_scene(hall_scene(scenario.world))
        self.mount = mount_for(
            scenario.run.mount_tilt_deg, scenario.run.mount_offset_mm, scenario.run.seed
        )
        self.renderer = CatadioptricRenderer(
            cam, atlas, self.height, colour=colour, mount=self.mount
        )
        self.run_renderer = self.renderer
        if r.lighting_change:  # the run's lights: dimmed, one lamp off
            lamp = (0.25 * atlas.scene.half_x, -0.2 * atlas.scene.half_y)
            dim = dataclasses.replace(
                atlas,
                atlas_gray=run_lighting(atlas.atlas_gray, atlas, lamp),
                atlas_bgr=run_lighting(atlas.atlas_bgr, atlas, lamp),
            )
            self.run_renderer = CatadioptricRenderer(
                cam, dim, self.height, colour=colour, mount=self.mount
            )
        rng = rng if rng is not None else np.random.default_rng(scenario.run.seed + 13)
        self.optics = optics_for(scenario.camera, cam, rng)
        # the sensor's noise: its own generators, so runs repeat whatever else draws numbers
        seed = scenario.run.seed + 17
        self.sensor = Sensor(r, cam, np.random.default_rng(seed)) if r.active else None
        self.taught_sensor = Sensor(r, cam, np.random.default_rng(seed + 1)) if r.active else None
        self.people = People(r.people, atlas.scene, scenario.run.seed + 29) if r.people else None
        # where the body and mast hide the mirror (painted dark), and the rim (nothing is
        # seen beyond it, people included): precomputed, so a frame is one masked copy each
        self.hidden = (cam.mask_image() == 0) if (r.body_radius_px or r.mast_deg) else None
        rim = cam.with_changes(inner_px=0.0, sectors_deg=()).mask_image() if r.people else None
        self.beyond_rim = (rim == 0) if rim is not None else None
        self.frames = 0
        self._last_pose: tuple[float, float, float] | None = None

    def _blurred(self, renderer, pose) -> tuple[np.ndarray, float]:
        """The frame over the exposure, and the length (px) of a motion blur left to the
        sensor. The image moves by ``blur_px`` during the exposure: from 1 px on, sub-frames
        are rendered along the motion (at most 1 px apart, up to 4) and averaged; a shorter
        blur is returned for the sensor to add as a Gaussian of the same variance."""
        img = renderer.render(pose)
        r, last = self.realism, self._last_pose
        if r.exposure_s <= 0 or last is None:
            return img, 0.0
        frac = r.exposure_s * self.rate_hz  # the exposure as a fraction of the frame interval
        dx, dy = pose[0] - last[0], pose[1] - last[1]
        dth = math.remainder(pose[2] - last[2], 2 * math.pi)
        rim = self.camera.rim_px if math.isfinite(self.camera.rim_px) else 300.0
        blur_px = frac * rim * (abs(dth) + math.hypot(dx, dy) / 2.0)
        if blur_px < 1.0:
            return img, blur_px
        n = min(4, 1 + math.ceil(blur_px))
        acc = img.astype(np.uint16)
        for k in range(1, n):
            a = frac * k / (n - 1)
            p = (pose[0] - a * dx, pose[1] - a * dy, pose[2] - a * dth)
            try:
                acc += renderer.render(p)
            except Exception:  # a sub-frame inside a pillar: keep what we have
                n = k
                break
        return cv2.convertScaleAbs(acc, alpha=1.0 / n), 0.0

    def _finish(
        self, img: np.ndarray, pose, t: float, sensor, people: bool, motion_px: float = 0.0
    ) -> np.ndarray:
        copied = False
        if people and self.people is not None:
            img, copied = img.copy(), True
            self.people.draw(img, self.camera, pose, self.height, t)
            np.copyto(img, 0, where=self._fit(self.beyond_rim, img))
        if self.hidden is not None:
            img = img if copied else img.copy()
            # the dark underside of the body, the mast
            np.copyto(img, 8, where=self._fit(self.hidden, img))
        img = self.optics.apply(img)
        return sensor.apply(img, t, motion_px) if sensor is not None else img

    @staticmethod
    def _fit(mask: np.ndarray, img: np.ndarray) -> np.ndarray:
        """An (H, W) mask for an (H, W) or (H, W, 3) image."""
        return mask if img.ndim == 2 else mask[..., None]

    def image(self, pose_world_robot, still: bool = False) -> np.ndarray:
        """(H, W) uint8 (or BGR) image at (x m, y m, theta rad), the next frame of the run;
        ``still``: the robot stands (no motion blur from the previous frame's pose)."""
        pose = tuple(float(v) for v in pose_world_robot)
        t = self.frames / self.rate_hz
        if still:
            self._last_pose = None
        img, motion_px = self._blurred(self.run_renderer, pose)
        self.frames += 1
        self._last_pose = pose
        return self._finish(img, pose, t, self.sensor, True, motion_px)

    def desired_image(self, pose_world_robot) -> np.ndarray:
        """The image taught at the goal: the taught lighting, nobody walking, no motion."""
        pose = tuple(float(v) for v in pose_world_robot)
        return self._finish(self.renderer.render(pose), pose, 0.0, self.taught_sensor, False)
