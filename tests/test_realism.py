"""The virtual camera's imperfections (sim.render.realism): each one does what it says, is
off at zero, and runs are repeatable."""

import dataclasses

import numpy as np
import pytest

from episervo.errors import ConfigError
from sim.render.realism import PRESETS, Realism, realism_from
from sim.scenario import load_scenario, scenario_from_dict
from sim.virtual_camera import VirtualCamera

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
