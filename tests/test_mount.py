"""A misaligned camera head (episervo_sim.mount): the rendered image and the ideal features
are those of the same tilted, offset head, and a perfect mount changes nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from episervo_sim.ideal_camera import IdealCamera
from episervo_sim.mount import Mount, mount_for
from episervo_sim.render import CatadioptricRenderer, build_scene
from episervo_sim.scenario import load_scenario
from episervo_sim.world import hall_scene


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    cam = sc.camera.build()
    return sc, cam, build_scene(hall_scene(sc.world))


def test_a_drawn_mount_has_the_tilt_and_offset_asked_for():
    for seed in range(20):
        m = mount_for(1.0, 2.0, seed)
        axis = m.R_robot_sensor @ np.array([0.0, 0.0, 1.0])  # the head's axis, robot axes
        assert math.degrees(math.acos(axis[2])) == pytest.approx(1.0, abs=1e-9)
        assert math.hypot(*m.offset_m) == pytest.approx(2e-3, abs=1e-12)
        assert np.allclose(m.R_robot_sensor @ m.R_robot_sensor.T, np.eye(3), atol=1e-12)
    assert mount_for(0.0, 0.0, 3) is None
    # the offset turns with the robot: the focus circles the axis
    m = Mount(offset_m=(0.002, 0.0))
    assert m.sensor_pose((1.0, 2.0, math.pi / 2)) == pytest.approx((1.0, 2.002, math.pi / 2))


@pytest.mark.parametrize("seed", [1, 2])
def test_rendered_and_ideal_views_of_a_misaligned_head_agree(paper, seed):
    """Pixels -> the world points the tilted, offset head's renderer sees there -> projected
    back by the ideal camera with the same mount: the same pixels. Without the mount in the
    projection they land elsewhere (the tilt shows, by pixels)."""
    sc, cam, atlas = paper
    mount = mount_for(1.0, 2.0, seed)
    rend = CatadioptricRenderer(cam, atlas, sc.camera.height, azimuth_samples=2048, mount=mount)
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.3, 0.95, 200) * cam.rim_px
    a = rng.uniform(0, 2 * math.pi, 200)
    px = np.column_stack([cam.cx + r * np.cos(a), cam.cy + r * np.sin(a)])
    pose = (1.5, -2.0, 0.7)
    P = rend.world_points(pose, px)
    ok = np.isfinite(P[:, 0])
    assert ok.sum() > 150
    eye = IdealCamera(cam, P[ok], sc.camera.height, mount=mount)
    np.testing.assert_allclose(eye.observe(pose), px[ok], atol=1e-6)
    upright = IdealCamera(cam, P[ok], sc.camera.height).observe(pose)
    assert np.nanmax(np.linalg.norm(upright - px[ok], axis=1)) > 1.0


def test_a_perfect_mount_renders_the_same_image(paper):
    sc, cam, atlas = paper
    plain = CatadioptricRenderer(cam, atlas, sc.camera.height, azimuth_samples=2048)
    mounted = CatadioptricRenderer(
        cam, atlas, sc.camera.height, azimuth_samples=2048, mount=Mount()
    )
    pose = (0.5, 0.5, 0.3)
    assert np.array_equal(plain.render(pose), mounted.render(pose))
    tilted = CatadioptricRenderer(
        cam, atlas, sc.camera.height, azimuth_samples=2048, mount=mount_for(1.0, 0.0, 4)
    )
    assert not np.array_equal(plain.render(pose), tilted.render(pose))
