"""A ROS 2 base as a driver of the SDK: :class:`Ros2Base` sends what the base node's safety
rules let through to the robot's ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with a
frame id, as Jazzy's ros2_controllers take) and reads its ``odom`` (nav_msgs/Odometry).

Every safety rule stays in the base node in front of it (deadman, limits, the latched
e-stop); this driver adds a fault (:meth:`Ros2Base.fault`) while the robot cannot be driven
safely: its odometry silent for longer than ``odom_timeout_s`` (the robot's driver stalled
or gone: commands may not arrive either), or a QoS of the robot's that cannot match ours
(commands silently dropped). The node outputs zero while it lasts and the controller
pauses.

The ground truth (:meth:`Ros2Base.ground_truth`) is read from an optional nav_msgs/Odometry
topic in the world frame, as Gazebo's p3d plugin publishes it (and the simulated ROS 2
robot, ``episervo_sim.ros2_robot``); without one it is None, as on a real robot.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from ..control.types import Twist
from ..drivers.base import BaseDriver
from ..errors import ConfigError, MessageError
from . import cdr
from .transport import RELIABLE, Ros2Transport

#: --cmd-vel-type: the message type of each choice
CMD_VEL_TYPES = {"twist": cdr.TWIST, "twist_stamped": cdr.TWIST_STAMPED}


class _PoseTopic:
    """The newest planar pose on a nav_msgs/Odometry topic, and when it came."""

    def __init__(self, name: str, where: str):
        self.name, self.where = name, where  # its address; in words (topic /odom)
        self.pose: tuple[float, float, float] | None = None
        self.at: float | None = None  # monotonic s of the last one
        self.count = 0
        self.got = threading.Event()


class Ros2Base(BaseDriver):
    """A ROS 2 robot's base through ``transport`` (see the module docstring).

    cmd_vel_topic, cmd_vel_type (``twist`` or ``twist_stamped``), frame_id (the
    TwistStamped's header frame); odom_topic; ground_truth_topic (None: none);
    odom_timeout_s: odometry silent for longer is a fault, s. ``clock``: monotonic seconds
    (a test's own). ``own_transport``: :meth:`close` closes the transport too."""

    def __init__(
        self,
        transport: Ros2Transport,
        *,
        cmd_vel_topic: str = "cmd_vel",
        cmd_vel_type: str = "twist",
        frame_id: str = "base_link",
        odom_topic: str = "odom",
        ground_truth_topic: str | None = None,
        odom_timeout_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        own_transport: bool = True,
    ):
        if cmd_vel_type not in CMD_VEL_TYPES:
            raise ConfigError(
                f"cmd_vel type must be one of {', '.join(CMD_VEL_TYPES)}, got {cmd_vel_type!r}"
            )
        if not odom_timeout_s > 0:
            raise ConfigError(f"the odometry timeout must be > 0 s, got {odom_timeout_s}")
        self.transport, self.own_transport = transport, own_transport
        self.cmd_type, self.frame_id = CMD_VEL_TYPES[cmd_vel_type], frame_id
        self.odom_timeout_s, self.clock = odom_timeout_s, clock
        self.started = clock()
        self._lock = threading.Lock()
        self._put = transport.publisher(cmd_vel_topic, self.cmd_type, RELIABLE)
        self.cmd_topic = transport.address(cmd_vel_topic)
        self.odom = _PoseTopic(transport.address(odom_topic), transport.where(odom_topic))
        transport.subscribe(odom_topic, cdr.ODOMETRY, self._on(self.odom), RELIABLE)
        self.truth: _PoseTopic | None = None
        if ground_truth_topic:
            gt = ground_truth_topic
            self.truth = _PoseTopic(transport.address(gt), transport.where(gt))
            transport.subscribe(ground_truth_topic, cdr.ODOMETRY, self._on(self.truth), RELIABLE)

    def _on(self, topic: _PoseTopic) -> Callable[[bytes, int], None]:
        def on_message(data: bytes, _t_ns: int) -> None:
            try:
                pose = cdr.read_odometry(cdr.decode(cdr.ODOMETRY, data)).pose
            except MessageError as exc:
                self.transport.counters.warn(
                    self.transport.name, "malformed_odometry", "on %s: %s", topic.where, exc
                )
                return
            with self._lock:
                topic.pose, topic.at = pose, self.clock()
                topic.count += 1
            topic.got.set()

        return on_message

    def apply(self, twist: Twist, dt: float) -> None:
        if self.cmd_type == cdr.TWIST:
            msg = cdr.twist(twist.vx, twist.vy, twist.omega)
        else:
            msg = cdr.twist_stamped(twist.vx, twist.vy, twist.omega, time.time(), self.frame_id)
        self._put(cdr.encode(self.cmd_type, msg))

    def odometry(self) -> tuple[float, float, float] | None:
        with self._lock:
            return self.odom.pose

    def ground_truth(self) -> tuple[float, float, float] | None:
        if self.truth is None:
            return None
        with self._lock:
            return self.truth.pose

    def fault(self) -> str | None:
        problems = self.transport.problems()
        if problems:
            return problems[0]
        with self._lock:
            at = self.odom.at
        silent = self.clock() - (at if at is not None else self.started)
        if silent <= self.odom_timeout_s:
            return None
        # the same text for as long as the cause lasts: a fault that changes is a new one
        # (counted, logged by the base and the controller)
        if at is None:
            return f"no robot odometry within {self.odom_timeout_s:g} s ({self.odom.where})"
        return f"robot odometry silent for more than {self.odom_timeout_s:g} s ({self.odom.where})"

    def wait_ready(self, timeout_s: float, stop: threading.Event | None = None) -> list[str]:
        """Wait (bounded, ends early on ``stop``) for the first odometry and, with a
        ground-truth topic, the first ground truth (the base node decides at start whether
        it publishes a ground-truth pose). Returns the topics still silent, in words."""
        end = time.monotonic() + timeout_s
        waiting = [t for t in (self.odom, self.truth) if t is not None]
        for t in waiting:
            while not t.got.wait(0.05):
                if time.monotonic() >= end or (stop is not None and stop.is_set()):
                    break
        return [t.where for t in waiting if not t.got.is_set()]

    def status(self) -> dict:
        """For the node's status: the transport's and each topic's count and age."""
        now = self.clock()
        with self._lock:
            topics = {
                t.name: {"count": t.count, "age_s": None if t.at is None else now - t.at}
                for t in (self.odom, self.truth)
                if t is not None
            }
        return {**self.transport.status(), "cmd_vel": self.cmd_topic, "topics": topics}

    def close(self) -> None:
        if self.own_transport:
            self.transport.close()
