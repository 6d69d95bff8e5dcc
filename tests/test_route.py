"""Routes: when keys are taken and switched (pure), a route folder on disk and its checks, and
a short route taught and repeated in process (issue 27)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from episervo.camera import default_camera
from episervo.control.types import ControllerState, Phase
from episervo.errors import ConfigError
from episervo.route import KeyPolicy, SwitchPolicy, key_due, switch_due
from episervo.route.folder import Route, RouteKey, load_route, save_route
from episervo.route.keys import chord_deviation
from episervo.route.switching import switch_distances


# ---------------------------------------------------------------------- keys
def test_a_straight_path_has_no_chord_deviation_and_a_corner_has_its_own():
    line = np.column_stack([np.linspace(0, 3, 50), np.zeros(50)])
    assert chord_deviation(line) == pytest.approx(0.0, abs=1e-12)
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])  # the chord is the diagonal
    assert chord_deviation(corner) == pytest.approx(1 / math.sqrt(2))


def test_a_key_is_taken_for_lost_pairs_a_turn_or_spacing_never_before_the_minimum():
    pol = KeyPolicy(min_shared_fraction=0.6, min_pairs=60, max_spacing_m=3.0, min_spacing_m=0.25)
    assert key_due(100, 500, 0.1, pol, chord_m=1.0) is None  # too close to the last key
    assert key_due(400, 500, 1.0, pol) is None
    why = key_due(250, 500, 1.0, pol)
    assert why.startswith("pairs: 250 of the last key's 500") and "50 %" in why
    assert key_due(55, 80, 1.0, pol).startswith("pairs: 55 matched < 60")
    assert key_due(400, 500, 1.0, pol, chord_m=0.05).startswith("turn: ")
    assert key_due(400, 500, 3.0, pol).startswith("spacing: 3.00 m")


@pytest.mark.parametrize(
    "bad, word",
    [
        ({"min_shared_fraction": 1.0}, "min_shared_fraction"),
        ({"max_spacing_m": 0.0}, "max_spacing_m"),
        ({"min_spacing_m": 5.0}, "min_spacing_m"),
        ({"max_chord_deviation_m": -1.0}, "max_chord_deviation_m"),
    ],
)
def test_a_bad_key_policy_names_its_field(bad, word):
    with pytest.raises(ValueError, match=word):
        KeyPolicy(**bad)


# ---------------------------------------------------------------------- switching
def _state(phase: Phase, distance_m: float | None) -> ControllerState:
    st = ControllerState(phase=phase)
    st.arrival = None if distance_m is None else SimpleNamespace(distance_m=distance_m)
    return st


def test_the_next_key_is_taken_when_translating_within_reach_or_at_done():
    assert switch_due(_state(Phase.ROTATE, None), 0.35) is None
    assert switch_due(_state(Phase.TRANSLATE, None), 0.35) is None  # no estimate yet
    assert switch_due(_state(Phase.TRANSLATE, 0.8), 0.35) is None
    assert switch_due(_state(Phase.TRANSLATE, 0.3), 0.35).startswith("in reach: 30.0 cm")
    assert switch_due(_state(Phase.DONE, None), 0.35).startswith("reached")
    assert switch_due(_state(Phase.STALLED, 0.1), 0.35) is None  # an outcome, not a switch


def test_a_switch_cuts_a_turn_by_at_most_max_cut_and_reaches_a_short_leg_halfway():
    pol = SwitchPolicy(switch_distance_m=0.35, max_cut_m=0.03)
    keys = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [4.0, 2.0], [4.0, 2.2], [4.0, 0.0]])
    d = switch_distances(keys, pol)
    assert d[0] == pytest.approx(0.03)  # the first key: the way in is not the route's
    assert d[1] == 0.35  # straight on
    assert d[2] == pytest.approx(0.03)  # a right angle: the cut is d sin(90 deg)
    assert d[3] == pytest.approx(0.1)  # the next leg is 0.2 m: half of it
    assert d[4] == pytest.approx(0.03)  # turning back
    assert d[5] == 0.0  # the last key is arrived at
    for i in range(1, 4):  # the corner a switch cuts: d sin(phi) <= max_cut
        a, b = keys[i] - keys[i - 1], keys[i + 1] - keys[i]
        sin = abs(a[0] * b[1] - a[1] * b[0]) / np.hypot(*a) / np.hypot(*b)
        assert d[i] * sin <= 0.03 + 1e-12


# ---------------------------------------------------------------------- the folder
def _route(n: int = 3, size: int = 96) -> Route:
    cam = default_camera(size, size)
    rng = np.random.default_rng(0)
    keys = [
        RouteKey(
            image=f"key_{i:03d}.png",
            t_s=2.0 * i,
            pose_odom=(float(i), 0.5 * i, 0.1 * i),
            pose_truth=(float(i), 0.5 * i, 0.1 * i),
            chosen="start" if i == 0 else "spacing: 1.00 m travelled (max 3 m)",
        )
        for i in range(n)
    ]
    images = [rng.integers(0, 255, (size, size), dtype=np.uint8) for _ in range(n)]
    return Route(name="t", keys=keys, camera=cam, images=images, length_m=3.0, teach_time_s=6.0)


def test_a_route_folder_round_trips_keys_images_and_calibration(tmp_path):
    r = _route()
    save_route(r, tmp_path / "r")
    back = load_route(tmp_path / "r", camera=r.camera)
    assert [k.image for k in back.keys] == [k.image for k in r.keys]
    assert back.keys[2].pose_odom == r.keys[2].pose_odom and back.keys[0].chosen == "start"
    assert all(np.array_equal(a, b) for a, b in zip(back.images, r.images))
    assert back.length_m == 3.0 and back.features == "rendered"


def _edit(tmp_path, old: str, new: str):
    p = tmp_path / "r" / "route.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize(
    "spoil, expected",
    [
        (lambda d: (d / "key_001.png").unlink(), "key 1: image .*key_001.png is missing"),
        (
            lambda d: _edit(d.parent, 'chosen = "start"', 'chosen = "start"\ncolour = 3'),
            "unknown key key\\[0\\].colour",
        ),
        (lambda d: _edit(d.parent, "version = 1", "version = 9"), "route version 9"),
        (
            lambda d: _edit(d.parent, 'features = "rendered"', 'features = "lidar"'),
            "features must be one of",
        ),
        (
            lambda d: __import__("cv2").imwrite(
                str(d / "key_002.png"), np.zeros((50, 60), np.uint8)
            ),
            "key 2: image key_002.png is 60x50, the route's camera 96x96",
        ),
        (lambda d: (d / "route.toml").unlink(), "no route here"),
    ],
)
def test_a_spoilt_route_folder_is_refused_in_one_line_naming_what(tmp_path, spoil, expected):
    save_route(_route(), tmp_path / "r")
    spoil(tmp_path / "r")
    with pytest.raises(ConfigError, match=expected) as e:
        load_route(tmp_path / "r")
    assert "\n" not in str(e.value)


def test_a_route_taught_with_another_calibration_is_refused_naming_what_differs(tmp_path):
    r = _route()
    save_route(r, tmp_path / "r")
    other = r.camera.with_changes(cx=r.camera.cx + 3.0)
    with pytest.raises(ConfigError, match="taught with another calibration.*cx") as e:
        load_route(tmp_path / "r", camera=other)
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------------- in process
@pytest.fixture(scope="module")
def warehouse_route(tmp_path_factory):
    """A 13 m route with three turns, taught in the warehouse with ideal features."""
    from episervo_sim.route_run import teach_route
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("warehouse").with_run(features="ideal")
    out = tmp_path_factory.mktemp("route") / "r"
    teach_route(sc, [(-7, 5), (-2, 5), (-2, 0), (1.5, -1)], out, features="ideal")
    return sc, out


def test_a_taught_route_has_keys_at_its_turns_and_at_most_the_spacing_apart(warehouse_route):
    sc, out = warehouse_route
    r = load_route(out)
    xy = np.array([k.pose_odom[:2] for k in r.keys])
    gaps = np.hypot(*np.diff(xy, axis=0).T)
    assert gaps.max() <= 3.0 + 0.02 and r.keys[0].chosen == "start"
    assert r.keys[-1].chosen == "end of the route" and abs(r.length_m - 13.3) < 0.1
    assert sum(k.chosen.startswith("turn:") for k in r.keys) >= 3, [k.chosen for k in r.keys]
    # every key is within 1 cm of the taught path (they are poses of it)
    from episervo.route.folder import load_truth_path
    from episervo_sim.route_run import lateral_deviation

    truth = load_truth_path(out)
    assert lateral_deviation(xy, truth[:, 1:3]).max() < 0.01


def test_a_route_repeats_through_every_key_and_ends_at_the_last_within_1_mm(warehouse_route):
    from episervo_sim.route_repeat import repeat_route

    sc, out = warehouse_route
    res = repeat_route(sc, load_route(out))
    m, r = res.metrics, res.metrics["route"]
    assert m["verdict"] == "DONE" and m["converged"] and not m["false_done"], m["reason"]
    assert m["position_error_m"] < 0.001 and abs(m["heading_error_deg"]) < 0.01
    assert r["keys_reached"] == r["keys_total"] and len(r["switches"]) == r["keys_total"] - 1
    assert [s["key"] for s in r["switches"]] == list(range(r["keys_total"] - 1))  # none skipped
    assert r["lateral_rms_m"] <= 0.03 and r["lateral_max_m"] <= 0.10, r
    assert r["mean_speed_ratio"] >= 0.5, r


def test_a_repeat_that_loses_its_key_for_good_says_which_and_stops(warehouse_route, monkeypatch):
    """The camera covered from 10 s on, for good: the controller starves at the key it was
    going to; the robot stands and looks for its route, and after the wait the repeat ends
    LOST at that key with the reason; no key is skipped, nothing is judged as arrived."""
    from episervo_sim.route_repeat import repeat_route

    sc, out = warehouse_route
    _cover(monkeypatch, from_frame=300, frames=None)
    res = repeat_route(sc, load_route(out))
    m, r = res.metrics, res.metrics["route"]
    assert m["verdict"] == "LOST" and not m["converged"] and not m["false_done"]
    k = r["key_at_end"]
    assert 0 < k < r["keys_total"] - 1 and m["reason"].startswith(f"LOST at key {k}: FAILED: ")
    assert "usable pairs" in m["reason"] and "no key in view for 20 s" in m["reason"]
    assert r["keys_reached"] == k == len(r["switches"]) and r["recoveries"] == 0


def _cover(monkeypatch, from_frame: int, frames: int | None):
    """The camera covered (every ideal feature hidden) from frame ``from_frame`` on, for
    ``frames`` frames (None: for good): a person standing in front of it."""
    from episervo_sim import features

    seen = features.IdealFeatures.observe
    clock = {"frames": 0}

    def covered(self, pose):
        m = seen(self, pose)
        clock["frames"] += 1
        f = clock["frames"]
        hidden = f > from_frame and (frames is None or f <= from_frame + frames)
        return m * np.nan if hidden else m

    monkeypatch.setattr(features.IdealFeatures, "observe", covered)


def test_a_key_hidden_for_5_s_is_recovered_and_the_route_ends_within_1_mm(
    warehouse_route, monkeypatch
):
    from episervo_sim.route_repeat import repeat_route

    sc, out = warehouse_route
    _cover(monkeypatch, from_frame=300, frames=150)  # 5 s at 30 Hz, from 10 s on
    m = repeat_route(sc, load_route(out)).metrics
    r = m["route"]
    assert r["losses"] == 1 and r["recoveries"] == 1, r["events"]
    lost = next(e for e in r["events"] if e["event"] == "lost")
    back = next(e for e in r["events"] if e["event"] == "recovered")
    assert "usable pairs" in lost["reason"] and back["after_s"] >= 5.0 - 1.0, r["events"]
    assert back["best"] >= lost["key"] - 1  # it carries on from where it was, not the start
    assert m["verdict"] == "DONE" and m["converged"] and m["position_error_m"] < 0.001


def test_a_repeat_started_halfway_joins_the_route_at_the_key_where_it_stands(warehouse_route):
    from episervo_sim.route_repeat import repeat_route

    sc, out = warehouse_route
    route = load_route(out)
    mid = len(route.keys) // 2
    x, y, th = route.keys[mid].pose_truth
    m = repeat_route(sc, route, start=(x + 0.3, y - 0.2, th + 1.0)).metrics
    r = m["route"]
    assert abs(r["joined_at"] - mid) <= 1, r["join"]
    assert r["join"]["best"] == r["joined_at"] and r["join"]["pairs"] > r["join"]["key0_pairs"]
    assert m["verdict"] == "DONE" and m["converged"], m["reason"]


@pytest.mark.parametrize(
    "argv, expected",
    [
        (
            ["route", "repeat", "NOPE", "--out", "x"],
            "no route here: NOPE does not exist",
        ),
        (["route", "teach", "--via", "1,2", "--out", "x"], "--via needs at least two points"),
        (["route", "teach", "--via", "1,2;a,b", "--out", "x"], "--via point 2 is 'a,b'"),
        (["route", "teach", "--via", "scenario", "--out", "x"], "names no tour"),
    ],
)
def test_a_route_command_with_bad_input_says_it_in_one_line_and_exits_2(
    argv, expected, capsys, tmp_path, monkeypatch
):
    from episervo.cli.main import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x").exists()  # nothing written


def test_a_live_teach_takes_the_start_a_key_past_a_corner_and_the_end():
    """KeyTeacher on rendered frames of a path with a corner, the tracker busy (one frame
    tracked every 0.3 m) while the odometry comes every 5 cm: the corner still takes a
    key at the first frame past it, and every pairs count is against what the key shares."""
    from episervo.route.teacher import KeyTeacher
    from episervo_sim.render import CatadioptricRenderer, build_scene
    from episervo_sim.scenario import load_scenario
    from episervo_sim.world import hall_scene

    sc = load_scenario("paper")
    cam = sc.camera.build()
    rend = CatadioptricRenderer(cam, build_scene(hall_scene(sc.world)), sc.camera.height)
    path = [(2.0 + 0.05 * i, 1.5, 0.0) for i in range(21)]  # 1 m forward
    path += [(3.0, 1.5 + 0.05 * i, 0.0) for i in range(1, 13)]  # then 0.6 m left
    teacher = KeyTeacher(cam)
    whys = []
    for i, pose in enumerate(path):
        if i % 6 == 0 or i == len(path) - 1:
            whys.append(teacher.frame(rend.render(pose), pose, 0.1 * i, pose))
        else:
            teacher.odometry(pose)
    route = teacher.finish("corner")
    chosen = [k.chosen for k in route.keys]
    assert chosen[0] == "start" and route.keys[-1].pose_odom == path[-1], chosen  # ends here
    assert any(c.startswith("turn") for c in chosen), chosen
    assert not any("last key's 0 features" in c for c in chosen), chosen
    turn = next(k for k in route.keys if k.chosen.startswith("turn"))
    assert turn.pose_odom[1] > 1.5  # past the corner, not before it
    assert route.length_m == pytest.approx(1.6, abs=1e-9)
    assert [k.image for k in route.keys] == [f"key_{i:03d}.png" for i in range(len(route.keys))]
    assert len(route.images) == len(route.keys) and route.images[0].shape == (cam.height, cam.width)
    with pytest.raises(ValueError, match="expected"):
        teacher.frame(np.zeros((10, 10), np.uint8), path[-1], 9.0)
    # the tracking behind (one frame at the start only): the robot's last view ends it
    late = KeyTeacher(cam)
    late.frame(rend.render(path[0]), path[0], 0.0)
    for pose in path[1:]:
        late.odometry(pose)
    img = rend.render(path[-1])
    ended = late.finish("late", final=(img, path[-1], 5.0, path[-1]))
    assert [k.chosen for k in ended.keys] == ["start", "end of the route"]
    assert ended.keys[-1].pose_odom == path[-1] and ended.keys[-1].t_s == 5.0
    assert ended.length_m == pytest.approx(1.6, abs=1e-9)
