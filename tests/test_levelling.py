"""The head's lean from turns in place (episervo.tracking.levelling): the geometry, the
leveller on the tracks of a simulated head, and the verification in the robot's axes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from episervo.camera import default_camera
from episervo.tracking.levelling import (
    Leveller,
    robot_from_mirror,
    rotation_axis_angle,
    rotation_between,
    turn_axis,
)
from episervo.tracking.verification import verify
from episervo_sim.mount import Mount


def _rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _scene(rng, n=150) -> np.ndarray:
    """(n, 3) points all around the robot, 2-12 m away, floor to ceiling, world frame."""
    az = rng.uniform(-math.pi, math.pi, n)
    r = rng.uniform(2.0, 12.0, n)
    return np.column_stack([r * np.cos(az), r * np.sin(az), rng.uniform(-0.8, 2.5, n)])


def _rays(points_world, mount: Mount, pose) -> np.ndarray:
    """Unit rays, mirror frame, of the world points seen by the head on ``mount`` with the
    robot at pose (x, y, theta)."""
    x, y, th = pose
    p_robot = (points_world - [x, y, 0.0]) @ _rot_z(th)
    u = mount.to_sensor(p_robot)
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _lean_error_deg(R_used: np.ndarray, mount: Mount) -> float:
    z = np.array([0.0, 0.0, 1.0])
    return math.degrees(math.acos(np.clip((R_used @ z) @ (mount.R_robot_sensor @ z), -1, 1)))


def test_rotation_between_recovers_any_rotation_and_its_axis():
    rng = np.random.default_rng(7)
    for _ in range(50):
        Q = _random_rotation(rng)
        u1 = rng.normal(size=(30, 3))
        u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
        got = rotation_between(u1, u1 @ Q.T)
        assert np.allclose(got, Q, atol=1e-9)
        axis, angle = rotation_axis_angle(Q)
        assert 0.0 <= angle <= math.pi
        assert np.allclose(Q @ axis, axis, atol=1e-9)  # the axis is what Q keeps


def test_robot_from_mirror_takes_the_vertical_to_z_without_turning_about_it():
    rng = np.random.default_rng(3)
    for _ in range(50):
        up = np.array([*rng.normal(scale=0.05, size=2), 1.0])
        R = robot_from_mirror(up)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
        assert np.allclose(R @ (up / np.linalg.norm(up)), [0.0, 0.0, 1.0], atol=1e-12)
        # the smallest rotation: its axis is horizontal (no turn about the vertical)
        axis, _ = rotation_axis_angle(R)
        assert abs(axis[2]) < 1e-9
    assert np.array_equal(robot_from_mirror(np.array([0.0, 0.0, 2.0])), np.eye(3))


@pytest.mark.parametrize("tilt_deg", [0.0, 0.5, 1.0, 3.0])
def test_a_turn_in_place_gives_the_robot_s_vertical_in_the_mirror_frame(tilt_deg):
    rng = np.random.default_rng(11)
    mount = Mount.drawn(tilt_deg, 0.0, rng)
    P = _scene(rng)
    u1 = _rays(P, mount, (0.0, 0.0, 0.3))
    u2 = _rays(P, mount, (0.0, 0.0, 0.3 + math.radians(20.0)))
    u2 += rng.normal(scale=3e-4, size=u2.shape)  # about 0.1 px
    got = turn_axis(u1, u2)
    assert got is not None
    axis, angle, rms, k = got
    assert abs(math.degrees(angle) - 20.0) < 0.05
    assert rms < 1e-3 and k >= 0.9 * len(P)
    # the axis is the robot's vertical seen from the mirror: R^T z
    truth = mount.R_robot_sensor.T @ [0.0, 0.0, 1.0]
    assert math.degrees(math.acos(min(1.0, float(axis @ truth)))) < 0.03


def test_a_translation_a_small_turn_or_few_tracks_give_no_axis():
    rng = np.random.default_rng(5)
    mount = Mount.drawn(1.0, 0.0, rng)
    P = _scene(rng)
    u1 = _rays(P, mount, (0.0, 0.0, 0.0))
    # a drive of 20 cm while turning 10 deg: near and far points move apart, no rotation fits
    assert turn_axis(u1, _rays(P, mount, (0.2, 0.05, math.radians(10.0)))) is None
    # a turn of 2 deg: the axis would be the rays' noise over a small angle
    assert turn_axis(u1, _rays(P, mount, (0.0, 0.0, math.radians(2.0)))) is None
    # eight tracks
    u2 = _rays(P, mount, (0.0, 0.0, 0.4))
    assert turn_axis(u1[:8], u2[:8]) is None
    # tracks in one direction only: over a narrow fan a drive looks like a turn
    fan = np.abs(np.arctan2(u1[:, 1], u1[:, 0])) < 0.3
    assert fan.sum() >= 12
    assert turn_axis(u1[fan], u2[fan]) is None


def _turning_tracks(mount: Mount, rng, frames: int, rate_deg: float):
    """(ids, px) per frame of a head turning in place at rate_deg per frame, default camera."""
    cam = default_camera()
    P = _scene(rng, 200)
    ids = np.arange(len(P))
    for i in range(frames):
        u = _rays(P, mount, (1.0, -2.0, math.radians(rate_deg * i)))
        px = cam.project(u * 5.0) + rng.normal(scale=0.1, size=(len(P), 2))
        ok = np.isfinite(px[:, 0])
        yield ids[ok], px[ok]


def test_the_leveller_finds_a_leaning_head_and_leaves_an_upright_one_alone():
    cam = default_camera()
    rng = np.random.default_rng(2)
    lean = Mount.drawn(1.0, 0.0, rng)
    lv = Leveller(cam, min_tilt_deg=0.2)
    for ids, px in _turning_tracks(lean, rng, 120, 0.5):
        lv.observe(ids, px)
    assert lv.R_robot_mirror is not None and lv.estimate.applied
    assert lv.estimate.turns >= 3
    assert abs(lv.estimate.tilt_deg - 1.0) < 0.05
    assert _lean_error_deg(lv.R_robot_mirror, lean) < 0.05
    upright = Leveller(cam, min_tilt_deg=0.2)
    for ids, px in _turning_tracks(Mount(), rng, 120, 0.5):
        upright.observe(ids, px)
    assert upright.estimate.turns >= 3 and upright.estimate.tilt_deg < 0.05
    assert upright.R_robot_mirror is None and not upright.estimate.applied
    # a robot that never turns teaches nothing
    still = Leveller(cam, min_tilt_deg=0.2)
    for ids, px in _turning_tracks(lean, rng, 60, 0.0):
        still.observe(ids, px)
    assert still.estimate.turns == 0 and still.R_robot_mirror is None


def test_the_verification_in_the_robot_s_axes_keeps_the_pairs_of_a_leaning_head():
    cam = default_camera()
    rng = np.random.default_rng(9)
    mount = Mount.drawn(1.0, 0.0, rng)
    P = _scene(rng, 200)
    goal, here = (0.0, 0.0, 0.0), (2.0, 1.0, math.radians(40.0))
    md = cam.project(_rays(P, mount, goal) * 5.0)
    ma = cam.project(_rays(P, mount, here) * 5.0)
    ok = np.isfinite(md[:, 0]) & np.isfinite(ma[:, 0])
    md, ma = md[ok], ma[ok]
    kw = dict(threshold_rad=4e-3, iterations=2000)
    upright = verify(cam, md, ma, rng=np.random.default_rng(0), **kw)
    levelled = verify(
        cam, md, ma, rng=np.random.default_rng(0), R_robot_mirror=mount.R_robot_sensor, **kw
    )
    assert levelled.all()
    assert upright.mean() < 0.9  # the mirror's own axes are not those of a planar motion


def test_the_lean_goes_in_a_json_status_and_survives_a_new_desired_image():
    import json

    from episervo.tracking import PanoramicTracker

    cam = default_camera()
    rng = np.random.default_rng(4)
    lean = Mount.drawn(1.0, 0.0, rng)
    lv = Leveller(cam, min_tilt_deg=0.2)
    assert json.loads(json.dumps(lv.estimate.status(), allow_nan=False))["tilt_deg"] is None
    for ids, px in _turning_tracks(lean, rng, 60, 0.5):
        lv.observe(ids, px)
    status = json.loads(json.dumps(lv.estimate.status(), allow_nan=False))
    assert status["applied"] and abs(status["tilt_deg"] - 1.0) < 0.1
    img = rng.integers(0, 255, (cam.height, cam.width), dtype=np.uint8)
    first = PanoramicTracker(cam, img, leveller=lv)
    second = PanoramicTracker(cam, img[::-1].copy(), leveller=first.leveller)
    assert second.leveller is lv and np.array_equal(
        second.leveller.R_robot_mirror, lv.R_robot_mirror
    )
    assert len(lv._recent) == 0  # the old image's track ids are forgotten
    fresh = PanoramicTracker(cam, img)
    assert fresh.leveller is not lv and fresh.leveller.R_robot_mirror is None


def test_the_tracker_finds_the_lean_of_a_rendered_head_turning_in_place():
    """Rendered paper hall, the head leaning 1 deg: turning in place 1 deg a frame, the
    tracker measures the lean from its own corners, applies it, and gives the pairs as an
    upright head sees them (their rays in the robot's axes)."""
    from episervo.tracking import PanoramicTracker
    from episervo_sim.mount import mount_for
    from episervo_sim.scenario import load_scenario
    from episervo_sim.virtual_camera import VirtualCamera

    sc = load_scenario("paper").with_run(mount_tilt_deg=1.0, mount_offset_mm=2.0, seed=3)
    vcam = VirtualCamera(sc, rng=np.random.default_rng(0))
    mount = mount_for(1.0, 2.0, 3)
    x, y, th = sc.goal
    trk = PanoramicTracker(vcam.camera, vcam.desired_image(sc.goal))
    news = []
    for i in range(1, 121):  # a turn of 120 deg, then back to the goal heading
        step = i if i <= 60 else 120 - i
        trk.step(vcam.image((x, y, th + math.radians(2.0 * step))))
        news.append(trk.lean_news())
    lv = trk.leveller
    assert lv.estimate.applied and lv.estimate.turns >= 3
    assert _lean_error_deg(lv.R_robot_mirror, mount) < 0.15
    assert sum(bool(n) for n in news) == 1 and "leans" in "".join(news)
    # back at the goal: the pairs given are those of an upright head, desired and current alike
    m = trk.step(vcam.image(sc.goal))
    assert len(m.ids) >= 8
    raw = trk.desired_kp[m.ids]
    cam = vcam.camera
    up_rays = cam.back_project(m.desired_px)
    want = cam.back_project(raw) @ lv.R_robot_mirror.T
    cos = np.sum(unit(up_rays) * unit(want), axis=1)
    assert np.nanmin(cos) > math.cos(1e-6)
    assert np.nanmedian(np.linalg.norm(m.current_px - m.desired_px, axis=1)) < 0.5


def unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_an_upright_head_gets_the_same_pairs_with_the_leveller_as_without():
    """The leveller reads an upright head's lean near zero and never applies it: every
    frame's pairs are those of the tracker without it, bit for bit."""
    from episervo.tracking import PanoramicTracker, TrackerConfig
    from episervo_sim.scenario import load_scenario
    from episervo_sim.virtual_camera import VirtualCamera

    sc = load_scenario("paper")
    vcam = VirtualCamera(sc, rng=np.random.default_rng(0))
    x, y, th = sc.goal
    desired = vcam.desired_image(sc.goal)
    on = PanoramicTracker(vcam.camera, desired, TrackerConfig(level=True))
    off = PanoramicTracker(vcam.camera, desired, TrackerConfig(level=False))
    assert off.leveller is None and off.lean_status() is None
    for i in range(1, 91):  # a turn of 90 deg, then a drive with a slow turn
        pose = (
            (x, y, th + math.radians(1.5 * i))
            if i <= 60
            else (x + 0.01 * (i - 60), y, th + math.radians(90.0 - 0.2 * (i - 60)))
        )
        img = vcam.image(pose)
        a, b = on.step(img), off.step(img)
        assert np.array_equal(a.ids, b.ids) and np.array_equal(a.current_px, b.current_px)
        assert np.array_equal(a.desired_px, b.desired_px)
    assert on.leveller.estimate.turns >= 3
    assert on.leveller.estimate.tilt_deg < 0.3 and not on.leveller.estimate.applied
