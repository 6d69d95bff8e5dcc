"""Camera model: round trips, the mirror surface, the unified model, the field of view, files."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from episervo.camera import (
    HyperbolicCamera,
    calibration_dict,
    default_camera,
    load_calibration,
    save_calibration,
)
from episervo.errors import CalibrationError, InputError

from conftest import random_scene_points

cameras = st.builds(
    lambda a, ratio, f, cx, cy: HyperbolicCamera(
        a=a, b=a * ratio, fx=f, fy=f * 1.01, cx=cx, cy=cy, width=640, height=640
    ),
    st.floats(0.01, 0.08),
    st.floats(0.3, 1.5),
    st.floats(200, 3000),
    st.floats(300, 340),
    st.floats(300, 340),
)


def mirror_residual(cam, x):
    return (x[:, 2] + cam.e) ** 2 / cam.a**2 - (x[:, 0] ** 2 + x[:, 1] ** 2) / cam.b**2 - 1


@settings(max_examples=40, deadline=None)
@given(cam=cameras, seed=st.integers(0, 2**31))
def test_projection_round_trip_and_surface(cam, seed):
    rng = np.random.default_rng(seed)
    P = random_scene_points(rng, 200, default_camera())
    x = cam.to_mirror(P)
    ok = np.isfinite(x[:, 0])
    assert ok.sum() > 50
    x = x[ok]
    # every mirror point lies on the mirror sheet around the focus
    np.testing.assert_allclose(mirror_residual(cam, x), 0.0, atol=1e-9)
    assert np.all(x[:, 2] + cam.e >= cam.a - 1e-12)
    # the mirror point is on the ray of the scene point, on the same side of the focus
    u = P[ok] / np.linalg.norm(P[ok], axis=1, keepdims=True)
    v = x / np.linalg.norm(x, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", u, v), 1.0, atol=1e-12)
    # pixel -> mirror -> pixel and mirror -> pixel -> mirror
    m = cam.pixel_from_mirror(x)
    xb = cam.back_project(m)
    np.testing.assert_allclose(xb, x, atol=1e-12)
    np.testing.assert_allclose(cam.pixel_from_mirror(xb), m, atol=1e-8)


def test_back_projection_lies_on_mirror(camera):
    rng = np.random.default_rng(3)
    r = rng.uniform(0, camera.rim_px, 500)
    a = rng.uniform(-np.pi, np.pi, 500)
    m = np.column_stack([camera.cx + r * np.cos(a), camera.cy + r * np.sin(a)])
    x = camera.back_project(m)
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(mirror_residual(camera, x), 0.0, atol=1e-9)
    np.testing.assert_allclose(camera.project(x * 7.0), m, atol=1e-8)


def test_agrees_with_unified_sphere_model(camera):
    """Mei's model with z flipped (z_mei = -z_mirror) is the same camera."""
    rng = np.random.default_rng(11)
    P = random_scene_points(rng, 1000, camera)
    m = camera.project(P)
    xi = camera.unified_xi
    gx, gy = camera.unified_gamma
    s = P / np.linalg.norm(P, axis=1, keepdims=True)
    zm = -s[:, 2]
    u = gx * s[:, 0] / (zm + xi) + camera.cx
    v = gy * s[:, 1] / (zm + xi) + camera.cy
    ok = np.isfinite(m[:, 0])
    assert ok.sum() > 900
    np.testing.assert_allclose(m[ok], np.column_stack([u, v])[ok], atol=1e-9)


def test_points_without_image_are_nan(camera):
    P = np.array(
        [
            [0.0, 0.0, 5.0],  # straight up: through the mirror's hole
            [1.0, 0.0, 1.0],  # 45 deg up: above the rim (15 deg)
            [1.0, 0.0, 0.0],  # horizontal: visible
            [0.0, 0.0, 0.0],
        ]
    )  # the focus itself
    m = camera.project(P)
    assert np.isnan(m[0]).all() and np.isnan(m[1]).all() and np.isnan(m[3]).all()
    assert np.isfinite(m[2]).all()
    far = np.array([[camera.cx + camera.rim_px + 5, camera.cy]])
    assert np.isnan(camera.back_project(far)).all()


def test_default_camera_rim_fills_image(camera):
    assert camera.rim_px >= 0.48 * min(camera.width, camera.height)
    assert math.isclose(math.degrees(camera.elevation_at_radius(camera.rim_px)), 15.0, abs_tol=1e-6)


def test_bad_shapes_raise(camera):
    with pytest.raises(InputError, match="shape"):
        camera.project(np.zeros((4, 2)))
    with pytest.raises(InputError, match="shape"):
        camera.back_project(np.zeros((4, 3)))
    with pytest.raises(CalibrationError, match="a must be"):
        HyperbolicCamera(a=-1, b=0.02, fx=1, fy=1, cx=0, cy=0)
    with pytest.raises(CalibrationError, match="fx"):
        HyperbolicCamera(a=0.04, b=0.02, fx=float("nan"), fy=1, cx=0, cy=0)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_calibration_file_round_trip(tmp_path, camera, suffix):
    p = tmp_path / f"cal{suffix}"
    save_calibration(camera, p)
    back = load_calibration(p)
    assert back == camera


def test_calibration_file_errors(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = not [toml")
    with pytest.raises(CalibrationError, match="not a valid"):
        load_calibration(bad)
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"mirror": {"a": 0.04, "b": 0.02}}))
    with pytest.raises(CalibrationError, match="missing key 'intrinsics'"):
        load_calibration(partial)
    neg = tmp_path / "neg.json"
    d = calibration_dict(default_camera())
    d["mirror"]["b"] = -3
    neg.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="b must be"):
        load_calibration(neg)


def test_pixel_from_direction_matches_projection(camera):
    rng = np.random.default_rng(8)
    P = random_scene_points(rng, 300, camera)
    d = P / rng.uniform(0.5, 3.0, (300, 1))  # any norm
    np.testing.assert_allclose(camera.pixel_from_direction(d), camera.project(P), atol=1e-9)
    up = camera.pixel_from_direction(np.array([[0.0, 0.0, 1.0]]))
    assert np.isnan(up).all()  # no mirror point straight up
    grid = camera.pixel_from_direction(P.reshape(30, 10, 3))
    assert grid.shape == (30, 10, 2)
    np.testing.assert_allclose(
        camera.pixel_from_direction(d[7]), camera.project(P)[7], atol=1e-9
    )  # the single-vector path
