"""The route node over Zenoh (issue 27): the tracker's desired image from the wire, the
controller's restart on it, the route node's switching and its state; the launch of
deploy/route.toml on a taught route (multiprocess, slow)."""

from __future__ import annotations

import msgspec
import numpy as np

from episervo.camera import default_camera
from episervo.control import EpipolarController
from episervo.messages import ControllerStateMsg, ImageMsg, MatchesMsg, RouteStateMsg
from episervo.runtime import ZenohOptions


class FakePublisher:
    def __init__(self):
        self.sent: list = []

    def put(self, msg, counter=None):
        self.sent.append(msg)


class _Result:
    class status:
        value = "OK"

    reason = ""
    ids = np.arange(1)
    desired_px = np.zeros((1, 2))
    current_px = np.ones((1, 2))
    quality = np.ones(1)


class FakeTracker:
    totals: dict = {}

    def __init__(self, desired):
        self.desired = desired
        self.frames = 0

    def step(self, frame):
        self.frames += 1
        return _Result()


def _tracker_node(size=(8, 6)):
    """A tracker node without a session: a camera of ``size`` (w, h), a fake tracker whose
    desired images are recorded in ``set_to`` as (stamp, image)."""
    from episervo_services.tracker import TrackerNode

    node = TrackerNode(ZenohOptions())
    node.camera = type("Cam", (), {"width": size[0], "height": size[1]})()
    node.pub = FakePublisher()
    set_to: list = []

    def set_desired(img, announce=True, stamp=None):
        node.tracker = FakeTracker(img)
        node.desired_stamp = stamp
        set_to.append((stamp, img))

    node.set_desired = set_desired
    return node, set_to


def _frames(node, script):
    """Camera frames of node's calibrated size; ``script``: per frame, a callable run just
    before it is received (None: nothing)."""

    class Frames:
        def recv(self):
            if not script:
                return None
            seq, before = script.pop(0)
            if before:
                before()
            w, h = node.camera.width, node.camera.height
            return ImageMsg.from_array(np.zeros((h, w), np.uint8), seq * 0.1, seq)

    return Frames()


def test_a_desired_image_given_on_the_wire_is_taken_at_the_next_frame_and_a_bad_one_refused():
    node, set_to = _tracker_node()
    key = np.full((6, 8), 7, np.uint8)
    good = ImageMsg.from_array(key, 1000.5, -1)
    bad = ImageMsg.from_array(np.zeros((4, 4), np.uint8), 1001.0, -1)
    script = [
        (0, lambda: node.given.put(good)),
        (1, None),
        (2, lambda: node.given.put(bad)),  # refused: the node keeps serving with the good one
        (3, lambda: node.given.put(good)),  # the same image and stamp again: nothing changes
        (4, lambda: node.given.put(ImageMsg.from_array(key, 1002.0, -1))),  # a new stamp
    ]
    node.frames = _frames(node, script)
    assert node.run() == 0
    assert [s for s, _ in set_to] == [1000.5, 1002.0]
    assert np.array_equal(set_to[0][1], key)
    assert node.counters.get("desired_rejected") == 1
    assert node.counters.get("desired_unchanged") == 1
    # every frame answered, each against the desired image it was tracked with
    assert [m.seq for m in node.pub.sent] == [0, 1, 2, 3, 4]
    assert [m.desired_stamp for m in node.pub.sent] == [1000.5] * 4 + [1002.0]


def test_a_desired_image_of_another_size_is_refused_in_the_subscription():
    node, set_to = _tracker_node(size=(8, 6))
    node.given.put(ImageMsg.from_array(np.zeros((6, 9), np.uint8), 1.0, -1))
    assert node.given.pending is None and node.counters.get("desired_rejected") == 1


def _controller():
    from episervo_services.controller import ControllerNode

    node = ControllerNode(ZenohOptions(), dt_s=0.1)
    node.ctrl = EpipolarController(default_camera(), node.params)
    node.pub_cmd, node.pub_state = FakePublisher(), FakePublisher()
    resets: list[int] = []
    real = node.ctrl.reset

    def reset():
        resets.append(node.ctrl.state.frames)
        real()

    node.ctrl.reset = reset
    return node, resets


def _matches(seq: int, desired_stamp: float | None) -> MatchesMsg:
    return MatchesMsg.empty(seq * 0.1, seq, "OK", "", desired_stamp)


def test_the_controller_restarts_on_a_new_desired_image_and_its_state_says_which():
    node, resets = _controller()
    for k, d in enumerate([5.0, 5.0, 5.0, 6.0, 6.0]):
        node.on_matches(_matches(k, d))
    assert resets == [3]  # once, at the first frame against the new image
    assert node.counters.get("desired_changes") == 1
    assert node.ctrl.state.frames == 2  # stepped twice since
    assert [s.desired_stamp for s in node.pub_state.sent] == [5.0] * 3 + [6.0] * 2


def test_the_controller_does_not_restart_on_its_first_frames_nor_on_the_files_image():
    node, resets = _controller()
    for k in range(3):
        node.on_matches(_matches(k, None))  # a tracker with --desired FILE
    assert resets == [] and node.counters.get("desired_changes") == 0
    node.on_matches(_matches(3, 9.0))  # then taught
    assert resets == [3]


def test_the_desired_stamp_travels_in_matches_and_state_and_is_absent_by_default():
    m = _matches(3, 1234.5)
    assert MatchesMsg.decode(m.encode()).desired_stamp == 1234.5
    assert b"desired_stamp" not in _matches(3, None).encode()  # the old bytes: unchanged
    st = ControllerStateMsg(
        stamp=1.0,
        seq=2,
        phase="ROTATE",
        reason="",
        xi=0.0,
        s=0.0,
        n_pairs=0,
        vx=0.0,
        vy=0.0,
        omega=0.0,
        desired_stamp=7.0,
    )
    assert ControllerStateMsg.decode(st.encode()).desired_stamp == 7.0


# ---------------------------------------------------------------------- the route's progress
def _route(n: int = 4):
    """A straight route of n keys 1 m apart along x (tiny images: the logic only)."""
    from episervo.route.folder import Route, RouteKey

    keys = [
        RouteKey(image=f"key_{i:03d}.png", t_s=float(i), pose_odom=(float(i), 0.0, 0.0), chosen="")
        for i in range(n)
    ]
    images = [np.zeros((4, 4), np.uint8) for _ in range(n)]
    return Route(name="line", keys=keys, camera=default_camera(), images=images)


def _state(phase: str, desired_stamp, distance=None, seq=0, reason="") -> ControllerStateMsg:
    return ControllerStateMsg(
        stamp=seq / 30,
        seq=seq,
        phase=phase,
        reason=reason,
        xi=0.0,
        s=0.0,
        n_pairs=100,
        vx=0.0,
        vy=0.0,
        omega=0.0,
        distance_estimate=distance,
        desired_stamp=desired_stamp,
    )


def test_the_route_moves_on_within_reach_for_switch_frames_states_of_its_own_key_only():
    from episervo.route import SwitchPolicy
    from episervo_services.route import Progress

    p = Progress(_route(4), SwitchPolicy(switch_frames=2))
    assert p.phase == "EN_ROUTE" and p.step(_state("TRANSLATE", None, 0.0)) is None  # not given
    p.stamp = 10.0
    assert p.step(_state("TRANSLATE", 10.0, 0.01)) is None  # one frame within reach
    assert p.step(_state("TRANSLATE", 10.0, 0.01)) == "switch" and p.k == 1 and p.stamp is None
    p.stamp = 11.0
    # the states still in flight for key 0 are passed over, whatever they say
    assert p.step(_state("DONE", 10.0, 0.0)) is None and p.step(_state("TRANSLATE", 10.0)) is None
    assert p.step(_state("ROTATE", 11.0)) is None
    assert p.step(_state("TRANSLATE", 11.0, 0.9)) is None  # not within reach: 35 cm
    assert p.step(_state("DONE", 11.0, 0.0)) == "switch"  # DONE at an intermediate key: at once
    p.stamp = 12.0
    for d in (0.2, 0.1):
        p.step(_state("TRANSLATE", 12.0, d))
    assert p.k == 3 and p.phase == "LAST_KEY"
    p.stamp = 13.0
    assert p.step(_state("TRANSLATE", 13.0, 0.0)) is None  # the last key: no switching
    assert p.step(_state("DONE", 13.0, 0.0)) == "done" and p.phase == "DONE"
    assert [s["key"] for s in p.switches] == [0, 1, 2]
    assert p.switches[1]["reason"].startswith("reached")
    m = p.message()
    assert (m.key, m.keys_total, m.switches, m.phase) == (3, 4, 3, "DONE")
    assert RouteStateMsg.decode(m.encode()) == m


def test_a_terminal_phase_other_than_done_at_a_key_is_the_route_lost_there():
    from episervo.route import SwitchPolicy
    from episervo_services.route import Progress

    p = Progress(_route(4), SwitchPolicy())
    p.k, p.stamp = 2, 5.0
    what = p.step(_state("FAILED", 5.0, reason="3 usable pairs (< 8)"))
    assert what == "lost" and p.lost == "LOST at key 2: FAILED: 3 usable pairs (< 8)"
    assert p.phase == "LOST" and p.step(_state("TRANSLATE", 5.0, 0.0)) is None  # it stays


def test_the_route_state_ends_a_run_only_at_the_last_keys_done():
    m = RouteStateMsg(
        stamp=0.0,
        route="r",
        key=1,
        keys_total=3,
        phase="EN_ROUTE",
        desired_stamp=5.0,
        switches=1,
        reason="",
    )
    assert not m.ends_run("DONE", 5.0) and m.ends_run("FAILED", 5.0)
    last = msgspec.structs.replace(m, key=2, desired_stamp=6.0, phase="LAST_KEY")
    assert not last.ends_run("DONE", 5.0)  # the key before's, still in flight
    assert last.ends_run("DONE", 6.0) and last.ends_run("STALLED", 6.0)


def test_a_restarted_route_node_carries_on_from_its_state_file_and_refuses_another_routes(
    tmp_path,
):
    from episervo.route import SwitchPolicy
    from episervo.runtime import Counters
    from episervo_services.route import Progress, resume_from, save_progress

    p = Progress(_route(4), SwitchPolicy(switch_frames=1))
    p.stamp = 10.0
    p.step(_state("TRANSLATE", 10.0, 0.0))
    p.stamp = 11.0
    f = tmp_path / "route.state.json"
    save_progress(p, str(f), Counters())
    back, c = Progress(_route(4), SwitchPolicy()), Counters()
    resume_from(back, str(f), c)
    assert (back.k, back.stamp, len(back.switches)) == (1, 11.0, 1) and c.get("resumed") == 1
    other, c = Progress(_route(5), SwitchPolicy()), Counters()
    resume_from(other, str(f), c)
    assert (other.k, other.stamp) == (0, None) and c.get("state_ignored") == 1
    f.write_text("{not json")
    fresh, c = Progress(_route(4), SwitchPolicy()), Counters()
    resume_from(fresh, str(f), c)
    assert fresh.k == 0 and c.get("state_ignored") == 1
