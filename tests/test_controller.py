"""The controller as a pure object: bad input, starvation, limits, and golden scenario runs."""

import math
from dataclasses import replace

import numpy as np
import pytest

from episervo.control import (
    ControllerConfig,
    EpipolarController,
    Phase,
    Twist,
    TwistLimits,
    apply_limits,
)
from episervo.errors import ConfigError, InputError
from episervo_sim.runner import run_scenario
from episervo_sim.scenario import load_scenario


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def pairs_at(scenario, pose):
    from episervo_sim.ideal_camera import IdealCamera
    from episervo_sim.world import hall_points

    cam = scenario.camera.build()
    eye = IdealCamera(cam, hall_points(scenario.world), scenario.camera.height)
    md, ma = eye.observe(scenario.goal), eye.observe(pose)
    ok = np.isfinite(md[:, 0]) & np.isfinite(ma[:, 0])
    return cam, md[ok], ma[ok]


def test_bad_shapes_raise_input_error(camera):
    c = EpipolarController(camera)
    with pytest.raises(InputError, match=r"shape \(N, 2\)"):
        c.step(np.zeros((10, 3)), np.zeros((10, 3)), 0.1)
    with pytest.raises(InputError, match="same number of rows"):
        c.step(np.zeros((10, 2)), np.zeros((9, 2)), 0.1)
    with pytest.raises(InputError, match="dt"):
        c.step(np.zeros((10, 2)), np.zeros((10, 2)), 0.0)
    with pytest.raises(InputError, match="dt"):
        c.step(np.zeros((10, 2)), np.zeros((10, 2)), float("nan"))


def test_too_few_pairs_commands_zero_then_fails_with_reason(paper):
    cam, md, ma = pairs_at(paper, (3, 2, 0.3))
    c = EpipolarController(cam, ControllerConfig(starvation_frames=3))
    cmd = c.step(md[:5], ma[:5], 0.1)
    assert cmd == Twist() and c.phase is Phase.ALIGN
    assert "5 usable pairs" in c.state.reason
    for _ in range(3):
        cmd = c.step(md[:5], ma[:5], 0.1)
    assert c.phase is Phase.FAILED and cmd == Twist()
    assert "only 5 usable pairs (need >= 8)" in c.state.reason
    # a FAILED controller stays stopped
    assert c.step(md, ma, 0.1) == Twist()


def test_nan_and_out_of_mirror_rows_are_dropped_and_counted(paper):
    cam, md, ma = pairs_at(paper, (3, 2, 0.3))
    ma = ma.copy()
    ma[:10] = np.nan
    ma[10:15] = [5000.0, 5000.0]
    c = EpipolarController(cam)
    cmd = c.step(md, ma, 1 / 30)
    assert c.state.n_rejected == 15 and c.state.n_pairs == len(md) - 15
    assert np.all(np.isfinite(cmd.as_array()))


def test_all_nan_input_fails_cleanly(paper):
    cam, md, ma = pairs_at(paper, (3, 2, 0.3))
    c = EpipolarController(cam, ControllerConfig(starvation_frames=1))
    for _ in range(3):
        cmd = c.step(md, np.full_like(ma, np.nan), 0.1)
    assert c.phase is Phase.FAILED and "0 usable pairs" in c.state.reason and cmd == Twist()


def test_commands_respect_limits(paper):
    cam, md, ma = pairs_at(paper, (8, -6, 2.0))
    lim = TwistLimits(v_max=0.3, omega_max=0.4, a_max=0.5, alpha_max=0.7)
    c = EpipolarController(cam, ControllerConfig(limits=lim))
    prev, dt = Twist(), 0.05
    for _ in range(40):
        cmd = c.step(md, ma, dt)
        assert cmd.speed <= lim.v_max + 1e-12 and abs(cmd.omega) <= lim.omega_max + 1e-12
        assert abs(cmd.omega - prev.omega) <= lim.alpha_max * dt + 1e-12
        assert math.hypot(cmd.vx - prev.vx, cmd.vy - prev.vy) <= lim.a_max * dt + 1e-12
        prev = cmd


def test_apply_limits_scales_direction_and_rate():
    lim = TwistLimits(v_max=1.0, omega_max=1.0, a_max=10.0, alpha_max=10.0)
    out = apply_limits(Twist(3.0, 4.0, -5.0), Twist(0.6, 0.8, -1.0), lim, 1.0)
    assert out.vx == pytest.approx(0.6) and out.vy == pytest.approx(0.8)
    assert out.omega == pytest.approx(-1.0)
    slow = apply_limits(Twist(1.0, 0.0, 1.0), Twist(), TwistLimits(a_max=0.1, alpha_max=0.2), 0.5)
    assert slow.vx == pytest.approx(0.05) and slow.omega == pytest.approx(0.1)


def test_config_validation():
    with pytest.raises(ConfigError, match="rotation_law"):
        ControllerConfig(rotation_law="magic")
    with pytest.raises(ConfigError, match="hysteresis"):
        ControllerConfig(xi_enter=1e-3, xi_exit=1e-4)
    with pytest.raises(ConfigError, match="unknown controller key"):
        ControllerConfig.from_dict({"gain": 3})
    with pytest.raises(ConfigError, match="min_pairs"):
        ControllerConfig(min_pairs=4)
    assert ControllerConfig.from_dict({"k": 0.3, "limits": {"v_max": 0.5}}).limits.v_max == 0.5
    assert ControllerConfig.from_dict({}, preset="paper").rotation_law == "xi"


# ---------------------------------------------------------------- golden scenario runs
def test_paper_scenario_default_controller(paper):
    m = run_scenario(paper).metrics
    assert m["converged"], m["reason"]
    assert m["position_error_m"] <= 1e-3
    assert abs(m["heading_error_deg"]) <= 0.01
    assert list(m["phases"]) == ["ALIGN", "ROTATE", "DISAMBIGUATE", "TRANSLATE"]


def test_paper_scenario_paper_controller(paper):
    m = run_scenario(paper.with_run(controller="paper")).metrics
    assert m["converged"], m["reason"]
    assert "ALIGN" not in m["phases"]
    assert m["position_error_m"] <= 0.05 and abs(m["heading_error_deg"]) <= 0.05


@pytest.mark.parametrize(
    "start",
    [
        (-6.0, 8.0, math.radians(170)),
        (4.0, -9.0, math.radians(-120)),
        (0.5, 0.3, math.radians(90)),
        (-9.5, -9.5, math.radians(180)),
    ],
)
def test_default_controller_converges_from_any_heading(paper, start):
    m = run_scenario(replace(paper, start=start)).metrics
    assert m["converged"], m["reason"]
    assert m["position_error_m"] <= 0.01 and abs(m["heading_error_deg"]) <= 0.05


def test_paper_controller_fails_beyond_its_basin_with_a_reason(paper):
    m = run_scenario(
        replace(paper, start=(-6.0, 8.0, math.radians(170))).with_run(controller="paper")
    ).metrics
    assert not (m["converged"] and m["position_error_m"] < 0.01)
    if not m["converged"]:
        assert m["final_phase"] == "FAILED" and "xi" in m["reason"]


def test_noisy_paper_scenario_within_tolerances(paper):
    m = run_scenario(paper.with_run(noise_px=0.5, seed=3)).metrics
    assert m["converged"], m["reason"]
    assert abs(m["heading_error_deg"]) <= 0.5
    assert m["position_error_m"] <= 0.02 * m["start_distance_m"]


def test_runs_are_deterministic(paper):
    a = run_scenario(paper.with_run(noise_px=1.0, seed=5, max_time_s=5)).rows
    b = run_scenario(paper.with_run(noise_px=1.0, seed=5, max_time_s=5)).rows
    assert a == b


@pytest.mark.parametrize("law,delay_frames", [("s", 0), ("s", 3), ("signed", 0), ("signed", 3)])
def test_translation_the_wrong_way_along_the_baseline_is_reversed(paper, law, delay_frames):
    """If the epipole chosen after the probe is the wrong one (a realtime run saw it once),
    eq. (8) moves away and s grows: the controller must turn round, not stop and fail. With
    actuation delay (commands applied ``delay_frames`` frames late, as a real base does) the
    turn itself looks like a stall for a while; it must not turn round again (a realtime
    e-stop run oscillated that way until FAILED). The signed law reads the direction from
    the sign of its estimate, so the wrong choice costs it no turn at all."""
    from collections import deque

    from episervo.frames import integrate_body_twist
    from episervo_sim.features import make_features
    from episervo_sim.runner import controller_config_for

    cam = paper.camera.build()
    eye = make_features(paper, cam, np.random.default_rng(0))
    cfg = replace(controller_config_for(paper), translation_law=law)
    ctrl = EpipolarController(cam, cfg)
    pose, dt, flipped = tuple(paper.start), 1 / 30, False
    pending = deque([(0.0, 0.0, 0.0)] * delay_frames)
    turns = 0
    for _ in range(3000):
        ma = eye.observe(pose)
        seen = np.isfinite(eye.desired_px[:, 0]) & np.isfinite(ma[:, 0])
        if ctrl.phase is Phase.TRANSLATE and not flipped:
            ctrl.ctx.run.c = -ctrl.ctx.run.c  # white box: make the epipole choice wrong
            flipped = True
        c_before = None if ctrl.ctx.run.c is None else ctrl.ctx.run.c.copy()
        cmd = ctrl.step(eye.desired_px[seen], ma[seen], dt, ids=np.flatnonzero(seen))
        if c_before is not None and ctrl.phase is Phase.TRANSLATE:
            turns += float(c_before @ ctrl.ctx.run.c) < -0.5  # the epipole turned round
        if ctrl.phase.terminal:
            break
        pending.append((cmd.vx, cmd.vy, cmd.omega))
        pose = integrate_body_twist(pose, *pending.popleft(), dt)
    assert flipped
    assert ctrl.phase is Phase.DONE, ctrl.state.reason
    assert turns == (1 if law == "s" else 0)
    assert math.hypot(pose[0] - paper.goal[0], pose[1] - paper.goal[1]) < 0.01
