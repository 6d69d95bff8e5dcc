"""The online self-calibration (episervo.selfcal): the image centre and aspect from a rotation
in place, the mirror's shape from a planar motion, the refiner that applies them only when
their residual falls, and the controller that runs with it (issue 28)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from episervo.camera.hyperbolic import default_camera
from episervo.control import ControllerConfig, EpipolarController, Phase
from episervo.control.controller import SHAPING, TURNING
from episervo.selfcal import (
    CameraRefiner,
    SelfCalConfig,
    ellipse_residual_px,
    fit_radial_shape,
    fit_rotation_centre,
    with_shape,
)
from episervo_sim.calibration_error import perturb_calibration

from conftest import random_scene_points

NOISE = (0.0, 0.3)


def _rotz(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _view(camera, P: np.ndarray, at=(0.0, 0.0), heading: float = 0.0) -> np.ndarray:
    """(N, 2) pixels of world points P (N, 3; the mirror's height at z = 0) seen from a robot
    at ``at`` (m) turned by ``heading`` (rad) about the axis."""
    return camera.project((P - np.array([at[0], at[1], 0.0])) @ _rotz(heading))


def _cameras(model: str, seed: int):
    """(truth, belief): the default camera (or its unified twin) a little off centre, and a
    belief perturbed by 10 % (sim/calibration_error.py)."""
    cam = default_camera()
    cam = cam.with_changes(cx=cam.cx + 2.7, cy=cam.cy - 1.9, fy=cam.fy * 1.003)
    if model == "unified":
        cam = cam.to_unified()
    return cam, perturb_calibration(cam, 10.0, np.random.default_rng(seed))


def _turn(camera, P, rng, arc_deg: float, noise: float, frames: int = 30, at=(0.0, 0.0)):
    """(track (M,), pixels (M, 2)) of the points over a turn of arc_deg in place."""
    tr, px = [], []
    for t in np.radians(np.linspace(0.0, arc_deg, frames)):
        m = _view(camera, P, at, t)
        tr.append(np.arange(len(P)))
        px.append(m + rng.normal(0.0, noise, m.shape) if noise else m)
    return np.concatenate(tr), np.concatenate(px)


def _refiner(camera, config: SelfCalConfig) -> CameraRefiner:
    return CameraRefiner(camera, config, turning=TURNING, shaping=SHAPING)


def _azimuth_rms_deg(truth, belief, P) -> float:
    """RMS error, deg, of the azimuths the belief back-projects the points' pixels to."""
    m = truth.project(P)
    ok = np.isfinite(m[:, 0])
    x = belief.back_project(m[ok])
    err = np.angle(np.exp(1j * (np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(P[ok, 1], P[ok, 0]))))
    return float(np.degrees(np.sqrt(np.mean(err**2))))


def _elevation_rms_deg(truth, belief, P) -> float:
    """RMS elevation error, deg, of the belief's back-projected rays after the best scale of
    the tangent of elevation (the direction planar motion cannot see, and which does no
    harm: det[d1, d2, t] with t horizontal scales with it)."""
    m = truth.project(P)
    ok = np.isfinite(m[:, 0])
    x = belief.back_project(m[ok])
    tb = x[:, 2] / np.hypot(x[:, 0], x[:, 1])
    tt = P[ok, 2] / np.hypot(P[ok, 0], P[ok, 1])
    k = float(tb @ tt / (tt @ tt))
    return float(np.degrees(np.sqrt(np.mean((np.arctan(tb) - np.arctan(k * tt)) ** 2))))


# ---------------------------------------------------------------- the centre and aspect
@pytest.mark.parametrize("model", ["hyperbolic", "unified"])
@pytest.mark.parametrize("arc_deg", [30.0, 90.0])
@pytest.mark.parametrize("noise", NOISE)
def test_rotation_in_place_gives_the_centre_and_aspect(model, arc_deg, noise):
    truth, belief = _cameras(model, 3)
    rng = np.random.default_rng(1)
    P = random_scene_points(rng, 200, truth)
    tr, px = _turn(truth, P, rng, arc_deg, noise)
    fit = fit_rotation_centre(tr, px, prior=(belief.cx, belief.cy, belief.fx / belief.fy))
    assert fit.ok, fit.reason
    assert abs(fit.cx - truth.cx) < 0.5 and abs(fit.cy - truth.cy) < 0.5
    assert abs(fit.aspect / (truth.fx / truth.fy) - 1.0) < 1e-3
    assert fit.n_tracks == 200 and fit.arc_deg == pytest.approx(arc_deg, abs=0.5)
    assert fit.rms_px == pytest.approx(noise, abs=0.05)
    # its sigma means what it says (the error within 4 of them)
    assert abs(fit.cx - truth.cx) <= 4 * fit.sigma_cx + 1e-9
    prior_rms = ellipse_residual_px(
        tr, px, cx=belief.cx, cy=belief.cy, aspect=belief.fx / belief.fy
    )
    assert fit.rms_px < prior_rms


@pytest.mark.parametrize("model", ["hyperbolic", "unified"])
def test_the_refined_centre_gives_the_azimuths(model):
    """After a turn of 45 deg, 0.3 px noise: the scene points' back-projected azimuths within
    0.05 deg RMS (from degrees with the 10 % belief)."""
    truth, belief = _cameras(model, 5)
    rng = np.random.default_rng(2)
    P = random_scene_points(rng, 250, truth)
    ref = _refiner(belief, SelfCalConfig(enabled=True, shape=False))
    for t in np.radians(np.linspace(0.0, 45.0, 30)):
        ma = _view(truth, P, heading=t) + rng.normal(0.0, 0.3, (len(P), 2))
        ref.observe(phase="ALIGN", ids=np.arange(len(P)), md=ma, ma=ma, speed=0.0)
    s = ref.summary
    assert s.centre_applied >= 1, s.centre_note
    assert _azimuth_rms_deg(truth, belief, P) > 0.5
    assert _azimuth_rms_deg(truth, ref.camera, P) < 0.05
    assert abs(ref.camera.cx - truth.cx) < 0.5 and abs(ref.camera.cy - truth.cy) < 0.5


def test_too_little_arc_or_too_few_tracks_is_refused_with_the_reason():
    truth, belief = _cameras("hyperbolic", 3)
    rng = np.random.default_rng(1)
    P = random_scene_points(rng, 200, truth)
    cases = ((5.0, 200, "swept 5.0 deg"), (90.0, 12, "12 tracks"), (0.0, 200, "did not move"))
    for arc, n, why in cases:
        ref = _refiner(belief, SelfCalConfig(enabled=True))
        for t in np.radians(np.linspace(0.0, arc, 20)):
            ma = _view(truth, P[:n], heading=t)
            ref.observe(phase="ROTATE", ids=np.arange(n), md=ma, ma=ma, speed=0.0)
        assert ref.camera is belief
        assert not ref.summary.applied
        assert why in ref.summary.centre_note, ref.summary.centre_note
        assert ref.summary.centre_note.startswith("not ")


def test_frames_that_translate_are_not_rotation():
    """A frame whose recent commands moved the base is no rotation in place: nothing is
    collected (settle_frames), so nothing is fitted."""
    truth, belief = _cameras("hyperbolic", 3)
    P = random_scene_points(np.random.default_rng(1), 100, truth)
    ref = _refiner(belief, SelfCalConfig(enabled=True))
    for i, t in enumerate(np.radians(np.linspace(0.0, 60.0, 40))):
        ma = _view(truth, P, heading=t)
        ref.observe(phase="ROTATE", ids=np.arange(len(P)), md=ma, ma=ma, speed=0.1 * (i % 3 == 0))
    assert ref.summary.centre is None and ref.camera is belief


# ---------------------------------------------------------------- the shape
@pytest.mark.parametrize("model", ["hyperbolic", "unified"])
@pytest.mark.parametrize("noise", NOISE)
@pytest.mark.parametrize("seed", [0, 3])
def test_a_planar_motion_gives_the_mirror_shape(model, noise, seed):
    """With the centre and aspect right, the pairs of one view 2.5 m away and turned 40 deg
    give the shape: the elevations, once the unobservable tangent scale is out, within 0.05
    deg (hyperbolic, noise-free; its b/a at fixed a and f spans the equivalent profiles) and
    0.25 deg at 0.3 px noise. The unified model's xi at fixed gamma cannot quite make a
    tangent-scaled profile when gamma is 15 % off: within 0.6 deg there, and always at
    least 3 times better than the belief when that was worse than 0.5 deg."""
    truth, belief = _cameras(model, seed)
    f = belief.f_mean
    belief = belief.with_changes(cx=truth.cx, cy=truth.cy, fx=f * truth.fx / truth.f_mean)
    belief = belief.with_changes(fy=f * truth.fy / truth.f_mean)
    rng = np.random.default_rng(10 + seed)
    P = random_scene_points(rng, 300, truth)
    md, ma = _view(truth, P), _view(truth, P, at=(2.0, 1.5), heading=math.radians(40.0))
    if noise:
        md, ma = md + rng.normal(0, noise, md.shape), ma + rng.normal(0, noise, ma.shape)
    fit = fit_radial_shape(belief, [(md, ma)])
    assert fit.ok, fit.reason
    assert fit.residual <= fit.residual_prior
    before = _elevation_rms_deg(truth, belief, P)
    after = _elevation_rms_deg(truth, with_shape(belief, fit.value), P)
    if model == "hyperbolic":
        assert after < (0.05 if noise == 0 else 0.25), (before, after)
    else:
        assert after < 0.6, (before, after)
    if before > 0.5:
        assert after < before / 3, (before, after)


def test_too_few_pairs_for_the_shape_is_refused():
    truth, belief = _cameras("hyperbolic", 0)
    P = random_scene_points(np.random.default_rng(4), 10, truth)
    fit = fit_radial_shape(belief, [(_view(truth, P), _view(truth, P, at=(2.0, 0.0)))])
    assert not fit.ok and "10 usable pairs" in fit.reason


# ---------------------------------------------------------------- the refiner
def _drive_refiner(truth, belief, seed: int, arc_deg: float = 60.0, noise: float = 0.3):
    """A turn in place of arc_deg at 2.5 m from the goal, then the first frames of
    DISAMBIGUATE: the refiner of ``belief`` after it, and the points."""
    rng = np.random.default_rng(seed)
    P = random_scene_points(rng, 250, truth)
    md = _view(truth, P)
    ref = _refiner(belief, SelfCalConfig(enabled=True))
    ids = np.arange(len(P))
    for t in np.radians(np.linspace(-arc_deg, 0.0, 40)):
        ma = _view(truth, P, at=(2.0, 1.5), heading=t) + rng.normal(0, noise, md.shape)
        ref.observe(phase="ALIGN", ids=ids, md=md, ma=ma, speed=0.0)
    for _ in range(3):
        ma = _view(truth, P, at=(2.0, 1.5)) + rng.normal(0, noise, md.shape)
        ref.observe(phase="DISAMBIGUATE", ids=ids, md=md, ma=ma, speed=0.1)
    return ref, P


@pytest.mark.parametrize("model", ["hyperbolic", "unified"])
def test_the_refiner_applies_only_what_lowers_its_residual(model):
    truth, belief = _cameras(model, 3)
    ref, P = _drive_refiner(truth, belief, 7)
    s = ref.summary
    assert s.centre_applied >= 1 and s.centre_settled
    assert s.centre is not None and s.centre.rms_px < s.centre_prior_rms_px
    if s.shape_applied:
        assert s.shape is not None and s.shape.residual < s.shape.residual_prior
    assert _azimuth_rms_deg(truth, ref.camera, P) < 0.05
    # the truth itself: nothing to change, with noise or without (where an exact fit's
    # residual may round a hair below zero)
    for noise in NOISE:
        ref, _ = _drive_refiner(truth, truth, 7, noise=noise)
        assert ref.summary.centre_applied == 0 and ref.summary.centre_note.startswith("kept")
        assert not ref.summary.shape_applied and ref.camera is truth, ref.summary.shape_note


# ---------------------------------------------------------------- the controller
def test_selfcal_off_changes_nothing():
    ctrl = EpipolarController(default_camera())
    assert ctrl.refiner is None and ctrl.state.selfcal is None
    assert ControllerConfig().selfcal.enabled is False
    assert ControllerConfig.from_dict({"selfcal.enabled": True}).selfcal.enabled is True


def test_the_controller_converges_with_a_10_percent_calibration_error():
    """A start of the 10 % sweep that STALLED half a turn away without the refiner (the
    heading scan of ALIGN, misled by the wrong mirror shape, turned into the minimum of xi
    near 180 deg): with it, DONE within 1 mm."""
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario

    paper = load_scenario("paper")
    start = (0.23643249400513433, 9.009273926518706, -0.8879910758271121)
    sc = replace(paper, start=start).with_run(calib_error_pct=10.0, seed=100003)
    sc = sc.with_params(["controller.selfcal.enabled=true"])
    res = run_scenario(sc)
    m = res.metrics
    assert m["verdict"] == Phase.DONE.value, m["reason"]
    assert m["position_error_m"] < 1e-3 and abs(m["heading_error_deg"]) < 0.01
    # what it estimated, in metrics.json, against the truth the simulation knows
    sc_ = m["selfcal"]
    assert sc_["applied"] >= 1 and sc_["centre_sigma_px"] < 0.25, sc_
    given, refined = sc_["truth"]["given"], sc_["truth"]["refined"]
    assert given["azimuth_rms_deg"] > 1.0  # the error was real
    assert refined["centre_error_px"] < 0.5 and refined["azimuth_rms_deg"] < 0.05, refined


def test_a_start_near_the_goal_heading_surveys_before_it_aligns():
    """A start 16 deg from the goal heading: ALIGN would hand over at once and the rotations
    of the run (2 deg each) never show the centre; the survey turn (selfcal.survey_deg) does,
    and the run ends at the goal. Without the refiner the same start FAILED (the heading
    kept drifting: the wrong aspect bends the azimuths)."""
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario

    start = (-3.405, 5.769, -0.274)
    sc = replace(load_scenario("paper"), start=start).with_run(calib_error_pct=10, seed=100009)
    on = run_scenario(sc.with_params(["controller.selfcal.enabled=true"])).metrics
    assert on["verdict"] == Phase.DONE.value and on["converged"], on["reason"]
    surveyed = [c for c in on["phase_changes"] if c["phase"] == Phase.ROTATE.value][0]["t"]
    assert surveyed > 0.5, on["phase_changes"]  # 30 deg/s: the turn took its time
    assert on["selfcal"]["truth"]["refined"]["centre_error_px"] < 0.5, on["selfcal"]
    off = run_scenario(sc).metrics
    assert not off["converged"] and off["verdict"] != Phase.DONE.value, off["reason"]
    # the survey turns only while the centre is unknown: with it given as known, none
    none = run_scenario(
        sc.with_params(["controller.selfcal.enabled=true", "controller.selfcal.survey_deg=0"])
    ).metrics
    assert [c for c in none["phase_changes"] if c["phase"] == Phase.ROTATE.value][0]["t"] < 0.1
