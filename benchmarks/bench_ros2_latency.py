"""Benchmark: image -> command through the ROS 2 drivers (``dds``) beside the native camera
and base, in alternating rounds of one run (issue 26).

    python benchmarks/bench_ros2_latency.py [--frames 300] [--rounds 3] [--out DIR]

Both paths run the same tracker and controller processes (fresh in each round, with a Zenoh
router of the round's own) on the same pre-rendered frames of the paper run (its ideal path,
640 x 640 mono; the benchmark does not depend on a converging run):

- native: this file's camera process (episervo's camera node, ``CameraNode``, with a driver
  that hands over the frames) -> tracker -> controller -> episervo's base node
  (``BaseNode``) with a driver that records each ``apply()``, in a process of its own;
- ros2: this file's ROS 2 image publisher (a plain rclpy node: sensor_msgs/Image mono8,
  sensor-data QoS) -> ``episervo_services.ros2_camera --transport dds`` -> tracker ->
  controller -> ``episervo_services.ros2_base --transport dds`` -> this file's ROS 2 robot
  base (a plain rclpy node: ``cmd_vel`` geometry_msgs/Twist, reliable; it publishes the
  ``odom`` the ROS base needs at 30 Hz), again two processes.

Latency of a frame = from its publication (native: the driver hands it to the camera node;
ros2: the publisher builds the Image and publishes it) to the first time the command derived
from it reaches the motors side (native: the driver's ``apply()``; ros2: the robot's
``cmd_vel`` callback), both on CLOCK_MONOTONIC, which all processes of the host share.

Correlation: each frame's stamp (native: the driver's ``last_stamp``; ros2: the Image's
header stamp, which ros2_camera passes on) is carried by the tracker's Matches and the
controller's Twist (``TwistMsg.stamp``, ``seq``), which this process reads on Zenoh. The ROS
side cannot carry it further: ros2_base sends a plain Twist (a TwistStamped's header would
have the time of the base's output, not the frame's). So the command reaches the motors
where its value first appears there: the base's acceleration limits are raised to their
bound (20 m/s^2, 20 rad/s^2; the velocity limits stay) in both paths so that each command
passes bit for bit; a frame whose command equals (1e-9) another within 10 frames, or zero,
is left out (``ambiguous``), and one whose value never appears (a newer command came
before the base's next output, or the speed was clamped) is counted ``unmatched``.

The base nodes output at their own rate (``--base-rate``, 30 Hz, both ros2_base's default),
which adds up to one base period to both paths alike. The frames come at ``--frame-rate``
29.7 Hz so that their phase against the base's period sweeps the whole period about three
times a round, whatever phase a round starts at. The first ``--warmup`` frames of a round
(the tracker's initial matching) are left out.

Rounds alternate native, ros2, ros2, native, ... (ABBA: a drift of the machine's speed
weighs on both alike); the figure is the ratio of the ros2 round's median latency to the
native one's, per pair of rounds (median, min, max), with each round's p50 / p90. Every ROS
process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` of
the round's own (random, 1-100). Then, in this process, the cost of each conversion on the
ROS hops (CDR decode of the image, encode of the Twist, rclpy's deserialisation of it).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

ROBOT = "bench"
NS = "/" + ROBOT  # the ROS namespace of both sides
#: the base's acceleration limits raised to their bounds: a command passes bit for bit
BASE_PARAMS = ["limits.a_max=20", "limits.alpha_max=20"]
TOL = 1e-9  # two commands are the same within this, m/s or rad/s


# ----------------------------------------------------------------------- the child roles
def _go_event() -> threading.Event:
    """Set when the benchmark writes ``go`` on our stdin."""
    go = threading.Event()

    def read() -> None:
        for line in sys.stdin:
            if line.strip() == "go":
                go.set()
                return

    threading.Thread(target=read, daemon=True, name="go").start()
    return go


def _pace(t0: float, k: int, period: float) -> None:
    dt = t0 + k * period - time.monotonic()
    if dt > 0:
        time.sleep(dt)


def role_native_camera(argv: list[str]) -> int:
    """episervo's camera node around a driver that hands over the frames of a .npy file at
    ``--frame-rate`` once ``go`` comes, and writes (k, stamp, t_pub) of each to a JSON file."""
    from episervo.camera import load_calibration
    from episervo.drivers.camera import CameraDriver, CameraNode
    from episervo.runtime import node_parser, run_node

    class FramesCamera(CameraDriver):
        paced = True

        def __init__(self, args):
            self.calibration = load_calibration(args.calibration)
            self.frames = np.load(args.frames)
            self.period, self.times_file = 1.0 / args.frame_rate, args.times
            self.go, self.t0, self.k = _go_event(), None, 0
            self.times: list[tuple[int, float, float]] = []

        def grab(self):
            if not self.go.wait(0.2):
                return None
            if self.t0 is None:
                self.t0 = time.monotonic()
            k = self.k
            if k >= len(self.frames):
                if self.times_file:
                    Path(self.times_file).write_text(json.dumps(self.times))
                    self.times_file = None
                    print("done", flush=True)
                time.sleep(0.2)
                return None
            _pace(self.t0, k, self.period)
            t, stamp = time.monotonic(), time.time()
            self.times.append((k, stamp, t))
            self.last_stamp, self.k = stamp, k + 1
            return self.frames[k]

    p = node_parser("episervo-camera", "bench: the frames as episervo's camera")
    p.add_argument("--calibration", required=True)
    p.add_argument("--frames", required=True)
    p.add_argument("--times", required=True)
    p.add_argument("--frame-rate", type=float, default=29.7)
    return run_node(lambda a, opt, stop: CameraNode(FramesCamera(a), opt, stop=stop), p, argv)


def role_native_base(argv: list[str]) -> int:
    """episervo's base node around a driver that records (t, vx, vy, omega) of each
    ``apply()`` and saves them (.npy) when it closes."""
    from episervo.drivers import SafetyConfig
    from episervo.drivers.base import BaseDriver, BaseNode
    from episervo.runtime import node_parser, run_node

    class RecordingBase(BaseDriver):
        def __init__(self, path: str):
            self.path, self.rec = path, []

        def apply(self, twist, dt):
            self.rec.append((time.monotonic(), twist.vx, twist.vy, twist.omega))

        def close(self):
            np.save(self.path, np.array(self.rec, dtype=float).reshape(-1, 4))

    def make(a, opt, stop):
        return BaseNode(
            RecordingBase(a.applied),
            opt,
            rate_hz=a.rate,
            safety=SafetyConfig(timeout_s=0.5),
            latch_path="none",
            params=a.param,
            stop=stop,
        )

    p = node_parser("episervo-base", "bench: episervo's base node, recording what it applies")
    p.add_argument("--applied", required=True)
    p.add_argument("--rate", type=float, default=30.0)
    return run_node(make, p, argv)


def _rclpy_node(name: str):
    """An rclpy node in NS, and a stop event set by SIGINT/SIGTERM."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return rclpy, rclpy.create_node(name, namespace=NS), stop


def _wait_until(cond, timeout: float, stop: threading.Event) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end or stop.is_set():
            return False
        time.sleep(0.05)
    return True


def role_ros_camera(argv: list[str]) -> int:
    """A ROS 2 camera as a user would write it: sensor_msgs/Image mono8 on camera/image
    (sensor-data QoS); the frames of a .npy file at ``--frame-rate`` once ``go`` comes."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", required=True)
    ap.add_argument("--times", required=True)
    ap.add_argument("--frame-rate", type=float, default=29.7)
    a = ap.parse_args(argv)
    frames = np.load(a.frames)
    rclpy, node, stop = _rclpy_node("bench_camera")
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    pub = node.create_publisher(Image, "camera/image", qos_profile_sensor_data)
    go = _go_event()
    if _wait_until(lambda: pub.get_subscription_count() >= 1, 30.0, stop):
        print("ready", flush=True)
    h, w = frames.shape[1:]
    times = []
    if _wait_until(go.is_set, 60.0, stop):
        t0, period = time.monotonic(), 1.0 / a.frame_rate
        for k in range(len(frames)):
            _pace(t0, k, period)
            if stop.is_set():
                break
            t, ns = time.monotonic(), time.time_ns()
            m = Image(height=h, width=w, encoding="mono8", is_bigendian=0, step=w)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
            m.header.frame_id = "camera"
            m.data = frames[k].tobytes()
            pub.publish(m)
            times.append((k, ns / 1e9, t))
        Path(a.times).write_text(json.dumps(times))
        print("done", flush=True)
    stop.wait(60.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def role_ros_base(argv: list[str]) -> int:
    """A ROS 2 base as a user would write it: cmd_vel (geometry_msgs/Twist, reliable, depth
    10) in, odom (nav_msgs/Odometry, 30 Hz, its own thread) out; records (t, vx, vy, wz) of
    each cmd_vel callback and saves them (.npy) when stopped."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--applied", required=True)
    a = ap.parse_args(argv)
    rclpy, node, stop = _rclpy_node("bench_base")
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor

    rec: list[tuple[float, float, float, float]] = []

    def on_cmd_vel(m) -> None:
        rec.append((time.monotonic(), m.linear.x, m.linear.y, m.angular.z))

    node.create_subscription(Twist, "cmd_vel", on_cmd_vel, 10)
    pub = node.create_publisher(Odometry, "odom", 10)

    def odometry() -> None:
        nxt = time.monotonic()
        while not stop.is_set():
            o = Odometry()
            o.header.stamp = node.get_clock().now().to_msg()
            o.header.frame_id, o.child_frame_id, o.pose.pose.orientation.w = (
                "odom",
                "base_link",
                1.0,
            )
            pub.publish(o)
            nxt += 1 / 30
            stop.wait(max(0.0, nxt - time.monotonic()))

    threading.Thread(target=odometry, daemon=True).start()
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    said = False
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.1)
        if not said and node.count_publishers(NS + "/cmd_vel") >= 1:
            print("ready", flush=True)
            said = True
    np.save(a.applied, np.array(rec, dtype=float).reshape(-1, 4))
    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


ROLES = {
    "_native-camera": role_native_camera,
    "_native-base": role_native_base,
    "_ros-camera": role_ros_camera,
    "_ros-base": role_ros_base,
}


# ----------------------------------------------------------------------- the harness
class Child:
    """A process of a round, its output in ``logdir/name.log``; ``piped``: its stdout is
    read line by line (``ready``, ``done``) and its stdin takes ``go``."""

    def __init__(self, name: str, cmd: list[str], env: dict, logdir: Path, piped: bool = False):
        self.name, self.lines, self.cond = name, [], threading.Condition()
        self.log = open(logdir / f"{name}.log", "w")
        pipe = subprocess.PIPE
        self.p = subprocess.Popen(
            cmd,
            env=env,
            stdin=pipe if piped else subprocess.DEVNULL,
            stdout=pipe if piped else self.log,
            stderr=self.log,
            text=True,
        )
        if piped:
            threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.p.stdout:
            self.log.write(line)
            self.log.flush()
            with self.cond:
                self.lines.append(line.strip())
                self.cond.notify_all()

    def wait_line(self, word: str, timeout: float) -> bool:
        with self.cond:
            return (
                self.cond.wait_for(lambda: word in self.lines or self.p.poll() is not None, timeout)
                and word in self.lines
            )

    def cpu_s(self) -> float:
        """CPU seconds (user + system) the process has used so far (0 once it is gone)."""
        try:
            f = Path(f"/proc/{self.p.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return 0.0
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")

    def send(self, line: str) -> None:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)

    def reap(self, timeout: float = 8.0) -> None:
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait(5)
        self.log.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, procs: list[Child], timeout: float = 15.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        check_running(procs)
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"the router never listened on port {port}")


def check_running(procs: list[Child]) -> None:
    for c in procs:
        if c.p.poll() is not None:
            raise RuntimeError(f"{c.name} exited with {c.p.returncode} (see {c.log.name})")


def wait_ready(ep: str, procs: list[Child], timeout: float = 60.0) -> dict:
    """Until the four nodes are alive, the tracker and the controller have the calibration
    and the base has no fault (the ROS base: the robot's odometry came); their status."""
    from episervo.runtime import ZenohOptions
    from episervo_services.tools import status

    end, st = time.monotonic() + timeout, {}
    nodes = ("camera", "base", "tracker", "controller")
    while time.monotonic() < end:
        check_running(procs)
        st = status(ZenohOptions(connect=(ep,), robot=ROBOT), expect=nodes)
        if (
            "has_desired" in st.get("tracker", {})
            and "phase" in st.get("controller", {})
            and "fault" in st.get("base", {})
            and st["base"]["fault"] is None
        ):
            return st
        time.sleep(0.2)
    raise RuntimeError(f"the pipeline was never ready: {json.dumps(st, default=str)[:800]}")


def start_round(path: str, files: dict, tmp: Path, ep: str, env: dict) -> list[Child]:
    """The processes of one round of ``path`` (native or ros2), the router first."""
    py, me = sys.executable, str(Path(__file__).resolve())
    common = ["--connect", ep, "--robot", ROBOT, "--log-level", "warning"]
    params = [x for p in BASE_PARAMS for x in ("--param", p)]
    ros = ["--transport", "dds", "--ros-namespace", ROBOT]
    rate = ["--frame-rate", str(files["frame_rate"])]
    frames = ["--frames", str(files["frames"]), "--times", str(files["times"])]
    spec: list[tuple[str, list[str], bool]] = [
        ("tracker", ["-m", "episervo_services.tracker", "--desired", str(files["desired"])], False),
        ("controller", ["-m", "episervo_services.controller"], False),
    ]
    base_rate = ["--rate", str(files["base_rate"])]
    if path == "native":
        spec += [
            (
                "camera",
                [me, "_native-camera", "--calibration", str(files["calib"]), *frames, *rate],
                True,
            ),
            (
                "base",
                [me, "_native-base", "--applied", str(files["applied"]), *base_rate, *params],
                False,
            ),
        ]
    else:
        spec += [
            ("ros_camera", [me, "_ros-camera", *frames, *rate], True),
            ("ros_base", [me, "_ros-base", "--applied", str(files["applied"])], True),
            (
                "camera",
                [
                    "-m",
                    "episervo_services.ros2_camera",
                    *ros,
                    "--image-topic",
                    "camera/image",
                    "--calibration",
                    str(files["calib"]),
                ],
                False,
            ),
            (
                "base",
                [
                    "-m",
                    "episervo_services.ros2_base",
                    *ros,
                    "--cmd-vel-topic",
                    "cmd_vel",
                    "--cmd-vel-type",
                    "twist",
                    "--odom-topic",
                    "odom",
                    "--latch",
                    "none",
                    *base_rate,
                    *params,
                ],
                False,
            ),
        ]
    port = int(ep.rsplit(":", 1)[1])
    procs = [
        Child(
            "router",
            [py, "-m", "episervo_services.router", "--listen", ep, "--log-level", "warning"],
            env,
            tmp,
        )
    ]
    try:
        wait_port(port, procs)
        for name, args, piped in spec:
            tail = common if name in ("tracker", "controller", "camera", "base") else []
            procs.append(Child(name, [py, *args, *tail], env, tmp, piped))
    except BaseException:
        stop_all(procs)
        raise
    return procs


def stop_all(procs: list[Child]) -> None:
    for c in reversed(procs):  # the router last
        c.stop()
        if c.name != "router":
            c.reap()
    procs[0].reap()


def observe(ep: str):
    """A Zenoh session of this process that keeps every Twist, Matches and ControllerState
    payload (decoded after the round, as bench_pipeline_latency does)."""
    import zenoh

    from episervo.runtime import Keys, ZenohOptions, zenoh_config

    sess = zenoh.open(zenoh_config(ZenohOptions(connect=(ep,))))
    keys, raw = Keys(ROBOT), {"cmd": [], "matches": [], "state": []}
    subs = [
        sess.declare_subscriber(
            key, lambda s, into=raw[name]: into.append((time.monotonic(), s.payload.to_bytes()))
        )
        for name, key in (("cmd", keys.cmd_vel), ("matches", keys.matches), ("state", keys.state))
    ]
    return sess, subs, raw


def run_round(path: str, files: dict, tmp: Path, domain: int) -> dict:
    """One round of ``path``: start, wait until ready, ``go``, the frames, one more second,
    stop; then the latencies of its frames (:func:`latencies`)."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
    )
    for f in (files["times"], files["applied"]):
        Path(f).unlink(missing_ok=True)
    procs = start_round(path, files, tmp, ep, env)
    sess = None
    try:
        sess, subs, raw = observe(ep)
        wait_ready(ep, procs)
        by = {c.name: c for c in procs}
        if path == "ros2":
            for name in ("ros_camera", "ros_base"):
                if not by[name].wait_line("ready", 30.0):
                    raise RuntimeError(f"{name}: its ROS 2 peer never matched (see {tmp})")
        source = by["camera" if path == "native" else "ros_camera"]
        cpu0 = {c.name: c.cpu_s() for c in procs}
        source.send("go")
        n = files["n"]
        if not source.wait_line("done", n / files["frame_rate"] + 30.0):
            raise RuntimeError(f"{source.name} never finished its frames (see {tmp})")
        time.sleep(1.0)  # the last frames' commands
        cpu = {c.name: (c.cpu_s() - cpu0[c.name]) * 1e3 / n for c in procs}
        from episervo.runtime import ZenohOptions
        from episervo_services.tools import status

        st = status(ZenohOptions(connect=(ep,), robot=ROBOT), expect=("tracker", "camera"))
        for s in subs:
            s.undeclare()
    finally:
        if sess is not None:
            sess.close()
        stop_all(procs)
    out = latencies(files, raw, files["warmup"])
    out["tracker_counters"] = st.get("tracker", {}).get("counters", {})
    # each process's CPU from go to a second after the last frame, per frame sent, ms
    out["cpu_ms_per_frame"] = cpu | {"total": sum(cpu.values())}
    cam = st.get("camera", {})
    out["camera"] = {k: cam.get(k) for k in ("frames", "replaced", "refused") if k in cam}
    return out


def _close(a, b) -> bool:
    return bool(np.all(np.abs(np.asarray(a) - np.asarray(b)) <= TOL))


def latencies(files: dict, raw: dict, warmup: int) -> dict:
    """Per frame: its command's value from the Twist with its stamp, then the first time that
    value reached the motors side after the frame's publication (module docstring)."""
    from episervo.messages import ControllerStateMsg, MatchesMsg, TwistMsg

    times = json.loads(Path(files["times"]).read_text())
    applied = np.load(files["applied"])
    stamps = np.array([s for _, s, _ in times])
    t_pub = {k: t for k, _, t in times}
    cmd: dict[int, tuple[tuple[float, float, float], int, float]] = {}
    for t, b in raw["cmd"]:
        m = TwistMsg.decode(b)
        if m.seq < 0 or not len(stamps):
            continue
        i = int(np.argmin(np.abs(stamps - m.stamp)))
        if abs(stamps[i] - m.stamp) < 1e-6:
            cmd[times[i][0]] = ((m.vx, m.vy, m.omega), m.seq, t)
    compute: dict[int, float] = {}
    t_matches: dict[int, float] = {}  # seq -> when this process got the frame's Matches
    for key, cls in (("matches", MatchesMsg), ("state", ControllerStateMsg)):
        for t, b in raw[key]:
            m = cls.decode(b)
            if key == "matches":
                t_matches[m.seq] = t
            if m.compute_ms is not None:
                compute[m.seq] = compute.get(m.seq, 0.0) + m.compute_ms
    t_app, v_app = applied[:, 0], applied[:, 1:]
    lat, comp, ambiguous, unmatched = {}, {}, 0, 0
    legs: dict[str, list[float]] = {"to_matches": [], "matches_to_twist": [], "twist_to_motors": []}
    for k in sorted(cmd):
        if k < warmup:
            continue
        v, seq, t_twist = cmd[k]
        near = [cmd[j][0] for j in range(k - 10, k + 11) if j != k and j in cmd]
        if _close(v, (0.0, 0.0, 0.0)) or any(_close(v, u) for u in near):
            ambiguous += 1
            continue
        i0, i1 = np.searchsorted(t_app, [t_pub[k], t_pub[k] + 1.0])
        hit = [i for i in range(i0, i1) if _close(v_app[i], v)]
        if not hit:
            unmatched += 1
            continue
        lat[k] = (t_app[hit[0]] - t_pub[k]) * 1e3
        if seq in t_matches:
            legs["to_matches"].append((t_matches[seq] - t_pub[k]) * 1e3)
            legs["matches_to_twist"].append((t_twist - t_matches[seq]) * 1e3)
            legs["twist_to_motors"].append((t_app[hit[0]] - t_twist) * 1e3)
        if seq in compute:
            comp[k] = compute[seq]
    ms = np.array(list(lat.values()))
    both = [k for k in lat if k in comp]
    rest = np.array([lat[k] - comp[k] for k in both])
    return {
        "sent": len(times),
        "measured_after_warmup": len(times) - warmup,
        "answered": sum(1 for k in cmd if k >= warmup),
        "ambiguous": ambiguous,
        "unmatched": unmatched,
        "n": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)) if ms.size else float("nan"),
        "p90_ms": float(np.percentile(ms, 90)) if ms.size else float("nan"),
        "compute_p50_ms": float(np.median([comp[k] for k in both])) if both else float("nan"),
        "rest_p50_ms": float(np.median(rest)) if both else float("nan"),
        # as this process saw them on Zenoh: publication -> Matches (camera hop, tracker),
        # Matches -> Twist (controller), Twist -> motors (the base's wait for its period, its
        # hop to the motors), p50 ms
        "legs_p50_ms": {k: float(np.median(v)) if v else float("nan") for k, v in legs.items()},
    }


# ----------------------------------------------------------------------- frames, costs
def paper_frames(n: int, tmp: Path) -> dict:
    """The first ``n`` frames of the paper scenario's ideal run (its path at 30 Hz), the
    desired image and the calibration, as files for the rounds' processes."""
    import cv2

    from episervo.camera import save_calibration
    from episervo_sim.render import CatadioptricRenderer, build_scene
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario
    from episervo_sim.world import hall_scene

    sc = load_scenario("paper")
    cam = sc.camera.build()
    rend = CatadioptricRenderer(cam, build_scene(hall_scene(sc.world)), sc.camera.height)
    run = run_scenario(sc.with_run(max_time_s=n / 30.0 + 1))
    poses = [(r[1], r[2], r[3]) for r in run.rows][:n]
    frames = np.stack([rend.render(p) for p in poses])
    files = {
        "frames": tmp / "frames.npy",
        "desired": tmp / "desired.png",
        "calib": tmp / "camera.toml",
    }
    np.save(files["frames"], frames)
    cv2.imwrite(str(files["desired"]), rend.render(sc.goal))
    save_calibration(cam, files["calib"])
    return files | {"n": len(frames), "sample": frames[len(frames) // 2]}


def _median_us(fn, repeat: int = 200) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6)


def conversion_costs(img: np.ndarray) -> dict:
    """In this process, median us of each conversion on each path's hops (one 640 x 640
    mono frame; one command)."""
    from episervo.messages import ImageMsg, TwistMsg
    from episervo.ros2 import cdr

    out = {
        "native: ImageMsg.from_array + encode (camera node)": _median_us(
            lambda: ImageMsg.from_array(img, 1.0, 1).encode()
        ),
    }
    data = cdr.encode(cdr.IMAGE, cdr.image(img, time.time()))
    out["ros2: CDR decode + read_image (ros2_camera)"] = _median_us(
        lambda: cdr.read_image(cdr.decode(cdr.IMAGE, data))
    )
    out["ros2: CDR encode of the Twist (ros2_base apply)"] = _median_us(
        lambda: cdr.encode(cdr.TWIST, cdr.twist(0.1, 0.2, 0.3))
    )
    tw = TwistMsg(1.0, 1, 0.1, 0.2, 0.3).encode()
    out["native: TwistMsg decode (base node)"] = _median_us(lambda: TwistMsg.decode(tw))
    try:
        from geometry_msgs.msg import Twist
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import Image

        twb = cdr.encode(cdr.TWIST, cdr.twist(0.1, 0.2, 0.3))
        out["ros2: rclpy deserialise of the Twist (robot callback)"] = _median_us(
            lambda: deserialize_message(twb, Twist)
        )
        h, w = img.shape

        def build():
            m = Image(height=h, width=w, encoding="mono8", is_bigendian=0, step=w)
            m.data = img.tobytes()
            return m

        out["ros2: Image build (publisher, before publish)"] = _median_us(build, 50)
    except ImportError:
        pass
    return out


# ----------------------------------------------------------------------- the run
def summarise(rounds: list[dict]) -> dict:
    """The ratio ros2 / native of the p50 (and p90) per pair of rounds: median, min, max."""
    pairs = {}
    for r in rounds:
        pairs.setdefault(r["pair"], {})[r["path"]] = r
    out = {}
    for q in ("p50_ms", "p90_ms"):
        ratios = [p["ros2"][q] / p["native"][q] for p in pairs.values() if len(p) == 2]
        out[f"ratio_{q[:3]}"] = {
            "median": float(np.median(ratios)),
            "min": float(min(ratios)),
            "max": float(max(ratios)),
            "pairs": len(ratios),
        }
    for path in ("native", "ros2"):
        mine = [r for r in rounds if r["path"] == path]
        out[path] = {
            q: float(np.median([r[q] for r in mine]))
            for q in ("p50_ms", "p90_ms", "compute_p50_ms", "rest_p50_ms")
        }
    out["added_p50_ms"] = out["ros2"]["p50_ms"] - out["native"]["p50_ms"]
    out["target_ratio"] = 1.30
    return out


def verdict(r50: dict) -> str:
    if r50["max"] <= 1.30:
        return "met in every pair"
    return "EXCEEDED" if r50["median"] > 1.30 else "met by the median, not by every pair"


def print_round(r: dict) -> None:
    print(
        f"round {r['pair']} {r['path']:6s}: image -> motors p50 {r['p50_ms']:.2f} ms, p90 "
        f"{r['p90_ms']:.2f} ms over {r['n']} frames ({r['answered']} of "
        f"{r['measured_after_warmup']} answered, {r['ambiguous']} ambiguous, "
        f"{r['unmatched']} unmatched); tracker + controller compute p50 "
        f"{r['compute_p50_ms']:.2f} ms, the rest {r['rest_p50_ms']:.2f} ms; load "
        f"{r['load_1min'][0]:.1f}-{r['load_1min'][1]:.1f}; CPU/frame "
        f"{r['cpu_ms_per_frame']['total']:.1f} ms; legs "
        + ", ".join(f"{k} {v:.2f}" for k, v in r["legs_p50_ms"].items())
        + f"{'; ros2_camera ' + json.dumps(r['camera']) if r['path'] == 'ros2' else ''}",
        flush=True,
    )


def run_rounds(n: int, files: dict, tmp: Path) -> list[dict]:
    """``n`` pairs of rounds, native and ros2 in turn (ABBA), each in ``tmp/roundI-PATH``."""
    domains = random.SystemRandom().sample(range(1, 101), 2 * n)
    rounds: list[dict] = []
    for i in range(n):
        order = ("native", "ros2") if i % 2 == 0 else ("ros2", "native")
        for path in order:
            logdir = tmp / f"round{i + 1}-{path}"
            logdir.mkdir()
            load0 = os.getloadavg()[0]
            r = run_round(path, files, logdir, domains[len(rounds)])
            r |= {"pair": i + 1, "path": path, "ros_domain_id": domains[len(rounds)]}
            r["load_1min"] = [load0, os.getloadavg()[0]]  # the machine's, before and after
            rounds.append(r)
            print_round(r)
    return rounds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per round")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of each path")
    ap.add_argument("--warmup", type=int, default=30, help="first frames of a round left out")
    ap.add_argument("--frame-rate", type=float, default=29.7, help="Hz")
    ap.add_argument("--base-rate", type=float, default=30.0, help="both base nodes' rate, Hz")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args()
    if args.frames < args.warmup + 30 or args.rounds < 1:
        ap.error("need --frames >= --warmup + 30 and --rounds >= 1")
    from _results import write_results

    t_start = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="episervo-bench-ros2-"))
    files = paper_frames(args.frames, tmp)
    sample = files.pop("sample")
    files |= {
        "times": tmp / "times.json",
        "applied": tmp / "applied.npy",
        "frame_rate": args.frame_rate,
        "base_rate": args.base_rate,
        "warmup": args.warmup,
    }
    print(f"{files['n']} frames of the paper run rendered ({tmp}); rounds:", flush=True)
    try:
        rounds = run_rounds(args.rounds, files, tmp)
    finally:
        files["frames"].unlink(missing_ok=True)  # 120 MB; the rounds' logs stay
    s = summarise(rounds)
    costs = conversion_costs(sample)
    n, ro, r50, r90 = s["native"], s["ros2"], s["ratio_p50"], s["ratio_p90"]
    print(
        f"median of the rounds: native p50 {n['p50_ms']:.2f} / p90 {n['p90_ms']:.2f} ms, "
        f"ros2 p50 {ro['p50_ms']:.2f} / p90 {ro['p90_ms']:.2f} ms (+{s['added_p50_ms']:.2f} ms)"
    )
    print(
        f"ros2 / native, p50: {r50['median']:.3f} (pairs {r50['min']:.3f}-{r50['max']:.3f}); "
        f"p90: {r90['median']:.3f} ({r90['min']:.3f}-{r90['max']:.3f}); target <= 1.30: "
        f"{verdict(r50)}"
    )
    for what, us in costs.items():
        print(f"  {what}: {us:.1f} us")
    wall = time.monotonic() - t_start
    print(f"wall time {wall:.0f} s")
    doc = {
        "frames": files["n"],
        "warmup": args.warmup,
        "frame_rate_hz": args.frame_rate,
        "base_rate_hz": args.base_rate,
        "base_params": BASE_PARAMS,
        "rounds": rounds,
        "summary": s,
        "conversion_costs_us": costs,
        "wall_time_s": wall,
    }
    write_results(args.out, "ros2_latency.json", "ros2_latency", {"results": doc})


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] in ROLES:
        sys.exit(ROLES[sys.argv[1]](sys.argv[2:]))
    main()
