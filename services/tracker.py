"""Feature tracker node: desired image + camera images -> matched pairs.

The desired image comes from a file (``--desired``) or is taught: a message on
``.../tracker/teach`` makes the next camera image the desired one (``episervo teach``).
Images arrive through a newest-message receiver: when tracking is slower than the camera,
the older queued frames are passed over and counted from the gaps in ``seq``. In lockstep
(``--every-frame``) every frame is tracked, in order: a pipelined base has two in flight.
"""

from __future__ import annotations

import logging
import threading
import time

import cv2
import numpy as np

from episervo.errors import ConfigError
from episervo.messages import ImageMsg, MatchesMsg, TeachMsg
from episervo.runtime import Answers, FrameTimes, Node, node_parser, run_node
from episervo.runtime.calibration import follow_calibration
from episervo.runtime.params import configured
from episervo.tracking import PanoramicTracker, TrackerConfig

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
        every_frame: bool = False,
        config: TrackerConfig | None = None,
        match_threads: int = 0,
    ):
        super().__init__("tracker", opt, stop)
        self.declare_params(config or TrackerConfig())  # served; read at start and each teach
        self.match_threads = match_threads
        self.seed, self.calibration_timeout_s = seed, calibration_timeout_s
        # realtime: with no image for this long the tracker says LOST (0: never, for lockstep)
        self.image_timeout_s = image_timeout_s
        self.every_frame = every_frame  # lockstep: every frame in order, none passed over
        self.last_image_at = time.monotonic()
        self.busy = False  # working on a frame: a slow frame is not a silent camera
        self.desired_img = read_desired(desired) if desired else None
        self.tracker: PanoramicTracker | None = None
        self.teach = threading.Event()
        self.times = FrameTimes(self.received_at)

    def setup(self) -> None:
        self.calibration = follow_calibration(self, self.calibration_timeout_s)
        self.camera = self.calibration.camera
        # an image of the calibrated size, as bgr8 at most, plus its header
        size = self.camera.width * self.camera.height * 3 + 4096
        self.frames = self.latest(self.keys.image, ImageMsg, max_bytes=size, every=self.every_frame)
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

    def set_desired(
        self, img: np.ndarray, announce: bool = True, stamp: float | None = None
    ) -> None:
        """The desired image; ``stamp``: the taught frame's (the simulation's judge finds the
        pose it was taken at by it), else now."""
        self.tracker = PanoramicTracker(
            self.camera, img, self.params, seed=self.seed, match_threads=self.match_threads
        )
        # the desired image goes on the wire too, so a recording can be re-run offline
        t = time.time() if stamp is None else stamp
        self.desired_bytes = ImageMsg.from_array(self.tracker.desired, t, -1).encode()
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
        answers: Answers[MatchesMsg] = Answers()  # by frame seq, for lockstep retries
        last_seq = None
        while (m := self.frames.recv()) is not None:
            self.last_image_at = time.monotonic()
            again = answers.get(m.seq)
            if again is not None and again.stamp == m.stamp and not self.teach.is_set():
                # a frame seen before (a lockstep retry, the same seq and stamp): answer as
                # before, so every frame changes the tracker's state exactly once
                self.counters.inc("duplicate_frames")
                self.pub.put(again)
                continue
            if last_seq is not None and m.seq > last_seq + 1:
                # newer frames replaced these while the tracker was busy (or they were lost)
                self.counters.inc("frames_skipped", m.seq - last_seq - 1)
            last_seq = m.seq
            frame = m.to_array()
            if self.teach.is_set():
                self.teach.clear()
                self.busy = True
                self.set_desired(frame, stamp=m.stamp)
                self.busy, self.last_image_at = False, time.monotonic()
                answers.clear()
                continue
            if self.tracker is None:
                self.counters.inc("frames_without_desired")
                continue
            t0 = time.perf_counter()
            self.busy = True
            r = self.tracker.step(frame)
            self.busy, self.last_image_at = False, time.monotonic()
            step = (time.perf_counter() - t0) * 1e3
            self.times.step(step)
            out = matches_msg(m, r, step)
            answers.put(m.seq, out)
            self.pub.put(out)
            self.times.answered(step)
        return 0


def read_desired(path: str) -> np.ndarray:
    """The desired image file, grey; ConfigError if it cannot be read."""
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ConfigError("cannot read the desired image", path)
    return img


def matches_msg(frame: ImageMsg, r, compute_ms: float) -> MatchesMsg:
    """The wire message of the tracker's result ``r`` for ``frame``."""
    return MatchesMsg(
        stamp=frame.stamp,
        seq=frame.seq,
        status=r.status.value,
        reason=r.reason,
        ids=r.ids.astype(np.int64),
        desired_px=r.desired_px,
        current_px=r.current_px,
        quality=r.quality.astype(np.float32),
        compute_ms=compute_ms,
    )


def tracker_config(max_pairs: int) -> TrackerConfig:
    if max_pairs < 0:
        raise ConfigError(f"--max-pairs must be >= 0 (0: all), got {max_pairs}")
    try:
        return TrackerConfig(max_pairs=max_pairs)
    except ValueError as exc:
        raise ConfigError(f"--max-pairs: {exc}") from None


def match_threads(n: int) -> int:
    if n < 0:
        raise ConfigError(f"--match-threads must be >= 0 (0: as --cv-threads), got {n}")
    return n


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
    p.add_argument(
        "--max-pairs",
        type=int,
        default=TrackerConfig.max_pairs,
        metavar="N",
        help="pairs tracked at most (0: all; default %(default)s): tracking and control cost "
        "in proportion to them, the error falls only as 1/sqrt(N)",
    )
    p.add_argument(
        "--match-threads",
        type=int,
        default=0,
        metavar="N",
        help="OpenCV threads for a SIFT matching against the desired image (default 0: as "
        "--cv-threads). The matching is the one long step: with --cv-threads 1, 2 here "
        "halves the wait of a lockstep pipeline, whose other nodes are idle meanwhile",
    )
    p.add_argument(
        "--every-frame",
        action="store_true",
        help="lockstep: track every frame in order (default: the newest, passing over the "
        "frames that came while tracking)",
    )
    return p


def entry(argv=None) -> int:
    return run_node(
        lambda a, opt, stop: TrackerNode(
            opt,
            stop,
            desired=a.desired,
            seed=a.seed,
            image_timeout_s=a.image_timeout,
            every_frame=a.every_frame,
            config=configured(tracker_config(a.max_pairs), a.param),
            match_threads=match_threads(a.match_threads),
        ),
        parser(),
        argv,
    )


if __name__ == "__main__":
    raise SystemExit(entry())
