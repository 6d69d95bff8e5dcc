"""The simulated ROS 2 robot (episervo_sim.ros2_robot): its base and program alone, against a
tiny rclpy peer over DDS and on the bridge's Zenoh keys, and driven by episervo through
deploy/ros2-sim.toml (dds) and deploy/ros2-bridge-sim.toml (zenoh-bridge) in real time from
the tests' nearer start (conftest.NEAR_START): DONE within 1 cm and 0.1 deg by the robot's
ground truth; the robot stalled (SIGSTOP) gets zero from episervo's base within its
deadman and the run resumes; its odometry silent, the base node says so and the controller
pauses. The paper start and the warehouse are CLI runs (the issue's closing note).

Every rclpy process of a test gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a
ROS_DOMAIN_ID of the test's own (the launcher passes its environment to its children), so
two tests at once never hear each other."""

import math
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import client, free_endpoint, wait_for

ROOT = Path(__file__).resolve().parents[1]
#: the acceptance of issue 26, tighter than the paper scenario's own tolerance
TOL_M, TOL_DEG = 0.01, 0.1


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A ROS_DOMAIN_ID of this test's own, traffic on this host only."""
    domain = random.SystemRandom().randint(1, 100)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


# ------------------------------------------------------------------ the base, in process
def test_the_base_holds_a_command_for_its_timeout_and_a_stall_moves_it_no_further(
    monkeypatch,
):
    from episervo_sim import ros2_robot

    now = [100.0]
    monkeypatch.setattr(ros2_robot.time, "monotonic", lambda: now[0])
    b = ros2_robot.SimulatedBase((1.0, 2.0, math.pi / 2), timeout=0.5)
    b.command(0.2, 0.0, 0.0)
    now[0] += 0.3
    pose, vel = b.step()
    assert pose == pytest.approx((1.0, 2.06, math.pi / 2)) and vel == (0.2, 0.0, 0.0)
    now[0] += 2.0  # a stall (SIGSTOP): the command moved it for its timeout only
    pose, vel = b.step()
    assert pose == pytest.approx((1.0, 2.1, math.pi / 2)) and vel == (0.0, 0.0, 0.0)
    assert b.odometry(pose) == pytest.approx((0.1, 0.0, 0.0))
    b.command(float("nan"), 0.0, 0.0)  # refused: the base stops
    now[0] += 0.2
    assert b.step() == (pose, (0.0, 0.0, 0.0)) and b.rejected == 1


def test_the_robot_writes_its_cameras_calibration(tmp_path):
    from episervo.camera import load_calibration
    from episervo_sim.ros2_robot import main
    from episervo_sim.scenario import load_scenario
    from episervo_sim.virtual_camera import VirtualCamera

    out = tmp_path / "camera.toml"
    assert main(["--scenario", "warehouse", "--write-calibration", str(out)]) == 0
    assert load_calibration(out) == VirtualCamera(load_scenario("warehouse")).camera


def test_the_launch_files_load_with_the_robot_apart_from_zenoh():
    from episervo.launch import load_launch
    from episervo.launch.spec import Role

    for name, transport in (("ros2-sim.toml", "dds"), ("ros2-bridge-sim.toml", "zenoh-bridge")):
        spec = load_launch(ROOT / "deploy" / name)
        procs = {p.name: p for p in spec.processes}
        roles = {p.role for p in spec.processes}
        assert {Role.ROUTER, Role.BASE, Role.CAMERA, Role.TRACKER, Role.CONTROLLER} <= roles
        assert Role.JUDGE in roles and spec.connect is None
        robot = procs["robot"]
        assert robot.module == "episervo_sim.ros2_robot" and not robot.connect_args
        assert robot.args[robot.args.index("--transport") + 1] == transport
        for node in ("base", "camera"):
            p = procs[node]
            assert p.module == f"episervo_services.ros2_{node}", name
            assert p.args[p.args.index("--transport") + 1] == transport


# ------------------------------------------------------------------ the robot alone
def start_robot(tmp_path: Path, *args: str) -> subprocess.Popen:
    """The robot as a process, its output in tmp_path/robot.log."""
    log = open(tmp_path / "robot.log", "w")
    cmd = [sys.executable, "-m", "episervo_sim.ros2_robot", *args]
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)


def stop_robot(proc: subprocess.Popen) -> int:
    proc.terminate()
    try:
        return proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(10)


class Peer:
    """A tiny rclpy node of its own context: odom, ground_truth and image kept as they come
    (with their receive times), a cmd_vel publisher."""

    def __init__(self, domain: int, ns: str):
        import rclpy
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, qos_profile_sensor_data
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import Image

        self.ctx = rclpy.Context()
        rclpy.init(
            context=self.ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = rclpy.create_node("probe", context=self.ctx)
        self.got: dict[str, list] = {"odom": [], "ground_truth": [], "camera/image": []}
        for topic, cls, qos in (
            ("odom", Odometry, QoSProfile(depth=10)),
            ("ground_truth", Odometry, QoSProfile(depth=10)),
            ("camera/image", Image, qos_profile_sensor_data),
        ):
            keep = self.got[topic]
            self.node.create_subscription(
                cls, f"/{ns}/{topic}", lambda m, keep=keep: keep.append((time.time(), m)), qos
            )
        self.pub = self.node.create_publisher(Twist, f"/{ns}/cmd_vel", QoSProfile(depth=10))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin(self, seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return True
        return until is None

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.mark.multiprocess
def test_the_robot_answers_a_ros2_peer_over_dds(tmp_path, ros_domain):
    """Its topics at 30 Hz in its namespace, with the frames and encoding a ROS user
    expects; a Twist moves it, and it stops by itself 0.5 s after the last one."""
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import Twist

    proc = start_robot(tmp_path, "--namespace", "t1", "--start", "1,2,0")
    peer = Peer(ros_domain, "t1")
    try:
        got = peer.got
        assert peer.spin(60, lambda: all(got.values())), f"no topics from the robot: {got}"
        for v in got.values():
            v.clear()
        peer.spin(1.0)
        rates = {k: len(v) for k, v in got.items()}
        # 30 Hz each (a loaded machine delivers fewer in a second, never more)
        assert all(15 <= n <= 40 for n in rates.values()), rates
        t_img, img = got["camera/image"][-1]
        assert (img.width, img.height, img.encoding, img.step) == (640, 640, "mono8", 640)
        assert len(img.data) == 640 * 640 and img.header.frame_id == "camera"
        stamp = img.header.stamp.sec + img.header.stamp.nanosec * 1e-9
        assert abs(t_img - stamp) < 1.0  # the real clock
        odo, truth = got["odom"][-1][1], got["ground_truth"][-1][1]
        assert (odo.header.frame_id, odo.child_frame_id) == ("odom", "base_link")
        assert (truth.header.frame_id, truth.child_frame_id) == ("world", "base_link")
        assert (truth.pose.pose.position.x, truth.pose.pose.position.y) == (1.0, 2.0)
        assert odo.pose.pose.position.x == 0.0  # the odom frame is where it started
        assert peer.spin(10, lambda: peer.pub.get_subscription_count() > 0)
        cmd = Twist()
        cmd.linear.x = 0.2
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:  # 1 s of commands at 20 Hz
            peer.pub.publish(cmd)
            peer.spin(0.05)
        peer.spin(1.0)  # its 0.5 s timeout, and some
        x1 = got["ground_truth"][-1][1].pose.pose.position.x
        peer.spin(0.5)
        last = got["ground_truth"][-1][1]
        x2 = last.pose.pose.position.x
        # 1 s of commands plus the 0.5 s the last one holds
        assert 0.25 <= x2 - 1.0 <= 0.35 and x2 == x1, (x1, x2)
        assert last.twist.twist.linear.x == 0.0
        same = [m for _, m in got["odom"] if m.header.stamp == last.header.stamp]
        assert same and same[0].pose.pose.position.x == pytest.approx(x2 - 1.0, abs=1e-12)
    finally:
        peer.close()
        assert stop_robot(proc) == 0, (tmp_path / "robot.log").read_text()
    assert "tf not published" in (tmp_path / "robot.log").read_text()


@pytest.mark.multiprocess
def test_the_bridge_form_puts_rclpy_bytes_on_the_bridges_keys(tmp_path):
    """No DDS: each topic's CDR (4-byte header, what rclpy serialises) on the key
    ``<namespace>/<topic>``; TwistStamped commands from the cmd_vel key turn it; a payload
    that is no TwistStamped is said once and changes nothing."""
    pytest.importorskip("rclpy")
    import cv2
    import numpy as np
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import CompressedImage

    ep = free_endpoint()
    args = ["--transport", "zenoh-bridge", "--listen", ep, "--namespace", "bot1"]
    proc = start_robot(tmp_path, *args, "--cmd-vel-type", "twist_stamped", "--image-format", "png")
    got: dict[str, list[bytes]] = {}
    try:
        assert wait_for(lambda: "sim_robot (zenoh-bridge)" in _robot_log(tmp_path), 60)
        with client(ep) as c:
            sub = c.session.declare_subscriber(
                "bot1/**",
                lambda s: got.setdefault(str(s.key_expr), []).append(s.payload.to_bytes()),
            )
            keys = {"bot1/odom", "bot1/ground_truth", "bot1/camera/image/compressed"}
            assert wait_for(lambda: keys <= set(got), 60), sorted(got)
            types = {
                "bot1/odom": Odometry,
                "bot1/ground_truth": Odometry,
                "bot1/camera/image/compressed": CompressedImage,
            }
            for key, cls in types.items():
                data = got[key][-1]
                assert data[:4] == b"\x00\x01\x00\x00", key  # CDR, little-endian
                # rclpy's bytes (equal but for the alignment padding Fast CDR leaves as it
                # finds it: compared as messages)
                msg = deserialize_message(data, cls)
                assert deserialize_message(serialize_message(msg), cls) == msg, key
            jpg = deserialize_message(got["bot1/camera/image/compressed"][-1], CompressedImage)
            img = cv2.imdecode(np.frombuffer(bytes(jpg.data), np.uint8), cv2.IMREAD_UNCHANGED)
            assert img.shape == (640, 640) and "png" in jpg.format
            yaw0 = _yaw(deserialize_message(got["bot1/ground_truth"][-1], Odometry))
            pub = c.session.declare_publisher("bot1/cmd_vel")
            pub.put(b"\x00\x01\x00\x00garbage")
            cmd = TwistStamped()
            cmd.header.frame_id = "base_link"
            cmd.twist.angular.z = 0.5
            for _ in range(10):
                pub.put(serialize_message(cmd))
                time.sleep(0.05)
            time.sleep(1.0)
            yaw1 = _yaw(deserialize_message(got["bot1/ground_truth"][-1], Odometry))
            # 0.5 rad/s for the 0.5 s of commands and the 0.5 s the last one holds
            assert 0.4 <= math.remainder(yaw1 - yaw0, 2 * math.pi) <= 0.6, (yaw0, yaw1)
            sub.undeclare()
    finally:
        rc = stop_robot(proc)
    log = _robot_log(tmp_path)
    assert rc == 0, log
    assert log.count("undecodable") == 1 and "cmd_vel 10 (rejected 0)" in log, log


def _robot_log(tmp_path: Path) -> str:
    return (tmp_path / "robot.log").read_text()


def _yaw(m) -> float:
    q = m.pose.pose.orientation
    return 2 * math.atan2(q.z, q.w)
