"""Feature tracker node: desired image + camera images -> matched pairs.

The desired image comes from a file (``--desired``), is taught: a message on
``.../tracker/teach`` makes the next camera image the desired one (``episervo teach``), or is
given: an Image on ``.../tracker/desired/set`` (the route node's key images) of the
calibrated size becomes the desired one at the next frame (another size is logged, counted
in ``desired_rejected`` and refused; the same image with the same stamp again changes
nothing). Each Matches carries the stamp of the desired image it is against
(``desired_stamp``; absent for the file's): a new one makes the controller restart.
Images arrive through a newest-message receiver: when tracking is slower than the camera,
the older queued frames are passed over and counted from the gaps in ``seq``. In lockstep
(``--every-frame``) every frame is tracked, in order: a pipelined base has two in flight.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from episervo.errors import ConfigError
from episervo.messages import ImageMsg, MatchesMsg, TeachMsg
from episervo.runtime import Stage, node_parser, run_node
from episervo.runtime.watch import InputWatch
from episervo.runtime.params import configured
from episervo.tracking import PanoramicTracker, TrackerConfig

log = logging.getLogger("episervo")


@dataclass(frozen=True, kw_only=True)
class TrackerOptions:
    """What a tracker runs with (its entry function builds it from the command line).

    desired: the desired image file (None: taught). seed: the RANSAC seed. image_timeout_s:
    realtime, LOST after this long without a camera image (0: never, for lockstep).
    every_frame: lockstep, every frame in order, none passed over. match_threads: OpenCV
    threads of a matching against the desired image (0: as --cv-threads)."""

    desired: str | None = None
    seed: int = 0
    calibration_timeout_s: float = 30.0
    image_timeout_s: float = 0.0
    every_frame: bool = False
    config: TrackerConfig = field(default_factory=TrackerConfig)
    match_threads: int = 0


class TrackerNode(Stage):
    """Images to matched pairs (the module docstring); ``options``, or its fields by name."""

    def __init__(self, opt, stop=None, options: TrackerOptions | None = None, **fields):
        o = self.options = options or TrackerOptions(**fields)
        super().__init__("tracker", opt, stop, calibration_timeout_s=o.calibration_timeout_s)
        self.declare_params(o.config)  # served; read at start and each teach
        self.images = InputWatch(o.image_timeout_s)  # realtime: LOST when the camera is silent
        self.desired_img = read_desired(o.desired) if o.desired else None
        self.tracker: PanoramicTracker | None = None
        self.teach = threading.Event()
        self.given = GivenDesired(self)  # from desired/set, taken at the next frame
        self.desired_stamp: float | None = None  # None: the file's (or none yet)
        self.last_seq: int | None = None  # of the last frame tracked or taught

    def setup(self) -> None:
        self.camera = self.follow_calibration()
        # an image of the calibrated size, as bgr8 at most, plus its header
        size = self.camera.width * self.camera.height * 3 + 4096
        every = self.options.every_frame
        self.frames = self.latest(self.keys.image, ImageMsg, max_bytes=size, every=every)
        self.subscribe(self.keys.teach, TeachMsg, lambda m: self.teach.set())
        self.subscribe(self.keys.desired_set, ImageMsg, self.given.put, max_bytes=size)
        self.pub = self.publisher(self.keys.matches)
        # the desired image, also for whoever asks later (a recorder started mid-run)
        self.desired = self.latched(self.keys.desired, "published_Image")
        self.images.watch(self, self._no_image, "image-timeout")
        if self.desired_img is not None:
            self.set_desired(self.desired_img, announce=False)
            # announced once a subscriber is known (a recorder's route can take a moment to
            # reach a new session), without holding up the first frames
            self.desired.announce()

    def _no_image(self, silent: float) -> None:
        """No camera image for image_timeout_s: LOST, not an old image's pairs (a camera that
        stalled or was disconnected); the controller then answers with zero."""
        if self.tracker is None:
            return
        self.counters.inc("lost_no_image")
        why = f"no camera image for {silent:.1f} s (camera stalled or disconnected)"
        self.pub.put(MatchesMsg.empty(time.time(), -1, "LOST", why, self.desired_stamp))

    def set_desired(
        self, img: np.ndarray, announce: bool = True, stamp: float | None = None
    ) -> None:
        """The desired image; ``stamp`` (also the Matches' desired_stamp): the taught frame's
        (the judge finds its pose by it) or the given image's; None (the file's): now."""
        self.tracker = _new_tracker(self, img)
        self.desired_stamp = stamp
        # the desired image goes on the wire too, so a recording can be re-run offline
        t = time.time() if stamp is None else stamp
        self.desired.set(ImageMsg.from_array(self.tracker.desired, t, -1).encode(), announce)
        self.counters.inc("desired_images")
        log.info("tracker: desired image set (%d features)", len(self.tracker.desired_kp))

    def stage_status(self) -> dict:
        return {
            "has_desired": self.tracker is not None,
            "redetection": dict(self.tracker.totals) if self.tracker else {},
            "lean": self.tracker.lean_status() if self.tracker else None,
        }

    def run(self) -> int:
        while (m := self.frames.recv()) is not None:
            self.images.heard()
            self.given.apply()
            if self.teach.is_set():  # this frame is the desired image (a retry included)
                self._teach(m)
            else:  # a frame seen before (a lockstep retry) is answered as before
                self.answer(
                    m.seq, m.stamp, lambda: self._track(m), lambda out, _: self.pub.put(out)
                )
        return 0

    def _teach(self, m: ImageMsg) -> None:
        self._count_skipped(m)
        frame = m.to_array()
        self.teach.clear()
        with self.images.busy():
            self.set_desired(frame, stamp=m.stamp)
        self.answers.clear()

    def _track(self, m: ImageMsg) -> MatchesMsg | None:
        """The matched pairs of a frame not seen before (None without a desired image)."""
        self._count_skipped(m)
        frame = m.to_array()
        if self.tracker is None:
            self.counters.inc("frames_without_desired")
            return None
        with self.images.busy():
            r, step = self.timed(self.tracker.step, frame)
        if news := self.tracker.lean_news():
            log.info("tracker: %s", news)
        return matches_msg(m, r, step, self.desired_stamp)

    def _count_skipped(self, m: ImageMsg) -> None:
        if self.last_seq is not None and m.seq > self.last_seq + 1:
            # newer frames replaced these while the tracker was busy (or they were lost)
            self.counters.inc("frames_skipped", m.seq - self.last_seq - 1)
        self.last_seq = m.seq


def _new_tracker(node: TrackerNode, img: np.ndarray) -> PanoramicTracker:
    """A tracker of the desired image ``img`` for ``node``, with its options and the head's
    lean its last tracker measured (the lean is the head's, not the image's)."""
    o, last = node.options, node.tracker
    return PanoramicTracker(
        node.camera,
        img,
        node.params,
        seed=o.seed,
        match_threads=o.match_threads,
        leveller=last.leveller if last else None,
    )


class GivenDesired:
    """Desired images given on desired/set to ``node`` (a TrackerNode): checked as they come
    (the calibrated size; another is logged, counted in ``desired_rejected`` and refused), the
    newest kept until the node's next frame :meth:`apply`-s it."""

    def __init__(self, node: TrackerNode):
        self.node = node
        self.lock = threading.Lock()
        self.pending: ImageMsg | None = None

    def put(self, m: ImageMsg) -> None:
        node, cam = self.node, self.node.camera
        if (m.width, m.height) != (cam.width, cam.height):
            node.warn_counted(
                "desired_rejected",
                "desired image on %s refused: %dx%d, the calibration is %dx%d",
                node.keys.desired_set,
                m.width,
                m.height,
                cam.width,
                cam.height,
            )
            return
        with self.lock:
            self.pending = m

    def apply(self) -> None:
        """Before a frame: a desired image given since the last becomes the node's desired
        one, unless it is the one in use with its stamp (a repeat: ``desired_unchanged``)."""
        with self.lock:
            g, self.pending = self.pending, None
        if g is None:
            return
        node, img = self.node, g.to_array()
        if node.tracker is not None and g.stamp == node.desired_stamp and self._same(img):
            node.counters.inc("desired_unchanged")
            return
        try:
            with node.images.busy():
                node.set_desired(img, stamp=g.stamp)
        except ConfigError as exc:  # an image the tracker cannot use: the old one stays
            node.warn_counted("desired_rejected", "desired image refused: %s", exc)
            return
        node.answers.clear()

    def _same(self, img: np.ndarray) -> bool:
        d = self.node.tracker.desired
        g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        return d.shape == g.shape and bool(np.array_equal(d, g))


def read_desired(path: str) -> np.ndarray:
    """The desired image file, grey; ConfigError if it cannot be read."""
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ConfigError("cannot read the desired image", path)
    return img


def matches_msg(
    frame: ImageMsg, r, compute_ms: float, desired_stamp: float | None = None
) -> MatchesMsg:
    """The wire message of the tracker's result ``r`` for ``frame`` (against the desired image
    stamped ``desired_stamp``; None: the file's)."""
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
        desired_stamp=desired_stamp,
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


def options(a) -> TrackerOptions:
    """The tracker's options from its parsed command line."""
    return TrackerOptions(
        desired=a.desired,
        seed=a.seed,
        image_timeout_s=a.image_timeout,
        every_frame=a.every_frame,
        config=configured(tracker_config(a.max_pairs), a.param),
        match_threads=match_threads(a.match_threads),
    )


def entry(argv=None) -> int:
    return run_node(lambda a, opt, stop: TrackerNode(opt, stop, options(a)), parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
