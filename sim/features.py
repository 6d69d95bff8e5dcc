"""Feature sources of the closed loop: what the controller sees at each robot pose.

Both give the desired features once (``desired_px``, (M, 2) pixels) and, per pose, the current
pixels of the same M features ((M, 2), NaN where a feature is not seen or not tracked), so the
loop and the figures treat them alike.

- IdealFeatures: scene points projected with the true calibration (+ Gaussian pixel noise).
- RenderedFeatures: images rendered from the textured hall, run through the OpenCV tracker;
  the M features are the tracker's features of the desired image.
"""

from __future__ import annotations

import numpy as np

from episervo.camera import Camera
from episervo.tracking import PanoramicTracker, TrackerConfig

from .ideal_camera import IdealCamera
from .mount import mount_for
from .render.optics import optics_for
from .scenario import Scenario
from .virtual_camera import VirtualCamera
from .world import floor_plan, hall_points


class IdealFeatures:
    kind = "ideal"

    def __init__(self, scenario: Scenario, camera: Camera, rng: np.random.Generator):
        run = scenario.run
        self.points_world = hall_points(scenario.world)
        self.eye = IdealCamera(
            camera,
            self.points_world,
            scenario.camera.height,
            scenario.run.noise_px,
            rng,
            plan=floor_plan(scenario.world),  # walls, boxes and pillars hide what is behind
            mount=mount_for(run.mount_tilt_deg, run.mount_offset_mm, run.seed),
        )
        self.optics = optics_for(scenario.camera, camera, rng)
        self.desired_px = self.observe(scenario.goal)
        self.status = "OK"
        self.last_image = None

    def observe(self, pose) -> np.ndarray:
        m = self.eye.observe(pose)
        m[self.optics.hidden(m)] = np.nan  # behind the camera body
        return m


class RenderedFeatures:
    kind = "rendered"

    def __init__(
        self,
        scenario: Scenario,
        camera: Camera,
        rng: np.random.Generator,
        tracker_config: TrackerConfig | None = None,
    ):
        self.vcam = VirtualCamera(scenario, rng=rng)
        self.renderer, self.scene = self.vcam.renderer, self.vcam.renderer.scene
        self.noise_px = scenario.run.noise_px
        self.rng = rng
        self.desired_image = self._noisy(self.vcam.desired_image(scenario.goal))
        # the tracker knows the calibration's mask: the camera body and mast of the realism
        seen = camera.with_changes(
            inner_px=self.vcam.camera.inner_px, sectors_deg=self.vcam.camera.sectors_deg
        )
        self.tracker = PanoramicTracker(
            seen, self.desired_image, tracker_config, seed=scenario.run.seed
        )
        self.desired_px = self.tracker.desired_kp.copy()
        self.points_world = np.zeros((0, 3))
        self.status = "OK"
        self.status_counts: dict[str, int] = {}
        self.last_image = self.desired_image
        self.last_matches = None

    def _image(self, pose) -> np.ndarray:
        return self._noisy(self.vcam.image(pose))

    def _noisy(self, img: np.ndarray) -> np.ndarray:
        if self.noise_px > 0:  # here: image noise, grey levels of standard deviation 4 * noise_px
            img = np.clip(img + self.rng.normal(0, 4.0 * self.noise_px, img.shape), 0, 255)
            img = img.astype(np.uint8)
        return img

    def observe(self, pose) -> np.ndarray:
        img = self._image(pose)
        m = self.tracker.step(img)
        self.last_image, self.last_matches = img, m
        self.status = m.status.value
        self.status_counts[self.status] = self.status_counts.get(self.status, 0) + 1
        out = np.full_like(self.desired_px, np.nan)
        out[m.ids] = m.current_px
        # the desired pixels as the tracker gives them (those of an upright head once it
        # knows the lean, episervo.tracking.levelling); the runner reads this array
        self.desired_px[m.ids] = m.desired_px
        return out


def make_features(scenario: Scenario, camera: Camera, rng: np.random.Generator):
    if scenario.run.features == "rendered":
        from .scenario import tracker_config_for

        return RenderedFeatures(scenario, camera, rng, tracker_config_for(scenario))
    return IdealFeatures(scenario, camera, rng)
