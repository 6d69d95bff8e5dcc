"""The virtual camera's imperfections (episervo_sim.render.realism): each one does what it says, is
off at zero, and runs are repeatable."""

import dataclasses

import numpy as np
import pytest

from episervo.errors import ConfigError
from episervo_sim.render.realism import PRESETS, Realism, realism_from
from episervo_sim.scenario import load_scenario, scenario_from_dict
from episervo_sim.virtual_camera import VirtualCamera

POSE = (5.0, 3.0, 0.4)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def frames(sc, n=3, pose=POSE):
    v = VirtualCamera(sc)
    return v, [v.image(pose) for _ in range(n)]


def test_the_paper_scenario_has_none(paper):
    assert paper.realism == Realism() and not paper.realism.active
    v, (a, b, _) = frames(paper)
    np.testing.assert_array_equal(a, b)  # no noise: the same frame twice
    np.testing.assert_array_equal(v.desired_image(paper.goal), v.renderer.render(paper.goal))


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(Realism)])
def test_each_imperfection_changes_the_image(paper, field):
    value = getattr(PRESETS["harsh"], field)
    sc = paper.with_realism(Realism(**{field: value}))
    v = VirtualCamera(sc)
    base = v.renderer.render(POSE).astype(float)
    if field == "exposure_s":  # motion blur needs motion: a turn between frames
        v.image((POSE[0], POSE[1], POSE[2] - 0.1))
    if field == "gain_drift":  # a slow drift: some seconds into the run
        v.frames = 150
    if field == "people":  # walk until someone is in view
        for _ in range(300):
            img = v.image(POSE)
            if np.abs(img.astype(float) - base).max() > 0:
                break
    img = v.image(POSE).astype(float)
    assert np.abs(img - base).mean() > 0.05, field


def test_lighting_change_dims_the_run_not_the_taught_image(paper):
    sc = paper.with_realism(Realism(lighting_change=True))
    v = VirtualCamera(sc)
    taught, run = v.desired_image(POSE).astype(float), v.image(POSE).astype(float)
    inside = v.camera.mask_image() > 0
    ratio = run[inside].mean() / taught[inside].mean()
    assert 0.45 < ratio < 0.62, ratio  # 60 % overall, one lamp off on top
    np.testing.assert_array_equal(taught, v.renderer.render(POSE))


def test_people_cover_at_most_a_fifth_of_the_image(paper):
    sc = paper.with_realism(Realism(people=12))
    v = VirtualCamera(sc)
    fractions = [
        v.people.draw(np.zeros((640, 640), np.uint8), v.camera, POSE, 1.0, t)
        for t in np.arange(0, 30, 0.5)
    ]
    assert max(fractions) <= 0.2 and max(fractions) > 0.01, max(fractions)


def test_body_and_mast_are_in_the_calibration_mask(paper):
    sc = paper.with_realism(Realism(body_radius_px=50, mast_deg=10))
    v, (img, *_) = frames(sc, 1)
    assert v.camera.inner_px == 50 and v.camera.sectors_deg == ((175.0, 185.0),)
    cx, cy = int(v.camera.cx), int(v.camera.cy)
    assert img[cy, cx] == 8 and img[cy, cx - 150] == 8  # the body, the mast behind
    assert v.camera.mask_image()[cy, cx - 150] == 0


def test_runs_are_repeatable(paper):
    sc = paper.with_realism(PRESETS["realistic"])
    _, a = frames(sc)
    _, b = frames(sc)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_presets_scenario_tables_and_bad_values():
    assert realism_from("realistic", people=4).people == 4
    with pytest.raises(ConfigError, match="realism must be one of"):
        realism_from("gritty")
    with pytest.raises(ConfigError, match="unknown realism field"):
        realism_from("none", smog=1)
    with pytest.raises(ConfigError, match="jpeg_quality"):
        Realism(jpeg_quality=101)
    with pytest.raises(ConfigError, match=">= 0"):
        Realism(read_noise=-1)
    d = {
        "goal": {"pose": [0, 0, 0]},
        "start": {"pose": [1, 1, 0]},
        "realism": {"preset": "harsh", "people": 1},
    }
    sc = scenario_from_dict(d)
    assert sc.realism == dataclasses.replace(PRESETS["harsh"], people=1)
    d["realism"] = {"preset": "harsh", "fog": 1}
    with pytest.raises(ConfigError, match="fog"):
        scenario_from_dict(d)


def test_motion_blur_sets_in_at_a_pixel(paper):
    """The image moving 1.5 px during the exposure is visibly smoother (sub-frames along the
    motion); moving 0.7 px it is all but the sharp frame (a box that short has a variance of
    0.04 px^2, added to the defocus as a Gaussian)."""
    import cv2

    sc = paper.with_realism(Realism(exposure_s=0.004))
    frac = 0.004 * sc.run.rate_hz

    def sharpness(img):
        return float(np.abs(cv2.Laplacian(img.astype(np.float32), cv2.CV_32F)).mean())

    got = {}
    for blur_px in (0.7, 1.5):
        v = VirtualCamera(sc)
        dth = blur_px / (frac * v.camera.rim_px)
        still = v.image(POSE, still=True)
        np.testing.assert_array_equal(still, v.renderer.render(POSE))
        pose = (POSE[0], POSE[1], POSE[2] + dth)
        got[blur_px] = (v.image(pose), v.renderer.render(pose))
    short, sharp = got[0.7]
    assert np.abs(short.astype(float) - sharp).mean() < 0.5
    assert sharpness(got[1.5][0]) < 0.97 * sharpness(got[1.5][1])


def test_noise_fields_are_standard_normal_and_never_a_nearby_shift_of_the_last():
    """The sensor's N(0, 1) fields: zero mean, unit variance, repeatable from the seed, and
    no field correlates with the previous one at any shift within a tracker's reach."""
    import cv2

    from episervo_sim.render.noise import NoiseSource

    a = NoiseSource((480, 640), np.random.default_rng(5))
    b = NoiseSource((480, 640), np.random.default_rng(5))
    reach = 30
    prev = a.next().copy()
    np.testing.assert_array_equal(prev, b.next())
    for _ in range(40):
        f = a.next().copy()
        np.testing.assert_array_equal(f, b.next())
        assert abs(float(f.mean())) < 0.01 and abs(float(f.std()) - 1.0) < 0.01
        patch = f[140:340, 220:420]
        area = prev[140 - reach : 340 + reach, 220 - reach : 420 + reach]
        ncc = cv2.matchTemplate(area, patch, cv2.TM_CCOEFF_NORMED)
        assert ncc.shape == (2 * reach + 1, 2 * reach + 1)
        assert float(np.abs(ncc).max()) < 0.05, float(np.abs(ncc).max())
        prev = f


@pytest.mark.parametrize("shape", [(640, 640), (720, 720), (481, 643), (100, 60), (480, 640, 3)])
def test_jpeg_in_two_bands_equals_the_whole_image(paper, shape):
    import cv2

    from episervo_sim.render.jpeg import jpeg_roundtrip

    img = VirtualCamera(paper).renderer.render(POSE)
    img = cv2.resize(img, shape[1::-1])
    img = cv2.merge([img, img // 2, 255 - img]) if len(shape) == 3 else img
    rng = np.random.default_rng(1)
    img = cv2.add(img, rng.integers(0, 8, img.shape, dtype=np.uint8))  # noise, as the sensor's
    whole = jpeg_roundtrip(img, 90, split=False)
    assert whole.shape == img.shape and 0 < np.abs(whole.astype(int) - img).mean() < 10
    np.testing.assert_array_equal(jpeg_roundtrip(img, 90), whole)
