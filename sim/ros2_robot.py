"""The simulated base and its rendering camera as a ROS 2 robot, written as a ROS 2 user
would write one: a plain rclpy program that shares nothing with episervo's drivers (it
imports no ``episervo.ros2`` nor ``episervo.drivers``), only the simulation::

    python -m episervo_sim.ros2_robot --scenario paper --namespace sim

Topics (relative to ``--namespace``):

- ``cmd_vel`` (subscribed, reliable): ``geometry_msgs/Twist``, or ``TwistStamped`` with
  ``--cmd-vel-type twist_stamped``; body frame (``base_link``), m/s and rad/s. As real ROS
  bases do, the robot keeps its last command for ``--cmd-timeout`` (0.5 s) and then stops
  by itself.
- ``odom`` (reliable, 30 Hz): ``nav_msgs/Odometry``, ``odom`` -> ``base_link``; the odom
  frame is where the robot started (the pose is exact: this base does not slip).
- ``ground_truth`` (reliable, 30 Hz): ``nav_msgs/Odometry`` in the ``world`` frame, as
  Gazebo's p3d plugin publishes it: what a simulation judges by.
- ``camera/image`` (sensor-data QoS: best effort, depth 5; 30 Hz): ``sensor_msgs/Image``
  (mono8, rgb8 or bgr8), or ``camera/image/compressed``: ``sensor_msgs/CompressedImage``
  (png or jpeg), rendered at the true pose and stamped when it was rendered.

Every stamp is the real clock (``get_clock().now()``). The base integrates at 100 Hz on a
thread of its own, the camera renders on another: a frame's rendering never delays the
motion.

``tf``: not published here. rclpy cannot build ``tf2_msgs/TFMessage`` without the
``tf2_msgs`` package, which has no wheel on this machine's registry; where it is installed
the robot publishes ``odom`` -> ``base_link`` on ``tf`` at the odometry's rate.

``--transport zenoh-bridge``: no DDS at all. The same messages, built with rclpy's classes
and serialised by ``rclpy.serialization.serialize_message``, are put on the Zenoh keys that
zenoh-bridge-ros2dds uses (topic ``/sim/cmd_vel`` -> key ``sim/cmd_vel``; the payload is the
CDR bytes with their 4-byte header, no attachment), and ``cmd_vel`` is taken from its key
with ``deserialize_message``. The robot then stands for the bridge and its ROS side: by
default it is a Zenoh peer listening on ``--listen`` (as the bridge is), or a client of the
router at ``--connect``.

Faults, for tests: ``--odom-silent-after S [--odom-silent-for D]`` stops publishing
``odom`` S s after the start, for D s (default: for good), and each SIGUSR1 turns ``odom``
off or on again; SIGSTOP / SIGCONT stalls the whole robot. ``--write-calibration FILE``
writes the camera's calibration (what its vendor would ship beside it) and exits.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from typing import Callable

import numpy as np

from episervo.frames import integrate_body_twist, parse_pose

from .ros2_links import BridgeLink, DdsLink

#: the robot's frames
WORLD, ODOM, BASE_LINK, CAMERA = "world", "odom", "base_link", "camera"


class SimulatedBase:
    """A holonomic base that holds its last command for ``timeout`` s (wall time), then
    stops. Poses (x m, y m, theta rad): ``pose`` in the world frame, :meth:`odometry` in the
    odom frame (the start pose). Thread-safe."""

    def __init__(self, start: tuple[float, float, float], timeout: float = 0.5):
        self.start = self.pose = tuple(float(v) for v in start)
        self.timeout = timeout
        self.lock = threading.Lock()
        self.cmd = (0.0, 0.0, 0.0)
        self.cmd_t = -math.inf  # monotonic s of the last command
        self.t = time.monotonic()  # monotonic s the pose is at
        self.commands = self.rejected = 0

    def command(self, vx: float, vy: float, wz: float) -> None:
        """A cmd_vel (body frame, m/s, rad/s); a non-finite one stops the base."""
        now = time.monotonic()
        with self.lock:
            self._advance(now)
            if all(math.isfinite(v) for v in (vx, vy, wz)):
                self.cmd = (float(vx), float(vy), float(wz))
                self.commands += 1
            else:
                self.cmd = (0.0, 0.0, 0.0)
                self.rejected += 1
            self.cmd_t = now

    def _advance(self, now: float) -> None:
        # the command moves the base until it times out: a stall (SIGSTOP) moves it no further
        until = min(now, self.cmd_t + self.timeout)
        if until > self.t and self.cmd != (0.0, 0.0, 0.0):
            self.pose = integrate_body_twist(self.pose, *self.cmd, until - self.t)
        self.t = now

    def step(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Integrate up to now: (world pose, the velocity being applied)."""
        now = time.monotonic()
        with self.lock:
            self._advance(now)
            moving = now < self.cmd_t + self.timeout
            return self.pose, (self.cmd if moving else (0.0, 0.0, 0.0))

    def odometry(self, pose) -> tuple[float, float, float]:
        """``pose`` (world) in the odom frame."""
        x0, y0, th0 = self.start
        c, s = math.cos(th0), math.sin(th0)
        dx, dy = pose[0] - x0, pose[1] - y0
        th = math.remainder(pose[2] - th0, 2 * math.pi)
        return (c * dx + s * dy, -s * dx + c * dy, th)


# ------------------------------------------------------------------ ROS 2 messages
def odometry_msg(stamp, frame: str, pose, velocity):
    """nav_msgs/Odometry: ``pose`` (x, y, theta) in ``frame``, ``velocity`` (vx, vy, wz)
    in base_link."""
    from nav_msgs.msg import Odometry

    m = Odometry()
    m.header.stamp, m.header.frame_id, m.child_frame_id = stamp, frame, BASE_LINK
    m.pose.pose.position.x, m.pose.pose.position.y = float(pose[0]), float(pose[1])
    m.pose.pose.orientation.z = math.sin(pose[2] / 2)
    m.pose.pose.orientation.w = math.cos(pose[2] / 2)
    m.twist.twist.linear.x, m.twist.twist.linear.y = float(velocity[0]), float(velocity[1])
    m.twist.twist.angular.z = float(velocity[2])
    return m


def tf_msg(stamp, pose):
    """tf2_msgs/TFMessage: odom -> base_link (ImportError without tf2_msgs)."""
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    t = TransformStamped()
    t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, ODOM, BASE_LINK
    t.transform.translation.x, t.transform.translation.y = float(pose[0]), float(pose[1])
    t.transform.rotation.z, t.transform.rotation.w = math.sin(pose[2] / 2), math.cos(pose[2] / 2)
    return TFMessage(transforms=[t])


def image_msg(stamp, img: np.ndarray, fmt: str):
    """sensor_msgs/Image (mono8, rgb8, bgr8) or CompressedImage (png, jpeg) of ``img``:
    (H, W) gray or (H, W, 3) BGR uint8."""
    import cv2
    from sensor_msgs.msg import CompressedImage, Image

    if fmt in ("png", "jpeg"):
        ok, buf = cv2.imencode(".png" if fmt == "png" else ".jpg", img)
        if not ok:
            raise RuntimeError(f"OpenCV could not encode a {fmt} image")
        m = CompressedImage(format=f"mono8; {fmt} compressed mono8", data=buf.tobytes())
    else:
        if fmt == "rgb8":
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        h, w = img.shape[:2]
        m = Image(height=h, width=w, encoding=fmt, is_bigendian=0, step=img.strides[0])
        m.data = np.ascontiguousarray(img).tobytes()
    m.header.stamp, m.header.frame_id = stamp, CAMERA
    return m


def cmd_vel_type(name: str):
    from geometry_msgs.msg import Twist, TwistStamped

    return TwistStamped if name == "twist_stamped" else Twist


# ------------------------------------------------------------------ the robot
def paced(stop: threading.Event, rate_hz: float, work: Callable[[], None]) -> None:
    """Run ``work`` every ``1 / rate_hz`` s until ``stop``; after a stall (a slow frame,
    SIGSTOP) the next run is at once and the pace starts again from there."""
    period, nxt = 1.0 / rate_hz, time.monotonic()
    while not stop.is_set():
        work()
        nxt += period
        now = time.monotonic()
        if nxt < now - period:
            nxt = now
        stop.wait(max(0.0, nxt - now))


class RosRobot:
    """The base and the camera behind ``link`` (a :class:`DdsLink` or :class:`BridgeLink`)."""

    def __init__(self, link, args, scenario):
        from episervo_sim.virtual_camera import VirtualCamera

        self.link, self.args = link, args
        start = args.start if args.start is not None else scenario.start
        self.base = SimulatedBase(start, args.cmd_timeout)
        self.vcam = VirtualCamera(scenario, colour=args.image_format in ("rgb8", "bgr8"))
        self.stop = threading.Event()
        self.t0 = time.monotonic()
        self.odom_muted = False  # SIGUSR1 turns it over
        self.failed: str | None = None
        self.published = {"odom": 0, "ground_truth": 0, "image": 0, "tf": 0}
        self.cmd_cls = cmd_vel_type(args.cmd_vel_type)
        link.subscribe("cmd_vel", self.cmd_cls, self.on_cmd_vel)
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CompressedImage, Image

        self.pub_odom = link.publisher("odom", Odometry)
        self.pub_truth = link.publisher("ground_truth", Odometry)
        compressed = args.image_format in ("png", "jpeg")
        topic = args.image_topic or ("camera/image/compressed" if compressed else "camera/image")
        self.image_topic = topic
        self.pub_image = link.publisher(topic, CompressedImage if compressed else Image, True)
        self.pub_tf, self.tf_missing = None, ""
        try:
            from tf2_msgs.msg import TFMessage

            self.pub_tf = link.publisher("tf", TFMessage)
        except ImportError:
            self.tf_missing = "tf not published: no tf2_msgs package (no ros-tf2-msgs wheel)"

    def on_cmd_vel(self, msg) -> None:
        t = msg.twist if hasattr(msg, "twist") else msg  # TwistStamped or Twist
        self.base.command(t.linear.x, t.linear.y, t.angular.z)

    def mute_odom(self, *_) -> None:
        """SIGUSR1: odometry silent from now on, or back (a fault to test against)."""
        self.odom_muted = not self.odom_muted
        print(f"sim_robot: odom {'silent' if self.odom_muted else 'published again'}", flush=True)

    def odom_silent(self) -> bool:
        a = self.args
        if a.odom_silent_after is None or self.odom_muted:
            return self.odom_muted
        since = time.monotonic() - self.t0 - a.odom_silent_after
        return since >= 0 and (a.odom_silent_for is None or since < a.odom_silent_for)

    def publish_state(self) -> None:
        pose, velocity = self.base.step()
        stamp = self.link.now()
        self.pub_truth(odometry_msg(stamp, WORLD, pose, velocity))
        self.published["ground_truth"] += 1
        if self.odom_silent():
            return
        odo = self.base.odometry(pose)
        self.pub_odom(odometry_msg(stamp, ODOM, odo, velocity))
        self.published["odom"] += 1
        if self.pub_tf is not None:
            self.pub_tf(tf_msg(stamp, odo))
            self.published["tf"] += 1

    def publish_image(self) -> None:
        pose, _ = self.base.step()  # the true pose now, when the frame is taken
        stamp = self.link.now()
        img = self.vcam.image(pose)
        self.pub_image(image_msg(stamp, img, self.args.image_format))
        self.published["image"] += 1

    def run(self) -> None:
        a = self.args
        loops = [
            (a.integrate_rate, lambda: self.base.step()),
            (a.rate, self.publish_state),
            (a.camera_rate, self.publish_image),
        ]
        threads = [
            threading.Thread(target=self._loop, args=(hz, work, n), daemon=True, name=n)
            for (hz, work), n in zip(loops, ("integrate", "state", "camera"))
        ]
        for th in threads:
            th.start()
        try:
            self.link.spin(self.stop)
        finally:
            self.stop.set()
            for th in threads:
                th.join(timeout=2.0)

    def _loop(self, rate_hz: float, work: Callable[[], None], name: str) -> None:
        """One of the robot's loops; an error in it (the robot inside a pillar) ends the robot
        in one line, exit status 1."""
        try:
            paced(self.stop, rate_hz, work)
        except Exception as exc:
            self.failed = f"sim_robot: {name} loop failed: {type(exc).__name__}: {exc}"
            print(self.failed, flush=True)
            self.stop.set()

    def describe(self) -> str:
        a, n = self.args, self.link.name
        return (
            f"sim_robot ({a.transport}): {n('cmd_vel')} ({self.cmd_cls.__name__}, "
            f"timeout {a.cmd_timeout:g} s) -> base at {self.base.start}; {n('odom')}, "
            f"{n('ground_truth')} at {a.rate:g} Hz; {n(self.image_topic)} "
            f"({a.image_format}) at {a.camera_rate:g} Hz"
            + (f"; {self.tf_missing}" if self.tf_missing else f"; {n('tf')}")
        )


# ------------------------------------------------------------------ the program
def _pose(text: str):
    try:
        return parse_pose(text, "the pose")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _seconds(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return v


def _rate(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a rate > 0 Hz, got {text!r}")
    return v


#: the flags: (name, argparse keywords)
FLAGS = (
    ("--scenario", dict(default="paper", help="built-in scenario name or .toml path")),
    ("--start", dict(type=_pose, metavar="X,Y,THETA", help="default: the scenario's")),
    ("--namespace", dict(default="", help="ROS namespace of every topic, e.g. sim")),
    ("--transport", dict(choices=("dds", "zenoh-bridge"), default="dds")),
    ("--listen", dict(metavar="ENDPOINT", help="zenoh-bridge: a peer listening here")),
    ("--connect", dict(metavar="ENDPOINT", help="zenoh-bridge: a client of this router")),
    ("--cmd-vel-type", dict(choices=("twist", "twist_stamped"), default="twist")),
    ("--cmd-timeout", dict(type=_seconds, default=0.5, help="stop without cmd_vel, s")),
    ("--image-format", dict(choices=("mono8", "rgb8", "bgr8", "png", "jpeg"), default="mono8")),
    ("--image-topic", dict(help="default camera/image (compressed: camera/image/compressed)")),
    ("--rate", dict(type=_rate, default=30.0, help="odom and ground_truth, Hz")),
    ("--camera-rate", dict(type=_rate, default=30.0, help="camera images, Hz")),
    ("--integrate-rate", dict(type=_rate, default=100.0, help="the base's, Hz")),
    ("--odom-silent-after", dict(type=_seconds, metavar="S", help="fault: no odom after S s")),
    ("--odom-silent-for", dict(type=_seconds, metavar="D", help="... for D s (default: ever)")),
    ("--write-calibration", dict(metavar="FILE", help="write the camera's calibration, exit")),
)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m episervo_sim.ros2_robot",
        description="The simulated base and camera as a ROS 2 robot (see the module's doc).",
    )
    for flag, kw in FLAGS:
        p.add_argument(flag, **kw)
    return p


def write_calibration(scenario, path: str) -> None:
    from episervo.camera import save_calibration
    from episervo_sim.virtual_camera import VirtualCamera

    save_calibration(VirtualCamera(scenario).camera, path)
    print(f"sim_robot: the camera's calibration: {path}", flush=True)


def _link(a):
    if a.transport == "dds":
        return DdsLink(a.namespace)
    listen = a.listen or (None if a.connect else "tcp/127.0.0.1:7447")  # the bridge's
    return BridgeLink(a.namespace, listen, a.connect)


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    try:
        from episervo_sim.scenario import load_scenario

        scenario = load_scenario(a.scenario)
        if a.write_calibration:
            write_calibration(scenario, a.write_calibration)
            return 0
        import rclpy  # noqa: F401  (both transports build rclpy's messages)
    except ImportError as exc:
        print(f"sim_robot: {exc.name or exc} is missing: pip install 'episervo[ros2]'")
        return 2
    except (ValueError, OSError) as exc:  # a bad scenario or calibration path: one line
        print(f"sim_robot: {exc}")
        return 2
    try:
        link = _link(a)
    except Exception as exc:  # rclpy's or Zenoh's: an endpoint taken, no network
        print(f"sim_robot: cannot open the {a.transport} transport: {exc}")
        return 1
    try:
        robot = RosRobot(link, a, scenario)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: robot.stop.set())
        signal.signal(signal.SIGUSR1, robot.mute_odom)
        print(robot.describe(), flush=True)
        robot.run()
        b = robot.base
        pose, _ = b.step()
        print(
            f"sim_robot: stopped at ({pose[0]:.6f} m, {pose[1]:.6f} m, "
            f"{math.degrees(pose[2]):.5f} deg) in the world; cmd_vel {b.commands} "
            f"(rejected {b.rejected}), published {robot.published}",
            flush=True,
        )
    finally:
        link.close()
    return 1 if robot.failed else 0


if __name__ == "__main__":
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    sys.exit(main())
