"""Parameters (docs/parameters.md): one declaration per field, checked in one place; set in a
launch file, on the launch command line or in process alike; read and changed over Zenoh;
kept in every recording."""

import json
import math
import re
import threading
from pathlib import Path

import pytest

from episervo.control import ControllerConfig, EpipolarController
from episervo.drivers.camera import CameraConfig
from episervo.drivers.safety import SafetyConfig
from episervo.errors import ConfigError
from episervo.params import check_value, parse_value, spec_of, specs
from episervo.tracking import TrackerConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper():
    from episervo_sim.scenario import load_scenario

    return load_scenario("paper")


# ---------------------------------------------------------------------------- declarations
def test_the_parameters_doc_is_what_the_command_writes(tmp_path):
    from episervo.cli.main import main
    from episervo.node_params import NODE_PARAMS, config_class, markdown_reference

    doc = (ROOT / "docs" / "parameters.md").read_text()
    assert doc == markdown_reference(), "run `episervo param doc -o docs/parameters.md`"
    assert main(["param", "doc", "-o", str(tmp_path / "p.md")]) == 0
    assert (tmp_path / "p.md").read_text() == doc
    for name in NODE_PARAMS:
        for key, s in specs(config_class(name)).items():
            assert f"| `{key}` |" in doc, (name, key)
            assert s.param.doc, (name, key)  # every parameter says what it is


@pytest.mark.parametrize(
    "cls, kw, key, expected",
    [
        (ControllerConfig, {"alpha": -1}, "alpha", "a finite number > 0 (rad/s per unit of Psi)"),
        (ControllerConfig, {"rotate_window_frames": 1.5}, "rotate_window_frames", "whole number"),
        (ControllerConfig, {"rotation_law": "magic"}, "rotation_law", "one of 'newton'"),
        (ControllerConfig, {"line_search": 1}, "line_search", "true or false"),
        (TrackerConfig, {"ratio": 1.5}, "ratio", "> 0 and <= 1"),
        (TrackerConfig, {"max_pairs": "250"}, "max_pairs", "a whole number >= 0"),
        (SafetyConfig, {"timeout_s": math.inf}, "timeout_s", "a finite number > 0 and <= 5 (s)"),
        (CameraConfig, {"rate_hz": 0}, "rate_hz", ">= 0.5 and <= 1000 (Hz)"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_key_what_was_expected_and_what_came(
    cls, kw, key, expected
):
    with pytest.raises(ConfigError) as e:
        cls(**kw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{key}: expected ") and expected in msg, msg
    assert repr(next(iter(kw.values()))) in msg, msg


def test_values_are_read_as_their_parameter_takes_them():
    c = ControllerConfig.from_dict({"alpha": 400, "limits": {"v_max": 1}}, preset="paper")
    assert type(c.alpha) is float and c.alpha == 400.0 and c.limits.v_max == 1.0
    assert c.rotation_law == "xi"  # the preset, under the changes
    alpha = spec_of(ControllerConfig, "alpha")
    assert parse_value(alpha, "0.1") == 0.1 and parse_value(alpha, 3) == 3.0
    assert parse_value(spec_of(ControllerConfig, "line_search"), "false") is False
    assert parse_value(spec_of(TrackerConfig, "max_pairs"), "120") == 120
    with pytest.raises(ConfigError, match=r"max_pairs: expected a whole number >= 0, got '1.5'"):
        parse_value(spec_of(TrackerConfig, "max_pairs"), "1.5")
    with pytest.raises(ConfigError, match=r"unknown controller key 'alpah'; did you mean 'alpha'"):
        ControllerConfig.from_dict({"alpah": 3})
    # a cross-field rule stays the configuration's own
    with pytest.raises(ConfigError, match="at least replenish_below"):
        TrackerConfig(max_pairs=10)
    # the base's limits are the controller's class, not live there
    assert specs(ControllerConfig)["limits.v_max"].live
    assert not specs(SafetyConfig)["limits.v_max"].live


def test_reconfigure_reaches_every_part_of_the_machine_and_refuses_what_is_not_live(paper):
    """After a live change no part of the running controller holds the old configuration
    (a walk over the whole object graph, so a new holder added later is caught)."""
    import dataclasses

    import numpy as np

    from episervo.params import with_changes
    from episervo_sim.runner import controller_config_for

    cam = paper.camera.build()
    ctrl = EpipolarController(cam, controller_config_for(paper))
    md = np.array([[300.0 + 10 * i, 200.0 + 7 * (i % 5)] for i in range(20)])
    for _ in range(3):
        ctrl.step(md, md + 2.0, 1 / 30)
    old = ctrl.config
    new = with_changes(old, {"alpha": 2.0, "limits.omega_max": 0.3})
    ctrl.reconfigure(new)

    seen, stack, holders = set(), [ctrl], []
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, (str, bytes, int, float, np.ndarray, type)):
            continue
        seen.add(id(o))
        if isinstance(o, ControllerConfig):
            holders.append(o)
            continue
        if isinstance(o, dict):
            stack += list(o.values())
        elif isinstance(o, (list, tuple, set)):
            stack += list(o)
        elif hasattr(o, "__dict__"):
            stack += list(vars(o).values())
        elif dataclasses.is_dataclass(o):
            stack += [getattr(o, f.name) for f in dataclasses.fields(o)]
    assert holders and all(h is new for h in holders), holders
    with pytest.raises(ConfigError, match="only live parameters can.*max_rotation_rad"):
        ctrl.reconfigure(with_changes(new, {"max_rotation_rad": 1.0}))


# ---------------------------------------------------------------------------- launch files
def _launch_file(tmp_path: Path, controller_params: str = "", tracker_params: str = "") -> Path:
    text = (ROOT / "deploy" / "sim.toml").read_text()
    old = 'args = ["--controller", "default", "--dt", "0.03333333333333333"]\nrestart = "always"\n'
    assert old in text
    text = text.replace(
        old,
        old.replace('"default"', '"paper"') + (f"[process.params]\n{controller_params}\n"),
    )
    if tracker_params:
        old = '"--match-threads", "2"]\n'
        assert old in text
        text = text.replace(old, old + f"[process.params]\n{tracker_params}\n")
    p = tmp_path / "params.toml"
    p.write_text(text)
    return p


def test_launch_file_params_are_checked_before_anything_starts(tmp_path):
    from episervo.launch.launcher import _argv
    from episervo.launch.params import apply_sets
    from episervo.launch.spec import load_launch

    spec = load_launch(_launch_file(tmp_path, "alpha = 5\nlimits.v_max = 0.5", "max_pairs = 120"))
    ctl = next(p for p in spec.processes if p.name == "controller")
    assert ctl.params == {"alpha": 5.0, "limits.v_max": 0.5}
    apply_sets(spec, ["controller.alpha=6", "tracker.ratio=0.7"])
    assert ctl.params["alpha"] == 6.0
    argv = _argv(spec, ctl, {"run": "R", "robot": "sim", "connect": "tcp/127.0.0.1:1"})
    assert argv[argv.index("--param") :][:4] == [
        "--param",
        "alpha=6.0",
        "--param",
        "limits.v_max=0.5",
    ]
    trk = next(p for p in spec.processes if p.name == "tracker")
    assert trk.params == {"max_pairs": 120, "ratio": 0.7}

    def refused(ctrl: str = "", trk: str = "", sets=()) -> str:
        with pytest.raises(ConfigError) as e:
            s = load_launch(_launch_file(tmp_path, ctrl, trk))
            apply_sets(s, sets)
        assert "\n" not in str(e.value), e.value
        return str(e.value)

    assert "unknown parameter 'alpah'; did you mean 'alpha'" in refused("alpah = 5")
    assert "alpha: expected a finite number > 0" in refused('alpha = "five"')
    assert "max_pairs: expected a whole number >= 0, got -1" in refused("", "max_pairs = -1")
    assert "did you mean 'controller'" in refused(sets=["controler.alpha=2"])
    assert "expected NAME.KEY=VALUE" in refused(sets=["alpha=2"])
    assert "ratio: expected a finite number > 0 and <= 1, got '2'" in refused(
        sets=["tracker.ratio=2"]
    )
    judge = (ROOT / "deploy" / "sim.toml").read_text() + "[process.params]\nx = 1\n"
    (tmp_path / "judge.toml").write_text(judge)
    with pytest.raises(ConfigError, match="a judge has no parameters"):
        load_launch(tmp_path / "judge.toml")


@pytest.mark.parametrize(
    "key, value, bound",
    [
        ("timeout_s", "1e9", "<= 5 (s)"),  # a deadman that never fires is none
        ("reject_factor", "1e9", "<= 10"),
        ("limits.v_max", "1e9", "<= 5 (m/s)"),
        ("limits.omega_max", "7", f"<= {2 * math.pi!r} (rad/s)"),
        ("limits.a_max", "21", "<= 20 (m/s^2)"),
        ("limits.alpha_max", "1e300", "<= 20 (rad/s^2)"),
    ],
)
def test_the_bases_safety_rules_have_an_upper_bound_everywhere_they_are_given(
    tmp_path, key, value, bound
):
    """A huge deadman timeout or limit, from a launch file's [process.params], ``--set`` or
    the configuration itself, is refused in one line naming the bound (and the bound is in
    docs/parameters.md)."""
    from episervo.launch.params import apply_sets
    from episervo.launch.spec import load_launch

    spec = spec_of(SafetyConfig, key)
    with pytest.raises(ConfigError) as e:
        parse_value(spec, value)
    assert f"{key}: expected a finite number" in str(e.value) and bound in str(e.value), e.value
    assert check_value(spec, spec.param.le) == spec.param.le  # the bound itself is allowed
    with pytest.raises(ConfigError, match=re.escape(bound)):
        apply_sets(load_launch(ROOT / "deploy" / "sim.toml"), [f"base.{key}={value}"])
    text = (ROOT / "deploy" / "sim.toml").read_text()
    old = '"--delay-frames", "2", "--state", "{run}/base.state.json"]\n'
    assert old in text
    p = tmp_path / "huge.toml"
    p.write_text(text.replace(old, old + f"[process.params]\n{key} = {value}\n"))
    with pytest.raises(ConfigError, match=re.escape(bound)):
        load_launch(p)
    if key.startswith("limits."):  # the controller's limits are the same class
        with pytest.raises(ConfigError, match=re.escape(bound)):
            parse_value(spec_of(ControllerConfig, key), value)
    doc = (ROOT / "docs" / "parameters.md").read_text()
    row = next(ln for ln in doc.splitlines() if ln.startswith(f"| `{key}` | `{spec.default}`"))
    assert f"| {spec.range_text()} |" in row and "<=" in row and "at most" in row, row


def test_a_node_takes_its_param_flags_and_refuses_a_bad_one():
    from episervo.runtime.params import configured
    from episervo_services.controller import parser

    a = parser().parse_args(["--controller", "paper", "--param", "alpha=5", "--param", "k=0.3"])
    c = configured(ControllerConfig.preset(a.controller), a.param)
    assert (c.alpha, c.k, c.rotation_law) == (5.0, 0.3, "xi")
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        configured(ControllerConfig(), ["alpha"])
    with pytest.raises(ConfigError, match="hysteresis"):  # the whole configuration checked
        configured(ControllerConfig(), ["xi_exit=1e-12"])


def test_in_process_set_takes_the_same_keys_and_checks(paper):
    from episervo_sim.scenario import controller_config_for, tracker_config_for

    sc = paper.with_params(
        ["controller.alpha=5", "tracker.max_pairs=120", "controller.limits.v_max=0.5"]
    )
    assert controller_config_for(sc).alpha == 5.0 and controller_config_for(sc).limits.v_max == 0.5
    assert tracker_config_for(sc).max_pairs == 120
    with pytest.raises(ConfigError, match="did you mean 'max_pairs'"):
        paper.with_params(["tracker.max_pair=1"])
    with pytest.raises(ConfigError, match="controller.KEY=VALUE or tracker.KEY=VALUE"):
        paper.with_params(["base.timeout_s=1"])


def test_simulate_set_is_checked_and_the_metrics_say_what_ran(tmp_path, capsys):
    from episervo.cli.main import main

    args = ["simulate", "--out", str(tmp_path), "--no-figures", "--quiet", "--max-time", "0.5"]
    assert main([*args, "--set", "controller.alpah=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "did you mean 'alpha'" in err, err
    main([*args, "--set", "controller.limits.v_max=0.25", "--controller", "paper"])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["params"]["controller"]["limits.v_max"] == 0.25
    assert m["params"]["controller"]["rotation_law"] == "xi"


def test_a_recording_states_the_parameters_in_every_part_and_without_its_summary(tmp_path):
    from episervo.messages import ParamsMsg, TwistMsg
    from episervo.recording import McapRecorder, SplitRecorder, recording_info

    key = "episervo/sim/controller/params"
    first = ParamsMsg(stamp=1.0, node="controller", values=json.dumps({"alpha": 3.0})).encode()
    later = ParamsMsg(stamp=2.0, node="controller", values=json.dumps({"alpha": 2.0})).encode()
    rec = SplitRecorder(tmp_path / "s.mcap", split_bytes=2000, chunk_bytes=512)
    rec.write(key, first, 1)
    for i in range(300):
        rec.write("episervo/sim/base/cmd_vel", TwistMsg(i, i, 0.1, 0, 0).encode(), 10 + i)
    rec.write(key, later, 400)
    for i in range(300):
        rec.write("episervo/sim/base/cmd_vel", TwistMsg(i, i, 0.1, 0, 0).encode(), 500 + i)
    rec.close()
    assert len(rec.paths) >= 3
    said = [recording_info(p)["params"]["controller"]["alpha"] for p in rec.paths]
    # every part says what was in force: before the change (parts with no Params message of
    # their own too), then after it
    assert said[:2] == [3.0, 3.0] and said[-1] == 2.0, said
    assert said == sorted(said, reverse=True), said
    # a recorder killed before its close: the parameters from the messages themselves
    killed = McapRecorder(tmp_path / "k.mcap", chunk_bytes=256)
    killed.write(key, first, 1)
    for i in range(100):
        killed.write("episervo/sim/base/cmd_vel", TwistMsg(i, i, 0.1, 0, 0).encode(), 10 + i)
    info = recording_info(tmp_path / "k.mcap")
    assert not info["complete"] and info["params"] == {"controller": {"alpha": 3.0}}


# ---------------------------------------------------------------------------- the node's side
class _FakeNode:
    """What a ParamServer needs of its node, without a session."""

    def __init__(self, name: str):
        from episervo.runtime import Counters

        self.name, self.counters = name, Counters()

    def warn_counted(self, counter: str, *a) -> None:
        self.counters.inc(counter)


def test_a_set_takes_live_values_only_and_says_why_not():
    from episervo.messages import ParamsMsg
    from episervo.runtime.params import ParamServer

    applied = []
    srv = ParamServer(
        _FakeNode("controller"), ControllerConfig(), lambda c: applied.append(c) or 41
    )
    ok = srv.change({"alpha": "2.5", "limits.v_max": 0.4})
    assert ok.ok and ok.last_frame == 41 and applied[-1].alpha == 2.5
    assert json.loads(ok.values)["limits.v_max"] == 0.4 and srv.config is applied[-1]
    no = srv.change({"max_rotation_rad": "1"})
    assert no.ok is False and "controller.max_rotation_rad is read at start" in no.reason
    assert "set it in the launch file" in no.reason and srv.config.max_rotation_rad != 1.0
    assert "did you mean 'alpha'" in srv.change({"alpah": 1}).reason
    assert "expected a finite number > 0" in srv.change({"alpha": "-1"}).reason
    bad = srv.request(b"\x93\x01")
    assert bad.ok is False and "malformed set request" in bad.reason
    assert srv.request(ParamsMsg(stamp=0.0, node="controller", values="[1]").encode()).ok is False
    assert (
        srv.node.counters.get("params_changed") == 1
        and srv.node.counters.get("params_refused") == 3
    )
    assert srv.node.counters.get("params_malformed") == 2
    # a node without live handling takes nothing live
    fixed = ParamServer(_FakeNode("tracker"), TrackerConfig(), None)
    r = fixed.change({"max_pairs": 100})
    assert r.ok is False and r.reason.startswith("tracker.max_pairs is read at start")
    assert json.loads(fixed.message().live) == []


def test_a_huge_integer_or_deeply_nested_set_is_refused_not_a_traceback(tmp_path, capsys):
    """A JSON or TOML integer beyond any float and JSON nested past Python's recursion limit
    are refused in one line (a set: an answer, counted), never an exception that skips the
    reply (and, in a launch file, an exit 2, not an internal error)."""
    from episervo.cli.main import main
    from episervo.launch.spec import load_launch
    from episervo.messages import ParamsMsg
    from episervo.runtime.params import ParamServer

    huge = "9" * 400
    with pytest.raises(ConfigError) as e:
        check_value(spec_of(SafetyConfig, "timeout_s"), int(huge), "base")
    msg = str(e.value)
    assert msg.startswith("base:timeout_s: expected a finite number > 0") and "\n" not in msg
    assert "an integer of 400 digits" in msg and len(msg) < 200, msg

    srv = ParamServer(_FakeNode("controller"), ControllerConfig(), lambda c: 1)
    big = srv.request(
        ParamsMsg(
            stamp=0.0,
            node="controller",
            values=f'{{"alpha": {huge}}}',
        ).encode()
    )
    assert big.ok is False and "alpha: expected a finite number > 0" in big.reason, big.reason
    deep = srv.request(
        ParamsMsg(
            stamp=0.0,
            node="controller",
            values="[" * 100_000 + "]" * 100_000,
        ).encode()
    )
    assert deep.ok is False and deep.reason.startswith("malformed set request"), deep.reason
    nested = '{"alpha": ' + "[" * 100_000 + "]" * 100_000 + "}"
    assert srv.request(ParamsMsg(stamp=0.0, node="controller", values=nested).encode()).ok is False
    assert srv.node.counters.get("params_refused") == 1
    assert srv.node.counters.get("params_malformed") == 2
    assert srv.config.alpha == ControllerConfig().alpha

    text = (ROOT / "deploy" / "sim.toml").read_text()
    old = '"--delay-frames", "2", "--state", "{run}/base.state.json"]\n'
    f = tmp_path / "huge.toml"
    f.write_text(text.replace(old, old + f"[process.params]\ntimeout_s = {huge}\n"))
    with pytest.raises(ConfigError, match="timeout_s: expected a finite number"):
        load_launch(f)
    capsys.readouterr()
    assert main(["launch", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "timeout_s: expected" in err and "internal" not in err, err


class _StretchedWaits(threading.Event):
    """The camera's pacing event, whose waits ignore their timeout while ``stretch`` is set:
    only a set() ends them (a wait as long as any rate could make it, without a clock)."""

    def __init__(self):
        super().__init__()
        self.stretch, self.stretched = True, threading.Event()

    def wait(self, timeout=None):
        if not self.stretch:
            return super().wait(timeout)
        self.stretched.set()
        return super().wait(60.0)


def test_a_camera_rate_change_wakes_the_wait_for_the_next_frame_and_is_bounded():
    """A live rate_hz change takes effect during the wait for the next frame (a slow rate
    cannot park the loop), stop ends that wait too, and the range refuses a rate whose
    period would be a wait of hours (or overflow the wait's timeout)."""
    import queue

    import numpy as np

    from episervo.drivers.camera import CameraDriver, CameraNode
    from episervo.runtime import ZenohOptions
    from episervo_sim.devices import SimCamera
    from episervo_sim.scenario import load_scenario

    class Still(CameraDriver):  # no pose needed: each grab is a frame
        calibration = SimCamera(load_scenario("paper")).calibration

        def grab(self):
            return np.zeros((4, 4), np.uint8)

    node = CameraNode(Still(), ZenohOptions(), clock="realtime", rate_hz=0.5)
    frames: queue.Queue[int] = queue.Queue()
    node._frame = lambda stamp, seq: frames.put(seq) or True  # no session: count the frames
    node._pacing = waits = _StretchedWaits()
    loop = threading.Thread(target=node._run_realtime, daemon=True)
    loop.start()
    assert waits.stretched.wait(30), "the loop never waited for its first frame"
    assert frames.empty()
    waits.stretch = False
    answer = node._params.change({"rate_hz": "1000"})
    assert answer.ok, answer.reason
    assert [frames.get(timeout=30) for _ in range(3)] == [1, 2, 3]  # the wait ended at once
    for bad in ("0.001", "1e-300", "1e9", "0"):
        no = node._params.change({"rate_hz": bad})
        assert no.ok is False and "rate_hz: expected a finite number >= 0.5 and <= 1000" in (
            no.reason
        ), no.reason
    assert node.rate_hz == 1000.0
    waits.stretched.clear()
    waits.stretch = True
    assert waits.stretched.wait(30)
    node.stop.set()  # ends a wait, however long
    loop.join(30)
    assert not loop.is_alive(), "stop did not end the wait for the next frame"


# ---------------------------------------------------------------------------- runs
@pytest.mark.slow
@pytest.mark.multiprocess
def test_params_in_a_launch_give_the_in_process_run_bit_for_bit_and_the_recording_holds_them(
    tmp_path,
):
    """A controller gain and limit set in the launch file and a tracker setting on the
    command line give the in-process run with the same values to the last bit (a short
    run: the paper controller's ROTATE fails once it has turned max_rotation_rad); each
    value makes a difference (the run without it differs), and the recording, the counters
    files and summary.json say what every node ran with (a re-run takes them from there)."""
    from episervo.launch import launch
    from episervo.recording import recording_info
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario

    out = tmp_path / "run"
    rc = launch(
        str(
            _launch_file(
                tmp_path,
                "alpha = 5\nmax_rotation_rad = 0.3\nselfcal.enabled = true\n"
                "selfcal.min_arc_deg = 10",
            )
        ),
        out=str(out),
        quiet=True,
        record=str(out / "session.mcap"),
        sets=("tracker.max_pairs=120",),
    )
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 1 and m["verdict"] == "FAILED", (rc, m["reason"])

    def inproc(*sets):
        sc = load_scenario("paper").with_run(
            features="rendered", delay_frames=2, controller="paper"
        )
        return run_scenario(sc.with_params(sets)).metrics

    sets = (
        "controller.alpha=5",
        "controller.max_rotation_rad=0.3",
        "tracker.max_pairs=120",
        "controller.selfcal.enabled=true",
        "controller.selfcal.min_arc_deg=10",
    )
    ref = inproc(*sets)
    assert m["steps"] == ref["steps"] and m["final_pose"] == ref["final_pose"], (m, ref)
    assert m["reason"] == ref["reason"]
    # the online calibration over Zenoh: what it estimated, as in process, in metrics.json
    # (from the controller's state messages) and in the recording
    wire = ("cx", "cy", "aspect", "centre_sigma_px", "shape", "shape_sigma", "applied")
    assert m["selfcal"]["cx"] is not None
    assert {k: m["selfcal"][k] for k in wire} == {k: ref["selfcal"][k] for k in wire}
    assert [c["phase"] for c in m["phase_changes"]] == [c["phase"] for c in ref["phase_changes"]]
    for left_out in range(2):  # alpha, max_pairs: each one changes the run
        other = inproc(*[s for i, s in enumerate(sets) if i != (0 if left_out == 0 else 2)])
        assert other["final_pose"] != ref["final_pose"], sets[left_out]

    from episervo.messages import ControllerStateMsg
    from episervo.recording import iter_recording

    states = [
        ControllerStateMsg.decode(r.payload)
        for r in iter_recording(out / "session.mcap", decode_images=False)
        if r.schema == ControllerStateMsg.SCHEMA
    ]
    assert states and all(st.selfcal_cx is not None for st in states)
    assert states[-1].selfcal_aspect == m["selfcal"]["aspect"]
    assert states[-1].selfcal_applied == m["selfcal"]["applied"]
    info = recording_info(out / "session.mcap")
    p = info["params"]
    assert p["controller"]["alpha"] == 5.0 and p["controller"]["rotation_law"] == "xi"
    assert p["tracker"]["max_pairs"] == 120 and set(p) >= {
        "controller",
        "tracker",
        "base",
        "camera",
    }
    counted = json.loads((out / "controller.counters.json").read_text())
    assert counted["params"]["max_rotation_rad"] == 0.3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_status"]["tracker"]["params"]["max_pairs"] == 120
    # a re-run starts with the parameters the recording states: the same commands
    from episervo.rerun import rerun

    r = rerun(out / "session.mcap")
    assert r["controller"] == "recorded" and r["compared"] >= m["steps"], r
    assert r["identical"] == r["compared"], r


@pytest.mark.slow
@pytest.mark.multiprocess
def test_param_set_changes_the_next_frame_refuses_the_rest_and_a_viewers(tmp_path, capsys):
    """Over a running (secure) lockstep launch: the operator's `param set` of a live limit
    bounds every command from the next frame on (seen in ControllerState); a start-only
    parameter is refused with its reason; a viewer's set is refused by the router, a set by
    a wildcard query by the node; `param get` and the recording show the new value."""
    from conftest import wait_for
    from episervo.cli.main import main
    from episervo.messages import ControllerStateMsg, ParamsMsg
    from episervo.recording import recording_info
    from episervo.runtime import Node, ZenohOptions
    from episervo.runtime.discovery import discover
    from episervo.launch import launch
    from test_services import Background, connect_of

    class Secure(Background):  # the launch's own deployment, as `episervo launch` makes
        def _run(self, path):
            self.rc = launch(
                str(path), out=str(self.out), quiet=True, stop=self.stop_event, record=self.record
            )

    out = tmp_path / "run"
    path = tmp_path / "sim.toml"
    path.write_text((ROOT / "deploy" / "sim.toml").read_text())
    with Secure(path, out, record=str(out / "session.mcap")) as bg:
        connect_of(out)
        assert wait_for(lambda: (out / "pids.json").exists(), 120)
        found = discover(str(out), None, "viewer")
        assert found.config, "the launch is secure by default"
        states: list[ControllerStateMsg] = []
        lock = threading.Lock()

        def keep(msg):
            with lock:
                states.append(msg)

        opt = ZenohOptions(connect=(), config=found.config, robot=found.robot)
        with Node("watch", opt, liveliness=False) as viewer:
            viewer.subscribe(viewer.keys.state, ControllerStateMsg, keep)
            assert wait_for(lambda: any(abs(s.omega) > 0.05 for s in states), 300), "no rotation"
            cli = ["--run", str(out), "--timeout", "10"]
            capsys.readouterr()

            # a viewer may read, not set
            assert main(["param", "get", "controller", "limits.omega_max", *cli]) == 0
            assert capsys.readouterr().out.strip() == "1.0"
            assert (
                main(
                    [
                        "param",
                        "set",
                        "controller",
                        "limits.omega_max",
                        "0.5",
                        *cli,
                        "--as",
                        "viewer",
                    ]
                )
                == 1
            )
            err = capsys.readouterr().err.strip()
            assert "\n" not in err and "only the operator may set parameters" in err, err
            req = ParamsMsg(
                stamp=0.0,
                node="controller",
                values=json.dumps({"limits.omega_max": 0.5}),
            ).encode()
            got = [
                ParamsMsg.decode(d)
                for _, d in viewer.query(viewer.keys.params("controller") + "/*", 10, payload=req)
            ]
            assert got and all(g.ok is False and "names one node exactly" in g.reason for g in got)

            # start-only parameters are refused with the reason
            assert main(["param", "set", "tracker", "max_pairs", "100", *cli]) == 1
            err = capsys.readouterr().err
            assert "tracker.max_pairs is read at start" in err and "launch file" in err, err
            assert main(["param", "set", "controller", "max_rotation_rad", "1", *cli]) == 1
            assert "controller.max_rotation_rad is read at start" in capsys.readouterr().err

            # the operator's live changes: the rate limits at their bounds (20 per s^2: 0.67 a
            # frame at 30 Hz), the limits to 0.5 (within a frame's change of 0.01), then 0.01
            for key, value in (("limits.alpha_max", "20"), ("limits.a_max", "20")):
                assert main(["param", "set", "controller", key, value, *cli]) == 0
            for key in ("limits.v_max", "limits.omega_max"):
                assert main(["param", "set", "controller", key, "0.5", *cli]) == 0
            said = capsys.readouterr().out.strip().splitlines()[-1]
            halved = int(re.search(r"the frames after (\d+) run with it", said).group(1))
            assert wait_for(lambda: any(s.seq > halved for s in states), 300)
            assert main(["param", "set", "controller", "limits.v_max", "0.01", *cli]) == 0
            assert main(["param", "set", "controller", "limits.omega_max", "0.01", *cli]) == 0
            said = capsys.readouterr().out.strip().splitlines()[-1]
            assert said.startswith("controller.limits.omega_max = 0.01 (was 0.5)"), said
            last = int(re.search(r"the frames after (\d+) run with it", said).group(1))
            assert wait_for(lambda: sum(s.seq > last for s in states) >= 10, 300)
            with lock:
                before = [s for s in states if s.seq <= last]
                after = [s for s in states if s.seq > last]
            assert any(abs(s.omega) > 0.01 for s in before)
            assert min(s.seq for s in after) == last + 1  # the very next frame
            # the speed clamp scales (vx, vy) by v_max / |v|: the norm it gives is v_max to
            # the last bit or one rounding above it (0.010000000000000002: the failure of
            # sessions 15 and 16 under load), so the limit holds to 1e-12 relative
            over = [
                (s.seq, s.phase, s.omega, s.vx, s.vy)
                for s in after
                if abs(s.omega) > 0.01 or math.hypot(s.vx, s.vy) > 0.01 * (1 + 1e-12)
            ]
            assert not over, (last, over)  # seq, phase and command of each frame over a limit
            assert main(["param", "get", "controller", "limits.omega_max", *cli]) == 0
            assert capsys.readouterr().out.strip() == "0.01"
        bg.stop()
    assert recording_info(out / "session.mcap")["params"]["controller"]["limits.omega_max"] == 0.01
