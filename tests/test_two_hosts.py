"""Robot and station on two hosts: two network namespaces joined by a veth pair
(deploy/two-hosts/netns.sh), a router on each, linked over the pair."""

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


pytestmark = pytest.mark.skipif(_why_not() is not None, reason=str(_why_not()))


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


def launch_on(host: str, file: str, out: Path, **kw) -> subprocess.Popen:
    """`episervo launch FILE` on a host (in its namespace)."""
    return subprocess.Popen(
        [
            "ip",
            "netns",
            "exec",
            host,
            sys.executable,
            "-m",
            "episervo.cli",
            "launch",
            str(ROOT / "deploy" / "two-hosts" / file),
            "--out",
            str(out),
            "--quiet",
        ],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


@pytest.mark.slow
def test_the_paper_run_across_two_hosts_converges(tmp_path, hosts):
    """The robot host runs its router, the base and the camera; the station its router
    (linked to the robot's over the veth pair), the tracker, the controller and the judge.
    Lockstep, every image crosses the link: the run converges within 1 cm and 0.1 deg, and
    the robot's launch ends by itself with the controller's verdict."""
    robot = launch_on(f"{hosts}-robot", "robot.toml", tmp_path / "robot")
    try:
        station = launch_on(f"{hosts}-station", "station.toml", tmp_path / "station")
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
    finally:
        if robot.poll() is None:
            robot.kill()
            robot.wait(10)


PROBE = r"""
import json, sys, time, zenoh
from episervo.messages import OdometryMsg
ep, out, stop = sys.argv[1], sys.argv[2], sys.argv[3]
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([ep]))
conf.insert_json5("scouting/multicast/enabled", "false")
f = open(out, "w", buffering=1)
def on(s):
    m = OdometryMsg.decode(s.payload.to_bytes())
    f.write(json.dumps([time.time(), m.stamp, m.vx, m.vy, m.omega, m.timed_out]) + "\n")
with zenoh.open(conf) as z:
    sub = z.declare_subscriber("episervo/sim/base/odom", on)
    end = time.monotonic() + 600
    import os
    while not os.path.exists(stop) and time.monotonic() < end:
        time.sleep(0.05)
"""


def realtime(tmp_path: Path, name: str) -> Path:
    """The realtime variant of a two-host launch file (camera 30 Hz, base at its own rate),
    from a start 6 m from the goal (half the paper's: a shorter run, still seconds of
    translation)."""
    scen = tmp_path / "near.toml"
    if not scen.exists():
        sc = (ROOT / "sim" / "scenarios" / "paper.toml").read_text()
        near = sc.replace("pose = [10.0, 7.0, 0.7853981633974483]", "pose = [5.0, 3.5, 0.5]")
        assert near != sc
        scen.write_text(near)
    text = (ROOT / "deploy" / "two-hosts" / name).read_text()
    text = text.replace('"paper"', json.dumps(str(scen)))
    text = text.replace('"--clock", "lockstep", "--rate", "30",', '"--clock", "realtime",')
    text = text.replace('"--clock", "lockstep"]', '"--clock", "realtime", "--rate", "30"]')
    text = text.replace(', "--dt", "0.03333333333333333"', "")
    assert "lockstep" not in text and "--dt" not in text, text
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.slow
def test_a_cut_link_stops_the_base_by_its_deadman_and_the_run_resumes(tmp_path, hosts):
    """Realtime. The link is cut for 2 s while the robot translates: the robot's base, which
    no longer hears the station's controller, outputs zero within its deadman time (0.5 s)
    plus one period (seen in its odometry on the robot host). The link restored, the run
    resumes and converges."""
    import threading
    import time

    from conftest import wait_for

    def start(host, name, out):
        return subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                host,
                sys.executable,
                "-m",
                "episervo.cli",
                "launch",
                str(realtime(tmp_path, name)),
                "--out",
                str(out),
                "--quiet",
            ],
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    robot = start(f"{hosts}-robot", "robot.toml", tmp_path / "robot")
    procs = [robot]
    stop_file, log = tmp_path / "stop-probe", tmp_path / "odom.jsonl"
    try:
        launch_json = tmp_path / "robot" / "launch.json"
        assert wait_for(launch_json.exists, 60)
        ep = json.loads(launch_json.read_text())["connect"]
        probe = subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                f"{hosts}-robot",
                sys.executable,
                "-c",
                PROBE,
                ep,
                str(log),
                str(stop_file),
            ],
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
        procs.append(probe)
        station = start(f"{hosts}-station", "station.toml", tmp_path / "station")
        procs.append(station)

        def rows():
            try:
                return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
            except (OSError, ValueError):
                return []

        def translating():  # the last 10 odometry messages all with a linear speed
            r = rows()[-10:]
            return len(r) == 10 and all(abs(x[2]) + abs(x[3]) > 0.05 for x in r)

        assert wait_for(translating, 300), rows()[-5:]
        t_cut = time.time()
        subprocess.run(["sh", str(NETNS), "cut", hosts], check=True)
        threading.Event().wait(2.0)  # the link stays down for 2 s (the scenario, not a sync)
        subprocess.run(["sh", str(NETNS), "restore", hosts], check=True)
        out, _ = station.communicate(timeout=600)
        assert station.returncode == 0, out[-3000:]
        m = json.loads((tmp_path / "station" / "metrics.json").read_text())
        assert m["converged"] and not m["false_done"], m["reason"]
        zero = next((x for x in rows() if x[0] > t_cut and x[2] == x[3] == x[4] == 0.0), None)
        assert zero is not None, "the base never stopped"
        # when the first zero was seen on the robot host (the base's own stamps are its
        # simulated clock): at most the deadman, one integration period (100 Hz) and one
        # odometry period (30 Hz) after the last command, which came before the cut
        took = zero[0] - t_cut
        bound = 0.5 + 0.01 + 1.0 / 30 + 0.02  # + delivery on the host
        assert took <= bound, f"the base reported zero {took:.3f} s after the cut"
        (tmp_path / "cut.json").write_text(json.dumps({"time_to_zero_s": took}))
        print(f"time to zero after the cut: {took:.3f} s (bound {bound:.3f} s)")
    finally:
        stop_file.write_text("")
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()


@pytest.mark.slow
@pytest.mark.parametrize("side", ["robot", "station"])
def test_a_router_restart_is_survived(tmp_path, hosts, side):
    """Realtime. One side's router is killed (SIGKILL) while the robot translates; its
    launch restarts it. Meanwhile the robot's base outputs zero by its deadman, and then
    the run resumes over the new router and converges."""
    import signal
    import time

    from conftest import wait_for

    def start(host, name, out):
        return subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                host,
                sys.executable,
                "-m",
                "episervo.cli",
                "launch",
                str(realtime(tmp_path, name)),
                "--out",
                str(out),
                "--quiet",
            ],
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    robot = start(f"{hosts}-robot", "robot.toml", tmp_path / "robot")
    procs = [robot]
    stop_file, log = tmp_path / "stop-probe", tmp_path / "odom.jsonl"
    try:
        launch_json = tmp_path / "robot" / "launch.json"
        assert wait_for(launch_json.exists, 60)
        ep = json.loads(launch_json.read_text())["connect"]
        probe = subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                f"{hosts}-robot",
                sys.executable,
                "-c",
                PROBE,
                ep,
                str(log),
                str(stop_file),
            ],
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
        )
        procs.append(probe)
        station = start(f"{hosts}-station", "station.toml", tmp_path / "station")
        procs.append(station)

        def rows():
            try:
                return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
            except (OSError, ValueError):
                return []

        def translating():
            r = rows()[-10:]
            return len(r) == 10 and all(abs(x[2]) + abs(x[3]) > 0.05 for x in r)

        assert wait_for(translating, 300), rows()[-5:]
        pids = json.loads((tmp_path / side / "pids.json").read_text())
        t_kill = time.time()
        os.kill(pids["router"], signal.SIGKILL)
        out, _ = station.communicate(timeout=600)
        assert station.returncode == 0, out[-3000:]
        m = json.loads((tmp_path / "station" / "metrics.json").read_text())
        assert m["converged"] and not m["false_done"], m["reason"]
        if side == "station":  # the robot's own router lives on: its odometry shows the stop
            zero = next((x for x in rows() if x[0] > t_kill and x[2] == x[3] == x[4] == 0.0), None)
            assert zero is not None and zero[0] - t_kill <= 0.5 + 0.01 + 1.0 / 30 + 0.02
    finally:
        stop_file.write_text("")
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
