"""Calibrations of the standard tools (OpenCV omnidir, Kalibr, camodocal) and the unified
camera they describe, checked against an independent implementation of the model written
here (it shares no code with episervo.camera)."""

import math

import numpy as np
import pytest

from episervo.camera import (
    HyperbolicCamera,
    UnifiedCamera,
    default_camera,
    load_calibration,
    save_calibration,
)
from episervo.errors import CalibrationError

# a distorted catadioptric camera, as a calibration tool would report it
XI, FU, FV, PU, PV, SKEW = 0.92, 265.0, 262.5, 321.7, 317.2, 0.4
K1, K2, P1, P2 = -0.2, 0.04, 0.001, -0.0007
W, H = 640, 640


def reference_project(P_camera: np.ndarray, skew: float = SKEW) -> np.ndarray:
    """The unified model with radtan distortion, from its definition (Mei 2007; OpenCV
    omnidir): (N, 3) points in the calibration's camera frame -> (N, 2) pixels."""
    out = np.empty((len(P_camera), 2))
    for i, (x, y, z) in enumerate(P_camera):
        n = math.sqrt(x * x + y * y + z * z)
        xs, ys, zs = x / n, y / n, z / n
        mx, my = xs / (zs + XI), ys / (zs + XI)
        r2 = mx * mx + my * my
        radial = 1 + K1 * r2 + K2 * r2 * r2
        dx = 2 * P1 * mx * my + P2 * (r2 + 2 * mx * mx)
        dy = P1 * (r2 + 2 * my * my) + 2 * P2 * mx * my
        xd, yd = mx * radial + dx, my * radial + dy
        out[i] = (FU * xd + skew * yd + PU, FV * yd + PV)
    return out


def scene_points_camera_frame(rng, n: int) -> np.ndarray:
    """Points the mirror sees: in the camera frame (z towards the mirror), directions from
    straight along the axis out to 100 degrees off it, 1-20 m away."""
    off = np.radians(rng.uniform(0, 100, n))
    az = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(1, 20, n)
    return np.column_stack(
        [r * np.sin(off) * np.cos(az), r * np.sin(off) * np.sin(az), r * np.cos(off)]
    )


def write_opencv(path, fmt_skew=SKEW):
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", np.array([[FU, fmt_skew, PU], [0, FV, PV], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[K1, K2, P1, P2]]))
    fs.write("xi", np.array([[XI]]))
    fs.release()


def write_kalibr(path, chain: bool):
    import yaml

    cam = {
        "camera_model": "omni",
        "intrinsics": [XI, FU, FV, PU, PV],
        "distortion_model": "radtan",
        "distortion_coeffs": [K1, K2, P1, P2],
        "resolution": [W, H],
    }
    doc = (
        {
            "cam0": {"camera_model": "pinhole", "intrinsics": [1, 1, 1, 1], "resolution": [4, 4]},
            "cam1": cam,
        }
        if chain
        else cam
    )
    path.write_text(yaml.safe_dump(doc))


def write_camodocal(path):
    path.write_text(
        "%YAML:1.0\n---\nmodel_type: MEI\ncamera_name: omni\n"
        f"image_width: {W}\nimage_height: {H}\n"
        f"mirror_parameters:\n   xi: {XI!r}\n"
        f"distortion_parameters:\n   k1: {K1!r}\n   k2: {K2!r}\n   p1: {P1!r}\n   p2: {P2!r}\n"
        f"projection_parameters:\n   gamma1: {FU!r}\n   gamma2: {FV!r}\n   u0: {PU!r}\n"
        f"   v0: {PV!r}\n"
    )


def files(tmp_path):
    """(name, path, load kwargs, skew the file can carry)."""
    out = []
    for ext in ("yaml", "xml"):
        p = tmp_path / f"omnidir.{ext}"
        write_opencv(p)
        out.append((f"opencv-{ext}", p, {"size": (W, H)}, SKEW))
    p = tmp_path / "camchain.yaml"
    write_kalibr(p, chain=True)
    out.append(("kalibr-camchain", p, {}, 0.0))
    p = tmp_path / "camera.yaml"
    write_kalibr(p, chain=False)
    out.append(("kalibr-camera", p, {}, 0.0))
    p = tmp_path / "camodocal.yaml"
    write_camodocal(p)
    out.append(("camodocal", p, {}, 0.0))
    return out


def test_every_format_projects_as_the_reference_model(tmp_path):
    rng = np.random.default_rng(13)
    Pc = scene_points_camera_frame(rng, 500)
    P_mirror = Pc * np.array([1.0, 1.0, -1.0])  # the mirror frame: the camera's, z flipped
    for name, path, kw, skew in files(tmp_path):
        cam = load_calibration(path, **kw)
        assert isinstance(cam, UnifiedCamera) and (cam.width, cam.height) == (W, H), name
        got = cam.project(P_mirror)
        want = reference_project(Pc, skew)
        assert np.isfinite(got).all(), name
        err = np.abs(got - want).max()
        assert err < 1e-6, (name, err)
        # episervo's own file keeps every value
        own = tmp_path / f"{name}.toml"
        save_calibration(cam, own)
        assert load_calibration(own) == cam


def test_back_projection_inverts_the_distortion_over_the_image(tmp_path):
    """Every 3rd pixel inside the rim: back-projected to a unit ray, projected again, to
    within 1e-6 px."""
    cam = load_calibration(_opencv(tmp_path), size=(W, H))
    cam = cam.with_changes(rim_px=300.0)
    vv, uu = np.mgrid[0:H:3, 0:W:3]
    m = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    m = m[np.hypot(m[:, 0] - PU, m[:, 1] - PV) < 290]
    rays = cam.back_project(m)
    assert np.isfinite(rays).all()
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    err = np.abs(cam.project(rays) - m).max()
    assert err < 1e-6, err
    # beyond the rim: no ray
    assert np.isnan(cam.back_project(np.array([[PU + 305.0, PV]]))).all()


def _opencv(tmp_path):
    p = tmp_path / "omnidir.yaml"
    write_opencv(p)
    return p


def test_the_hyperbolic_camera_is_the_undistorted_unified_one():
    rng = np.random.default_rng(3)
    for cam in (default_camera(), default_camera(720, 720, a=0.03, b=0.025).with_changes(fy=300)):
        u = cam.to_unified()
        P = rng.normal(size=(400, 3)) * np.array([5, 5, 2])
        np.testing.assert_allclose(u.project(P), cam.project(P), atol=1e-9, equal_nan=True)
        m = cam.project(P)
        m = m[np.isfinite(m[:, 0])]
        # same rays: the hyperbolic camera's mirror points, the unified camera's unit rays
        xh, xu = cam.back_project(m), u.back_project(m)
        np.testing.assert_allclose(xh / np.linalg.norm(xh, axis=1, keepdims=True), xu, atol=1e-12)
        np.testing.assert_allclose(u.pixel_azimuths(m), cam.pixel_azimuths(m), atol=1e-12)


def test_bad_files_name_what_is_wrong(tmp_path):
    p = tmp_path / "omnidir.yaml"
    write_opencv(p)
    with pytest.raises(CalibrationError, match="no image size.*--size"):
        load_calibration(p)
    k = tmp_path / "k.yaml"
    k.write_text(
        "cam0:\n  camera_model: pinhole\n  intrinsics: [1, 1, 1, 1]\n  resolution: [4, 4]\n"
    )
    with pytest.raises(CalibrationError, match="no omni camera"):
        load_calibration(k)
    k.write_text("cam0:\n  camera_model: omni\n  intrinsics: [1, 2, 3]\n  resolution: [4, 4]\n")
    with pytest.raises(CalibrationError, match="bad value"):
        load_calibration(k)
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")
    odd = tmp_path / "odd.txt"
    odd.write_text("hello")
    with pytest.raises(CalibrationError, match="unknown calibration format"):
        load_calibration(odd)
    with pytest.raises(CalibrationError, match="inner_px"):
        load_calibration(p, size=(W, H), rim_px=100, inner_px=200)
    garbled = tmp_path / "garbled.yaml"  # OpenCV's own parser refuses it
    garbled.write_text("%YAML:1.0\n---\n: : [\n")
    with pytest.raises(CalibrationError, match="garbled.yaml.*OpenCV cannot parse it"):
        load_calibration(garbled, size=(W, H))


def test_the_mask_hides_the_dead_zone_and_the_sectors():
    cam = HyperbolicCamera(
        a=0.04,
        b=0.02,
        fx=300,
        fy=300,
        cx=319.5,
        cy=319.5,
        rim_px=300,
        inner_px=50,
        sectors_deg=((80, 100),),
    )
    mask = cam.mask_image()
    assert mask[319, 319] == 0  # the camera body
    assert mask[319 + 200, 319] == 0  # straight down in the image: azimuth 90 deg, the mast
    assert mask[319 - 200, 319] == 255 and mask[319, 319 + 200] == 255
    assert mask[0, 0] == 0  # beyond the rim
