"""The one lockstep answer cache the tracker and the controller answer frames through
(episervo/runtime/lockstep.py, episervo/runtime/stage.py): in this process, no session."""

import numpy as np
import pytest

from episervo.camera import default_camera
from episervo.control import EpipolarController
from episervo.messages import ImageMsg, MatchesMsg
from episervo.runtime import AnswerCache, Counters, Stage, ZenohOptions


class Computed:
    """compute() for frame ``seq``: a new answer each call, counted."""

    def __init__(self):
        self.calls: list[int] = []

    def __call__(self, seq: int):
        def compute():
            self.calls.append(seq)
            return f"answer {seq} #{len(self.calls)}"

        return compute


def test_a_retried_frame_is_answered_from_the_cache_and_a_new_one_computed():
    counters, computed = Counters(), Computed()
    cache: AnswerCache[str] = AnswerCache(counters)
    first = cache.answer(4, 0.4, computed(4))
    assert first == ("answer 4 #1", True)
    assert cache.answer(4, 0.4, computed(4)) == ("answer 4 #1", False)  # the same answer
    assert computed.calls == [4] and counters.get("duplicate_frames") == 1
    assert cache.answer(5, 0.5, computed(5)) == ("answer 5 #2", True)  # a new seq: computed
    # the same seq with another stamp is another frame (a restarted camera): computed
    assert cache.answer(4, 9.0, computed(4)) == ("answer 4 #3", True)
    assert computed.calls == [4, 5, 4] and counters.get("duplicate_frames") == 1
    assert cache.newest == 5


def test_the_cache_holds_the_last_frames_only_and_never_a_realtime_one():
    counters, computed = Counters(), Computed()
    cache: AnswerCache[str] = AnswerCache(counters, size=3)
    for k in range(5):
        cache.answer(k, k / 10, computed(k))
    assert len(cache) == 3
    assert cache.answer(1, 0.1, computed(1))[1] is True  # dropped: computed again
    assert cache.answer(4, 0.4, computed(4))[1] is False  # still kept
    cache.answer(-1, 0.0, computed(-1))  # seq < 0: outside lockstep, never kept
    assert cache.answer(-1, 0.0, computed(-1))[1] is True
    with pytest.raises(ValueError, match="size >= 1"):
        AnswerCache(counters, size=0)


def test_no_answer_is_not_kept_and_clear_forgets_every_answer():
    counters = Counters()
    cache: AnswerCache[str] = AnswerCache(counters)
    assert cache.answer(1, 0.1, lambda: None) == (None, True)  # e.g. no desired image yet
    assert cache.answer(1, 0.1, lambda: "now") == ("now", True)
    cache.clear()  # a new desired image: old answers no longer hold
    assert cache.answer(1, 0.1, lambda: "after") == ("after", True)
    assert counters.get("duplicate_frames") == 0


def test_the_controllers_cache_answers_an_older_frame_with_the_last_answer():
    """reuse_last (the controller in lockstep): a frame no newer than the newest one seen and
    not kept gets the newest answer, without a step; before any answer it is computed.
    retries False (realtime): every frame is computed."""
    counters, computed = Counters(), Computed()
    cache: AnswerCache[str] = AnswerCache(counters, size=2, reuse_last=True)
    cache.seen(3)  # a frame handled outside the cache (paused by an e-stop)
    assert cache.answer(2, 0.2, computed(2)) == ("answer 2 #1", True)  # nothing to reuse
    assert counters.get("duplicate_frames") == 1
    for k in (4, 5, 6):
        cache.answer(k, k / 10, computed(k))
    assert cache.answer(4, 0.4, computed(4)) == ("answer 6 #4", False)  # dropped: the last
    assert cache.answer(6, 7.0, computed(6)) == ("answer 6 #4", False)  # another stamp
    assert cache.answer(5, 0.5, computed(5)) == ("answer 5 #3", False)  # kept: its own
    assert counters.get("duplicate_frames") == 4 and len(computed.calls) == 4

    realtime: AnswerCache[str] = AnswerCache(Counters(), retries=False)
    realtime.answer(1, 0.1, computed(1))
    assert realtime.answer(1, 0.1, computed(1))[1] is True and realtime.newest == 1


def test_a_stage_publishes_a_new_answer_with_its_step_and_a_retry_without():
    stage = Stage("stage", ZenohOptions())
    published: list[tuple[str, float | None]] = []

    def publish(answer, step):
        published.append((answer, step))

    def compute():
        return stage.timed(lambda x: f"step {x}", 1)[0]

    assert stage.answer(7, 0.7, compute, publish) == "step 1"
    assert stage.answer(7, 0.7, compute, publish) == "step 1"
    assert stage.answer(8, 0.8, lambda: None, publish) is None  # no answer: nothing sent
    assert [a for a, _ in published] == ["step 1", "step 1"]
    assert published[0][1] is not None and published[0][1] >= 0 and published[1][1] is None
    assert stage.counters.get("duplicate_frames") == 1
    st = stage.status()  # one step timed, one answer timed
    assert st["step_ms_p50"] is not None and st["io_ms_p50"] is not None
    assert "calibration_changed" not in st  # not set up: no calibration followed yet


class FakePublisher:
    def __init__(self):
        self.sent: list = []

    def put(self, msg, counter=None):
        self.sent.append(msg)


def controller(dt_s):
    from episervo_services.controller import ControllerNode

    node = ControllerNode(ZenohOptions(), dt_s=dt_s)
    node.ctrl = EpipolarController(default_camera(), node.params)
    node.pub_cmd, node.pub_state = FakePublisher(), FakePublisher()
    steps = []
    real = node.ctrl.step

    def step(*a, **kw):
        steps.append(1)
        return real(*a, **kw)

    node.ctrl.step = step
    return node, steps


def test_the_lockstep_controller_answers_a_retry_as_before_and_steps_once():
    node, steps = controller(dt_s=0.1)
    frames = [MatchesMsg.empty(k * 0.1, k, "OK", "") for k in range(3)]
    for m in frames:
        node.on_matches(m)
    node.on_matches(frames[1])  # the base asks again for step 1
    assert len(steps) == 3 and node.counters.get("duplicate_frames") == 1
    cmds, states = node.pub_cmd.sent, node.pub_state.sent
    assert (cmds[3].seq, cmds[3].stamp) == (1, 0.1) and cmds[3].vx == cmds[1].vx
    assert states[3].compute_ms is None and states[1].compute_ms is not None
    assert node._reconfigure(node.params) == 2  # the newest frame seen
    for k in range(3, 12):
        node.on_matches(MatchesMsg.empty(k * 0.1, k, "OK", ""))
    node.on_matches(frames[0])  # older than the cache holds (from before a restart)
    assert len(steps) == 12 and node.counters.get("duplicate_frames") == 2
    assert node.pub_cmd.sent[-1].seq == 0 and node.pub_state.sent[-1].compute_ms is None


def test_a_lockstep_controller_with_nothing_to_do_goes_on_at_its_control_period():
    """Paused (the base's e-stop) or terminal and kept alive: each frame is answered, one
    control period after the one before at the soonest; a running controller is not held."""
    import threading
    import time

    node, steps = controller(dt_s=0.05)
    node.on_matches(MatchesMsg.empty(0.0, 0, "OK", ""))  # running: not held
    assert node.idle.frames == 0 and not node.ctrl.state.phase.terminal
    node.estop = True
    t0 = time.monotonic()
    for k in range(1, 6):
        node.on_matches(MatchesMsg.empty(k * 0.05, k, "OK", ""))
    assert time.monotonic() - t0 >= 4 * 0.05  # a lower bound: load only makes it longer
    assert node.idle.frames == 5 and [c.seq for c in node.pub_cmd.sent] == list(range(6))
    assert all(c.vx == c.vy == c.omega == 0.0 for c in node.pub_cmd.sent[1:])
    stop = threading.Event()
    stop.set()
    from episervo.runtime.lockstep import IdlePace

    pace = IdlePace(60.0)
    assert pace.wait(stop) == 0.0 and pace.wait(stop) > 0  # a stop ends the wait at once
    with pytest.raises(ValueError, match="period > 0"):
        IdlePace(0.0)


def test_the_realtime_controller_steps_on_every_frame():
    node, steps = controller(dt_s=None)
    m = MatchesMsg.empty(1.0, 5, "OK", "")
    node.on_matches(m)
    node.on_matches(m)
    assert len(steps) == 2 and node.counters.get("duplicate_frames") == 0


def test_the_tracker_answers_a_retried_frame_as_before_unless_it_is_taught():
    from episervo_services.tracker import TrackerNode

    class FakeTracker:
        totals: dict = {}

        def __init__(self):
            self.frames = 0

        def lean_news(self):  # as PanoramicTracker: the head's lean, once
            return ""

        def step(self, frame):
            self.frames += 1
            return type(
                "R",
                (),
                dict(
                    status=type("S", (), {"value": "OK"})(),
                    reason="",
                    ids=np.arange(1),
                    desired_px=np.zeros((1, 2)),
                    current_px=np.ones((1, 2)),
                    quality=np.ones(1),
                ),
            )()

    node = TrackerNode(ZenohOptions())
    node.pub, node.tracker = FakePublisher(), FakeTracker()
    taught: list[float] = []
    node.set_desired = lambda frame, stamp=None: taught.append(stamp)
    # (frame seq, taught before it): a retry, a retry taught, a retry after the teach
    script = [(0, False), (1, False), (1, False), (1, True), (1, False), (3, False)]

    class Frames:
        def recv(self):
            if not script:
                return None
            seq, teach = script.pop(0)
            if teach:
                node.teach.set()
            return ImageMsg.from_array(np.zeros((4, 4), np.uint8), seq * 0.1, seq)

    node.frames = Frames()
    assert node.run() == 0
    assert taught == [0.1] and not node.teach.is_set()
    assert node.tracker.frames == 4 and node.counters.get("duplicate_frames") == 1
    assert [m.seq for m in node.pub.sent] == [0, 1, 1, 1, 3]
    assert node.pub.sent[2] is node.pub.sent[1]  # the same answer again
    assert node.pub.sent[3] is not node.pub.sent[1]  # taught since: computed again
    assert node.counters.get("frames_skipped") == 1  # frame 2 was passed over
