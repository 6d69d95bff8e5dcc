"""Teaching a route from a live camera: key images from a stream of frames.

Each frame is a camera image with the odometry pose at its time (and, in simulation, the
ground truth). The first frame is the route's first key; then each frame's image is
tracked against the last key's (the OpenCV tracker, as a repeat will) and
:func:`~episervo.route.keys.key_due` says whether the view has changed enough that it
becomes the next key: the pairs lost, the path leaving the chord at a turn, the spacing.
:meth:`KeyTeacher.finish` makes the last frame the route's end. ``episervo route teach``
without ``--scenario`` runs it over Zenoh (:mod:`episervo_services.route_teach`) while the
robot is driven by hand (``episervo teleop``) or by a script.
"""

from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from .folder import Route, RouteKey
from .keys import KeyPolicy, chord_deviation, key_due

Pose = tuple[float, float, float]


class KeyTeacher:
    """camera: the calibration the images are of. tracker_config: the tracker's
    (:class:`~episervo.tracking.TrackerConfig`; None: its defaults). policy: when a key is
    due. seed: the tracker's RANSAC seed."""

    def __init__(
        self, camera: Camera, tracker_config=None, policy: KeyPolicy | None = None, seed: int = 0
    ):
        from ..tracking import TrackerConfig

        self.camera = camera
        self.cfg = tracker_config or TrackerConfig()
        self.policy = policy or KeyPolicy()
        self.seed = seed
        self.keys: list[RouteKey] = []
        self.images: list[np.ndarray] = []
        #: odometry positions since the last key ((x, y) m), the key first
        self._path: list[tuple[float, float]] = []
        self._travelled = 0.0
        self._length = 0.0
        self._n_key = 0
        self._tracker = None
        self._last: tuple[np.ndarray, Pose, float, Pose | None] | None = None
        self._t0: float | None = None
        self.frames = 0

    def odometry(self, pose_odom: Pose) -> None:
        """An odometry pose between frames (x m, y m, theta rad): the path since the last key
        follows the odometry, not only the frames tracked, so that a corner passed while
        the tracker was busy still takes its key at the next frame."""
        if self._path:
            x0, y0 = self._path[-1]
            step = math.hypot(pose_odom[0] - x0, pose_odom[1] - y0)
            if step == 0.0:
                return
            self._travelled += step
            self._length += step
        self._path.append((pose_odom[0], pose_odom[1]))

    def frame(
        self, image: np.ndarray, pose_odom: Pose, t_s: float, pose_truth: Pose | None = None
    ) -> str | None:
        """One frame: (H, W) uint8 image of the calibrated size, its odometry pose (x m, y m,
        theta rad) and time (s, any origin). Returns why it became a key (None: it did not)."""
        if image.shape != (self.camera.height, self.camera.width):
            raise ValueError(
                f"image of shape {image.shape}, expected {(self.camera.height, self.camera.width)}"
            )
        self.frames += 1
        if self._t0 is None:
            self._t0 = t_s
        self.odometry(pose_odom)
        self._last = (image, pose_odom, t_s, pose_truth)
        if not self.keys:
            self._take("start")
            return "start"
        assert self._tracker is not None
        shared = self._tracker.step(image).n
        chord = chord_deviation(np.asarray(self._path))
        why = key_due(shared, self._n_key, self._travelled, self.policy, chord)
        if why:
            self._take(why)
        return why

    def _take(self, why: str) -> None:
        from ..tracking import PanoramicTracker

        assert self._last is not None and self._t0 is not None
        image, pose, t_s, truth = self._last
        self.keys.append(
            RouteKey(
                image=f"key_{len(self.keys):03d}.png",
                t_s=t_s - self._t0,
                pose_odom=tuple(float(c) for c in pose),  # type: ignore[arg-type]
                pose_truth=None if truth is None else tuple(float(c) for c in truth),  # type: ignore[arg-type]
                chosen=why,
            )
        )
        self.images.append(image.copy())
        self._tracker = PanoramicTracker(self.camera, image, self.cfg, seed=self.seed)
        # what the tracker pairs at the key itself: the count the shared pairs are a
        # fraction of (it keeps a bounded number of tracks, fewer than the key's features)
        self._n_key = self._tracker.step(image).n
        self._path = [self._path[-1]]
        self._travelled = 0.0

    def finish(self, name: str, scenario: str = "", final=None) -> Route:
        """The route taught so far, ended by ``final`` (image, odometry pose, time, ground
        truth or None: the robot's last view, which the tracking may not have got to), else
        by the last frame (a key of its own unless it is one already). ValueError before
        any frame."""
        if self._last is None or self._t0 is None:
            raise ValueError("no camera frame came: nothing to teach")
        if final is not None and final[2] > self._last[2]:
            self.odometry(final[1])
            self._last = final
        if self.keys[-1].t_s != self._last[2] - self._t0:
            self._take("end of the route")
        return Route(
            name=name,
            keys=list(self.keys),
            camera=self.camera,
            features="rendered",
            scenario=scenario,
            length_m=self._length,
            teach_time_s=self._last[2] - self._t0,
            images=list(self.images),
        )
