"""``episervo route teach`` on a live robot: key images from its camera over Zenoh while it
is driven (``episervo teleop``, or a script on the teleop role), until stopped.

A tool node: it asks for the camera's calibration and follows ``camera/image`` (one
subscription; the newest image each time the loop is ready: tracking against the last key
takes longer than a frame on a small computer, and a frame passed over loses nothing a key
needs), ``base/odom`` and, in simulation, ``sim/pose``. Each image is taken with the newest
odometry pose at its arrival (the odometry and the camera run on clocks of their own; at
0.3 m/s a frame of 30 Hz is 1 cm). :class:`~episervo.route.teacher.KeyTeacher` decides the
keys. Stopped (Ctrl-C, SIGTERM, ``max_time_s``), it makes the robot's last view the route's
end and writes the folder, with the ground-truth path when the simulation gave one. The path
since the last key follows every odometry message, not only the frames tracked: on a loaded
computer the tracking falls behind, and a corner passed meanwhile still takes its key at the
next frame."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from episervo.errors import ConfigError
from episervo.messages import CalibrationMsg, ImageMsg, OdometryMsg, PoseMsg
from episervo.route import KeyPolicy
from episervo.route.folder import Route, save_route, save_truth_path
from episervo.route.teacher import KeyTeacher
from episervo.runtime import Node, ZenohOptions, as_tool


class _Motion:
    """What the robot's odometry and (in simulation) ground truth say between the frames,
    filled by the subscriptions, read by the teach loop."""

    def __init__(self, node: Node):
        self.node = node
        self.lock = threading.Condition()
        node.notify_on_stop(self.lock)  # a stop ends the wait for the next image
        self._taken = 0  # images handed to the teach loop: a newer one has a higher count
        self._arrived = 0
        self.t0 = time.monotonic()
        self.odom: tuple[float, float, float] | None = None
        self.between: list[tuple[float, float, float]] = []  # the odometry since the last frame
        self.truth: list[tuple[float, float, float, float]] = []  # (t s, x, y, theta)
        #: the newest image, with the odometry, ground truth and time at its arrival: the
        #: route's end is the robot's last view, not the last one the tracking got to
        self.newest: tuple | None = None
        node.subscribe(node.keys.odom, OdometryMsg, self._on_odom)
        node.subscribe(node.keys.pose, PoseMsg, self._on_pose)
        node.subscribe(node.keys.image, ImageMsg, self._on_image, max_bytes=ImageMsg.MAX_BYTES)

    def _on_odom(self, m: OdometryMsg) -> None:
        with self.lock:
            self.odom = (m.x, m.y, m.theta)
            if len(self.between) < 10_000:  # bounded: a minute at 100 Hz between two frames
                self.between.append(self.odom)

    def _on_pose(self, m: PoseMsg) -> None:
        with self.lock:
            if len(self.truth) < 2_000_000:  # bounded: 11 hours at 50 Hz
                self.truth.append((time.monotonic() - self.t0, m.x, m.y, m.theta))

    def _on_image(self, m: ImageMsg) -> None:
        with self.lock:
            if self.odom is not None:
                here = self.truth[-1][1:] if self.truth else None
                self.newest = (m, self.odom, time.monotonic() - self.t0, here)
                self._arrived += 1
                self.lock.notify_all()

    def next_image(self):
        """Wait for an image newer than the last one taken (with odometry at its arrival);
        returns (image message, odometry pose, time s, ground truth or None, the odometry
        passed since the last one taken), or None once the node stops."""
        with self.lock:
            self.lock.wait_for(lambda: self._arrived > self._taken or self.node.stop.is_set())
            if self.node.stop.is_set() or self.newest is None:
                return None
            self._taken = self._arrived
            passed, self.between = self.between, []
            return (*self.newest, passed)

    def truth_path(self) -> np.ndarray:
        with self.lock:
            return np.asarray(self.truth, dtype=float).reshape(-1, 4)


def teach_live(
    opt: ZenohOptions,
    out: str | Path,
    *,
    name: str | None = None,
    policy: KeyPolicy | None = None,
    stop: threading.Event | None = None,
    max_time_s: float | None = None,
    progress: Callable[[str], None] | None = None,
    tracker_config=None,
    started: Callable[[], None] | None = None,
) -> Route:
    """Teach until ``stop`` is set (or ``max_time_s`` of wall time); write and return the
    route. ``started()`` is called once the camera has answered. ConfigError when no camera
    answers with its calibration, or no image came."""
    stop = stop or threading.Event()
    with Node("route-teach", as_tool(opt), stop=stop, liveliness=False) as node:
        cal = node.query_message(node.keys.calibration, CalibrationMsg, 15.0)
        if cal is None:
            raise ConfigError(
                f"no camera answered on {node.keys.calibration} within 15 s (is the robot's "
                "camera running? `episervo status` lists its nodes)"
            )
        if started is not None:
            started()
        teacher = KeyTeacher(cal.to_camera(), tracker_config, policy)
        motion = _Motion(node)
        timer = threading.Timer(max_time_s or 0.0, stop.set)
        timer.daemon = True
        if max_time_s is not None:
            timer.start()
        _follow(node, teacher, motion, progress)
        timer.cancel()
        if teacher.frames == 0:
            raise ConfigError(
                f"no camera image with odometry came on {node.keys.image} (is the base running?)"
            )
        final = None
        if motion.newest is not None:  # the robot's last view ends the route
            m, pose, t, here = motion.newest
            img = _grey(m.to_array())
            if img.shape == (teacher.camera.height, teacher.camera.width):
                final = (img, pose, t, here)
        route = teacher.finish(name or Path(out).name, final=final)
        path = motion.truth_path()
    save_route(route, out)
    if len(path) >= 2:
        save_truth_path(out, path[:, 0], path[:, 1:])
    return route


def _follow(node: Node, teacher: KeyTeacher, motion: _Motion, progress) -> None:
    """Each newest image to the teacher with the odometry, until the node stops."""
    cam, last_print = teacher.camera, 0.0
    while (got := motion.next_image()) is not None:
        m, pose, t, here, passed = got
        img = _grey(m.to_array())
        if img.shape != (cam.height, cam.width):
            node.warn_counted(
                "image_wrong_size", "image of %s, not the calibration's size", img.shape
            )
            continue
        if teacher.frames:  # the path between frames (a corner the tracking missed)
            for p in passed:
                teacher.odometry(p)
        why = teacher.frame(img, pose, t, here)
        if progress and (why or time.monotonic() - last_print > 1.0):
            last_print = time.monotonic()
            said = f"; key {len(teacher.keys) - 1}: {why}" if why else ""
            progress(f"teach: {teacher.frames} frames, {len(teacher.keys)} keys{said}")


def _grey(img: np.ndarray) -> np.ndarray:
    """A colour camera's image in grey, as a route keeps its keys."""
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
