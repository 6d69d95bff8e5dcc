"""episervo topics, echo and hz: the rate arithmetic, and each tool over a loopback router."""

import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from conftest import client, free_endpoint, odometry, router
from episervo.messages import ImageMsg, MatchesMsg, OdometryMsg
from episervo.runtime import ZenohOptions
from episervo_services.live import KeyRate, echo, full_key, hz, readable, topics


def test_rate_of_receive_times():
    r = KeyRate(window=5)
    assert r.stats()["rate_hz"] is None
    for i in range(8):
        r.add(10.0 + 0.1 * i, 100)
    st = r.stats()
    assert st["count"] == 8 and st["bytes"] == 800 and st["window"] == 5  # the last five
    assert st["rate_hz"] == pytest.approx(10.0)
    assert st["interval_ms"]["mean"] == pytest.approx(100.0)
    assert st["interval_ms"]["std"] == pytest.approx(0.0, abs=1e-9)


def test_keys_and_readable_fields():
    assert full_key("r1", "base/odom") == "episervo/r1/base/odom"
    assert full_key("r1", "/episervo/r2/base/odom") == "episervo/r2/base/odom"
    with pytest.raises(ValueError):
        full_key("r1", " / ")
    img = readable(ImageMsg.from_array(np.zeros((4, 6), np.uint8), 1.0, 3))
    assert img["schema"] == "episervo.Image v1" and img["data"] == "<24 bytes>"
    m = MatchesMsg(
        stamp=1.0,
        seq=2,
        status="OK",
        reason="",
        ids=np.arange(5),
        desired_px=np.ones((5, 2)),
        current_px=np.ones((5, 2)),
        quality=np.ones(5, np.float32),
    )
    assert readable(m)["desired_px"].startswith("array (5, 2) float64")


class Odometry:
    """Publishes odometry of robot ``robot`` every ``period`` s on a thread (at most 3000)."""

    def __init__(self, endpoint: str, robot: str, period: float = 0.01):
        self.stop = threading.Event()
        self.sent = 0
        self.node = client(endpoint, robot=robot, name="test-odom")
        self.period = period

    def _run(self, pub):
        for i in range(3000):
            if self.stop.is_set():
                return
            pub.put(odometry(float(i), i, x=0.1 * i))
            self.sent += 1
            self.stop.wait(self.period)

    def __enter__(self):
        self.node.__enter__()
        self.thread = threading.Thread(
            target=self._run, args=(self.node.publisher(self.node.keys.odom),), daemon=True
        )
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)
        self.node.__exit__(*exc)


@pytest.mark.multiprocess
def test_topics_echo_and_hz_over_a_router():
    ep = free_endpoint()
    opt = ZenohOptions(connect=(ep,), robot="r1")
    with router(ep), Odometry(ep, "r1"), Odometry(ep, "r2"):
        found = topics(opt, 1.0)
        assert list(found) == ["episervo/r1/base/odom"], found  # its own robot only
        st = found["episervo/r1/base/odom"]
        assert st["schema"] == "episervo.Odometry" and st["count"] > 0 and st["rate_hz"] > 0
        every = topics(opt, 1.0, robot="*")
        assert {"episervo/r1/base/odom", "episervo/r2/base/odom"} <= set(every)

        got = []
        n = echo(opt, "base/odom", count=3, timeout=30.0, on_message=lambda k, m: got.append(m))
        assert n == 3 and all(isinstance(m, OdometryMsg) for m in got)
        assert [m.seq for m in got] == sorted(m.seq for m in got)
        assert got[0].x == pytest.approx(0.1 * got[0].seq)

        reports = []
        last = hz(
            opt, "episervo/r2/base/odom", period_s=0.2, duration_s=1.0, on_stats=reports.append
        )
        assert reports and last["count"] > 0 and last["count"] >= reports[0]["count"]


@pytest.mark.multiprocess
def test_echo_counts_what_it_cannot_decode():
    ep = free_endpoint()
    opt = ZenohOptions(connect=(ep,), robot="r1")
    with router(ep), client(ep, robot="r1") as node:
        pub = node.publisher(node.keys.odom)
        got = []
        t = threading.Thread(
            target=lambda: echo(
                opt, "base/odom", count=1, timeout=30.0, on_message=lambda k, m: got.append(m)
            ),
            daemon=True,
        )
        t.start()
        assert node.wait_matched([pub], 20.0)
        pub.put_bytes(b"\x93not msgpack of ours", "published_junk")
        t.join(30)
        assert len(got) == 1 and isinstance(got[0], str) and "undecodable" in got[0]


@pytest.mark.multiprocess
def test_the_commands_as_a_user_types_them():
    ep = free_endpoint()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "episervo.cli"]
    with router(ep), Odometry(ep, "r1"):
        common = ["--connect", ep, "--robot", "r1"]
        out = subprocess.run(
            cmd + ["echo", "base/odom", "--once", "--json", "--timeout", "30", *common],
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
        )
        assert out.returncode == 0, out.stderr
        d = json.loads(out.stdout.splitlines()[0])
        assert d["key"] == "episervo/r1/base/odom" and d["schema"] == "episervo.Odometry v1"
        out = subprocess.run(
            cmd + ["topics", "--duration", "1", *common],
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
        )
        assert out.returncode == 0 and "episervo.Odometry" in out.stdout, out.stdout
    # nothing there: a clear message and a failing exit status
    ep2 = free_endpoint()
    with router(ep2):
        out = subprocess.run(
            cmd + ["topics", "--duration", "0.5", "--connect", ep2, "--robot", "none"],
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
        )
        assert out.returncode == 1 and "nothing published under episervo/none/" in out.stdout


def test_a_tool_tries_its_router_for_its_own_timeout_and_a_node_for_ten_seconds(tmp_path):
    """`estop release --timeout 3` against a router that will not have it gives up after
    3 s, not a node's 10 (bounded to 2-10 s: a loaded machine still connects); a tool
    joining a secure launch by its client config gets the same bound."""
    from episervo.runtime.options import as_tool, zenoh_config

    def timeout_ms(opt: ZenohOptions) -> int:
        return json.loads(zenoh_config(opt).get_json("connect/timeout_ms"))

    node = ZenohOptions(mode="client")
    assert timeout_ms(node) == 10_000
    assert timeout_ms(as_tool(ZenohOptions(), 3.0)) == 3000
    assert timeout_ms(as_tool(ZenohOptions(), 0.1)) == 2000
    assert timeout_ms(as_tool(ZenohOptions(), 60.0)) == 10_000
    assert timeout_ms(as_tool(ZenohOptions())) == 10_000
    conf = tmp_path / "client.json5"
    conf.write_text(
        '{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:9"], timeout_ms: 10000}}'
    )
    assert timeout_ms(as_tool(ZenohOptions(connect=(), config=str(conf)), 5.0)) == 5000
    assert timeout_ms(ZenohOptions(connect=(), config=str(conf))) == 10_000
