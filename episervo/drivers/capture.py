"""A real camera: frames from OpenCV's ``VideoCapture``, a UVC camera under a mirror, a video
file or a network stream, through the driver SDK (docs/protocol.md, deploy/README.md).

- Frames are cropped to the calibrated size (centred, or at ``crop``) and converted to its
  encoding (mono8, or bgr8 with ``colour``). A frame smaller than the calibration is
  rejected and counted (``bad_size``).
- Each frame is stamped when it was grabbed, before it is decoded.
- A **file** plays at its own frame rate. When decoding falls behind by more than a period,
  frames are skipped to keep the rate, and counted as dropped. A **device or stream**
  delivers at its own pace; gaps in its frames longer than 1.5 periods count as dropped.
- A source that fails to deliver (a read error, a file that is gone, a device unplugged) is
  *disconnected*. It is released and reopened with back-off (0.5 s doubling to 8 s), and
  meanwhile no image is published, so nobody works on an old one. A source with no frame
  for ``stall_s`` is reported *stalled*. The end of a file is *ended* (or it starts again
  with ``loop``).

Its state and counts are in the camera node's status (``source``).
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np

from ..camera import Camera
from .camera import CameraDriver

BACKOFF_S = (0.5, 8.0)


class CaptureCamera(CameraDriver):
    """source: a device index ("0"), a device path (/dev/video0), a video file or a URL.
    calibration: the camera's calibration (its size is the published size). crop: (x, y) of
    the calibrated window's top-left corner in the source's frames (default: centred)."""

    paced = True  # grab() waits for the next frame itself

    def __init__(
        self,
        source: str,
        calibration: Camera,
        *,
        colour: bool = False,
        mount_height: float | None = None,
        crop: tuple[int, int] | None = None,
        stall_s: float = 1.0,
        loop: bool = False,
    ):
        self.source, self.calibration, self.mount_height = source, calibration, mount_height
        self.colour, self.crop, self.stall_s, self.loop = colour, crop, stall_s, loop
        self.is_file = "://" not in source and not source.isdigit() and Path(source).is_file()
        self.cap = None
        self.state = "closed"
        self.frames = self.dropped = self.bad_size = self.reopens = 0
        self.fps: float | None = None
        self.backoff = BACKOFF_S[0]
        self.next_open = 0.0
        self.last_frame_at: float | None = None
        self.t0 = 0.0  # file playback: monotonic time of frame 0
        self.played = 0  # file playback: frames read since t0
        self.last_stamp: float | None = None
        self.last_exists_check = 0.0
        self.closed = threading.Event()
        self.reason = ""

    # ------------------------------------------------------------------ the device
    def _open(self) -> bool:
        import cv2

        src: int | str = int(self.source) if self.source.isdigit() else self.source
        cap = cv2.VideoCapture(src)
        if not cap.isOpened():
            cap.release()
            self._disconnected(f"cannot open {self.source}")
            return False
        self.cap = cap
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and np.isfinite(fps) and 0 < fps < 1000 else None
        self.state, self.reason = "streaming", ""
        self.t0, self.played = time.monotonic(), 0
        return True

    def _disconnected(self, why: str) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None
        if self.state != "disconnected":
            self.reason = why
        self.state = "disconnected"
        self.next_open = time.monotonic() + self.backoff
        self.backoff = min(self.backoff * 2, BACKOFF_S[1])

    def _fit(self, frame: np.ndarray) -> np.ndarray | None:
        """The calibrated window of ``frame`` in the calibrated encoding, or None."""
        import cv2

        W, H = int(self.calibration.width), int(self.calibration.height)
        h, w = frame.shape[:2]
        if w < W or h < H:
            self.bad_size += 1
            self.reason = f"frames are {w}x{h}, smaller than the calibrated {W}x{H}"
            return None
        x, y = self.crop if self.crop is not None else ((w - W) // 2, (h - H) // 2)
        frame = frame[y : y + H, x : x + W]
        if frame.shape[:2] != (H, W):
            self.bad_size += 1
            self.reason = f"crop at ({x}, {y}) leaves the {w}x{h} frame"
            return None
        if frame.ndim == 2:
            return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if self.colour else frame
        if self.colour:
            return np.ascontiguousarray(frame[..., :3])
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)

    # ------------------------------------------------------------------ CameraDriver
    def grab(self) -> np.ndarray | None:
        now = time.monotonic()
        if self.state == "ended" or self.closed.is_set():
            self.closed.wait(0.1)
            return None
        if self.cap is None:
            if now < self.next_open:
                self.closed.wait(min(0.1, self.next_open - now))
                return None
            if self.state == "disconnected":
                self.reopens += 1
            if not self._open():
                return None
        if self.is_file and now - self.last_exists_check > 0.5:
            self.last_exists_check = now
            if not os.path.exists(self.source):  # an open file stays readable once removed
                self._disconnected(f"{self.source} is gone")
                return None
        if self.is_file and self.fps:
            due = self.t0 + self.played / self.fps
            if now < due:
                self.closed.wait(due - now)
            else:
                behind = int((now - due) * self.fps)
                for _ in range(behind):  # keep the file's rate: skip what is too late
                    if not self.cap.grab():
                        break
                    self.dropped += 1
                    self.played += 1
        ok = self.cap.grab()
        stamp = time.time()
        if not ok:
            if self.is_file and os.path.exists(self.source):
                if self.loop:
                    self.cap.release()
                    self.cap = None
                    if self.played <= 1:  # opens, but yields nothing: not a loop
                        self._disconnected(f"{self.source} has no frames")
                    return None
                self.state, self.reason = "ended", f"end of {self.source}"
                self.cap.release()
                self.cap = None
                return None
            self._disconnected(f"no frame from {self.source}")
            return None
        self.played += 1
        ok, frame = self.cap.retrieve()
        if not ok or frame is None:
            self._disconnected(f"cannot decode a frame from {self.source}")
            return None
        t = time.monotonic()
        if not self.is_file and self.fps and self.last_frame_at is not None:
            gap = (t - self.last_frame_at) * self.fps
            if gap > 1.5:
                self.dropped += int(round(gap)) - 1
        self.last_frame_at = t
        out = self._fit(frame)
        if out is None:
            return None
        self.backoff = BACKOFF_S[0]  # it delivers: a later failure starts the back-off anew
        self.frames += 1
        self.last_stamp = stamp
        return out

    def status(self) -> dict:
        age = None if self.last_frame_at is None else time.monotonic() - self.last_frame_at
        state = self.state
        if state == "streaming" and age is not None and age > self.stall_s:
            state = "stalled"
        return {
            "source": self.source,
            "state": state,
            "reason": self.reason,
            "frames": self.frames,
            "dropped": self.dropped,
            "bad_size": self.bad_size,
            "reopen_attempts": self.reopens,
            "fps": self.fps,
            "last_frame_age_s": None if age is None else round(age, 3),
        }

    def close(self) -> None:
        self.closed.set()
        if self.cap is not None:
            self.cap.release()
            self.cap = None
