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
