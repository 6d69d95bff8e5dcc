"""A ROS 2 camera as a driver of the SDK: :class:`Ros2Camera` takes sensor_msgs/Image
(mono8, rgb8, bgr8) or sensor_msgs/CompressedImage (what OpenCV decodes: png, jpeg) from a
ROS 2 topic, with sensor-data QoS, and hands each new frame once to the camera node as a
gray (H, W) uint8 image stamped with its header's stamp.

The catadioptric calibration comes from a file (a CameraInfo cannot hold one). A frame of
another size than the calibration's, an encoding it cannot use (e.g. 16UC1) or data that do
not decode is not passed on: said in one line the first time for each cause, then counted
(``refused``, in the status). A topic silent for ``silent_s`` is said once per silence.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from ..camera import Camera
from ..drivers.camera import CameraDriver
from ..errors import ConfigError, MessageError
from . import cdr
from .transport import SENSOR_DATA, Ros2Transport

log = logging.getLogger("episervo")

#: --image-type: the message type of each choice
IMAGE_TYPES = {"image": cdr.IMAGE, "compressed": cdr.COMPRESSED_IMAGE}


class Ros2Camera(CameraDriver):
    """A panoramic camera on ROS 2 topic ``image_topic`` through ``transport``.

    image_type: ``image`` or ``compressed``; calibration: its camera model (the size every
    frame must have); wait_s: how long ``grab`` waits for a new frame; silent_s: a topic
    silent this long is said (once per silence). ``own_transport``: :meth:`close` closes the
    transport too."""

    paced = True  # grab waits for the robot's next frame

    def __init__(
        self,
        transport: Ros2Transport,
        calibration: Camera,
        *,
        image_topic: str = "camera/image",
        image_type: str = "image",
        mount_height: float | None = None,
        wait_s: float = 0.5,
        silent_s: float = 2.0,
        own_transport: bool = True,
    ):
        if image_type not in IMAGE_TYPES:
            raise ConfigError(
                f"image type must be one of {', '.join(IMAGE_TYPES)}, got {image_type!r}"
            )
        self.transport, self.own_transport = transport, own_transport
        self.calibration, self.mount_height = calibration, mount_height
        self.typename = IMAGE_TYPES[image_type]
        self.topic, self.where = transport.address(image_topic), transport.where(image_topic)
        self.wait_s, self.silent_s = wait_s, silent_s
        self._cond = threading.Condition()
        self._new: tuple[bytes, int] | None = None
        self._closed = False
        self.frames = self.replaced = 0  # passed on; overwritten before a grab took them
        #: refused frames by cause (size, encoding, decode)
        self.refused: dict[str, int] = {}
        self._last_frame = time.monotonic()
        self._said_silent = False
        self.silences = 0  # times the topic fell silent for silent_s
        # rosbags builds its type store and this type's decoder on first use (0.5-2 s): now,
        # not on the first frame, which came that much late and the frames behind it were lost
        sample = (cdr.image if self.typename == cdr.IMAGE else cdr.compressed_image)(
            np.zeros((2, 2), np.uint8), 0.0
        )
        cdr.decode(self.typename, cdr.encode(self.typename, sample))
        transport.subscribe(image_topic, self.typename, self._on_image, SENSOR_DATA)

    def _on_image(self, data: bytes, t_ns: int) -> None:
        with self._cond:  # decoded in grab, on the node's thread, not the transport's
            if self._new is not None:
                self.replaced += 1
            self._new = (data, t_ns)
            self._cond.notify_all()

    def _refuse(self, cause: str, line: str) -> None:
        n = self.refused[cause] = self.refused.get(cause, 0) + 1
        if n == 1:
            log.warning(
                "camera: frame on %s refused: %s (more counted: refused.%s)",
                self.where,
                line,
                cause,
            )

    def _decode(self, data: bytes) -> tuple[np.ndarray, float] | None:
        """(gray image, header stamp s) of CDR ``data``, or None (refused)."""
        try:
            msg = cdr.decode(self.typename, data)
        except MessageError as exc:
            self._refuse("decode", str(exc))
            return None
        try:
            img = (cdr.read_image if self.typename == cdr.IMAGE else cdr.read_compressed_image)(msg)
        except MessageError as exc:
            enc = getattr(msg, "encoding", None) or getattr(msg, "format", "")
            self._refuse(f"encoding {enc}" if "encoding" in exc.reason else "decode", str(exc))
            return None
        c = self.calibration
        if img.shape != (c.height, c.width):
            h, w = img.shape
            self._refuse(
                f"size {w}x{h}",
                f"{w}x{h} image, the calibration is {c.width}x{c.height}",
            )
            return None
        return img, cdr.time_s(msg.header.stamp)

    def grab(self) -> np.ndarray | None:
        """The next new frame (gray (H, W) uint8), waiting up to ``wait_s``; None if none
        came or it was refused. ``last_stamp``: its header stamp (epoch s), or when it came
        if the header has none."""
        with self._cond:
            self._cond.wait_for(lambda: self._new is not None or self._closed, self.wait_s)
            new, self._new = self._new, None
        now = time.monotonic()
        if new is None:
            if now - self._last_frame > self.silent_s and not self._said_silent:
                self._said_silent = True
                self.silences += 1
                log.warning(
                    "camera: no image on %s %s %.1f s (silence #%d)",
                    self.where,
                    "for" if self.frames or self.refused else "yet, after",
                    now - self._last_frame,
                    self.silences,
                )
            return None
        self._last_frame, self._said_silent = now, False
        got = self._decode(new[0])
        if got is None:
            return None
        img, stamp = got
        self.last_stamp = stamp if stamp > 0 else new[1] / 1e9
        self.frames += 1
        return img

    def status(self) -> dict:
        return {
            "ros2": self.transport.status(),
            "topic": self.topic,
            "frames": self.frames,
            "replaced": self.replaced,
            "refused": dict(self.refused),
            "silences": self.silences,
        }

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self.own_transport:
            self.transport.close()
