"""The simulated ROS 2 robot (episervo_sim.ros2_robot): its base and program alone, against a
tiny rclpy peer over DDS and on the bridge's Zenoh keys, and driven by episervo through
deploy/ros2-sim.toml (dds) and deploy/ros2-bridge-sim.toml (zenoh-bridge) in real time from
the tests' nearer start (conftest.NEAR_START): DONE within 1 cm and 0.1 deg by the robot's
ground truth; the robot stalled (SIGSTOP) gets zero from episervo's base within its
deadman and the run resumes; its odometry silent, the base node says so and the controller
pauses. The paper start and the warehouse are CLI runs (the issue's closing note).

Every rclpy process of a test gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a
ROS_DOMAIN_ID of its own (the robot alone: the test's; a launch: its free one), so two
tests at once never hear each other."""

import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import NEAR_START, client, free_endpoint, status_of, wait_for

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


def test_the_judge_at_rest_scores_where_the_robot_stopped(monkeypatch, tmp_path):
    """--final-pose rest: not the pose numbered as the terminal frame (a ROS 2 camera's
    numbers are its own), nor a pose repeated once, but the first after the terminal state
    that held for 0.3 s."""
    from episervo.messages import ControllerStateMsg, PoseMsg
    from episervo.runtime import ZenohOptions
    from episervo_sim import judge
    from episervo_sim.scenario import load_scenario

    now = [10.0]
    monkeypatch.setattr(judge.time, "monotonic", lambda: now[0])
    j = judge.JudgeNode(
        ZenohOptions(), scenario=load_scenario("paper"), out=tmp_path / "m.json", final_pose="rest"
    )

    def pose(seq, x):  # at 8 Hz (exact in binary)
        now[0] += 0.125
        j._on_pose(PoseMsg(now[0], seq, x, 0.0, 0.0))

    for seq in range(5):
        pose(seq, 0.1 - 0.02 * seq)
    done = dict(reason="at the goal", xi=0.0, s=0.0, n_pairs=50, vx=0.0, vy=0.0, omega=0.0)
    j._on_state(ControllerStateMsg(stamp=now[0], seq=2, phase="DONE", **done))
    assert j._final_pose() is None  # not seq 2's pose
    pose(5, 0.01)
    pose(6, 0.01)  # repeated once: the robot may still move
    pose(7, 0.005)
    for seq in range(8, 13):
        pose(seq, 0.005)
    rest = j._final_pose()
    assert rest is not None and rest.seq == 10 and rest.x == 0.005 and j.got_final.is_set()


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


def _tgkill(pid: int, tid: int, sig: int) -> None:
    import ctypes

    nr = {"x86_64": 234, "aarch64": 131}[os.uname().machine]  # SYS_tgkill
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(nr, pid, tid, sig) != 0:
        raise OSError(ctypes.get_errno(), f"tgkill {pid}/{tid}")


def stop_robot(proc: subprocess.Popen, via_thread: bool = False) -> int:
    """SIGTERM, then at most 10 s to exit. via_thread: the signal goes to one of the robot's
    other threads (Zenoh's, rclpy's), as Linux may deliver a process's signal to any."""
    others = sorted(int(t) for t in os.listdir(f"/proc/{proc.pid}/task")) if via_thread else []
    others = [t for t in others if t != proc.pid]
    if others:
        _tgkill(proc.pid, others[-1], signal.SIGTERM)
    else:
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
        # the odometry of the same tick (published with it; on a loaded machine it can come
        # after the ground truth)
        assert peer.spin(
            10, lambda: any(m.header.stamp == last.header.stamp for _, m in got["odom"])
        )
        same = [m for _, m in got["odom"] if m.header.stamp == last.header.stamp]
        assert same[0].pose.pose.position.x == pytest.approx(x2 - 1.0, abs=1e-12)
    finally:
        peer.close()
        assert stop_robot(proc, via_thread=True) == 0, (tmp_path / "robot.log").read_text()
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
            pace = threading.Event()  # a command stream at 20 Hz (the scenario, not a sync)
            for _ in range(10):
                pub.put(serialize_message(cmd))
                pace.wait(0.05)

            def stands() -> bool:  # its last 10 true poses the same, after its timeout
                last = [deserialize_message(d, Odometry) for d in got["bot1/ground_truth"][-10:]]
                return len({_yaw(m) for m in last}) == 1 and last[-1].twist.twist.angular.z == 0

            assert wait_for(stands, 10), "the robot did not stop after its command timeout"
            yaw1 = _yaw(deserialize_message(got["bot1/ground_truth"][-1], Odometry))
            # 0.5 rad/s for the 0.5 s of commands and the 0.5 s the last one holds
            assert 0.4 <= math.remainder(yaw1 - yaw0, 2 * math.pi) <= 0.6, (yaw0, yaw1)
            sub.undeclare()
    finally:
        rc = stop_robot(proc, via_thread=True)
    log = _robot_log(tmp_path)
    assert rc == 0, log
    assert log.count("undecodable") == 1 and "cmd_vel 10 (rejected 0)" in log, log


def _robot_log(tmp_path: Path) -> str:
    return (tmp_path / "robot.log").read_text()


def _yaw(m) -> float:
    q = m.pose.pose.orientation
    return 2 * math.atan2(q.z, q.w)


# ------------------------------------------------------------------ launches
def ros2_launch_file(tmp_path: Path, src: str, **replace: str) -> Path:
    """A copy of deploy/<src> whose robot starts at :data:`conftest.NEAR_START`."""
    text = (ROOT / "deploy" / src).read_text()
    start = '"--scenario", "paper", "--transport"'
    replace = {start: f'"--scenario", "paper", "--start", "{NEAR_START}", "--transport"'} | replace
    for a, b in replace.items():
        assert a in text, a
        text = text.replace(a, b)
    p = tmp_path / src
    p.write_text(text)
    return p


class Launch:
    """``launch()`` of a file on a thread, plain (the tests join its router with their own
    clients), ended through its stop event when the test leaves the block."""

    def __init__(self, path: Path, out: Path):
        from episervo.launch import launch

        self.out, self.rc, self.stop_event = out, None, threading.Event()

        def run():
            self.rc = launch(
                str(path), out=str(out), quiet=True, stop=self.stop_event, insecure=True
            )

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def connect(self, timeout: float = 60.0) -> str:
        f = self.out / "launch.json"
        assert wait_for(f.exists, timeout), f"no {f}"
        return json.loads(f.read_text())["connect"]

    def pid(self, name: str, timeout: float = 60.0) -> int:
        def known():
            try:
                return name in json.loads((self.out / "pids.json").read_text())
            except (OSError, ValueError):
                return False

        assert wait_for(known, timeout), f"no {name} in pids.json"
        return json.loads((self.out / "pids.json").read_text())[name]

    def join(self, timeout: float) -> bool:
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.thread.is_alive():
            self.stop_event.set()
            self.thread.join(30)


def check_metrics(out: Path) -> dict:
    """The run's metrics.json: DONE, within 1 cm and 0.1 deg by the ground truth."""
    m = json.loads((out / "metrics.json").read_text())
    assert m["verdict"] == "DONE" and m["converged"] and m["false_done"] is False, m["reason"]
    assert m["position_error_m"] <= TOL_M and abs(m["heading_error_deg"]) <= TOL_DEG, m
    return m


class Watch:
    """What a test client sees of a launch: episervo's base odometry (its applied output),
    the controller's commands and states, the ground truth, with receive times."""

    def __init__(self, c):
        from episervo.messages import ControllerStateMsg, OdometryMsg, PoseMsg, TwistMsg

        self.lock = threading.Lock()
        self.seen: dict[str, list] = {"odom": [], "cmd": [], "state": [], "pose": []}
        for name, key, cls in (
            ("odom", c.keys.odom, OdometryMsg),
            ("cmd", c.keys.cmd_vel, TwistMsg),
            ("state", c.keys.state, ControllerStateMsg),
            ("pose", c.keys.pose, PoseMsg),
        ):
            c.subscribe(key, cls, lambda m, name=name: self._keep(name, m))

    def _keep(self, name, m) -> None:
        with self.lock:
            self.seen[name].append((time.monotonic(), m))

    def since(self, name: str, t: float) -> list:
        with self.lock:
            return [(ti, m) for ti, m in self.seen[name] if ti >= t]


def zero_after(watch: Watch, t: float) -> float | None:
    """When the base's output was first zero after ``t`` (monotonic s), or None."""
    zero = [ti for ti, m in watch.since("odom", t) if m.vx == m.vy == m.omega == 0.0]
    return zero[0] if zero else None


#: episervo's base node's deadman (ros2_base --timeout), s
DEADMAN_S = 0.5


def moving_since(watch: Watch, t: float) -> bool:
    return any(abs(m.vx) + abs(m.vy) + abs(m.omega) > 1e-3 for _, m in watch.since("odom", t))


def stall(robot: int, watch: Watch, seconds: float = 2.0) -> float:
    """SIGSTOP the ROS robot for ``seconds``: episervo's base commands zero within its
    deadman of the last command it had (or of the stall). Returns when it was resumed."""
    os.kill(robot, signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        assert wait_for(lambda: zero_after(watch, t_stop) is not None, seconds)
        # the stall lasts its seconds (the scenario, not a sync)
        threading.Event().wait(max(0.0, t_stop + seconds - time.monotonic()))
    finally:
        os.kill(robot, signal.SIGCONT)
    t_cont = time.monotonic()
    t_zero = zero_after(watch, t_stop)
    held = [m for ti, m in watch.since("odom", t_zero) if ti < t_cont]
    assert all(m.vx == m.vy == m.omega == 0.0 for m in held), "the base moved while stalled"
    last = [ti for ti, m in watch.since("cmd", t_stop) if ti < t_zero and (m.vx or m.vy or m.omega)]
    late = t_zero - max([t_stop] + last)
    # the deadman plus one of the base's periods and delivery slack on a loaded machine
    assert late <= DEADMAN_S + 0.15, late
    print(f"stalled robot: base output zero {late:.3f} s after the last command")
    return t_cont


def silence_odometry(robot: int, watch: Watch, c) -> float:
    """SIGUSR1: the ROS robot's odom stops. The base node says so (status, fault) and the
    controller pauses; the base commands zero, and the robot stands. SIGUSR1 again."""
    os.kill(robot, signal.SIGUSR1)
    t_mute = time.monotonic()
    try:

        def paused():
            return [
                ti
                for ti, m in watch.since("state", t_mute)
                if m.reason.startswith("paused: base fault")
            ]

        assert wait_for(paused, 5.0), "the controller did not pause"
        t_paused = paused()[0]
        said = json.dumps(status_of(c, "base"))
        assert "odom" in said and "silent" in said, said

        # the robot's own timeout of the last command runs out: its true pose stops changing
        def standing() -> bool:
            last = [(m.x, m.y, m.theta) for _, m in watch.since("pose", t_paused)][-10:]
            return len(last) == 10 and len(set(last)) == 1

        assert wait_for(standing, 10), "the robot kept moving while its odometry was silent"
        t = time.monotonic()
        # a second of the robot's poses (30 Hz) from then on: it stands (waited for, not slept:
        # a loaded machine delivers them late)
        assert wait_for(lambda: len(watch.since("pose", t)) > 30, 10), "no poses while silent"
        outputs = watch.since("odom", t_paused + 0.2)
        assert outputs and all(m.vx == m.vy == m.omega == 0.0 for _, m in outputs)
        assert all(m.fault for _, m in watch.since("odom", t_paused + 0.2))
        poses = [(m.x, m.y, m.theta) for _, m in watch.since("pose", t)]
        assert len(set(poses)) == 1, "the robot moved"
    finally:
        os.kill(robot, signal.SIGUSR1)
    return time.monotonic()


@pytest.mark.multiprocess
def test_the_dds_launch_converges_through_a_stall_and_silent_odometry(tmp_path, monkeypatch):
    """deploy/ros2-sim.toml (rclpy, real clock, a free ROS domain of the launch's own): the
    robot stalled for 2 s and later its odometry silent, the run resumes each time and ends
    DONE within 1 cm and 0.1 deg by the robot's own ground truth."""
    pytest.importorskip("rclpy")
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)  # the launch's ros_domain = "free"
    out = tmp_path / "dds"
    with Launch(ros2_launch_file(tmp_path, "ros2-sim.toml"), out) as run:
        with client(run.connect()) as c:
            w = Watch(c)
            robot = run.pid("robot")
            assert wait_for(lambda: moving_since(w, 0.0), 180), "the robot never moved"
            t = stall(robot, w)
            assert wait_for(lambda: moving_since(w, t), 30), "the run did not resume"
            t = silence_odometry(robot, w, c)
            assert wait_for(lambda: moving_since(w, t), 30), "the run did not resume"
            assert run.join(240), "the run did not finish"
    assert run.rc == 0
    assert 1 <= int(json.loads((out / "launch.json").read_text())["ros_domain_id"]) <= 101
    m = check_metrics(out)
    print(f"dds: {m['verdict']} {m['position_error_m']:.4f} m {m['heading_error_deg']:.3f} deg")


@pytest.mark.multiprocess
def test_the_zenoh_bridge_launch_converges(tmp_path):
    """deploy/ros2-bridge-sim.toml: no DDS anywhere, the robot's bridge on an endpoint of its
    own; DONE within 1 cm and 0.1 deg by the robot's ground truth."""
    pytest.importorskip("rclpy")
    out = tmp_path / "bridge"
    path = ros2_launch_file(tmp_path, "ros2-bridge-sim.toml")
    with Launch(path, out) as run:
        assert run.join(300), "the run did not finish"
    assert run.rc == 0
    m = check_metrics(out)
    print(f"bridge: {m['verdict']} {m['position_error_m']:.4f} m {m['heading_error_deg']:.3f} deg")
