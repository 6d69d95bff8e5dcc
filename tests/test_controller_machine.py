"""The controller's phase machine, its table and docs, the arrival estimate and the honest
verdict."""

import ast
import importlib
import inspect
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from episervo.control import ControllerConfig, EpipolarController, Phase
from episervo.control.arrival import ArrivalEstimator, arrival_test, planar_motion
from episervo.control.floor_average import FloorAverage
from episervo.control.laws import rotation_law_names, translation_law_names
from episervo.control import controller as controller_module
from episervo.control import transitions
from episervo.control.phases import PHASE_HANDLERS, Outcome, PhaseHandler
from episervo.control.transitions import (
    MACHINE_TRANSITIONS,
    Transition,
    check_taken,
    generated_doc_block,
    table,
)
from episervo.control.types import PHASE_NAMES, Twist
from episervo.errors import ConfigError
from episervo.frames import rot_z
from episervo_sim.runner import run_scenario
from episervo_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def warehouse():
    return load_scenario("warehouse")


# ---------------------------------------------------------------- the table and its drawing
def test_docs_show_the_transition_table_the_code_has():
    text = (ROOT / "docs" / "controller.md").read_text()
    begin = text.index("<!-- transitions:begin")
    begin = text.index("\n", begin) + 1
    end = text.index("<!-- transitions:end -->")
    assert text[begin:end].strip() == generated_doc_block().strip(), (
        "docs/controller.md's diagram is stale: regenerate it from generated_doc_block()"
    )


def _transitions_named_by(module) -> set[int]:
    """ids of the Transition objects a module names (its globals: what its code can return)."""
    return {id(v) for v in vars(module).values() if isinstance(v, Transition)}


def test_every_transition_a_phase_can_return_is_a_row_of_its_own():
    """A phase can return only the Transition objects its module names: each is a row of the
    table out of that phase. The machine names its own two, and no phase does."""
    rows = {id(t): t for t in table()}
    for cls in PHASE_HANDLERS:
        named = _transitions_named_by(sys.modules[cls.__module__])
        assert named, f"{cls.__name__} names no transition"
        for i in named:
            assert i in rows, f"{cls.__name__} names a transition that is not in the table"
            assert rows[i].source is cls.phase, f"{cls.__name__} names {rows[i]}"
        assert {id(t) for t in cls.transitions()} == named
    assert _transitions_named_by(controller_module) == {id(t) for t in MACHINE_TRANSITIONS}
    assert all(t.source is None for t in MACHINE_TRANSITIONS)


def test_every_row_of_the_table_is_reachable():
    """Each row is named by the module that can take it (its phase's, or the machine's for
    the rows out of any running phase), and its source phase is reachable from a start."""
    named = set().union(
        *(_transitions_named_by(sys.modules[c.__module__]) for c in PHASE_HANDLERS),
        _transitions_named_by(controller_module),
    )
    for t in table():
        assert id(t) in named, f"declared but no phase can take it: {t}"
    seen, todo = set(), [Phase.ALIGN, Phase.ROTATE]  # the default and the paper controller
    while todo:
        p = todo.pop()
        if p not in seen:
            seen.add(p)
            todo += [t.target for t in table() if t.source is p]
    assert seen == set(Phase)
    assert len({(t.source, t.name) for t in table()}) == len(table())  # names are unique


def test_the_machine_refuses_a_transition_the_table_does_not_hold(paper):
    from episervo_sim.features import make_features
    from episervo_sim.runner import controller_config_for

    assert check_taken(Phase.TRANSLATE, transitions.ARRIVED) is transitions.ARRIVED
    assert check_taken(Phase.ROTATE, transitions.STARVED) is transitions.STARVED  # the machine's
    with pytest.raises(KeyError, match="no transition 'arrived' out of ROTATE"):
        check_taken(Phase.ROTATE, transitions.ARRIVED)
    cam = paper.camera.build()
    eye = make_features(paper, cam, np.random.default_rng(0))
    ctrl = EpipolarController(cam, replace(controller_config_for(paper), initial_alignment=False))
    rogue = replace(transitions.ARRIVED, source=Phase.ROTATE)  # equal fields, not a row
    ctrl._handlers[Phase.ROTATE].step = lambda ctx, m: Outcome(Twist(), rogue, "rogue")
    ma = eye.observe(paper.start)
    seen = np.isfinite(eye.desired_px[:, 0]) & np.isfinite(ma[:, 0])
    with pytest.raises(KeyError, match="no transition 'arrived' out of ROTATE"):
        ctrl.step(eye.desired_px[seen], ma[seen], 1 / 30)
    ctrl._handlers[Phase.ROTATE].step = lambda ctx, m: Outcome(Twist(), transitions.ARRIVED, "")
    with pytest.raises(KeyError, match="no transition 'arrived' out of ROTATE"):
        ctrl.step(eye.desired_px[seen], ma[seen], 1 / 30)


def _classes_on_disk(package: str, base: type | tuple[type, ...]) -> dict[str, set[type]]:
    """The subclasses of ``base`` each module of ``package`` defines, by module name: every
    ``*.py`` file in its folder but ``__init__`` and ``base``, imported by name (a file the
    package's __init__ does not import is found too)."""
    folder = ROOT / Path(*package.split("."))
    found = {}
    for f in sorted(folder.glob("*.py")):
        if f.stem not in ("__init__", "base"):
            mod = importlib.import_module(f"{package}.{f.stem}")
            found[f.stem] = {
                c
                for _, c in inspect.getmembers(mod, inspect.isclass)
                if c.__module__ == mod.__name__ and issubclass(c, base)
            }
    return found


def test_laws_and_phases_are_listed_in_their_registries():
    """Every law and phase module on disk holds a class of its registry, and the registries
    hold exactly the classes those modules define: a law or phase file left out of its
    registry fails here."""
    from episervo.control.laws import (
        ROTATION_LAW_CLASSES,
        TRANSLATION_LAW_CLASSES,
        RotationLaw,
        TranslationLaw,
    )

    laws = _classes_on_disk("episervo.control.laws", (RotationLaw, TranslationLaw))
    assert all(laws.values()), f"a law module holds no law: {laws}"
    law_classes = set().union(*laws.values())
    assert law_classes == set(ROTATION_LAW_CLASSES) | set(TRANSLATION_LAW_CLASSES)
    assert all(issubclass(c, RotationLaw) for c in ROTATION_LAW_CLASSES)
    assert all(issubclass(c, TranslationLaw) for c in TRANSLATION_LAW_CLASSES)
    assert rotation_law_names() == tuple(sorted(c.name for c in ROTATION_LAW_CLASSES))
    assert translation_law_names() == tuple(sorted(c.name for c in TRANSLATION_LAW_CLASSES))
    assert len(set(rotation_law_names()) | set(translation_law_names())) == len(law_classes)

    phases = _classes_on_disk("episervo.control.phases", PhaseHandler)
    assert all(len(cs) == 1 for cs in phases.values()), f"one phase per module: {phases}"
    assert set().union(*phases.values()) == set(PHASE_HANDLERS)
    # one handler per running phase, in run order
    assert [c.phase for c in PHASE_HANDLERS] == [p for p in Phase if not p.terminal]
    with pytest.raises(ConfigError, match="translation_law"):
        ControllerConfig(translation_law="teleport")
    with pytest.raises(ConfigError, match="rotate_window_frames"):
        ControllerConfig(rotate_window_frames=1.5)


# ---------------------------------------------------------------- the phase vocabulary
def test_the_phase_vocabulary_is_declared_once_and_every_list_of_it_agrees():
    """control.types declares the phases and the terminal ones; the wire's Literal, the
    launcher's and the judge's terminal sets are the same names."""
    import typing

    from episervo.control.types import PHASE_NAMES, PHASES, TERMINAL_PHASE_NAMES, TERMINAL_PHASES
    from episervo.launch import monitor
    from episervo.messages import ControllerStateMsg
    from episervo_sim import judge

    assert PHASES == tuple(Phase) and PHASE_NAMES == tuple(p.value for p in Phase)
    assert {p for p in Phase if p.terminal} == TERMINAL_PHASES
    assert TERMINAL_PHASE_NAMES == ("DONE", "STALLED", "FAILED")
    hint = typing.get_type_hints(ControllerStateMsg, include_extras=True)["phase"]
    if typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    assert typing.get_origin(hint) is typing.Literal
    assert set(typing.get_args(hint)) == set(PHASE_NAMES)
    assert monitor.TERMINAL == TERMINAL_PHASE_NAMES and judge.TERMINAL == TERMINAL_PHASE_NAMES


def test_every_table_by_phase_has_every_phase():
    """The figures' colours (a phase without one was shaded grey and left out of the legend),
    the Foxglove phase channel's enum and index, the phases the viewer draws epipoles in."""
    from episervo.foxglove.annotations import ALIGNED_PHASES
    from episervo.foxglove.plots import PHASES as PLOT_PHASES
    from episervo.plots import PHASE_COLOURS

    assert tuple(PHASE_COLOURS) == PHASE_NAMES  # every phase, in run order (the legend's)
    assert len(set(PHASE_COLOURS.values())) == len(PHASE_COLOURS)
    assert PLOT_PHASES == PHASE_NAMES
    assert set(ALIGNED_PHASES) <= set(PHASE_NAMES)


#: files that may write a phase name as a string literal, and why (control/types.py declares
#: the vocabulary; everywhere else a name compared or keyed is Phase.X.value or a constant)
PHASE_LITERALS_ALLOWED = {
    "episervo/control/types.py": "declares the vocabulary",
    "episervo/messages/control.py": "the wire's ControllerState.phase Literal: a type spells "
    "its values (test_the_phase_vocabulary_is_declared_once... ties them to PHASE_NAMES)",
}


def _phase_literals(path: Path) -> list[tuple[int, str]]:
    """(line, name) of every string constant of ``path`` that is a phase name, but for
    docstrings and other bare string statements (text for people)."""
    tree = ast.parse(path.read_text(), str(path))
    text = {
        id(n.value)
        for n in ast.walk(tree)
        if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
    }
    return [
        (n.lineno, n.value)
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and n.value in PHASE_NAMES and id(n) not in text
    ]


def test_no_phase_name_is_written_as_a_string_outside_its_declaration():
    """A phase name compared or keyed in the code comes from control.types (Phase.DONE.value,
    PHASE_NAMES, TERMINAL_PHASE_NAMES): grep finds every use from the declaration, and a
    renamed or added phase cannot leave a stale copy. Docstrings may say the word."""
    found: dict[str, list[tuple[int, str]]] = {}
    for top in ("episervo", "sim", "services"):
        for f in sorted((ROOT / top).rglob("*.py")):
            if hits := _phase_literals(f):
                found[f.relative_to(ROOT).as_posix()] = hits
    stray = {k: v for k, v in found.items() if k not in PHASE_LITERALS_ALLOWED}
    assert not stray, f"phase names written as strings (use Phase.X.value): {stray}"
    assert set(found) == set(PHASE_LITERALS_ALLOWED), "an allowed file no longer needs it"
    assert {name for _, name in found["episervo/control/types.py"]} == set(PHASE_NAMES)


# ---------------------------------------------------------------- the paper, unchanged
def test_paper_controller_reproduces_its_run_from_before_the_phase_machine(paper):
    """Final pose and step count of ``--controller paper`` on the paper scenario, recorded
    with the controller as it was before it became a phase machine (commit cc52312)."""
    m = run_scenario(paper.with_run(controller="paper")).metrics
    assert m["steps"] == 1317
    np.testing.assert_allclose(
        m["final_pose"],
        [-0.0065305566753707045, -0.004217678006505612, -0.00013479412931038937],
        rtol=1e-9,
        atol=1e-12,
    )
    # its stop at the floor of eq. 8 is 7.8 mm from the goal: the image says so, and the
    # verdict is not DONE
    assert m["verdict"] == "STALLED" and m["converged"] and not m["false_done"]
    assert "residual s_mean" in m["reason"]
    assert m["distance_estimate_m"] == pytest.approx(m["position_error_m"], rel=0.2)


# ---------------------------------------------------------------- the arrival estimate
def _directions(rng, n=300):
    az = rng.uniform(-math.pi, math.pi, n)
    el = rng.uniform(-0.8, 0.25, n)
    rho = rng.uniform(5.0, 25.0, n)
    P = np.column_stack(
        [rho * np.cos(el) * np.cos(az), rho * np.cos(el) * np.sin(az), rho * np.sin(el)]
    )
    return P


def test_planar_fit_recovers_a_small_offset_and_heading():
    for seed in range(20):
        rng = np.random.default_rng(seed)
        P = _directions(rng)
        t = rng.uniform(-0.05, 0.05, 2)
        psi = rng.uniform(-2e-3, 2e-3)
        ud = P / np.linalg.norm(P, axis=1, keepdims=True)
        Q = (P - np.array([t[0], t[1], 0.0])) @ rot_z(-psi).T  # seen from the offset robot
        ua = Q / np.linalg.norm(Q, axis=1, keepdims=True)
        dpsi, tau, cov = planar_motion(ud, ua)
        assert dpsi == pytest.approx(psi, abs=2e-4)
        # tau = kappa t with kappa a mean inverse depth (1/25 .. 1/5): same direction
        cos = float(tau @ t) / (np.linalg.norm(tau) * np.linalg.norm(t))
        assert cos > 0.95, seed
        assert 1 / 30 < np.linalg.norm(tau) / np.linalg.norm(t) < 1 / 4
        assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_the_desired_views_planar_fit_is_kept_and_gives_a_fresh_fits_numbers():
    """What depends on the desired directions alone is built once per set of them (found
    again by their bytes) and solves each frame to the same bits as a fit built afresh."""
    from episervo.control.arrival import _median
    from episervo.control.planar_fit import PlanarFits

    rng = np.random.default_rng(7)
    P = _directions(rng, 120)
    ud = P / np.linalg.norm(P, axis=1, keepdims=True)
    fits = PlanarFits(2)
    first = fits.of(ud)
    assert fits.of(ud.copy()) is first
    for _ in range(3):
        ua = ud + rng.normal(0, 1e-3, ud.shape)
        dpsi, tau = first.solve(ua)
        d0, t0, cov = planar_motion(ud, ua)
        assert (dpsi, tau.tobytes(), first.cov.tobytes()) == (d0, t0.tobytes(), cov.tobytes())
        assert first.tau_var_max == float(np.max(np.linalg.eigvalsh(cov[1:, 1:])))
    other = ud.copy()
    other[5, 0] = np.nextafter(other[5, 0], 1.0)  # one bit of one pair: another set
    second = fits.of(other)
    assert second is not first and fits.of(other) is second and fits.of(ud) is first
    fits.of(ud[:60])  # a third set: the least recently used (other) goes
    assert fits.of(ud) is first and fits.of(other) is not second
    for n in range(1, 40):  # the median without np.median's overhead: the same bits
        x = np.abs(rng.normal(size=n))
        assert _median(x) == float(np.median(x))


def test_signed_offset_has_the_sign_of_the_side_and_noise_gives_its_floor(camera):
    rng = np.random.default_rng(4)
    P = _directions(rng)
    ud = P / np.linalg.norm(P, axis=1, keepdims=True)
    md = camera.pixel_from_direction(ud)
    c = np.array([0.6, 0.8, 0.0])
    for lam in (0.5, -0.5):
        Q = P - lam * c
        ua = Q / np.linalg.norm(Q, axis=1, keepdims=True)
        est = ArrivalEstimator(camera, 0.1, 15, 0.05, (0.01, 2.0)).update(ud, ua, md, c, 0.0)
        assert math.copysign(1.0, est.offset_rad) == math.copysign(1.0, lam)
        assert est.noise_rad < 1e-9  # no noise: nothing across the circles
    # noise of 1e-3 rad on the current directions: the floor estimate finds it
    Q = P - 0.5 * c
    ua = Q / np.linalg.norm(Q, axis=1, keepdims=True) + rng.normal(0, 1e-3, (len(P), 3))
    est = ArrivalEstimator(camera, 0.1, 15, 0.05, (0.01, 2.0)).update(ud, ua, md, c, 0.0)
    assert est.noise_rad == pytest.approx(1e-3, rel=0.15)  # isotropic noise, one axis


def test_floor_average_shrinks_current_noise_but_not_the_desired_bias(camera):
    """At the floor, K frames of independent current noise average down as 1/sqrt(K); a fixed
    offset (the desired image's one draw of noise) does not, and the averaged standard error
    must not pretend it does, nor shrink much on a few frames."""
    rng = np.random.default_rng(2)
    P = _directions(rng)
    ud = P / np.linalg.norm(P, axis=1, keepdims=True)
    md = camera.pixel_from_direction(ud)
    c = np.array([1.0, 0.0, 0.0])
    est_a = ArrivalEstimator(camera, 0.05, 15, 0.05, (0.01, 2.0))
    avg_cur, avg_des = FloorAverage(), FloorAverage()
    fixed = rng.normal(0, 1e-3, ud.shape)
    for k in range(200):
        ua = ud + rng.normal(0, 1e-3, ud.shape)  # current noise only
        e1 = est_a.update(ud, ua, md, c, 0.0)
        e2 = est_a.update(ud, ud + fixed, md, c, 0.0)
        a1, _ = avg_cur.update(e1, e1.dheading_rad)
        a2, _ = avg_des.update(e2, e2.dheading_rad)
    single = est_a.update(ud, ud + rng.normal(0, 1e-3, ud.shape), md, c, 0.0).distance_se_m
    # 1/sqrt(200) = 0.07 if the share were known; it is taken at the low end of what 199
    # differences say (0.8 of it) and the formula's variance runs a little above the measured
    # one, so about 0.7
    assert a1.distance_se_m < 0.8 * single
    assert a2.distance_se_m == pytest.approx(
        est_a.update(ud, ud + fixed, md, c, 0.0).distance_se_m, rel=0.05
    )


def test_arrival_test_needs_every_condition(camera):
    rng = np.random.default_rng(0)
    P = _directions(rng)
    ud = P / np.linalg.norm(P, axis=1, keepdims=True)
    md = camera.pixel_from_direction(ud)
    est = ArrivalEstimator(camera, 0.05, 15, 0.05, (0.01, 2.0)).update(
        ud, ud + rng.normal(0, 2e-4, ud.shape), md, np.array([1.0, 0, 0]), 0.0
    )
    cfg = ControllerConfig()
    assert arrival_test(est, est.s_floor_px, 0.0, cfg).ok
    assert not arrival_test(est, 10 * est.s_floor_px + 1, 0.0, cfg).ok  # s too big
    assert not arrival_test(est, est.s_floor_px, math.radians(1.0), cfg).ok  # heading
    far = replace(est, distance_m=0.05)
    v = arrival_test(far, est.s_floor_px, 0.0, cfg)
    assert not v.ok and "distance estimate" in v.reason
    blurred = replace(est, distance_m=0.0, distance_se_m=0.01)  # 4 cm bound
    v = arrival_test(blurred, est.s_floor_px, 0.0, cfg)
    assert not v.ok and "bounds the distance only" in v.reason
    # kappa never learnt (a robot taught where it stands): the claim is scaled to the farthest
    # scene allowed -- a tiny estimate still passes, a merely small one does not
    assert not est.kappa_measured
    assert arrival_test(
        replace(est, distance_m=1e-5, distance_se_m=1e-5), est.s_floor_px, 0.0, cfg
    ).ok
    v = arrival_test(replace(est, distance_m=1e-3, distance_se_m=1e-3), est.s_floor_px, 0.0, cfg)
    assert not v.ok and "bounds the distance only" in v.reason
    assert arrival_test(
        replace(est, distance_m=1e-3, distance_se_m=1e-3, kappa_measured=True),
        est.s_floor_px,
        0.0,
        cfg,
    ).ok


# ---------------------------------------------------------------- rates, delay, drops
@pytest.mark.parametrize("world", ["paper", "warehouse"])
@pytest.mark.parametrize(
    "rate,delay,drop", [(5, 0, 0.0), (5, 5, 0.2), (60, 5, 0.2), (60, 0, 0.2), (12, 3, 0.2)]
)
def test_loop_converges_at_any_rate_delay_and_drop(world, rate, delay, drop):
    sc = load_scenario(world).with_run(
        rate_hz=rate, delay_frames=delay, drop=drop, dt_jitter=0.5, max_time_s=300
    )
    m = run_scenario(sc).metrics
    assert m["verdict"] == "DONE", m["reason"]
    assert m["position_error_m"] <= 0.01 and abs(m["heading_error_deg"]) <= 0.1, m


def test_frame_conditions_are_checked(paper):
    from episervo_sim.scenario import scenario_from_dict

    with pytest.raises(ConfigError, match="run.drop"):
        scenario_from_dict(
            {"goal": {"pose": [0, 0, 0]}, "start": {"pose": [1, 1, 0]}, "run": {"drop": 1.5}}
        )
    with pytest.raises(ConfigError, match="run.delay_frames"):
        scenario_from_dict(
            {"goal": {"pose": [0, 0, 0]}, "start": {"pose": [1, 1, 0]}, "run": {"delay_frames": -1}}
        )


# ---------------------------------------------------------------- the honest verdict
@pytest.mark.parametrize("world", ["paper", "warehouse"])
def test_noisy_runs_never_say_done_away_from_the_goal(world):
    """1 px of noise from 6 starts, then 3 px: DONE only when it is true (ground truth
    within the run's tolerance); otherwise STALLED with the remaining distance estimated."""
    from episervo_sim.sweep import SweepSpec, random_starts

    sc = load_scenario(world)
    starts = random_starts(SweepSpec(starts=6, seed=3), sc.goal, sc)
    for i, start in enumerate(starts):
        for noise in (1.0, 3.0):
            m = run_scenario(
                replace(sc, start=tuple(start)).with_run(noise_px=noise, seed=i)
            ).metrics
            assert not m["false_done"], m
            assert m["verdict"] in ("DONE", "STALLED"), m["reason"]
            if noise == 1.0:
                assert m["position_error_m"] < 0.08, m
            if m["verdict"] == "STALLED":
                assert "distance estimate" in m["reason"] and "residual" in m["reason"]
                assert m["distance_estimate_m"] is not None


def test_controller_cannot_confirm_arrival_through_heavy_noise(paper):
    m = run_scenario(paper.with_run(noise_px=4.0, seed=2)).metrics
    assert m["verdict"] == "STALLED"
    assert "bounds the distance only" in m["reason"] or "beyond" in m["reason"]
    assert not m["false_done"]


def test_metrics_hold_the_verdict_apart_from_the_ground_truth(paper):
    m = run_scenario(paper).metrics
    assert m["verdict"] == "DONE" and m["converged"] and not m["false_done"]
    assert m["tolerance"] == {"position_m": 0.02, "heading_deg": 0.2}
    assert m["position_error_m"] <= 1e-3 and abs(m["heading_error_deg"]) <= 0.01
    tight = run_scenario(paper.with_run(tol_position_m=1e-5)).metrics
    assert tight["verdict"] == "DONE" and not tight["converged"] and tight["false_done"]


def test_timeout_is_not_a_verdict_of_the_controller(paper):
    m = run_scenario(paper.with_run(max_time_s=2.0)).metrics
    assert m["verdict"] == "TIMEOUT" and not m["converged"]
    assert m["final_phase"] in ("ALIGN", "ROTATE")


def test_stalled_state_reports_distance_through_the_controller_api(paper):
    from episervo_sim.features import make_features
    from episervo_sim.runner import controller_config_for

    cam = paper.camera.build()
    eye = make_features(paper.with_run(noise_px=4.0, seed=2), cam, np.random.default_rng(2))
    ctrl = EpipolarController(cam, controller_config_for(paper))
    from episervo.frames import integrate_body_twist

    pose = tuple(paper.start)
    for _ in range(4000):
        ma = eye.observe(pose)
        seen = np.isfinite(eye.desired_px[:, 0]) & np.isfinite(ma[:, 0])
        cmd = ctrl.step(eye.desired_px[seen], ma[seen], 1 / 30, ids=np.flatnonzero(seen))
        if ctrl.phase.terminal:
            break
        pose = integrate_body_twist(pose, cmd.vx, cmd.vy, cmd.omega, 1 / 30)
    st = ctrl.state
    assert st.phase in (Phase.STALLED, Phase.DONE)
    assert st.distance_estimate_m is not None and st.arrival.noise_px > 0


def test_a_non_finite_command_fails_before_the_clamp_can_hide_it(paper):
    """max(-lim, min(lim, nan)) is lim: a NaN rotation rate must be caught before limiting."""
    from episervo_sim.features import make_features
    from episervo_sim.runner import controller_config_for

    cam = paper.camera.build()
    eye = make_features(paper, cam, np.random.default_rng(0))
    ctrl = EpipolarController(cam, replace(controller_config_for(paper), initial_alignment=False))
    ctrl.ctx.rotation.omega = lambda e, dt: math.nan  # a law gone wrong
    ma = eye.observe(paper.start)
    seen = np.isfinite(eye.desired_px[:, 0]) & np.isfinite(ma[:, 0])
    cmd = ctrl.step(eye.desired_px[seen], ma[seen], 1 / 30)
    assert ctrl.phase is Phase.FAILED and "non-finite command" in ctrl.state.reason
    assert cmd.as_array().tolist() == [0.0, 0.0, 0.0]


def test_newton_law_without_alignment_turns_out_of_a_local_minimum_once(paper, monkeypatch):
    """Started 170 deg off with ALIGN disabled (a route's key after a switch), eq. 7 descends
    into xi's minimum near 180 deg; the controller sees it by the full-circle scan, ALIGN
    turns to the scan's minimum (out of the basin), and the run ends DONE at the goal --
    never translating from the local minimum. A second local minimum in the same run is
    FAILED, with the reason."""
    from episervo.control.phases import rotate

    start = replace(paper, start=(3.0, 2.0, math.radians(170)))
    m = run_scenario(replace(start, controller={"initial_alignment": False})).metrics
    assert list(m["phases"])[:2] == ["ROTATE", "ALIGN"], m["phase_changes"]
    out = m["phase_changes"][1]["reason"]
    assert "full-circle minimum of xi is 180 deg away" in out and "aligning" in out
    assert m["verdict"] == "DONE" and m["converged"] and not m["false_done"]
    # a scan that keeps saying "local minimum": ALIGN once, then FAILED
    monkeypatch.setattr(rotate, "heading_from_rotation_scan", lambda *a, **k: 3.0)
    m = run_scenario(replace(start, controller={"initial_alignment": False})).metrics
    assert m["verdict"] == "FAILED" and "local minimum" in m["reason"], m["reason"]
    assert [c["phase"] for c in m["phase_changes"]].count("ALIGN") == 1
    assert not m["false_done"]
