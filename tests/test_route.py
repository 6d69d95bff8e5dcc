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
    pol = SwitchPolicy(switch_distance_m=0.35)
    assert switch_due(_state(Phase.ROTATE, None), pol) is None
    assert switch_due(_state(Phase.TRANSLATE, None), pol) is None  # no estimate yet
    assert switch_due(_state(Phase.TRANSLATE, 0.8), pol) is None
    assert switch_due(_state(Phase.TRANSLATE, 0.3), pol).startswith("in reach: 30 cm")
    assert switch_due(_state(Phase.DONE, None), pol).startswith("reached")
    assert switch_due(_state(Phase.STALLED, 0.1), pol) is None  # an outcome, not a switch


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
