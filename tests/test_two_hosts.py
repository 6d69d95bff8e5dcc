"""Robot and station on two hosts: two network namespaces joined by a veth pair
(deploy/two-hosts/netns.sh), a router on each, linked over the pair, in the secure
two-host layout of `episervo deploy init --two-hosts` (mutual TLS, access control, every
node a client with its role's certificate)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NETNS = ROOT / "deploy" / "two-hosts" / "netns.sh"


def _why_not() -> str | None:
    if sys.platform != "linux":
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to make network namespaces (CI runs as root)"
    if shutil.which("ip") is None:
        return "needs iproute2 (`ip`)"
    return None


pytestmark = [
    pytest.mark.multiprocess,
    pytest.mark.skipif(_why_not() is not None, reason=str(_why_not())),
]


@pytest.fixture
def hosts():
    """Two namespaces, PREFIX-robot (10.77.0.1) and PREFIX-station (10.77.0.2); removed
    afterwards whatever happened."""
    prefix = f"ep{os.getpid() % 100000}"
    subprocess.run(["sh", str(NETNS), "down", prefix], check=False)
    up = subprocess.run(["sh", str(NETNS), "up", prefix], capture_output=True, text=True)
    if up.returncode != 0:
        subprocess.run(["sh", str(NETNS), "down", prefix], check=False)
        pytest.skip(f"cannot make network namespaces here: {up.stderr.strip()}")
    try:
        yield prefix
    finally:
        subprocess.run(["sh", str(NETNS), "down", prefix], check=False)


def on_host(host: str, *argv: str, **kw) -> subprocess.Popen:
    """``python ARGV`` on a host (in its namespace), output captured unless ``kw`` says."""
    kw = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True, **kw}
    return subprocess.Popen(
        ["ip", "netns", "exec", host, sys.executable, *argv],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        **kw,
    )


def launch_on(host: str, file: Path, out: Path, *extra: str) -> subprocess.Popen:
    """`episervo launch FILE` on a host (``extra``: more of its arguments)."""
    return on_host(
        host, "-m", "episervo.cli", "launch", str(file), "--out", str(out), "--quiet", *extra
    )


@pytest.mark.slow
def test_the_secure_paper_run_across_two_hosts_converges(tmp_path, hosts):
    """`episervo deploy init --two-hosts --host 10.77.0.1 --sim`: the robot host runs its
    router, the base and the camera; the station its router (linked to the robot's over the
    veth pair by mutual TLS, access control on both), the tracker, the controller and the
    judge, every node a TLS client with its role's certificate. Lockstep, every image
    crosses the link: the run converges within 1 cm and 0.1 deg, and the robot's launch
    ends by itself with the controller's verdict. The station's recorder (recorder role)
    records the robot's images across the link: recorded + missed (counted from the gaps in
    seq) is what the camera published. (From the tests' nearer start: what crosses the link
    is the same, for half the frames.)"""
    from conftest import near_start

    dep = deployment(tmp_path)
    near = dep.root / "robot-near.toml"  # beside the deployment's files, as it names them
    near.write_text(near_start((dep.root / "robot.toml").read_text()))
    robot = launch_on(f"{hosts}-robot", near, tmp_path / "robot")
    try:
        rec = tmp_path / "station" / "run.mcap"
        station = launch_on(
            f"{hosts}-station",
            dep.root / "station.toml",
            tmp_path / "station",
            "--record",
            str(rec),
        )
        try:
            out, _ = station.communicate(timeout=600)
        finally:
            if station.poll() is None:
                station.kill()
        assert station.returncode == 0, out[-3000:]
        m = json.loads((tmp_path / "station" / "metrics.json").read_text())
        assert m["converged"] and not m["false_done"], m["reason"]
        assert m["position_error_m"] <= 0.01 and abs(m["heading_error_deg"]) <= 0.1, m
        rout, _ = robot.communicate(timeout=120)  # it saw the verdict and stopped its nodes
        assert robot.returncode == 0, rout[-3000:]
        fc = m["final_counters"]
        robot_side = json.loads((tmp_path / "robot" / "base.counters.json").read_text())
        # every command the controller published on the station reached the robot's base
        assert robot_side["counters"]["received_Twist"] == fc["controller"]["published_Twist"]
        from episervo.recording import recording_info

        info = recording_info(rec)
        missed = json.loads((tmp_path / "station" / "recorder.counters.json").read_text())
        camera = json.loads((tmp_path / "robot" / "camera.counters.json").read_text())
        key = "episervo/sim/camera/image"
        got = info["channels"][key]["count"] + missed["missed"].get(key, 0)
        retries = robot_side["counters"].get("lockstep_retries", 0)
        published = camera["counters"]["published_Image"]
        assert published - retries <= got <= published, (info["channels"][key], missed, retries)
    finally:
        if robot.poll() is None:
            robot.kill()
            robot.wait(10)


PROBE = r"""
import json, sys, time, zenoh
from episervo.messages import OdometryMsg
config, out = sys.argv[1], sys.argv[2]
conf = zenoh.Config.from_file(config)  # the deployment's: TLS, the viewer's certificate
conf.insert_json5("connect/timeout_ms", "30000")  # the router may still be starting
conf.insert_json5(
    "connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}'
)
f = open(out, "w", buffering=1)
def on(s):
    m = OdometryMsg.decode(s.payload.to_bytes())
    f.write(json.dumps([time.time(), m.stamp, m.vx, m.vy, m.omega, m.timed_out]) + "\n")
with zenoh.open(conf) as z:
    sub = z.declare_subscriber("episervo/sim/base/odom", on)
    import threading
    done = threading.Thread(target=sys.stdin.read, daemon=True)  # until the test closes it
    done.start()
    done.join(600)
"""


def deployment(tmp_path: Path):
    """`episervo deploy init --two-hosts --host 10.77.0.1 --sim` into tmp_path/deploy."""
    from episervo.deploy import init_deployment

    return init_deployment(
        tmp_path / "deploy", "sim", sim=True, hosts=("10.77.0.1",), two_hosts=True
    )


def realtime(tmp_path: Path, name: str) -> Path:
    """The realtime variant of a secure two-host launch file (camera 30 Hz, base at its own
    rate), from a start 3.6 m from the goal (under a third of the paper's: a shorter run,
    still seconds of translation)."""
    scen = tmp_path / "near.toml"
    if not scen.exists():
        sc = (ROOT / "sim" / "scenarios" / "paper.toml").read_text()
        near = sc.replace("pose = [10.0, 7.0, 0.7853981633974483]", "pose = [3.0, 2.0, 0.4]")
        assert near != sc
        scen.write_text(near)
    dep = tmp_path / "deploy"
    if not dep.exists():
        deployment(tmp_path)
    text = (dep / name).read_text()
    text = text.replace('"paper"', json.dumps(str(scen)))
    text = text.replace('"--clock", "lockstep", "--rate", "30", ', '"--clock", "realtime", ')
    text = text.replace('"--clock", "lockstep"]', '"--clock", "realtime", "--rate", "30"]')
    text = text.replace(', "--dt", "0.03333333333333333"', "")
    assert "lockstep" not in text and "--dt" not in text, text
    p = tmp_path / name
    p.write_text(text)
    return p


class RealtimeRun:
    """The realtime two-host run: the robot's launch, a probe on the robot host that logs
    every odometry message it receives ((receive time, stamp, vx, vy, omega, timed_out) per
    line), then the station's launch. Everything is stopped on exit."""

    def __init__(self, tmp_path: Path, prefix: str):
        self.tmp, self.prefix = tmp_path, prefix
        self.log = tmp_path / "odom.jsonl"
        self.probe: subprocess.Popen | None = None
        self.procs: list[subprocess.Popen] = []

    def _launch(self, host: str, name: str) -> subprocess.Popen:
        p = launch_on(f"{self.prefix}-{host}", realtime(self.tmp, name), self.tmp / host)
        self.procs.append(p)
        return p

    def __enter__(self):
        from conftest import wait_for

        self.robot = self._launch("robot", "robot.toml")
        launch_json, pids = self.tmp / "robot" / "launch.json", self.tmp / "robot" / "pids.json"
        # the nodes start once the router listens: then the probe can join it
        assert wait_for(lambda: pids.exists() and "camera" in pids.read_text(), 60)
        assert launch_json.exists()
        # the probe runs until its stdin closes (or 600 s), on the robot host's loopback
        self.probe = on_host(
            f"{self.prefix}-robot",
            "-c",
            PROBE,
            str(self.tmp / "deploy" / "zenoh" / "launch.json5"),
            str(self.log),
            stdin=subprocess.PIPE,
            stdout=None,
            stderr=None,
        )
        self.procs.append(self.probe)
        self.station = self._launch("station", "station.toml")
        return self

    def rows(self) -> list:
        try:
            return [json.loads(x) for x in self.log.read_text().splitlines() if x.strip()]
        except (OSError, ValueError):
            return []

    def wait_translating(self) -> None:
        """Until the last 10 odometry messages all show a linear speed."""
        from conftest import wait_for

        def translating():
            r = self.rows()[-10:]
            return len(r) == 10 and all(abs(x[2]) + abs(x[3]) > 0.05 for x in r)

        assert wait_for(translating, 300), self.rows()[-5:]

    def converged(self) -> dict:
        """The station's launch ended with the run converged: its metrics."""
        out, _ = self.station.communicate(timeout=600)
        assert self.station.returncode == 0, out[-3000:]
        m = json.loads((self.tmp / "station" / "metrics.json").read_text())
        assert m["converged"] and not m["false_done"], m["reason"]
        return m

    def first_zero_after(self, t: float) -> float:
        """Seconds from ``t`` (epoch) to the first zero command the base put out, on the robot
        host's clock. The base stamps its odometry on its own (realtime) clock and the probe
        notes when each message arrives: with their offset at its smallest over the run (the
        quickest delivery), the zero's own stamp says when the base put it out, not how long
        a loaded host took to hand it to the probe."""
        rows = self.rows()
        zero = next((x for x in rows if x[0] > t and x[2] == x[3] == x[4] == 0.0), None)
        assert zero is not None, "the base never stopped"
        offset = min(x[0] - x[1] for x in rows)
        return zero[1] + offset - t

    def base_counters(self) -> dict:
        self.robot.communicate(timeout=120)  # it saw the verdict and stopped its nodes
        return json.loads((self.tmp / "robot" / "base.counters.json").read_text())

    def __exit__(self, *exc):
        if self.probe is not None and self.probe.stdin:
            self.probe.stdin.close()  # the probe's signal to end
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()


#: when the base must have put out zero: its deadman, one integration period (100 Hz), one
#: odometry period (30 Hz), and the quickest delivery of an odometry message on the host
ZERO_BOUND_S = 0.5 + 0.01 + 1.0 / 30 + 0.02


@pytest.mark.slow
def test_a_cut_link_stops_the_base_by_its_deadman_and_the_run_resumes(tmp_path, hosts):
    """Realtime. The link is cut for 2 s while the robot translates: the robot's base, which
    no longer hears the station's controller, outputs zero within its deadman time (0.5 s)
    plus one period (seen in its odometry on the robot host). The link restored, the run
    resumes and converges."""
    import threading
    import time

    with RealtimeRun(tmp_path, hosts) as run:
        run.wait_translating()
        t_asked = time.time()
        subprocess.run(["sh", str(NETNS), "cut", hosts], check=True)
        # the link is down by now, at the latest (a loaded host takes a while to run the
        # script): the base's deadman counts from its last command, which came before
        t_cut = time.time()
        threading.Event().wait(2.0)  # the link stays down for 2 s (the scenario, not a sync)
        subprocess.run(["sh", str(NETNS), "restore", hosts], check=True)
        run.converged()
        took = run.first_zero_after(t_cut)
        assert took <= ZERO_BOUND_S, (
            f"the base put out zero {took:.3f} s after the cut (asked for "
            f"{t_cut - t_asked:.3f} s before it was done)"
        )
        assert run.base_counters()["safety"]["timeouts"] >= 1
        (tmp_path / "cut.json").write_text(json.dumps({"time_to_zero_s": took}))
        print(f"time to zero after the cut: {took:.3f} s (bound {ZERO_BOUND_S:.3f} s)")


@pytest.mark.slow
@pytest.mark.parametrize("side", ["robot", "station"])
def test_a_router_restart_is_survived(tmp_path, hosts, side):
    """Realtime. One side's router is killed (SIGKILL) while the robot translates; its
    launch restarts it. Meanwhile the robot's base outputs zero by its deadman, and then
    the run resumes over the new router and converges."""
    import signal
    import time

    with RealtimeRun(tmp_path, hosts) as run:
        run.wait_translating()
        pids = json.loads((tmp_path / side / "pids.json").read_text())
        t_kill = time.time()
        os.kill(pids["router"], signal.SIGKILL)
        run.converged()
        if side == "station":  # the robot's own router lives on: its odometry shows the stop
            assert run.first_zero_after(t_kill) <= ZERO_BOUND_S
        # the robot's base heard nothing for its deadman time: it stopped by itself
        assert run.base_counters()["safety"]["timeouts"] >= 1
