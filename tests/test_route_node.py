"""The route node over Zenoh (issue 27): the tracker's desired image from the wire, the
controller's restart on it, the route node's switching and its state; the launch of
deploy/route.toml on a taught route (multiprocess, slow)."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
from pathlib import Path

import msgspec
import numpy as np
import pytest

from episervo.camera import default_camera
from episervo.control import EpipolarController
from episervo.messages import ControllerStateMsg, ImageMsg, MatchesMsg, RouteStateMsg
from episervo.runtime import ZenohOptions

ROOT = Path(__file__).resolve().parents[1]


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

    def lean_news(self):  # as PanoramicTracker: the head's lean, once
        return ""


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
    assert resets == [0, 3]  # its first frame (a fresh controller), then the new image's
    assert node.counters.get("desired_changes") == 1
    assert node.ctrl.state.frames == 2  # stepped twice since
    assert [s.desired_stamp for s in node.pub_state.sent] == [5.0] * 3 + [6.0] * 2


def test_towards_a_routes_intermediate_key_the_controller_runs_as_the_in_process_repeat():
    """The route node's state comes before its key's image: towards an intermediate key the
    controller restarts with en_route_config (no ALIGN after a switch, ROTATE handing over
    at 0.02 rad); the last key, or a state of another image, leaves its configuration as
    launched; a live change of a gain still applies there."""
    from episervo_services.controller import route_config

    node, resets = _controller()
    final = node.params
    rs = RouteStateMsg(
        stamp=0.0,
        route="r",
        key=1,
        keys_total=3,
        phase="EN_ROUTE",
        desired_stamp=6.0,
        switches=1,
        reason="",
        switched=True,
    )
    assert route_config(final, rs, 6.0).initial_alignment is False
    assert route_config(final, rs, 6.0).heading_enter_rad == 0.02
    # a key recovered to after a loss comes from any heading: ALIGN as at the first
    recovered = msgspec.structs.replace(rs, switched=False, recoveries=1)
    assert route_config(final, recovered, 6.0).initial_alignment is final.initial_alignment
    first = msgspec.structs.replace(rs, key=0, switches=0, desired_stamp=5.0, switched=False)
    assert route_config(final, first, 5.0).initial_alignment is final.initial_alignment
    last = msgspec.structs.replace(rs, key=2, phase="LAST_KEY")
    assert route_config(final, last, 6.0) == final and route_config(final, rs, 7.0) == final
    node.route = first
    node.on_matches(_matches(0, 5.0))
    node.route = rs
    node.on_matches(_matches(1, 5.0))  # the route moved on; this frame is still key 0's
    assert node.ctrl.config.heading_enter_rad == 0.02 and node.ctrl.config.initial_alignment
    node.on_matches(_matches(2, 6.0))
    assert node.ctrl.config.initial_alignment is False and node.ctrl.state.phase.value != "ALIGN"
    assert node._reconfigure(final) == 2  # taken where the run is, no ConfigError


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
    assert p.step(_state("DONE", 13.0, 0.0)) == "done" and p.phase == "ARRIVED"
    assert [s["key"] for s in p.switches] == [0, 1, 2]
    assert p.switches[1]["reason"].startswith("reached")
    m = p.message()
    assert (m.key, m.keys_total, m.switches, m.phase) == (3, 4, 3, "ARRIVED")
    assert RouteStateMsg.decode(m.encode()) == m


def test_a_terminal_phase_other_than_done_at_a_key_is_the_route_lost_there():
    from episervo.route import SwitchPolicy
    from episervo_services.route import Progress

    p = Progress(_route(4), SwitchPolicy())
    p.k, p.stamp = 2, 5.0
    what = p.step(_state("FAILED", 5.0, reason="3 usable pairs (< 8)"))
    assert what == "lost" and p.lost == "LOST at key 2: FAILED: 3 usable pairs (< 8)"
    assert p.phase == "LOST" and p.step(_state("TRANSLATE", 5.0, 0.0)) is None  # it stays


def test_a_loss_with_recoveries_left_stands_and_looks_and_the_route_goes_on_from_the_key_found(
    tmp_path,
):
    """A loss at a key is a recovery while there are some left: the route RECOVERING gives
    no key (none resent) and says the loss does not end the run; the key found by ranking
    is served from any heading (not switched to); the loss after the last recovery, or none
    found, ends the route LOST with the reason; a restart resumes the recovery."""
    from episervo.route import SwitchPolicy
    from episervo.route.progress import Progress
    from episervo.runtime import Counters
    from episervo_services.route import resume_from, save_progress

    p = Progress(_route(6), SwitchPolicy(switch_frames=1), max_recoveries=1)
    p.stamp = 5.0
    assert p.step(_state("TRANSLATE", 5.0, 0.0)) == "switch" and p.switched  # to key 1
    p.stamp = 6.0
    assert p.message().recoveries_left == 1
    assert p.step(_state("FAILED", 6.0, reason="3 usable pairs (< 8)")) == "recover"
    m = p.message()
    assert (m.phase, m.key, m.recoveries_left, p.stamp) == ("RECOVERING", 1, 1, None)
    assert not m.ends_run("FAILED", 6.0) and not m.ends_route  # the route will go on
    f = tmp_path / "route.state.json"
    save_progress(p, str(f), Counters())
    back = Progress(_route(6), SwitchPolicy(), max_recoveries=1)
    assert resume_from(back, str(f), Counters()) and back.phase == "RECOVERING"
    p.found(3, 120)  # the best key in view, two past the lost one
    m = p.message()
    assert (m.phase, m.key, m.switched, m.recoveries, m.recoveries_left) == (
        "EN_ROUTE",
        3,
        False,
        1,
        0,
    )
    assert [e["event"] for e in p.events] == ["lost", "recovered"]
    assert p.reach_k == pytest.approx(min(p.reach[3], SwitchPolicy().max_cut_m))  # reached
    p.stamp = 7.0
    assert p.message().ends_run("FAILED", 7.0)  # no recovery left: this loss ends the run
    assert not p.message().ends_run("FAILED", 6.0)  # the lost key's, still in flight
    assert p.step(_state("FAILED", 7.0, reason="xi not decreasing")) == "lost"
    assert p.lost == "LOST at key 3: FAILED: xi not decreasing (after 1 recoveries)"
    assert p.message().ends_route and p.message().recoveries_left == 0
    # recovering, with no key in view for long enough
    q = Progress(_route(6), SwitchPolicy(), max_recoveries=2)
    q.stamp = 1.0
    assert q.step(_state("STALLED", 1.0, reason="no distance estimate for 30 frames")) == "recover"
    q.give_up("no key in view for 600 camera images")
    assert q.lost == (
        "LOST at key 0: STALLED: no distance estimate for 30 frames; no key in view for 600 camera "
        "images"
    )
    assert q.message().ends_route and q.finished


def test_joining_ranks_the_keys_and_starts_at_the_best_in_view():
    """The ranking (episervo.route.ranking) picks, among the keys that share nearly the most
    pairs, the nearest by the derotated residual; with none sharing enough, the most shared;
    a recovery ranks only the keys near the lost one."""
    from episervo.route.progress import Progress
    from episervo.route import SwitchPolicy
    from episervo.route.ranking import RECOVER_WINDOW, pick, window

    pairs = np.array([10, 150, 160, 40, 0])
    resid = np.array([0.3, 0.01, 0.05, 0.2, np.inf])
    assert pick(pairs, resid, 40) == 1  # 150 is within 80 % of 160, and nearer
    assert pick(np.array([5, 30, 12]), np.array([0.1, 0.2, 0.3]), 40) == 1
    assert list(window(100, None)) == list(range(100))
    assert list(window(100, 3)) == list(range(0, 3 + RECOVER_WINDOW + 1))
    p = Progress(_route(4), SwitchPolicy())
    p.joining = True
    assert p.message().phase == "JOINING"
    p.found(2, 150)
    assert (p.k, p.phase, p.events[-1]["event"], p.switched) == (2, "EN_ROUTE", "joined", False)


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
    assert not m.ends_route and msgspec.structs.replace(m, phase="LOST").ends_route
    assert not m.ends_run("FAILED", 4.0)  # the key before's, still in flight
    ranking = msgspec.structs.replace(m, phase="RECOVERING")
    assert not ranking.ends_run("FAILED", 5.0) and not ranking.ends_run("DONE", 5.0)


def test_a_route_node_gone_for_good_leaves_the_run_to_end_as_without_a_route():
    """RouteWatch (the launcher's and the judge's): while the route node speaks, a loss it
    will recover from ends nothing; once it has been silent for stale_states controller
    states and stale_s seconds (killed, not restarted), a terminal state ends the run."""
    from episervo.route.progress import RouteWatch

    w = RouteWatch(stale_states=3, stale_s=0.0)
    assert w.ends_run("FAILED", 1.0, terminal=True)  # no route: as always
    rs = RouteStateMsg(
        stamp=0.0,
        route="r",
        key=1,
        keys_total=3,
        phase="RECOVERING",
        desired_stamp=0.0,
        switches=1,
        reason="",
        recoveries_left=2,
    )
    assert not w.on_route(rs)
    assert [w.ends_run("FAILED", 5.0, terminal=True) for _ in range(3)] == [False, False, True]
    assert not w.on_route(rs) and not w.ends_run("FAILED", 5.0, terminal=True)  # it spoke
    assert w.on_route(msgspec.structs.replace(rs, phase="LOST", lost="LOST at key 1: ..."))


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


# ---------------------------------------------------------------------- the route role
def test_the_route_role_may_give_the_desired_image_and_say_its_progress_and_nothing_else():
    """Its ACL: puts on tracker/desired/set and route/state only; it is not among everyone
    (who may receive all and engage the e-stop), and receives only the controller's state
    the calibration and the camera's images, plus the queries of its own status."""
    from episervo.deploy import access_control
    from episervo.deploy.roles import role

    r = role("route")
    assert r.put == ("tracker/desired/set", "route/state") and r.serve == () and r.node
    acl = access_control("r7")
    rules = {x["id"]: x for x in acl["rules"]}
    subjects = {x["id"]: x["cert_common_names"] for x in acl["subjects"]}
    cn = "route.r7.episervo"
    assert cn not in subjects["everyone"] and subjects["route"] == [cn]
    mine = next(p["rules"] for p in acl["policies"] if p["subjects"] == ["route"])
    assert rules["route-put"]["key_exprs"] == [
        "episervo/r7/tracker/desired/set",
        "episervo/r7/route/state",
    ]
    observe = rules["route-observe"]
    assert observe["flows"] == ["ingress"] and set(observe["key_exprs"]) == {
        "episervo/r7/controller/state",
        "episervo/r7/camera/calibration",
        "episervo/r7/camera/image",  # to rank its keys against the view (join, recover)
        "episervo/r7/_flush/route",
    }
    assert "engage-estop" not in mine and "observe" not in mine
    # no other role may give the desired image (the tracker publishes tracker/desired only)
    assert rules["route-matched"]["messages"] == ["declare_subscriber"]  # its puts find them
    for other in acl["rules"]:
        if (
            other["id"] != "route-put"
            and "put" in other["messages"]
            and "ingress" in other["flows"]
        ):
            assert "episervo/r7/tracker/desired/set" not in other["key_exprs"], other["id"]


def test_a_replay_withholds_the_given_desired_image_as_a_command():
    """A recording of a route run holds the key images on tracker/desired/set: replayed into
    a live robot they would change its goal, so a replay withholds them as it does a teach."""
    from episervo_services.replay import is_command_key

    assert is_command_key("episervo/sim/tracker/desired/set")
    assert not is_command_key("episervo/sim/tracker/desired")  # the announcement: data
    assert not is_command_key("episervo/sim/route/state")


# ---------------------------------------------------------------------- over Zenoh
@pytest.fixture(scope="module")
def taught_route(tmp_path_factory):
    """A 3 m route in the warehouse, taught in process with rendered features (3 keys at a
    spacing of at most 1.5 m), from the scenario's start: the launch's base starts there."""
    from episervo.route import KeyPolicy
    from episervo_sim.route_run import teach_route
    from episervo_sim.scenario import load_scenario

    out = tmp_path_factory.mktemp("taught") / "route"
    sc = load_scenario("warehouse")
    policy = KeyPolicy(max_spacing_m=1.5)
    teach_route(sc, [(-7, 5), (-4, 5)], out, features="rendered", policy=policy)
    return out


class Launch:
    """deploy/route.toml launched on a thread (secure unless ``insecure``) into ``run``, whose
    ``route`` folder is a copy of the taught one."""

    def __init__(
        self,
        route: Path,
        run: Path,
        insecure: bool = False,
        start: str | None = None,
        cover: str | None = None,
    ):
        import shutil

        from episervo.launch import launch

        shutil.copytree(route, run / "route")
        self.run, self.stop = run, threading.Event()
        self.rc: object = None
        file = ROOT / "deploy" / "route.toml"
        if start or cover:  # the base elsewhere, the camera covered for a while
            text = file.read_text()
            base = 'module = "episervo_services.base"\nargs = ['
            camera = 'module = "episervo_services.camera"\nargs = ['
            assert base in text and camera in text
            if start:
                text = text.replace(base, f'{base}"--start", "{start}", ')
            if cover:
                text = text.replace(camera, f'{camera}"--cover", "{cover}", ')
            file = run / "route-launch.toml"
            file.write_text(text)

        def go():
            try:
                self.rc = launch(
                    str(file),
                    out=str(run),
                    quiet=True,
                    stop=self.stop,
                    insecure=insecure,
                )
            except BaseException as exc:  # the test sees it as the launch's result
                self.rc = exc

        self.thread = threading.Thread(target=go, daemon=True)
        self.thread.start()

    def join(self, timeout: float) -> bool:
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.thread.is_alive():  # always end the launch, even when an assertion failed
            self.stop.set()
            self.thread.join(60)

    def metrics(self) -> dict:
        return json.loads((self.run / "metrics.json").read_text())

    def route_record(self) -> dict:
        """The route node's last status (its counters file, written at exit)."""
        return json.loads((self.run / "route.counters.json").read_text())


def _state_file(run: Path) -> dict:
    try:
        return json.loads((run / "route.state.json").read_text())
    except (OSError, ValueError):
        return {}


def _desired_images(run: Path) -> int:
    """Desired images the tracker has taken so far (its log's lines)."""
    try:
        return (run / "tracker.log").read_text(errors="replace").count("desired image set")
    except OSError:
        return 0


def _check_the_end(m: dict, rec: dict, keys_total: int) -> None:
    assert m["verdict"] == "DONE" and m["goal"] == "route", (m["verdict"], m["reason"])
    assert m["converged"] and not m["false_done"] and m["position_error_m"] < 0.01, m
    r = m["route"]
    assert r["keys_total"] == keys_total and r["keys_reached"] == keys_total, r
    assert r["phase"] == "ARRIVED" and r["lost"] is None
    switches = rec["switches"]
    # through every key, in order, each once
    assert [s["key"] for s in switches] == list(range(keys_total - 1)), switches
    assert rec["phase"] == "ARRIVED" and rec["key"] == keys_total - 1


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_route_repeated_over_zenoh_switches_through_every_key_and_ends_at_the_last(
    tmp_path, taught_route
):
    """deploy/route.toml, secure (the route node with its own role): DONE within 1 cm of the
    last key's true pose, the route node through every key in order."""
    from episervo.route.folder import load_route

    n = len(load_route(taught_route).keys)
    with Launch(taught_route, tmp_path / "run") as la:
        assert la.join(600), "the route run did not end"
    assert la.rc == 0, la.rc
    m, rec = la.metrics(), la.route_record()
    _check_the_end(m, rec, n)
    assert rec["counters"].get("keys_given", 0) >= n
    # each key's switch is in metrics.json too (the launch adds every node's last status)
    assert m["services"]["route"]["switches"] == rec["switches"]
    print(
        f"route over Zenoh: {n} keys, DONE {1000 * m['position_error_m']:.2f} mm and "
        f"{m['heading_error_deg']:.4f} deg from the last key; switches "
        + "; ".join(f"key {s['key']} at frame {s['seq']}: {s['reason']}" for s in rec["switches"])
    )


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_route_node_killed_mid_route_is_restarted_and_carries_on_from_its_key(
    tmp_path, taught_route
):
    """SIGKILL the route node once it is at key 1 (of 3): the launch restarts it, it resumes
    at key 1 from route.state.json (the same image and stamp: the tracker and the controller
    carry on), and the run ends DONE at the last key with every key switched once."""
    from episervo.route.folder import load_route
    from conftest import wait_for

    n = len(load_route(taught_route).keys)
    run = tmp_path / "run"
    with Launch(taught_route, run) as la:
        assert wait_for(lambda: _state_file(run).get("key", 0) >= 1, 600), "never at key 1"
        # and the tracker has taken key 1's image (the controller servoes to it)
        assert wait_for(lambda: _desired_images(run) >= 2, 60), "key 1 never reached the tracker"
        at = _state_file(run)
        assert at["key"] == 1 and at["phase"] == "EN_ROUTE", at
        pid = json.loads((run / "pids.json").read_text())["route"]
        os.kill(pid, signal.SIGKILL)
        assert la.join(600), "the route run did not end"
    assert la.rc == 0, la.rc
    m, rec = la.metrics(), la.route_record()
    assert m["restarts"]["route"] == 1, m["restarts"]
    assert rec["counters"].get("resumed") == 1, rec["counters"]  # the restarted node's
    # it gave key 1 again with the same stamp: the tracker kept it, the controller ran on
    tracker, controller = (m["final_counters"][n] for n in ("tracker", "controller"))
    assert tracker.get("desired_unchanged", 0) >= 1 and tracker["desired_images"] == n, tracker
    assert controller["desired_changes"] == n - 1, controller
    _check_the_end(m, rec, n)
    assert rec["switches"][0]["key"] == 0 and math.isclose(
        rec["switches"][0]["t"], at["switches"][0]["t"]
    )  # the switch before the kill, kept
    print(
        f"route node killed at key {at['key']}, resumed there; DONE "
        f"{1000 * m['position_error_m']:.2f} mm from the last key"
    )


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_route_over_zenoh_joins_at_the_key_where_the_robot_stands(tmp_path, taught_route):
    """The base starts beside key 1 (of 3), turned: the route node ranks the keys against the
    first camera image, joins at key 1 and gives it first (key 0 never), and the run ends
    DONE at the last key."""
    from episervo.route.folder import load_route

    route = load_route(taught_route)
    n = len(route.keys)
    x, y, th = route.keys[1].pose_truth
    start = f"{x + 0.1:.3f},{y - 0.08:.3f},{th + 0.3:.4f}"
    with Launch(taught_route, tmp_path / "run", start=start) as la:
        assert la.join(600), "the route run did not end"
    assert la.rc == 0, la.rc
    m, rec = la.metrics(), la.route_record()
    joined = rec["events"][0]
    assert joined["event"] == "joined" and joined["key"] == 1, rec["events"]
    assert joined["pairs"] >= 40 and rec["counters"].get("joins") == 1, rec
    assert [s["key"] for s in rec["switches"]] == list(range(1, n - 1)), rec["switches"]
    assert m["verdict"] == "DONE" and m["converged"] and m["position_error_m"] < 0.01, m
    assert m["final_counters"]["tracker"]["desired_images"] == n - 1  # key 0 never given
    err = 1000 * m["position_error_m"]
    print(f"joined at key 1 with {joined['pairs']} pairs; DONE {err:.2f} mm")


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_route_over_zenoh_recovers_when_its_key_is_hidden_for_5_s(tmp_path, taught_route):
    """The camera covered for 150 frames (5 s at 30 Hz) from frame 140, on the way to key 1
    (key 0 is left at about frame 114, key 1 at 192): the controller
    loses its key, the route node stands RECOVERING (the loss does not end the run), ranks
    the keys near the lost one once the view clears, servoes on from the key it finds (the
    nearest: the key behind, just left, or the one it was going to) and ends DONE at the
    last key, with the loss and the recovery in its record."""
    with Launch(taught_route, tmp_path / "run", cover="140,150") as la:
        assert la.join(600), "the route run did not end"
    assert la.rc == 0, la.rc
    m, rec = la.metrics(), la.route_record()
    events = [e["event"] for e in rec["events"]]
    assert "lost" in events and "recovered" in events, rec["events"]
    lost = next(e for e in rec["events"] if e["event"] == "lost")
    back = next(e for e in rec["events"] if e["event"] == "recovered")
    # it carries on from where it stands (the key behind, if it is the nearer), not the start
    assert back["key"] >= lost["key"] - 1 and back["pairs"] >= 40, rec["events"]
    assert back["t"] - lost["t"] > 0
    assert rec["counters"].get("losses") == 1 and rec["counters"].get("recoveries") == 1
    assert m["verdict"] == "DONE" and m["converged"] and m["position_error_m"] < 0.01, m
    assert m["route"]["recoveries"] == 1 and m["route"]["lost"] is None, m["route"]
    left = {s["key"] for s in rec["switches"]}  # a key left again after the recovery: once
    assert m["route"]["keys_reached"] == len(left) + 1, (m["route"], rec["switches"])
    assert m["route"]["losses"] == 1, m["route"]
    print(f"lost at key {lost['key']} ({lost['reason']}); recovered to key {back['key']}")


@pytest.mark.slow
@pytest.mark.multiprocess
def test_the_route_role_over_the_router_gives_the_desired_image_and_can_do_nothing_else(
    tmp_path,
):
    """Over a deployment's own router, with the route node's certificate: its desired image
    reaches the tracker (a viewer's does not); its Twists, teach and e-stop never reach the
    base or the tracker; it gets the calibration by query but hears no odometry."""
    from conftest import as_role, make_deployment, status_of, wait_for
    from episervo.launch.isolation import tcp_host_port, wait_listening
    from episervo.messages import CalibrationMsg, EstopMsg, OdometryMsg, TeachMsg, TwistMsg
    from test_deploy import Processes

    dep = make_deployment(tmp_path)
    host, port = tcp_host_port(dep.endpoints[0])
    with Processes(dep, tmp_path / "run") as ps:
        router = ps.start("router", "episervo_services.router")
        assert wait_listening(host, port, 30, lambda: router.poll() is None), ps.log("router")
        ps.start("base", "episervo_services.base", "--clock", "realtime", "--scenario", "paper")
        ps.start("camera", "episervo_services.camera", "--clock", "realtime", "--rate", "10")
        ps.start("tracker", "episervo_services.tracker")  # no desired image yet
        lock = threading.Lock()
        heard: dict[str, list] = {"viewer": [], "route": []}
        with (
            as_role(dep, dep.client("viewer"), "viewer") as viewer,
            as_role(dep, dep.node_config("route"), "route-role") as rt,
        ):
            for who, node in (("viewer", viewer), ("route", rt)):
                node.subscribe(
                    node.keys.odom,
                    OdometryMsg,
                    lambda m, w=who: (lock.acquire(), heard[w].append(m), lock.release()),
                )
            assert wait_for(lambda: len(heard["viewer"]) > 3, 60), ps.log("base")

            def tracker() -> dict:
                return status_of(viewer, "tracker")

            assert wait_for(lambda: tracker().get("counters", {}).get("received_Image"), 60)
            cal = rt.query_message(rt.keys.calibration, CalibrationMsg, 10)  # it may read this
            assert cal is not None, "the route role cannot query the calibration"
            img = np.full((cal.height, cal.width), 90, np.uint8)
            img[::7, :] = 200  # something to detect
            img[:, ::11] = 30

            def put_n(node, key, msg, n=10):
                pub = node.publisher(key, block=True)
                for _ in range(n):
                    with lock:
                        seen = len(heard["viewer"])
                    assert wait_for(lambda: len(heard["viewer"]) > seen, 5)
                    pub.put(msg)

            # a viewer's desired image never reaches the tracker; the route role's does
            put_n(viewer, viewer.keys.desired_set, ImageMsg.from_array(img, 1.0, -1), 5)
            put_n(rt, rt.keys.teach, TeachMsg(0.0))
            put_n(rt, rt.keys.cmd_vel, TwistMsg(0.0, -1, 0.5, 0.3, 0.2), 20)
            put_n(rt, rt.keys.estop_engage, EstopMsg(0.0, True, "route"), 5)
            put_n(rt, rt.keys.desired_set, ImageMsg.from_array(img, 2.0, -1), 1)
            assert wait_for(lambda: tracker().get("has_desired"), 30), tracker()
            tr = tracker()["counters"]
            assert tr.get("received_Image", 0) > 0 and tr["desired_images"] == 1, tr
            assert "received_Teach" not in tr, tr
            announced = viewer.query_message(viewer.keys.desired, ImageMsg, 10)
            assert announced is not None and announced.stamp == 2.0  # the route role's
            base = status_of(viewer, "base")["counters"]
            assert "received_Twist" not in base and "received_Estop" not in base, base
            with lock:
                assert not any(m.estop for m in heard["viewer"])
                assert heard["route"] == [], "the route role heard the odometry"


@pytest.mark.slow
@pytest.mark.multiprocess
def test_a_route_taught_with_another_calibration_is_refused_in_one_line_and_nothing_moves(
    tmp_path, taught_route
):
    """The route's calibration.toml is not the camera's (cx 3 px off): the route node says so
    in one line and exits 2, the launch aborts (exit 5), the tracker was never given a key
    and the base never moved."""
    import shutil

    from episervo.camera import load_calibration
    from episervo.camera.files import save_calibration

    spoilt = tmp_path / "spoilt"
    shutil.copytree(taught_route, spoilt)
    cam = load_calibration(spoilt / "calibration.toml")
    save_calibration(cam.with_changes(cx=cam.cx + 3.0), spoilt / "calibration.toml")
    with Launch(spoilt, tmp_path / "run") as la:
        assert la.join(300), "the launch did not end"
    assert la.rc == 5, la.rc
    log = (la.run / "route.log").read_text(errors="replace")
    errors = [ln for ln in log.splitlines() if "taught with another calibration" in ln]
    assert len(errors) == 1 and "cx" in errors[0] and "Traceback" not in log, log
    tracker = (la.run / "tracker.log").read_text(errors="replace")
    assert "desired image set" not in tracker
    base = json.loads((la.run / "base.counters.json").read_text())["counters"]
    assert base.get("applied_nonzero", 0) == 0, base
    print(errors[0].split("error: ", 1)[-1])


@pytest.mark.parametrize(
    "flag, value, says",
    [
        ("--min-rank-pairs", "3", "a number of pairs >= 8"),
        ("--recover-frames", "0", "a number of camera images >= 1"),
        ("--max-recoveries", "x", "a number of recoveries"),
        ("--switch-frames", "0", "a number of states >= 1"),
    ],
)
def test_a_bad_route_node_option_is_refused_before_it_connects(capsys, flag, value, says):
    """Refused by the parser, naming the flag and what it expects (not after looking for a
    router, which would say there is none)."""
    from episervo_services.route import parser

    with pytest.raises(SystemExit) as e:
        parser().parse_args(["--route", "r", flag, value])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}: expected {says}" in err, err
