"""Camera side of the driver SDK: :class:`CameraDriver` (what a device implements) and
:class:`CameraNode` (everything else), the same path for the simulated camera and a real one.

Clocks:
- realtime: ``grab()`` at up to ``rate_hz``; each image stamped with its capture time (epoch
  seconds, taken before ``grab``) and a frame counter.
- lockstep: one image per ground-truth pose message (``sim/pose``), in the order they came
  (a pipelined base sends two at the start), with that message's stamp and seq, so a
  simulation is repeatable bit for bit. Any driver can take part: set
  ``wants_pose`` and take the pose in ``set_pose``.
"""

from __future__ import annotations

import abc
import collections
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..errors import ConfigError
from ..messages import CalibrationMsg, ImageMsg, PoseMsg
from ..params import check_fields, param
from ..runtime import FrameTimes, ZenohOptions
from .device import DeviceNode
from .delay import DelayLine


@dataclass(frozen=True)
class CameraConfig:
    """The camera node's parameters (each one's meaning is declared with it)."""

    rate_hz: float = param(
        30.0,
        "realtime: frames a second the node grabs, from 0.5 to 1000 (a change takes effect at "
        "once, also during a slow rate's wait; a paced device sets its own; lockstep: one "
        "frame per pose, whatever this says)",
        "Hz",
        ge=0.5,
        le=1000,
        live=True,
    )
    latency_s: float = param(
        0.0,
        "realtime: publish each image this long after its capture, as a slow link delivers it "
        "(the stamp stays the capture time); for studies",
        "s",
        ge=0,
    )

    def __post_init__(self):
        check_fields(self)


class CameraDriver(abc.ABC):
    """A panoramic camera. ``calibration`` is its camera model (a HyperbolicCamera or a
    UnifiedCamera); ``mount_height`` metres (mirror focus above the floor, if known).
    ``wants_pose``: the driver renders what it sees from the simulation's ground-truth pose
    (given to ``set_pose`` before ``grab``). ``paced``: ``grab`` waits for the device's next
    frame itself (a real camera), and ``last_stamp`` is that frame's capture time (epoch s);
    otherwise the node calls ``grab`` at its rate and stamps the frame before the call."""

    calibration: Camera
    mount_height: float | None = None
    wants_pose: bool = False
    paced: bool = False
    last_stamp: float | None = None

    @abc.abstractmethod
    def grab(self) -> np.ndarray | None:
        """The next frame: (H, W) uint8 mono or (H, W, 3) uint8 BGR; None if none is ready.
        May raise: the node logs and counts it (``grab_errors``) and goes on."""

    def set_pose(self, pose_world_robot: tuple[float, float, float]) -> None:
        """Simulated cameras: the pose (x m, y m, theta rad) the next frame is taken at."""

    def set_frame(self, seq: int) -> None:
        """The number of the next frame (lockstep: the base's step, the same again when the
        base asks for a step again; realtime: the node's own count). Most drivers ignore it;
        a simulated one may act on it (a lens covered for some frames)."""

    def close(self) -> None:
        """Release the device."""

    def status(self) -> dict:
        """Fields for the node's status (a real device: its state, frames, drops)."""
        return {}


class CameraNode(DeviceNode):
    """Publishes the driver's frames on ``camera/image`` and serves its calibration on
    ``camera/calibration`` (a queryable, and a publication once a second).

    rate_hz, latency_s: its parameters (:class:`CameraConfig`); the rate may change while it
    runs (``episervo param set camera rate_hz 10``)."""

    def __init__(
        self,
        driver: CameraDriver,
        opt: ZenohOptions,
        *,
        clock: str = "realtime",
        rate_hz: float = 30.0,
        latency_s: float = 0.0,
        stop: threading.Event | None = None,
        name: str = "camera",
    ):
        config = CameraConfig(rate_hz, latency_s)  # checked
        if latency_s > 0 and clock != "realtime":
            raise ConfigError(
                f"camera latency needs the realtime clock (got {latency_s} s with {clock})"
            )
        super().__init__(name, opt, clock, stop)
        self.driver, self.rate_hz, self.latency_s = driver, config.rate_hz, latency_s
        self.declare_params(config, self._reconfigure)
        self.calib = CalibrationMsg.from_camera(driver.calibration, 0.0, driver.mount_height)
        self._pose: PoseMsg | None = None
        # lockstep: the poses not rendered yet, oldest first (more than a few: a base gone
        # mad; the oldest go, counted)
        self._todo: collections.deque[PoseMsg] = collections.deque()
        self._cond = threading.Condition()
        self._published: collections.deque[float] = collections.deque(maxlen=61)
        # realtime: set by a rate change (and at stop) to end the wait for the next frame
        self._pacing = threading.Event()

    def setup(self) -> None:
        calib = self.calib.encode()
        self.queryable(self.keys.calibration, lambda: calib)
        # lockstep: an image is never dropped in transit (a large message under Zenoh's
        # default congestion control can be, to a slow subscriber as the recorder at start;
        # a recording then lacks a frame and its re-run is not the run)
        self.pub_img = self.publisher(self.keys.image, block=self.clock == "lockstep")
        self.pub_cal = self.publisher(self.keys.calibration)
        if self.driver.wants_pose or self.clock == "lockstep":
            self.subscribe(self.keys.pose, PoseMsg, self._on_pose)
        self.wait_matched([self.pub_cal])  # so the first calibration is not lost
        self.timer(1.0, lambda: self.pub_cal.put(self.calib), "calibration")
        self.delay = (
            DelayLine(
                self.pub_img.put,
                self.latency_s,
                self.stop,
                lambda: self.counters.inc("latency_queue_dropped"),
            )
            if self.latency_s > 0
            else None
        )

    def _reconfigure(self, config: CameraConfig) -> None:
        self.rate_hz = config.rate_hz  # realtime: the wait for the next frame counts anew
        self._pacing.set()

    def _wake_pacing_on_stop(self) -> None:
        self.stop.wait()
        self._pacing.set()

    def _next_frame_time(self, last: float) -> float:
        """Wait until 1 / rate_hz after ``last`` (monotonic s), the rate as it is while
        waiting: a change ends the wait and the deadline is counted again from ``last`` at
        the new rate. A deadline more than a period behind (slow grabs, a rate raised
        during a long wait) restarts from now: the missed frames are skipped, not taken in
        a burst. Returns the deadline (``last`` of the next call); at once when stopped."""
        while not self.stop.is_set():
            self._pacing.clear()  # before the rate is read: a change from now on wakes
            period = 1.0 / self.rate_hz
            deadline, now = last + period, time.monotonic()
            if now >= deadline:
                return now if now > deadline + period else deadline
            self._pacing.wait(deadline - now)
        return last

    def _on_pose(self, m: PoseMsg) -> None:
        with self._cond:
            self._pose = m
            if self.clock == "lockstep":
                if len(self._todo) >= 8:
                    self._todo.popleft()
                    self.counters.inc("lockstep_poses_dropped")
                self._todo.append(m)
            self._cond.notify_all()

    def status(self) -> dict:
        c = self.driver.calibration
        extra = self.driver.status()
        rate = FrameTimes.rate(list(self._published))
        return {"clock": self.clock, "size": [c.width, c.height], "frames_per_s": rate, **extra}

    def _frame(self, stamp: float | None, seq: int) -> bool:
        """Grab one frame and publish it (stamp None: the driver's ``last_stamp``); False
        when there was none."""
        t_capture = time.monotonic()
        try:
            img = self.driver.grab()
        except Exception as exc:  # e.g. a simulated pose inside a pillar, a device error
            self.warn_counted("grab_errors", "cannot grab a frame: %s", exc)
            return False
        if img is None:
            self.counters.inc("grab_empty")
            return False
        if stamp is None:
            stamp = self.driver.last_stamp or time.time()
        try:
            msg = ImageMsg.from_array(img, stamp, seq)
        except ValueError as exc:
            self.warn_counted("bad_frames", "bad frame from the driver: %s", exc)
            return False
        if self.delay is not None:
            self.delay.put(t_capture, msg)
        else:
            self.pub_img.put(msg)
        self._published.append(time.monotonic())
        return True

    def _release(self) -> None:
        self.driver.close()

    def _run_lockstep(self) -> None:
        # a frame nobody receives costs the base a retry: wait (bounded) for a tracker
        self.wait_matched([self.pub_img], 10.0)
        while not self.stop.is_set():
            with self._cond:
                self._cond.wait_for(lambda: self.stop.is_set() or bool(self._todo), 0.2)
                if self.stop.is_set() or not self._todo:
                    continue
                m = self._todo.popleft()  # one image per pose message
            self.driver.set_pose((m.x, m.y, m.theta))
            self.driver.set_frame(m.seq)
            self._frame(m.stamp, m.seq)

    def _run_realtime(self) -> None:
        seq, nxt = 0, time.monotonic()
        if self.driver.paced:  # the device sets the pace: publish each frame as it comes
            while not self.stop.is_set():
                if self._frame(None, seq + 1):
                    seq += 1
            return
        self._thread(self._wake_pacing_on_stop, "pacing-stop")
        while not self.stop.is_set():
            nxt = self._next_frame_time(nxt)
            if self.stop.is_set():
                break
            if self.driver.wants_pose:
                m = self._pose
                if m is None:
                    continue  # no pose yet: nothing to render
                self.driver.set_pose((m.x, m.y, m.theta))
            seq += 1
            self.driver.set_frame(seq)
            self._frame(time.time(), seq)


def run_camera(
    driver: CameraDriver,
    opt: ZenohOptions,
    rate_hz: float = 30.0,
    stop: threading.Event | None = None,
    clock: str = "realtime",
) -> int:
    """Run ``driver`` as the robot's camera until ``stop`` is set (or SIGINT/SIGTERM when
    started from :func:`episervo.runtime.run_node`)."""
    with CameraNode(driver, opt, clock=clock, rate_hz=rate_hz, stop=stop) as node:
        return node.run()
