"""The driver SDK's nodes, over the simulated devices and the example driver alike: the
same checks for every implementation, plus the camera's delay line."""

import contextlib
import importlib.util
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import client, free_endpoint, router, wait_for
from episervo.control import Twist
from episervo.drivers.delay import DelayLine
from episervo.messages import ImageMsg, OdometryMsg, PoseMsg, TwistMsg
from episervo.runtime import ZenohOptions

ROOT = Path(__file__).resolve().parents[1]


def example_driver_class():
    spec = importlib.util.spec_from_file_location(
        "kinematic_base_driver", ROOT / "deploy" / "examples" / "kinematic_base_driver.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.KinematicBase


def sim_base(start):
    from episervo_sim.devices import SimBase

    return SimBase(start)


BASES = {"simulated": sim_base, "example": lambda start: example_driver_class()(start)}


class Sender:
    def __init__(self):
        self.sent: list[tuple[float, ImageMsg]] = []

    def __call__(self, msg) -> None:
        self.sent.append((time.monotonic(), msg))


def test_delay_line_publishes_each_image_its_latency_after_capture_in_order():
    send, stop = Sender(), threading.Event()
    line = DelayLine(send, 0.1, stop)
    img = np.zeros((4, 4), np.uint8)
    t0 = time.monotonic()
    captured = []
    try:
        for k in range(5):
            t = time.monotonic()
            captured.append(t)
            line.put(t, ImageMsg.from_array(img, 100.0 + k, k))
        assert wait_for(lambda: len(send.sent) == 5, 5.0)
    finally:
        stop.set()
        line.thread.join(2)
    assert [m.seq for _, m in send.sent] == [0, 1, 2, 3, 4]
    assert [m.stamp for _, m in send.sent] == [100.0 + k for k in range(5)]  # capture stamps
    for (t_sent, _), t_cap in zip(send.sent, captured):
        assert t_sent >= t_cap + 0.1
    assert send.sent[0][0] - t0 >= 0.1


def test_delay_line_is_bounded_and_counts_what_it_drops():
    send, stop, dropped = Sender(), threading.Event(), []
    line = DelayLine(send, 30.0, stop, lambda: dropped.append(1), limit=4)  # nothing comes due
    img = np.zeros((2, 2), np.uint8)
    try:
        for k in range(10):
            line.put(time.monotonic(), ImageMsg.from_array(img, float(k), k))
        with line.cond:
            queued = [m.seq for _, m in line.queue]
    finally:
        stop.set()
        line.thread.join(2)
    assert queued == [6, 7, 8, 9]
    assert len(dropped) == 6 and send.sent == []


def test_camera_latency_needs_the_realtime_clock():
    from episervo.drivers.camera import CameraNode
    from episervo_sim.devices import SimCamera
    from episervo_sim.scenario import load_scenario

    cam = SimCamera(load_scenario("paper"))
    with pytest.raises(ValueError, match="needs the realtime clock"):
        CameraNode(cam, ZenohOptions(), clock="lockstep", latency_s=0.1)
    assert CameraNode(cam, ZenohOptions(), clock="realtime", latency_s=0.1).latency_s == 0.1


def test_a_covered_simulated_camera_is_grey_for_exactly_its_frames_whatever_the_retries():
    """--cover FRAME,FRAMES: frames FRAME .. FRAME+FRAMES-1 are flat grey (a person in front
    of the lens); a step asked for again is the same frame, not one more; a bad cover is
    refused naming it."""
    from episervo.errors import ConfigError
    from episervo_sim.devices import SimCamera
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("paper")
    cam = SimCamera(sc, cover=(5, 2))
    cam.set_pose(sc.start)
    flat = []
    for seq in (3, 4, 5, 5, 5, 6, 7, 8):  # frame 5 asked for three times
        cam.set_frame(seq)
        img = cam.grab()
        flat.append(bool(img.min() == img.max()))
    assert flat == [False, False, True, True, True, True, False, False]
    with pytest.raises(ConfigError, match="--cover"):
        SimCamera(sc, cover=(5, 0))


@contextlib.contextmanager
def lockstep_base(impl: str, **kw):
    """A lockstep BaseNode of driver ``impl`` at (1, 2, 0) on its own router, run on a thread;
    yields (node, odometry list, pose list, command publisher); stopped at exit."""
    from episervo.drivers import BaseNode

    ep = free_endpoint()
    odom, poses = [], []
    with router(ep), client(ep) as c:
        c.subscribe(c.keys.odom, OdometryMsg, odom.append)
        c.subscribe(c.keys.pose, PoseMsg, poses.append)
        cmd = c.publisher(c.keys.cmd_vel)
        stop = threading.Event()
        opt = ZenohOptions(connect=(ep,))
        node = BaseNode(BASES[impl]((1.0, 2.0, 0.0)), opt, clock="lockstep", stop=stop, **kw)
        th = threading.Thread(target=lambda: node.__enter__().run(), daemon=True)
        th.start()
        try:
            assert wait_for(lambda: len(odom) >= 1 and len(poses) >= 1, 20), "no step 0"
            assert c.wait_matched([cmd], 10)
            yield node, odom, poses, cmd
        finally:
            stop.set()
            th.join(10)
            node.__exit__(None, None, None)


@pytest.mark.parametrize("impl", sorted(BASES))
@pytest.mark.multiprocess
def test_base_node_in_lockstep_steps_once_per_command_and_publishes_ground_truth(impl):
    """Lockstep is the SDK's: any driver steps exactly once per command of the current seq,
    and a command for another step is not applied."""
    with lockstep_base(impl, rate_hz=10.0, retry_s=5.0) as (node, odom, poses, cmd):
        for k in range(3):
            cmd.put(TwistMsg(float(k), k + 50, 0.5, 0.0, 0.0))  # not this step: ignored
            cmd.put(TwistMsg(float(k), k, 0.5, 0.0, 0.0))
            assert wait_for(lambda: len(odom) >= k + 2, 10), f"no step {k + 1}"
    assert [m.seq for m in odom[:4]] == [0, 1, 2, 3]
    assert [m.seq for m in poses[:4]] == [0, 1, 2, 3]  # ground truth with each step
    # acceleration-limited from rest, then 3 periods of 0.1 s: it moved forward, a little
    assert 1.0 < odom[3].x < 1.0 + 3 * 0.05 and odom[3].y == 2.0
    assert odom[3].x == poses[3].x
    assert node.counters.get("applied_nonzero") == 3


@pytest.mark.parametrize("impl", sorted(BASES))
@pytest.mark.multiprocess
def test_a_lockstep_base_waiting_for_its_command_stops_when_told_not_at_the_retry(impl):
    """SIGINT to a base waiting a minute for the next command: it ends at once (the wait
    is woken by the stop), not when the wait runs out."""
    from episervo.drivers import BaseNode

    ep = free_endpoint()
    with router(ep):
        stop = threading.Event()
        node = BaseNode(
            BASES[impl]((1.0, 2.0, 0.0)),
            ZenohOptions(connect=(ep,)),
            clock="lockstep",
            stop=stop,
            retry_s=600.0,
        )
        done = threading.Event()
        th = threading.Thread(target=lambda: (node.__enter__().run(), done.set()), daemon=True)
        th.start()
        try:
            assert wait_for(lambda: node.counters.get("published_Odometry") >= 1, 20)
            stop.set()
            assert done.wait(60), "still waiting for a command after the stop"
        finally:
            stop.set()
            th.join(10)
            node.__exit__(None, None, None)
    assert node.counters.get("lockstep_retries") == 0  # it never gave up on step 0


@pytest.mark.parametrize("impl", sorted(BASES))
@pytest.mark.multiprocess
def test_pipelined_base_applies_each_frames_command_one_step_late_and_asks_again(impl):
    """delay_frames=1: step k applies the command of frame k - 1, whatever came since (a
    newer frame's command arriving first is not taken); step 0 applies nothing, once frame 0
    is answered (the frames enter the pipeline in order); a lost command makes the base send
    frame k - 1's pose message again (same seq, stamp and pose), not step k's; a frame it no
    longer knows is skipped, counted."""
    kw = dict(rate_hz=10.0, retry_s=0.3, delay_frames=1)
    with lockstep_base(impl, **kw) as (node, odom, poses, cmd):
        # frame 1's command comes first, then frame 0's: step 1 applies frame 0's (+x)
        cmd.put(TwistMsg(0.1, 1, 0.0, 0.5, 0.0))
        cmd.put(TwistMsg(0.0, 0, 0.5, 0.0, 0.0))
        assert wait_for(lambda: len(odom) >= 4, 10), "no steps 2 and 3"
        # step 3 needs frame 2's command: none comes, so frame 2 is asked for again
        assert wait_for(lambda: sum(m.seq == 2 for m in poses) >= 2, 10), "no retry"
        again = [m for m in poses if m.seq == 2]
        cmd.put(TwistMsg(0.2, 2, 0.0, 0.0, 0.0))
        assert wait_for(lambda: len(odom) >= 5, 10), "no step 4"
        # the base forgets frame 3's pose message (as after a restart): skipped
        node._sent.clear()
        assert wait_for(lambda: node.counters.get("lockstep_skipped") == 1, 10)
        assert wait_for(lambda: len(odom) >= 6, 10), "no step 5"
    assert [m.seq for m in odom[:6]] == [0, 1, 2, 3, 4, 5]
    assert odom[1].x == 1.0 and odom[1].y == 2.0  # step 0: no command yet, still
    assert odom[2].x > 1.0 and odom[2].y == 2.0  # step 1: frame 0's +x, not frame 1's +y
    assert odom[3].y > 2.0  # step 2: frame 1's +y
    assert all(m.stamp == again[0].stamp and m.x == again[0].x for m in again)
    assert node.counters.get("lockstep_retries") >= 2


@pytest.mark.parametrize("impl", sorted(BASES))
@pytest.mark.multiprocess
def test_a_base_two_frames_deep_applies_each_command_two_steps_late(impl):
    """delay_frames=2 (deploy/sim.toml): steps 0 and 1 apply nothing, each once its own
    frame is answered; step k then applies frame k - 2's command, and waits for no other."""
    with lockstep_base(impl, rate_hz=10.0, retry_s=5.0, delay_frames=2) as (node, odom, _, cmd):
        cmd.put(TwistMsg(0.0, 0, 0.5, 0.0, 0.0))  # frame 0: +x
        cmd.put(TwistMsg(0.1, 1, 0.0, 0.5, 0.0))  # frame 1: +y
        assert wait_for(lambda: len(odom) >= 5, 10), "no steps 0-3"
        cmd.put(TwistMsg(0.2, 2, 0.0, 0.0, 0.0))
        assert wait_for(lambda: len(odom) >= 6, 10), "no step 4"
    assert [m.seq for m in odom[:6]] == [0, 1, 2, 3, 4, 5]
    assert all((m.x, m.y) == (1.0, 2.0) for m in odom[:3])  # steps 0 and 1: still
    assert odom[3].x > 1.0 and odom[3].y == 2.0  # step 2: frame 0's +x
    assert odom[4].y > 2.0  # step 3: frame 1's +y
    assert not node.counters.get("lockstep_retries")


@pytest.mark.parametrize("impl", sorted(BASES))
@pytest.mark.multiprocess
def test_base_node_in_realtime_stops_by_itself_when_commands_stop(impl):
    from episervo.drivers import BaseNode, SafetyConfig

    ep = free_endpoint()
    odom = []
    with router(ep), client(ep) as c:
        c.subscribe(c.keys.odom, OdometryMsg, lambda m: odom.append((time.monotonic(), m)))
        cmd = c.publisher(c.keys.cmd_vel)
        with BaseNode(
            BASES[impl]((0.0, 0.0, 0.0)),
            ZenohOptions(connect=(ep,)),
            rate_hz=50.0,
            safety=SafetyConfig(timeout_s=0.3),
        ) as node:
            th = threading.Thread(target=node.run, daemon=True)
            th.start()
            assert c.wait_matched([cmd], 10)
            for _ in range(20):
                cmd.put(TwistMsg(time.time(), -1, 0.3, 0.0, 0.0))
                assert wait_for(lambda: bool(odom) and odom[-1][1].vx > 0.0, 5)
            t_last = time.monotonic()

            def stopped():
                return any(t > t_last and m.vx == 0.0 for t, m in list(odom))

            assert wait_for(stopped, 5), "the base did not stop"
            t_stop = min(t for t, m in list(odom) if t > t_last and m.vx == 0.0)
            node.stop.set()
            th.join(10)
    # the deadman plus one period plus delivery slack
    assert t_stop - t_last <= 0.3 + 0.02 + 0.1, t_stop - t_last
    assert odom[-1][1].timed_out


@pytest.mark.multiprocess
def test_oversized_payloads_are_rejected_before_decoding_and_counted():
    """One Matches of 50 000 pairs (2.2 MB) must not reach the controller's handler; the
    node counts it and keeps serving the next, normal one."""
    from episervo.messages import MatchesMsg
    from episervo.runtime import Node

    ep = free_endpoint()
    got = []
    n = 50_000
    big = MatchesMsg(
        stamp=0.0,
        seq=1,
        status="OK",
        reason="",
        ids=np.arange(n),
        desired_px=np.zeros((n, 2)),
        current_px=np.zeros((n, 2)),
        quality=np.ones(n, np.float32),
    )
    small = MatchesMsg(
        stamp=0.0,
        seq=2,
        status="OK",
        reason="",
        ids=np.arange(3),
        desired_px=np.zeros((3, 2)),
        current_px=np.zeros((3, 2)),
        quality=np.ones(3, np.float32),
    )
    with router(ep), client(ep) as c, Node("controller", ZenohOptions(connect=(ep,))) as node:
        node.subscribe(node.keys.matches, MatchesMsg, got.append)
        # blocking: with the default (drop) the small one can be dropped in transit behind the
        # big one on a loaded machine, which is not what this test is about
        pub = c.publisher(c.keys.matches, block=True)
        assert c.wait_matched([pub], 10)
        pub.put(big)
        pub.put(small)
        assert wait_for(lambda: len(got) == 1, 10)
        assert wait_for(lambda: node.counters.get("oversize_tracker_matches") == 1, 5)
    assert [m.seq for m in got] == [2]
    assert len(big.encode()) > MatchesMsg.MAX_BYTES > len(small.encode())


def test_the_latch_outlives_the_base_and_an_unreadable_one_reads_as_latched(tmp_path):
    """The latch file: a base restarted while latched comes up latched, with the reason; a
    damaged file, or one that cannot be made, reads as latched with a reason saying why,
    never as released; a release rewrites it. The pose state only costs the pose."""
    from episervo.drivers import BaseNode
    from episervo.drivers.state import RECORD_BYTES

    latch, state = tmp_path / "latch" / "r.latch", tmp_path / "base.state.json"

    def base(**kw):
        return BaseNode(
            BASES["simulated"]((1.0, 2.0, 0.5)),
            ZenohOptions(),
            clock="lockstep",
            rate_hz=30.0,
            latch_path=str(latch),
            state_path=str(state),
            **kw,
        )

    def restarted():  # a base that reads the files at start, then gives them up
        b = base()
        b.close_files()
        return b

    first = base()
    assert not first.guard.estopped and first.restored is None  # a first start: released
    assert latch.stat().st_size == RECORD_BYTES  # allocated at once
    first.estop.engage("operator")
    first.seq, first.t = 41, 1.4
    first.save_state()
    first.close_files()
    again = base()
    assert again.guard.estopped and again.guard.estop_reason == "operator"
    assert (again.seq, again.t) == (41, 1.4) and again.restored.pose == [1.0, 2.0, 0.5]
    assert again.guard.output(again.t, 1 / 30) == Twist()  # latched: zero, whatever comes
    assert again.status()["estop_reason"] == "operator"
    assert again.estop.release() is None
    again.close_files()
    assert not restarted().guard.estopped  # released, and saved so
    assert latch.stat().st_size == RECORD_BYTES  # rewritten in place

    latch.write_bytes(b"{not json" + b" " * 100)
    damaged = base()
    assert damaged.guard.estopped and "e-stop state unreadable" in damaged.guard.estop_reason
    assert damaged.estop.release() is None  # an operator's release rewrites it
    damaged.close_files()
    assert not restarted().guard.estopped
    latch.write_bytes(b"")  # emptied: no file of ours is ever empty, so it is damage
    emptied = base()
    assert "e-stop state unreadable" in emptied.guard.estop_reason
    assert emptied.estop.release() is None
    emptied.close_files()

    state.write_bytes(b"\x00garbage")  # the pose state is damaged: only the pose is lost
    lost = restarted()
    assert lost.restored is None and not lost.guard.estopped
    assert lost.counters.get("state_read_errors") == 1

    blocked = tmp_path / "a-file"
    blocked.write_text("")
    cannot = BaseNode(
        BASES["simulated"]((0, 0, 0)), ZenohOptions(), latch_path=str(blocked / "r.latch")
    )
    assert cannot.guard.estopped
    assert cannot.guard.estop_reason.startswith("e-stop state cannot be saved: ")
    refused = cannot.estop.release()  # cannot be saved: refused, still latched
    assert refused is not None and refused.startswith("e-stop state cannot be saved: ")
    assert cannot.guard.estopped and "cannot be saved" in cannot.guard.estop_reason


def test_a_state_file_of_the_earlier_version_keeps_its_latch(tmp_path):
    import json

    from episervo.drivers import BaseNode

    p = tmp_path / "base.state.json"
    p.write_text(json.dumps({"estop": True, "estop_reason": "operator", "pose": [1, 2, 0.5]}))
    node = BaseNode(BASES["simulated"]((0, 0, 0)), ZenohOptions(), state_path=str(p))
    assert node.guard.estopped and node.guard.estop_reason == "operator"
    assert node.restored.pose == [1.0, 2.0, 0.5]
    node.close_files()


@pytest.mark.multiprocess
def test_a_release_that_cannot_be_saved_is_refused_and_said_in_the_odometry(tmp_path, monkeypatch):
    """Over Zenoh: with the latch file's writes failing (a full disk), an engage holds and
    a release is refused; the odometry carries the reason, the status too; once the disk
    takes writes again a release goes through."""
    import errno

    from episervo.drivers.state import RecordFile
    from episervo.messages import EstopMsg

    latch = tmp_path / "r.latch"
    with lockstep_base("simulated", rate_hz=10.0, retry_s=0.2, latch_path=str(latch)) as (
        node,
        odom,
        _,
        _,
    ):
        with client(node.opt.connect[0]) as c:
            engage = c.publisher(c.keys.estop_engage)
            release = c.publisher(c.keys.estop_release)
            assert c.wait_matched([engage, release], 10)
            real_write = RecordFile.write

            def full(self, record, sync):
                raise OSError(errno.ENOSPC, "No space left on device")

            monkeypatch.setattr(RecordFile, "write", full)
            engage.put(EstopMsg(0.0, True, "test"))
            assert wait_for(lambda: odom[-1].estop, 10)
            release.put(EstopMsg(0.0, False))
            assert wait_for(lambda: node.counters.get("estop_release_refused") == 1, 10)
            n = len(odom)
            assert wait_for(lambda: len(odom) > n + 1, 10)
            m = odom[-1]
            assert m.estop and m.estop_reason.startswith(
                "e-stop state cannot be saved: No space left on device"
            ), m
            st = node.status()
            assert st["estop"] and st["latch"]["error"].endswith("No space left on device")
            monkeypatch.setattr(RecordFile, "write", real_write)
            release.put(EstopMsg(0.0, False))
            assert wait_for(lambda: not odom[-1].estop, 10)
            assert odom[-1].estop_reason is None and node.status()["latch"]["error"] is None


def test_lockstep_answers_are_kept_by_frame_for_the_last_frames_only():
    """What the tracker and the controller answer a frame seen again with: its own answer
    while it is among the last ``size``, nothing for older ones or seq < 0 (realtime)."""
    from episervo.runtime import Answers

    a: Answers[str] = Answers(size=3)
    for k in range(5):
        a.put(k, f"answer {k}")
    a.put(-1, "realtime")
    a.put(3, "answer 3")  # the same frame again: kept once
    assert [a.get(k) for k in range(5)] == [None, None, "answer 2", "answer 3", "answer 4"]
    assert a.get(-1) is None and len(a) == 3
    a.clear()
    assert a.get(4) is None and len(a) == 0
    with pytest.raises(ValueError, match="size >= 1"):
        Answers(size=0)
