"""Feature tracker node: desired image + camera images -> matched pairs.

The desired image comes from a file (``--desired``) or is taught: a message on
``.../tracker/teach`` makes the next camera image the desired one (``episervo teach``).
Images arrive through a newest-message receiver: when tracking is slower than the camera,
the older queued frames are passed over and counted from the gaps in ``seq``.
"""

from __future__ import annotations

import logging
import threading
import time

import cv2
import numpy as np

from episervo.errors import ConfigError
from episervo.messages import ImageMsg, MatchesMsg, TeachMsg
from episervo.runtime import FrameTimes, Node, node_parser, run_node
from episervo.runtime.calibration import follow_calibration
from episervo.tracking import PanoramicTracker

log = logging.getLogger("episervo")


class TrackerNode(Node):
    def __init__(
        self,
        opt,
        stop=None,
        *,
        desired: str | None = None,
        seed: int = 0,
        calibration_timeout_s: float = 30.0,
        image_timeout_s: float = 0.0,
    ):
        super().__init__("tracker", opt, stop)
        self.seed, self.calibration_timeout_s = seed, calibration_timeout_s
        # realtime: with no image for this long the tracker says LOST (0: never, for lockstep)
        self.image_timeout_s = image_timeout_s
        self.last_image_at = time.monotonic()
        self.busy = False  # working on a frame: a slow frame is not a silent camera
        self.desired_img = None
        if desired:
            self.desired_img = cv2.imread(desired, cv2.IMREAD_GRAYSCALE)
            if self.desired_img is None:
                raise ConfigError("cannot read the desired image", desired)
        self.tracker: PanoramicTracker | None = None
        self.teach = threading.Event()
        self.times = FrameTimes(self.received_at)

    def setup(self) -> None:
        self.calibration = follow_calibration(self, self.calibration_timeout_s)
        self.camera = self.calibration.camera
        # an image of the calibrated size, as bgr8 at most, plus its header
        size = self.camera.width * self.camera.height * 3 + 4096
        self.frames = self.latest(self.keys.image, ImageMsg, max_bytes=size)
        self.subscribe(self.keys.teach, TeachMsg, lambda m: self.teach.set())
        self.pub = self.publisher(self.keys.matches)
        self.pub_desired = self.publisher(self.keys.desired)
        # the desired image, also for whoever asks later (a recorder started mid-run)
        self.desired_bytes: bytes | None = None
        self.queryable(self.keys.desired, lambda: self.desired_bytes)
        if self.image_timeout_s > 0:
            self.timer(self.image_timeout_s / 2, self._check_images, "image-timeout")
        if self.desired_img is not None:
            self.set_desired(self.desired_img, announce=False)
            # announced once a subscriber is known (a recorder's route can take a moment to
            # reach a new session), without holding up the first frames
            self._thread(self._announce_desired, "announce-desired")

    def _check_images(self) -> None:
        """No camera image for image_timeout_s: LOST, not an old image's pairs (a camera that
        stalled or was disconnected); the controller then answers with zero."""
        silent = time.monotonic() - self.last_image_at
        if self.tracker is None or self.busy or silent < self.image_timeout_s:
            return
        self.counters.inc("lost_no_image")
        why = f"no camera image for {silent:.1f} s (camera stalled or disconnected)"
        self.pub.put(MatchesMsg.empty(time.time(), -1, "LOST", why))

    def _announce_desired(self) -> None:
        self.wait_matched([self.pub_desired], 5.0)
        if self.desired_bytes is not None:
            self.pub_desired.put_bytes(self.desired_bytes, "published_Image")

    def set_desired(self, img: np.ndarray, announce: bool = True) -> None:
        self.tracker = PanoramicTracker(self.camera, img, seed=self.seed)
        # the desired image goes on the wire too, so a recording can be re-run offline
        self.desired_bytes = ImageMsg.from_array(self.tracker.desired, time.time(), -1).encode()
        if announce:
            self.pub_desired.put_bytes(self.desired_bytes, "published_Image")
        self.counters.inc("desired_images")
        log.info("tracker: desired image set (%d features)", len(self.tracker.desired_kp))

    def status(self) -> dict:
        return {
            "has_desired": self.tracker is not None,
            "redetection": dict(self.tracker.totals) if self.tracker else {},
            **self.calibration.status(),
            **self.times.status(),
        }

    def run(self) -> int:
        last_out: MatchesMsg | None = None
        last_seq = None
        while (m := self.frames.recv()) is not None:
            if last_seq is not None and m.seq > last_seq + 1:
                # newer frames replaced these while the tracker was busy (or they were lost)
                self.counters.inc("frames_skipped", m.seq - last_seq - 1)
            last_seq = m.seq
            self.last_image_at = time.monotonic()
            frame = m.to_array()
            if self.teach.is_set():
                self.teach.clear()
                self.busy = True
                self.set_desired(frame)
                self.busy, self.last_image_at = False, time.monotonic()
                last_out = None
                continue
            if self.tracker is None:
                self.counters.inc("frames_without_desired")
                continue
            if last_out is not None and m.seq == last_out.seq and m.seq >= 0:
                # the same frame again (a lockstep retry): answer as before, so every frame
                # changes the tracker's state exactly once
                self.counters.inc("duplicate_frames")
                self.pub.put(last_out)
                continue
            t0 = time.perf_counter()
            self.busy = True
            r = self.tracker.step(frame)
            self.busy, self.last_image_at = False, time.monotonic()
            step = (time.perf_counter() - t0) * 1e3
            self.times.step(step)
            last_out = MatchesMsg(
                m.stamp,
                m.seq,
                r.status.value,
                r.reason,
                r.ids.astype(np.int64),
                r.desired_px,
                r.current_px,
                r.quality.astype(np.float32),
                compute_ms=step,
            )
            self.pub.put(last_out)
            self.times.answered(step)
        return 0


def parser():
    p = node_parser("episervo-tracker", "Feature tracker: images -> matched pairs.")
    p.add_argument("--desired", default=None, help="desired image file (else: teach)")
    p.add_argument("--seed", type=int, default=0, help="RANSAC seed")
    p.add_argument(
        "--image-timeout",
        type=float,
        default=0.0,
        metavar="S",
        help="realtime: say LOST after S seconds without a camera image (default 0: never)",
    )
    return p


def entry(argv=None) -> int:
    return run_node(
        lambda a, opt, stop: TrackerNode(
            opt, stop, desired=a.desired, seed=a.seed, image_timeout_s=a.image_timeout
        ),
        parser(),
        argv,
    )


if __name__ == "__main__":
    raise SystemExit(entry())
