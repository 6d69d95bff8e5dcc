"""The ROS 2 drivers (episervo.ros2): the base and camera over a transport that records what
they send (rclpy's own bytes in, rclpy's deserialiser on what comes out), bad input (an image
of another size, 16UC1, rclpy missing, an incompatible QoS), the SDK's fault hook in the
base node and the controller; then the two transports for real, short: ``dds`` against a
plain rclpy node, ``zenoh-bridge`` against raw Zenoh keys."""

from __future__ import annotations

import contextlib
import logging
import random
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import client, free_endpoint, odometry, router, wait_for
from episervo.control import Twist
from episervo.drivers.base import BaseDriver, BaseNode
from episervo.errors import Ros2Unavailable
from episervo.messages import MatchesMsg, OdometryMsg, TwistMsg
from episervo.ros2 import cdr
from episervo.ros2.base import Ros2Base
from episervo.ros2.camera import Ros2Camera
from episervo.ros2.transport import SENSOR_DATA, Ros2Transport, make_transport
from episervo.runtime import ZenohOptions

ser = pytest.importorskip("rclpy.serialization")
geometry = pytest.importorskip("geometry_msgs.msg")
nav = pytest.importorskip("nav_msgs.msg")
sensor = pytest.importorskip("sensor_msgs.msg")

SILENT = "robot odometry silent for more than 0.5 s (topic /odom)"


class Recording(Ros2Transport):
    """A transport that keeps what is published and hands the test the subscriptions."""

    kind = "recording"

    def __init__(self, namespace: str = "bot1"):
        super().__init__(namespace, "test")
        self.sent: dict[str, list[bytes]] = {}
        self.subs: dict[str, tuple] = {}

    def publisher(self, topic, typename, qos=None):
        out = self.sent.setdefault(self.resolve(topic), [])
        return out.append

    def subscribe(self, topic, typename, on_message, qos=None):
        self.subs[self.resolve(topic)] = (typename, on_message, qos)

    def deliver(self, topic: str, data: bytes) -> None:
        self.subs[topic][1](data, time.time_ns())


def ros_odometry(x: float, y: float, yaw: float, frame: str = "odom") -> bytes:
    """rclpy's bytes of a nav_msgs/Odometry at (x, y, yaw)."""
    m = nav.Odometry()
    m.header.frame_id, m.child_frame_id = frame, "base_link"
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
    return ser.serialize_message(m)


def ros_image(h: int, w: int, encoding: str = "mono8", stamp: float = 1766000000.25) -> bytes:
    ch = {"mono8": 1, "rgb8": 3, "bgr8": 3, "16UC1": 2}[encoding]
    m = sensor.Image(height=h, width=w, encoding=encoding, step=w * ch)
    m.header.stamp.sec, m.header.stamp.nanosec = int(stamp), int(stamp % 1 * 1e9)
    m.data = np.random.default_rng(h * w).integers(0, 256, h * w * ch, np.uint8).tobytes()
    return ser.serialize_message(m)


# --- the base driver ----------------------------------------------------------------------


def test_the_base_sends_twist_stamped_and_reads_odometry_and_ground_truth():
    tr, now = Recording(), [100.0]
    base = Ros2Base(
        tr,
        cmd_vel_type="twist_stamped",
        frame_id="base_footprint",
        ground_truth_topic="ground_truth",
        odom_timeout_s=0.5,
        clock=lambda: now[0],
    )
    assert set(tr.subs) == {"/bot1/odom", "/bot1/ground_truth"}
    assert base.odometry() is None and base.ground_truth() is None
    base.apply(Twist(0.1, -0.05, 0.2), 0.02)
    got = ser.deserialize_message(tr.sent["/bot1/cmd_vel"][-1], geometry.TwistStamped)
    assert got.header.frame_id == "base_footprint" and abs(got.header.stamp.sec - time.time()) < 5
    assert (got.twist.linear.x, got.twist.linear.y, got.twist.angular.z) == (0.1, -0.05, 0.2)
    tr.deliver("/bot1/odom", ros_odometry(1.0, 2.0, 0.5))
    tr.deliver("/bot1/ground_truth", ros_odometry(-3.0, 1.0, -2.0, "world"))
    assert np.allclose(base.odometry(), (1.0, 2.0, 0.5))
    assert np.allclose(base.ground_truth(), (-3.0, 1.0, -2.0))
    plain = Ros2Base(Recording(), odom_topic="/odom")  # an absolute topic, Twist
    plain.apply(Twist(0.3, 0, 0), 0.02)
    assert ser.deserialize_message(plain.transport.sent["/bot1/cmd_vel"][0], geometry.Twist)
    assert "/odom" in plain.transport.subs


def test_the_base_faults_while_its_odometry_is_silent_or_its_qos_cannot_match():
    tr, now = Recording(), [100.0]
    base = Ros2Base(tr, odom_timeout_s=0.5, clock=lambda: now[0])
    assert base.fault() is None  # just started
    now[0] += 0.6
    assert base.fault() == "no robot odometry within 0.5 s (topic /bot1/odom)"
    tr.deliver("/bot1/odom", ros_odometry(0, 0, 0))
    assert base.fault() is None
    now[0] += 1.2
    assert base.fault() == "robot odometry silent for more than 0.5 s (topic /bot1/odom)"
    now[0] += 2.0  # the same fault for as long as it lasts (a new text would be a new fault)
    assert base.fault() == "robot odometry silent for more than 0.5 s (topic /bot1/odom)"
    tr.deliver("/bot1/odom", ros_odometry(0, 0, 0))
    assert base.fault() is None  # not latched
    tr._set_problem("/bot1/cmd_vel", "nothing we publish reaches ...", "qos_incompatible")
    assert base.fault() == "nothing we publish reaches ..."
    tr._set_problem("/bot1/cmd_vel", None)
    assert base.fault() is None
    tr.deliver("/bot1/odom", b"\x00\x01\x00\x00junk")  # counted, the pose kept
    assert tr.counters.get("malformed_odometry") == 1 and base.odometry() == (0.0, 0.0, 0.0)


# --- the camera driver --------------------------------------------------------------------


def test_the_camera_passes_each_new_frame_once_and_refuses_bad_ones_once_per_cause(camera, caplog):
    tr = Recording()
    cam = Ros2Camera(tr, camera, wait_s=0.01)
    name, (typename, _, qos) = next(iter(tr.subs.items()))
    assert (name, typename, qos) == ("/bot1/camera/image", cdr.IMAGE, SENSOR_DATA)
    h, w = camera.height, camera.width
    tr.deliver(name, ros_image(h, w))
    img = cam.grab()
    assert img.shape == (h, w) and img.dtype == np.uint8 and cam.last_stamp == 1766000000.25
    assert cam.grab() is None  # each frame once
    tr.deliver(name, ros_image(h, w, "bgr8"))
    assert cam.grab().shape == (h, w)
    with caplog.at_level(logging.WARNING, "episervo"):
        for _ in range(3):
            for bad in (ros_image(h - 1, w + 3), ros_image(h, w, "16UC1"), b"\x00\x01\x00\x00"):
                tr.deliver(name, bad)
                assert cam.grab() is None
    assert cam.refused == {f"size {w + 3}x{h - 1}": 3, "encoding 16UC1": 3, "decode": 3}
    lines = [r.getMessage() for r in caplog.records if "refused" in r.getMessage()]
    assert len(lines) == 3 and all("\n" not in x for x in lines), lines
    assert any(f"{w + 3}x{h - 1} image, the calibration is {w}x{h}" in x for x in lines)
    assert any("'16UC1' not supported" in x for x in lines)
    assert cam.status()["frames"] == 2


def test_the_camera_takes_compressed_images(camera):
    tr = Recording()
    cam = Ros2Camera(tr, camera, image_topic="/cam/compressed", image_type="compressed")
    gray = np.random.default_rng(0).integers(0, 256, (camera.height, camera.width), np.uint8)
    tr.deliver("/cam/compressed", cdr.encode(cdr.COMPRESSED_IMAGE, cdr.compressed_image(gray, 5.0)))
    assert (cam.grab() == gray).all() and cam.last_stamp == 5.0


# --- rclpy missing ------------------------------------------------------------------------


def test_dds_without_rclpy_says_what_to_install_in_one_line(monkeypatch):
    from episervo_services import ros2_base

    monkeypatch.setitem(sys.modules, "rclpy", None)  # as if not installed
    with pytest.raises(Ros2Unavailable) as e:
        make_transport("dds", namespace="bot1")
    line = str(e.value)
    assert "pip install 'episervo[ros2]'" in line and "\n" not in line, line
    args = ros2_base.parser().parse_args(["--transport", "dds"])
    with pytest.raises(Ros2Unavailable):
        ros2_base.make(args, ZenohOptions(), threading.Event())
    assert Ros2Unavailable.exit_status == 2


# --- the fault hook -----------------------------------------------------------------------


class FaultyBase(BaseDriver):
    def __init__(self):
        self.applied: list[Twist] = []
        self.why: str | None = None

    def apply(self, twist: Twist, dt: float) -> None:
        self.applied.append(twist)

    def fault(self) -> str | None:
        return self.why


@pytest.mark.multiprocess
def test_the_base_node_outputs_zero_while_its_driver_has_a_fault():
    ep, drv, odom, raw = free_endpoint(), FaultyBase(), [], []
    with router(ep), client(ep) as c:
        c.subscribe(c.keys.odom, OdometryMsg, odom.append)
        c.subscribe_bytes(c.keys.odom, lambda k, b, t: raw.append(b))
        cmd, stop = c.publisher(c.keys.cmd_vel), threading.Event()
        node = BaseNode(
            drv, ZenohOptions(connect=(ep,)), rate_hz=50.0, latch_path="none", stop=stop
        )
        th = threading.Thread(target=lambda: node.__enter__().run(), daemon=True)
        th.start()

        def drive():
            while not stop.is_set():
                cmd.put(TwistMsg(time.time(), -1, 0.2, 0.0, 0.1))
                stop.wait(0.05)

        threading.Thread(target=drive, daemon=True).start()
        try:
            assert wait_for(lambda: drv.applied and drv.applied[-1] != Twist(), 10)
            drv.why = SILENT
            assert wait_for(lambda: odom and odom[-1].fault == SILENT, 5)
            n = len(drv.applied)
            assert wait_for(lambda: len(drv.applied) > n + 10, 5)
            assert all(t == Twist() for t in drv.applied[n:]), drv.applied[n:]
            assert node.status()["fault"] == SILENT and node.guard.counters["fault_zero"] > 10
            assert odom[-1].vx == odom[-1].omega == 0.0
            drv.why = None  # it clears: driving resumes, from zero
            assert wait_for(lambda: odom[-1].fault is None and odom[-1].vx > 0, 5)
            assert node.status()["fault"] is None and b"fault" not in raw[-1]
            assert node.counters.get("faults") == 1 and node.counters.get("faults_cleared") == 1
        finally:
            stop.set()
            th.join(10)
            node.__exit__(None, None, None)


def test_the_controller_pauses_on_a_base_fault_as_on_an_estop(camera):
    from episervo.control import EpipolarController
    from episervo_services.controller import ControllerNode

    node = ControllerNode(ZenohOptions())
    node.ctrl = EpipolarController(camera, node.params)
    out: list = []
    node.pub_cmd = node.pub_state = SimpleNamespace(put=out.append)
    node.on_odom(odometry(1.0, 1, fault=SILENT))
    node.on_matches(MatchesMsg.empty(1.0, 1, "LOST", "no image"))
    assert out[0] == TwistMsg(1.0, 1, 0.0, 0.0, 0.0)
    assert out[1].reason == f"paused: base fault: {SILENT}"
    assert node.counters.get("paused_frames") == 1
    node.on_odom(odometry(1.1, 2))  # cleared: the controller steps again
    node.on_matches(MatchesMsg.empty(1.1, 2, "LOST", "no image"))
    assert not out[3].reason.startswith("paused"), out[3].reason
    assert node.counters.get("fault_changes") == 2


# --- the transports for real --------------------------------------------------------------


@pytest.fixture
def ros_env(monkeypatch):
    """This test's own DDS domain, on this host only."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random.randint(1, 100)))


@contextlib.contextmanager
def rclpy_node(name: str, namespace: str):
    """A plain rclpy node (a context and executor of its own), spun on a thread."""
    import rclpy
    import rclpy.executors

    ctx = rclpy.context.Context()
    rclpy.init(args=[], context=ctx)
    node = rclpy.create_node(name, namespace=namespace, context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        yield node
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        th.join(2)


@pytest.mark.multiprocess
def test_dds_base_and_camera_against_an_rclpy_robot(ros_env, camera):
    from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data

    with rclpy_node("robot", "/bot1") as robot:
        cmds: list = []
        robot.create_subscription(geometry.Twist, "cmd_vel", cmds.append, 10)
        odom_pub = robot.create_publisher(nav.Odometry, "odom", 10)
        img_pub = robot.create_publisher(sensor.Image, "camera/image", qos_profile_sensor_data)
        tr = make_transport("dds", namespace="bot1", name="episervo-base")
        base = Ros2Base(tr, odom_timeout_s=0.3)
        cam = Ros2Camera(tr, camera, own_transport=False)
        try:
            odom = ser.deserialize_message(ros_odometry(1.5, -0.5, 0.25), nav.Odometry)
            frame = ser.deserialize_message(ros_image(camera.height, camera.width), sensor.Image)

            def exchange() -> bool:
                base.apply(Twist(0.2, 0.0, -0.1), 0.02)
                odom_pub.publish(odom)
                img_pub.publish(frame)
                return bool(cmds) and base.odometry() is not None and cam._new is not None

            assert wait_for(exchange, 10, 0.05), tr.status()
            assert (cmds[-1].linear.x, cmds[-1].angular.z) == (0.2, -0.1)
            assert np.allclose(base.odometry(), (1.5, -0.5, 0.25)) and base.fault() is None
            assert cam.grab().shape == (camera.height, camera.width)
            assert wait_for(lambda: base.fault() is not None, 2)  # the robot stopped
            assert base.fault().startswith("robot odometry silent for more than")
            # a subscriber that wants transient-local commands never gets ours: a fault
            bad = robot.create_subscription(
                geometry.Twist,
                "cmd_vel",
                cmds.append,
                QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL),
            )
            assert wait_for(lambda: tr.problems(), 5)
            why = tr.problems()[0]
            assert "QoS incompatible (DURABILITY)" in why and "/bot1/cmd_vel" in why, why
            assert tr.counters.get("qos_incompatible") == 1
            odom_pub.publish(odom)
            assert "QoS incompatible" in base.fault()
            robot.destroy_subscription(bad)
            assert wait_for(lambda: not tr.problems(), 5), tr.problems()
        finally:
            base.close()


@pytest.mark.multiprocess
def test_zenoh_bridge_base_and_camera_against_raw_keys(camera):
    """The robot side as zenoh-bridge-ros2dds would give it: rclpy's CDR bytes on keys
    ``bot1/odom``, ``bot1/camera/image``; our commands on ``bot1/cmd_vel``."""
    ep = free_endpoint()
    with router(ep), client(ep, name="bridge") as bridge:
        cmds: list[bytes] = []
        bridge.subscribe_bytes("bot1/cmd_vel", lambda k, b, t: cmds.append(b))
        odom_pub, img_pub = bridge.publisher("bot1/odom"), bridge.publisher("bot1/camera/image")
        tr = make_transport("zenoh-bridge", namespace="bot1", bridge_connect=(ep,))
        base = Ros2Base(tr, cmd_vel_type="twist_stamped", frame_id="base_link")
        cam = Ros2Camera(tr, camera, own_transport=False)
        try:
            assert bridge.wait_matched([odom_pub, img_pub], 5)

            def exchange() -> bool:
                base.apply(Twist(0.1, 0.2, 0.3), 0.02)
                odom_pub.put_bytes(ros_odometry(2.0, 1.0, -1.0))
                img_pub.put_bytes(ros_image(camera.height, camera.width))
                return bool(cmds) and base.odometry() is not None and cam._new is not None

            assert wait_for(exchange, 10, 0.05), tr.status()
            got = ser.deserialize_message(cmds[-1], geometry.TwistStamped)
            assert (got.twist.linear.x, got.twist.linear.y, got.twist.angular.z) == (0.1, 0.2, 0.3)
            assert got.header.frame_id == "base_link" and cmds[-1][:4] == b"\x00\x01\x00\x00"
            assert np.allclose(base.odometry(), (2.0, 1.0, -1.0))
            assert cam.grab().shape == (camera.height, camera.width)
            assert tr.status()["matched"] == {"bot1/cmd_vel": True}
        finally:
            base.close()


@pytest.mark.multiprocess
def test_the_ros2_nodes_drive_a_bridged_robot_and_stop_it_when_its_odometry_stops(tmp_path, camera):
    """episervo_services.ros2_base and ros2_camera as a launch starts them (their flags),
    against a robot on raw bridge keys: the camera's frames come out as camera/image, the
    ground truth as sim/pose, commands go out as Twist; odometry silent: zero, the fault in
    episervo's odometry."""
    from episervo.camera.files import save_calibration
    from episervo.messages import ImageMsg, PoseMsg
    from episervo_services import ros2_base, ros2_camera

    save_calibration(camera, tmp_path / "camera.toml")
    ep, stop, feeding = free_endpoint(), threading.Event(), threading.Event()
    flags = ["--connect", ep, "--transport", "zenoh-bridge", "--ros-namespace", "sim"]
    with router(ep), client(ep, name="robot") as robot, client(ep) as c:
        cmds: list[bytes] = []
        robot.subscribe_bytes("sim/cmd_vel", lambda k, b, t: cmds.append(b))
        pubs = {k: robot.publisher(f"sim/{k}") for k in ("odom", "ground_truth", "camera/image")}
        odom, poses, images = [], [], []
        c.subscribe(c.keys.odom, OdometryMsg, odom.append)
        c.subscribe(c.keys.pose, PoseMsg, poses.append)
        c.subscribe(c.keys.image, ImageMsg, images.append, max_bytes=1 << 22)
        cmd = c.publisher(c.keys.cmd_vel)
        frame = ros_image(camera.height, camera.width)

        def feed():
            while not stop.wait(0.03):
                if feeding.is_set():
                    pubs["odom"].put_bytes(ros_odometry(0.5, 0.25, 0.1))
                    pubs["ground_truth"].put_bytes(ros_odometry(-3.0, 1.0, -2.0, "world"))
                pubs["camera/image"].put_bytes(frame)

        feeding.set()
        threading.Thread(target=feed, daemon=True).start()
        a = ros2_base.parser().parse_args(
            flags
            + ["--ground-truth-topic", "ground_truth", "--latch", "none", "--odom-timeout", "0.3"]
        )
        base = ros2_base.make(a, ZenohOptions(connect=(ep,)), stop)
        a = ros2_camera.parser().parse_args(
            flags + ["--calibration", str(tmp_path / "camera.toml")]
        )
        cam = ros2_camera.make(a, ZenohOptions(connect=(ep,)), stop)
        threads = [
            threading.Thread(target=lambda n=n: n.__enter__().run(), daemon=True)
            for n in (base, cam)
        ]
        for th in threads:
            th.start()
        try:
            assert wait_for(lambda: poses and images and odom and cmds, 15)
            assert (poses[-1].x, poses[-1].y) == pytest.approx((-3.0, 1.0))
            assert (odom[-1].x, odom[-1].y, odom[-1].fault) == (0.5, 0.25, None)
            assert images[-1].to_array().shape == (camera.height, camera.width)

            def driven() -> bool:
                cmd.put(TwistMsg(time.time(), -1, 0.2, 0.0, 0.0))
                return ser.deserialize_message(cmds[-1], geometry.Twist).linear.x > 0

            assert wait_for(driven, 5, 0.05)
            feeding.clear()  # the robot's odometry stops: a fault, zero at once
            assert wait_for(lambda: odom[-1].fault is not None, 5)
            assert odom[-1].fault.startswith("robot odometry silent for more than")
            n = len(cmds)
            assert wait_for(lambda: len(cmds) > n + 3, 5)
            # (one sent before the fault was seen may still be on its way)
            assert all(
                ser.deserialize_message(b, geometry.Twist).linear.x == 0 for b in cmds[n + 1 :]
            )
            assert base.status()["ros2"]["topics"]["sim/odom"]["count"] > 0
        finally:
            stop.set()
            for th in threads:
                th.join(10)
            base.__exit__(None, None, None)
            cam.__exit__(None, None, None)
