"""Hostile payloads on every subscribed key of every node of a launch (separate processes
over a loopback router): nothing crashes, every payload is counted."""

import json
import math
import time

import numpy as np
import pytest

from conftest import client, odometry, status_of, wait_for
from hostile import hostile_payloads
from test_services import Background, connect_of, launch_file, pids_of

#: who subscribes to what (key attribute of Keys -> nodes); the recorder takes every key
SUBSCRIBERS = {
    "pose": ("camera", "judge", "viewer"),
    "image": ("tracker", "viewer"),
    "calibration": ("tracker", "controller", "viewer"),
    "matches": ("controller", "viewer"),
    "desired": ("viewer", "judge"),
    "teach": ("tracker", "judge"),
    "desired_set": ("tracker",),
    "route_state": ("judge",),
    "state": ("judge", "viewer"),
    "cmd_vel": ("base", "viewer"),
    "odom": ("controller", "viewer"),
    "estop_engage": ("base",),
    "estop_release": ("base",),
}
NODES = ("base", "camera", "tracker", "controller", "judge", "viewer", "recorder")


def valid_samples() -> dict:
    """One valid message per key (its truncations are among the hostile payloads)."""
    from episervo.camera import default_camera
    from episervo.messages import (
        CalibrationMsg,
        ControllerStateMsg,
        EstopMsg,
        ImageMsg,
        MatchesMsg,
        PoseMsg,
        RouteStateMsg,
        TeachMsg,
        TwistMsg,
    )

    img = ImageMsg.from_array(np.zeros((640, 640), np.uint8), 1.0, 1)
    pts = np.zeros((8, 2))
    return {
        "pose": PoseMsg(1.0, 1, 0.0, 0.0, 0.0),
        "image": img,
        "calibration": CalibrationMsg.from_camera(default_camera(), 0.0, 1.0),
        "matches": MatchesMsg(
            stamp=1.0,
            seq=1,
            status="OK",
            reason="",
            ids=np.arange(8),
            desired_px=pts,
            current_px=pts,
            quality=np.ones(8, np.float32),
        ),
        "desired": img,
        "teach": TeachMsg(1.0),
        "desired_set": img,
        "route_state": RouteStateMsg(
            stamp=1.0,
            route="r",
            key=0,
            keys_total=2,
            phase="EN_ROUTE",
            desired_stamp=1.0,
            switches=0,
            reason="",
        ),
        "state": ControllerStateMsg(
            stamp=1.0,
            seq=1,
            phase="ROTATE",
            reason="",
            xi=math.nan,
            s=math.nan,
            n_pairs=8,
            vx=0,
            vy=0,
            omega=0.1,
        ),
        "cmd_vel": TwistMsg(1.0, 1, 0.0, 0.0, 0.0),
        "odom": odometry(1.0, 1),
        "estop_engage": EstopMsg(1.0, True),
        "estop_release": EstopMsg(1.0, False),
    }


def rejected(counters: dict, key: str) -> int:
    """Payloads a node refused on ``key``: malformed, or over the key's size limit (refused
    undecoded)."""
    tail = key.rsplit("/", 2)[-2] + "_" + key.rsplit("/", 1)[-1]
    return counters.get("malformed_" + tail, 0) + counters.get("oversize_" + tail, 0)


@pytest.mark.slow
@pytest.mark.multiprocess
def test_every_subscribed_key_of_every_node_counts_hostile_payloads(tmp_path):
    """Nested 100 000 deep, claiming 4 GB, a few MB, truncated and random payloads on each
    key a node subscribes to, each node as its own process (a lockstep launch whose tracker
    waits for a teach, so the run stays up): no node exits or logs a traceback, and each
    counts every payload on each of its keys as malformed or oversize."""
    path = launch_file(
        tmp_path,
        "fuzz.toml",
        **{
            '"--desired", "{run}/desired.png", ': "",
            'restart = "never"': 'restart = "never"\n\n[[process]]\nname = "viewer"\n'
            'role = "other"\nmodule = "episervo_services.viewer"\nargs = ["--port", "0"]',
        },
    )
    run = tmp_path / "fuzz"
    rng = np.random.default_rng(24)
    samples = valid_samples()
    with Background(path, run, record=str(tmp_path / "fuzz.mcap")) as bg:
        with client(connect_of(run)) as c:
            assert wait_for(lambda: set(NODES) <= set(c.alive()), 120), c.alive()
            assert wait_for(lambda: set(NODES) <= set(pids_of(run)), 10)
            pids = pids_of(run)
            before = {n: status_of(c, n)["counters"] for n in NODES}
            sent: dict[str, int] = {}
            for attr, msg in samples.items():
                key = getattr(c.keys, attr)
                pub = c.publisher(key, block=True)  # nothing dropped in transit
                payloads = hostile_payloads(msg.encode(), msg.SCHEMA, rng)
                for _, data in payloads:
                    pub.put_bytes(data)
                sent[key] = len(payloads)
            expect = {
                n: {
                    getattr(c.keys, a): sent[getattr(c.keys, a)]
                    for a, subs in SUBSCRIBERS.items()
                    if n in subs or n == "recorder"
                }
                for n in NODES
            }
            now: dict = {}

            def all_counted() -> bool:
                for n in NODES:
                    now[n] = status_of(c, n).get("counters", {})
                return all(
                    rejected(now[n], k) - rejected(before[n], k) >= want
                    for n in NODES
                    for k, want in expect[n].items()
                )

            def short() -> dict:  # (node, key tail): counted of sent, where they differ
                return {
                    (n, k.split("/", 2)[2]): (
                        rejected(now.get(n, {}), k) - rejected(before[n], k),
                        w,
                    )
                    for n in NODES
                    for k, w in expect[n].items()
                    if rejected(now.get(n, {}), k) - rejected(before[n], k) != w
                }

            t0 = time.monotonic()
            assert wait_for(all_counted, 120, poll=0.5), short()
            counted_s = time.monotonic() - t0
            got = {
                n: {k: rejected(now[n], k) - rejected(before[n], k) for k in expect[n]}
                for n in NODES
            }
            assert got == expect, short()  # each payload counted once, by each subscriber
            assert pids_of(run) == pids, "a node exited and was restarted"
            assert all("handler_errors" not in now[n] for n in NODES), now
            assert "estop_engaged" not in now["base"] and "estop_released" not in now["base"]
        bg.stop()
    summary = json.loads((run / "summary.json").read_text())
    assert not any(summary["restarts"].values()), summary["restarts"]
    for log in run.glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}:\n{text[-3000:]}"
    total = sum(sent.values())
    print(
        f"{total} hostile payloads on {len(sent)} keys, counted by {len(NODES)} nodes "
        f"within {counted_s:.1f} s"
    )
