"""The building world (issue 27): interior walls hide what is behind them in the ideal features
and in the rendered ray cast, the base cannot drive through a wall, the tour's clearance and
counts, the old worlds' points unchanged, bad floor-plan entries said in one line."""

import hashlib
import math
from dataclasses import replace

import numpy as np
import pytest

from episervo.camera import default_camera
from episervo.control import EpipolarController, Twist
from episervo.errors import ConfigError
from episervo_sim.floorplan import occluded, path_summary
from episervo_sim.ideal_camera import IdealCamera
from episervo_sim.render import CatadioptricRenderer, build_scene
from episervo_sim.render.hall import cast_vertical
from episervo_sim.runner import run_scenario
from episervo_sim.scenario import load_scenario, scenario_from_dict
from episervo_sim.world import floor_plan, hall_points, hall_scene


@pytest.fixture(scope="module")
def building():
    return load_scenario("building")


@pytest.fixture(scope="module")
def atlas(building):
    return build_scene(hall_scene(building.world))


# in the south-east room, below the doorway at (7, -1) to the corridor
EYE = (7.0, -3.0)
THROUGH_DOOR = (7.0, 0.94)  # on the corridor's north wall, seen through the doorway
BEHIND_WALL = (9.0, 0.94)  # the same wall, behind the corridor's south wall from EYE


def test_old_worlds_points_are_unchanged():
    # sha1 of the (N, 3) float64 points before the building existed
    want = {
        "paper": "98121f2ac087fe5cc821bb837b41f5fc039ec979",
        "warehouse": "56453c89938e612cbcaf4d08c19b8c087b45aead",
    }
    for name, digest in want.items():
        sc = load_scenario(name)
        assert hashlib.sha1(hall_points(sc.world).tobytes()).hexdigest() == digest, name
        assert not floor_plan(sc.world).has_obstacles  # its pillars: the rendered hall's only


def test_a_wall_hides_a_point_a_doorway_shows_it(building):
    plan = floor_plan(building.world)
    pts = np.array(
        [
            [*THROUGH_DOOR, 1.2],
            [*BEHIND_WALL, 1.2],
            [5.0, 6.0, 1.2],
            [10.0, -7.95, 1.2],
            [14.0, -3.0, 1.2],
        ]
    )
    hidden = occluded(plan, EYE, pts[:, :2])
    # through the door; behind the corridor wall; two walls away; a shelving face in the room
    # turned towards the eye (on it, not behind it); the room's outer wall (behind its skin)
    assert hidden.tolist() == [False, True, True, False, False]
    cam = building.camera.build()
    eye = IdealCamera(cam, pts, building.camera.height, plan=plan)
    m = eye.observe((*EYE, 0.3))
    assert np.isfinite(m[[0, 3, 4]]).all() and np.isnan(m[[1, 2]]).all()
    # a pillar hides what is behind it too (the north room's at (-2, 5))
    assert occluded(plan, (-2.0, 3.0), np.array([[-2.0, 7.9]])).tolist() == [True]


def test_points_on_faces_turned_away_are_hidden_as_the_full_test_says(building):
    from episervo_sim.floorplan import normals_at

    plan = floor_plan(building.world)
    pts = hall_points(building.world)[:, :2]
    normals = normals_at(plan, pts)
    assert np.all(np.abs(np.hypot(normals[:, 0], normals[:, 1]) - 1) < 1e-12)
    for eye in [EYE, (0.0, 0.0), (-9.5, 4.0), (-12.0, -7.0), (3.7, 5.0)]:
        full = occluded(plan, eye, pts)
        assert (occluded(plan, eye, pts, normals) == full).all(), eye
        assert 0.3 < full.mean() < 0.98


def test_the_building_points_lie_on_faces_none_inside_a_solid(building):
    from episervo_sim.floorplan import clearance

    pts = hall_points(building.world)
    assert 2000 < len(pts) < 4000
    d, _ = clearance(floor_plan(building.world), pts[:, :2])
    assert np.all(np.abs(d) < 1e-6)  # on a face or an outer wall
    assert pts[:, 2].min() >= building.world.z_min and pts[:, 2].max() <= building.world.z_max


def test_each_room_paints_its_faces_and_its_stretch_of_the_outer_walls(building):
    plan = floor_plan(building.world)
    skins = np.flatnonzero(plan.face_solid < 0)
    assert len(skins) == 11  # the corridor's two ends, three walls of each corner room, ...
    for f in range(len(plan.faces)):
        x0, y0, x1, y1 = plan.faces[f]
        # the room on the face's outward side
        L = math.hypot(x1 - x0, y1 - y0)
        mx, my = (x0 + x1) / 2 + 0.02 * (y1 - y0) / L, (y0 + y1) / 2 - 0.02 * (x1 - x0) / L
        room = plan.room_at(mx, my)
        if room is not None:
            assert (plan.face_texture[f], plan.face_gain[f]) == (room.texture, room.gain)
        if f in skins:
            assert room is not None  # turned into the hall, along an outer wall
            assert abs(abs(x0) - 14.0) < 1e-5 or abs(abs(y0) - 9.0) < 1e-5


def test_no_face_lies_on_another_solids_face(building):
    """A wall ending on another ends inside it: a face on another's face would draw a strip
    of its own texture in that wall."""
    from episervo_sim.floorplan import _rect_distance

    plan = floor_plan(building.world)
    own = plan.face_solid >= 0
    f = plan.faces[own]
    mid = 0.5 * (f[:, :2] + f[:, 2:])
    d = _rect_distance(plan, mid)
    d[np.arange(len(f)), plan.face_solid[own]] = np.inf  # not its own solid
    assert not np.any(np.abs(d) < 1e-4)


def _brute_force_cast(atlas, px, py, alpha):
    """Every face against every ray, no azimuth windows: the reference of the cast."""
    from episervo_sim.render.hall import SceneAtlas

    bare = SceneAtlas(
        scene=atlas.scene,
        atlas_bgr=None,
        atlas_gray=None,
        vertical_offsets=None,
        floor_offset=(0, 0),
        ceiling_offset=(0, 0),
        pillar_xyr=atlas.pillar_xyr,
    )
    D, S, U = cast_vertical(bare, px, py, alpha)
    f = atlas.faces
    c, s = np.cos(alpha)[:, None], np.sin(alpha)[:, None]
    ax, ay, ex, ey = f[:, 0] - px, f[:, 1] - py, f[:, 2] - f[:, 0], f[:, 3] - f[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        den = c * ey - s * ex
        t = (ax * ey - ay * ex) / den
        u = (ax * s - ay * c) / den
    t = np.where((t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    k = np.argmin(t, axis=1)
    tk = t[np.arange(len(alpha)), k]
    nearer = tk < D
    return np.where(nearer, tk, D), np.where(nearer, 4 + len(atlas.pillar_xyr) + k, S)


@pytest.mark.parametrize("pose", [(7.0, -3.0, 0.3), (0.0, 0.0, -2.0), (-9.5, 3.4, 1.0)])
def test_the_windowed_cast_is_the_brute_force_cast(atlas, pose):
    K = 4096
    th = pose[2]
    alpha = th + np.arange(K) * (2 * math.pi / K)
    D, S, _ = cast_vertical(atlas, pose[0], pose[1], alpha, circle_from=th)
    D0, S0 = _brute_force_cast(atlas, pose[0], pose[1], alpha)
    np.testing.assert_allclose(D, D0, rtol=1e-12)
    assert (S == S0).mean() > 0.999  # (ties at a corner may take either face)
    # and the general path (any azimuths, as ground truth casts them)
    D2, _, _ = cast_vertical(atlas, pose[0], pose[1], alpha)
    np.testing.assert_allclose(D2, D0, rtol=1e-12)


def test_a_rendered_ray_hits_the_wall_not_the_room_behind(building, atlas):
    cam = default_camera(160, 160)
    rend = CatadioptricRenderer(cam, atlas, building.camera.height, azimuth_samples=2048)
    pose = (*EYE, 0.0)
    for target, want_y in ((BEHIND_WALL, -1.06), (THROUGH_DOOR, 0.94)):
        az = math.atan2(target[1] - EYE[1], target[0] - EYE[0])
        hit = rend.world_points_along(pose, np.array([az]), np.array([0.0]))[0]
        assert hit[1] == pytest.approx(want_y, abs=1e-9), target
    img = rend.render(pose)
    assert img.shape == (160, 160) and img.std() > 10


def _drive_straight(monkeypatch, scenario, vx):
    """The loop with a controller that only ever says: drive ahead at vx m/s."""
    monkeypatch.setattr(EpipolarController, "step", lambda self, *a, **k: Twist(vx=vx))
    return run_scenario(scenario.with_run(max_time_s=20.0)).metrics


def test_driving_into_a_wall_is_a_collision_not_a_passage(building, monkeypatch):
    r = building.run.robot_radius_m
    m = _drive_straight(monkeypatch, replace(building, start=(5.0, -3.0, math.pi / 2)), 0.4)
    assert m["verdict"] == "COLLIDED" and m["collisions"] == 1 and not m["false_done"]
    assert "wall 1" in m["reason"], m["reason"]
    x, y, _ = m["final_pose"]
    assert y == pytest.approx(-1.06 - r, abs=1e-6) and x == pytest.approx(5.0)
    # through the doorway at (7, -1): across the corridor, to its north wall
    m = _drive_straight(monkeypatch, replace(building, start=(7.0, -3.0, math.pi / 2)), 0.4)
    assert m["verdict"] == "COLLIDED" and "wall 0" in m["reason"], m["reason"]
    assert m["final_pose"][1] == pytest.approx(0.94 - r, abs=1e-6)


def test_a_rendered_run_into_a_wall_collides_before_the_renderer_sees_it(building, monkeypatch):
    small = replace(building.camera, width=240, height_px=240)  # a fast renderer
    sc = replace(building, start=(5.0, -3.0, math.pi / 2), camera=small)
    sc = sc.with_run(features="rendered")
    m = _drive_straight(monkeypatch, sc, 0.4)
    assert m["verdict"] == "COLLIDED" and "wall 1" in m["reason"], m["reason"]
    assert m["final_pose"][1] == pytest.approx(-1.06 - building.run.robot_radius_m, abs=1e-6)


def test_a_start_inside_a_box_is_a_config_error(building):
    with pytest.raises(ConfigError, match="start pose .* inside the box 8"):
        run_scenario(replace(building, start=(3.0, -3.0, 0.0)))


def test_the_tour_is_long_clear_and_through_rooms_and_doors(building):
    s = path_summary(floor_plan(building.world), building.route)
    assert s["length_m"] >= 100.0
    assert s["turns"] >= 6 and s["doors"] >= 5
    assert "corridor" in s["rooms"] and len(set(s["rooms"]) - {"corridor"}) >= 4
    assert s["min_clearance_m"] >= 0.45, s
    assert building.route[0] == building.start[:2] and building.route[-1] == building.goal[:2]


@pytest.mark.parametrize(
    "world,says",
    [
        ({"walls": [[0.0, 0.0, 1.0]]}, "world.walls[0]"),
        ({"walls": [[0.0, 0.0, 30.0, 0.0]]}, "world.walls[0]"),
        ({"walls": [[0.0, -5.0, 0.0, 5.0]], "doors": [[3.0, 3.0, 1.0]]}, "world.doors[0]"),
        ({"walls": [[0.0, -5.0, 0.0, 5.0]], "doors": [[0.0, 4.8, 1.0]]}, "world.doors[0]"),
        ({"boxes": [[0.0, 0.0, -1.0, 1.0]]}, "world.boxes[0]"),
        ({"boxes": [[1.0, 1.0, 0.5, 0.5], "x"]}, "world.boxes[1]"),
        ({"boxes": [[1.0, 1.0, 0.5, 0.5]], "rooms": [{"rect": [0, 0, 1]}]}, "world.rooms[0]"),
    ],
)
def test_a_bad_floor_plan_entry_is_one_clear_line(world, says):
    d = {"world": world, "goal": {"pose": [0, 0, 0]}, "start": {"pose": [1, 1, 0]}}
    with pytest.raises(ConfigError) as exc:
        scenario_from_dict(d)
    assert says in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "route,says",
    [([[0, 0]], "route.via"), ([[0, 0], [1, "a"]], "route.via[1]"), ([[0, 0], [99, 0]], "via[1]")],
)
def test_a_bad_route_is_one_clear_line(route, says):
    d = {"route": {"via": route}, "goal": {"pose": [0, 0, 0]}, "start": {"pose": [1, 1, 0]}}
    with pytest.raises(ConfigError, match=says.replace("[", r"\[").replace("]", r"\]")):
        scenario_from_dict(d)


def test_the_single_goal_run_converges_with_ideal_features(building):
    m = run_scenario(building).metrics
    assert m["verdict"] == "DONE" and m["converged"] and m["collisions"] == 0, m["reason"]
    assert m["position_error_m"] < 0.01 and abs(m["heading_error_deg"]) < 0.1
