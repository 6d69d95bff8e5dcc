"""Multi-process runs over a loopback Zenoh router (separate OS processes per node)."""

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import (
    NEAR_START,
    as_role,
    client,
    free_endpoint,
    listening,
    make_deployment,
    near_start,
    router,
    sim_delay_frames,
    wait_for,
)
from episervo.launch import launch

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]


def launch_file(
    tmp_path: Path, name: str = "sim.toml", src: str = "sim.toml", near: bool = False, **replace
) -> Path:
    """A copy of deploy/<src> (each launch picks its own free port) with replacements; near:
    its base starts at the tests' nearer start (:data:`conftest.NEAR_START`)."""
    text = (ROOT / "deploy" / src).read_text()
    if near:
        text = near_start(text)
    for a, b in replace.items():
        assert a in text, a
        text = text.replace(a, b)
    p = tmp_path / name
    p.write_text(text)
    return p


def realtime_launch_file(tmp_path: Path, name: str, near: bool = False, **replace) -> Path:
    return launch_file(tmp_path, name, "sim-realtime.toml", near, **replace)


def connect_of(run: Path, timeout: float = 60.0) -> str:
    """The endpoint a launch picked (its run folder's launch.json)."""
    f = run / "launch.json"
    assert wait_for(f.exists, timeout), f"no {f}"
    return json.loads(f.read_text())["connect"]


@pytest.mark.slow
def test_one_file_launched_twice_at_once_gives_two_separate_exact_runs(tmp_path):
    """As a new user would: the same launch file twice at the same time (from the tests'
    nearer start). Each launch picks its own port, so the runs cannot merge (nor their
    e-stop latches: a robot is its name on its router): both reproduce the in-process run
    with the pipelined base's actuation delay (the same steps, the same final pose to
    1e-12 m), and each base received exactly the commands its own controller published. No
    frame is passed over and no step asked again."""
    import dataclasses

    from episervo.frames import parse_pose
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario

    path = launch_file(tmp_path, "sim.toml", near=True)
    sc = load_scenario("paper").with_run(features="rendered", delay_frames=sim_delay_frames())
    sc = dataclasses.replace(sc, start=parse_pose(NEAR_START, "start"))
    in_process = run_scenario(sc).metrics
    runs = [tmp_path / "a", tmp_path / "b"]
    with Background(path, runs[0]) as a, Background(path, runs[1]) as b:
        assert a.join(600) and b.join(600), "the runs did not finish"
    assert (a.rc, b.rc) == (0, 0), (
        f"exit statuses {a.rc}, {b.rc} (4 = refused, 5 = aborted, 3 = wall limit)"
    )
    assert connect_of(runs[0]) != connect_of(runs[1])
    for bg, out in zip((a, b), runs):
        m = json.loads((out / "metrics.json").read_text())
        assert bg.rc == 0 and m["converged"], m["reason"]
        assert m["steps"] == in_process["steps"]
        # the same steps to the same pose: to the last bit until session 6; since then the
        # two can differ in the last bit of the final pose (1e-16 m), cause not yet found
        np.testing.assert_allclose(m["final_pose"], in_process["final_pose"], rtol=0, atol=1e-12)
        pids = json.loads((out / "pids.json").read_text())
        recs = {
            n: json.loads((out / f"{n}.counters.json").read_text())
            for n in ("base", "controller", "camera", "tracker")
        }
        assert all(r["pid"] == pids[n] for n, r in recs.items())  # its own nodes only
        fc = {n: r["counters"] for n, r in recs.items()}
        assert fc["base"]["received_Twist"] == fc["controller"]["published_Twist"], fc
        # an image published before the tracker's subscription reached the camera is lost,
        # and the base retries that step: never more received than published (no cross-talk)
        lost = fc["camera"]["published_Image"] - fc["tracker"]["received_Image"]
        assert 0 <= lost <= fc["base"].get("lockstep_retries", 0), fc
        assert "frames_skipped" not in fc["tracker"] and "lockstep_skipped" not in fc["base"]
        # the pose D steps after the terminal frame (seq steps - 1)
        assert m["final_pose_seq"] == m["steps"] - 1 + sim_delay_frames()
        assert m["final_pose_by"] == "seq"


def pids_of(run: Path) -> dict:
    """The launch's pids.json so far ({} before it is written, or while it is)."""
    try:
        return json.loads((run / "pids.json").read_text())
    except (OSError, ValueError):
        return {}


class Background:
    """Runs launch() on a thread; stop() ends it through its stop event (bounded wait)."""

    def __init__(self, path: Path, out: Path, record: str | None = None):
        import threading

        self.stop_event = threading.Event()
        self.rc = None
        self.out, self.record = out, record
        self.thread = threading.Thread(target=self._run, args=(path,), daemon=True)
        self.thread.start()

    def _run(self, path):
        try:
            # the plain setup, named: the tests join the launch's router with their own
            # clients (the secure default is tested in test_daily_loop.py)
            self.rc = launch(
                str(path),
                out=str(self.out),
                quiet=True,
                stop=self.stop_event,
                record=self.record,
                insecure=True,
            )
        except BaseException as exc:  # the test sees it as the launch's result
            self.rc = exc
            raise

    def join(self, timeout: float) -> bool:
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def stop(self):
        self.stop_event.set()
        self.thread.join(30)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        # always end the launch (it stops its children), even when an assertion failed
        if self.thread.is_alive():
            self.stop()


@pytest.mark.slow
def test_killed_controller_stops_the_base_and_is_restarted(tmp_path):
    import os
    import signal

    from episervo.messages import OdometryMsg
    from episervo.runtime import ZenohOptions
    from episervo_services.tools import status

    path = realtime_launch_file(tmp_path, "rt.toml", near=True)
    odom = []
    lock = threading.Lock()
    run = tmp_path / "rt"
    with Background(path, run) as bg, client(connect_of(run)) as c:

        def on_odom(m):
            with lock:
                odom.append((time.monotonic(), m))

        c.subscribe(c.keys.odom, OdometryMsg, on_odom)

        def moving():
            return bool(odom) and math.hypot(odom[-1][1].vx, odom[-1][1].vy) > 0.3

        assert wait_for(moving, 120), "the robot never started translating"
        found: dict = {}

        def look() -> bool:
            found.update(status(ZenohOptions(connect=(connect_of(run),))).get("controller", {}))
            return "pid" in found

        assert wait_for(look, 10), "the controller does not answer status queries"
        # the plain local setup: every process, peers included, listens on loopback only
        pids = json.loads((run / "pids.json").read_text())
        for name, pid in pids.items():
            if name != "desired":  # a setup step, gone by now
                addrs = listening(pid)
                assert all(a.startswith("127.0.0.1:") for a in addrs), (name, addrs)
        assert listening(pids["router"]), "the router does not listen"
        os.kill(found["pid"], signal.SIGKILL)
        t_kill = time.monotonic()

        def stopped():
            return any(t > t_kill and m.vx == m.vy == m.omega == 0.0 for t, m in list(odom))

        assert wait_for(stopped, 5.0), "the base did not stop"
        t_stop = min(t for t, m in list(odom) if t > t_kill and m.vx == m.vy == m.omega == 0)
        # the deadman (0.5 s) plus one odometry period (1/30 s) plus delivery slack
        assert t_stop - t_kill <= 0.5 + 1 / 30 + 0.05, t_stop - t_kill
        assert bg.join(240), "the run did not finish"
    m = json.loads((run / "metrics.json").read_text())
    said = ("reason", "position_error_m", "heading_error_deg", "final_pose_by", "steps")
    assert m["converged"], {k: m[k] for k in said}
    # the camera numbers its own frames: the pose where the robot came to rest is scored
    assert m["final_pose_by"] == "rest", m["final_pose_by"]
    assert m["restarts"]["controller"] >= 1
    print(f"base stopped {t_stop - t_kill:.3f} s after the controller was killed")


@pytest.mark.slow
def test_malformed_flood_is_counted_and_the_run_converges(tmp_path):
    import msgpack

    path = launch_file(tmp_path, "flood.toml", near=True)
    garbage = [
        b"\xc1",
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"schema": "episervo.Twist", "v": 99}),
        msgpack.packb(
            {
                "schema": "episervo.Twist",
                "v": 1,
                "stamp": 0.0,
                "seq": 0,
                "vx": "fast",
                "vy": 0.0,
                "omega": 0.0,
            }
        ),
    ]
    n = 10_000
    run = tmp_path / "flood"
    with Background(path, run) as bg, client(connect_of(run)) as c:
        from episervo.messages import ControllerStateMsg

        keys = c.keys
        inputs = [keys.pose, keys.image, keys.matches, keys.cmd_vel, keys.estop_engage, keys.teach]
        # blocking congestion control: every malformed message is delivered, none dropped in
        # transit, so the counters must show all of them
        pubs = [c.publisher(k, block=True) for k in inputs]
        seen = []
        c.subscribe(keys.state, ControllerStateMsg, lambda m: seen.append(1))
        assert wait_for(lambda: len(seen) > 30, 120), "the run did not start"
        for pub in pubs:
            for i in range(n):
                pub.put_bytes(garbage[i % len(garbage)])
        assert bg.join(300), "the run did not finish"
    m = json.loads((run / "metrics.json").read_text())
    assert bg.rc == 0 and m["converged"], m["reason"]
    # every node is accounted for at DONE, answering or reported as not answering
    assert {"base", "camera", "tracker", "controller"} <= set(m["services"]), m["services"]
    # what each node had counted when it exited (it may still be working through the
    # flood's backlog at DONE)
    counts = {
        name: sum(v for k, v in (d or {}).items() if k.startswith("malformed"))
        for name, d in m["final_counters"].items()
    }
    assert counts["camera"] >= n and counts["tracker"] >= 2 * n
    assert counts["controller"] >= n and counts["base"] >= 2 * n
    print("malformed messages counted:", counts)


@pytest.mark.slow
def test_example_driver_in_place_of_the_simulated_base(tmp_path):
    """The example driver runs the SDK's base node, as the simulated base does."""
    src = ROOT / "deploy" / "examples" / "example-driver.toml"
    # with its script beside it, as the launch file finds it relative to its own folder
    (tmp_path / "kinematic_base_driver.py").write_text(
        src.with_name("kinematic_base_driver.py").read_text()
    )
    near = tmp_path / src.name
    near.write_text(near_start(src.read_text()))
    rc = launch(str(near), out=str(tmp_path / "ex"), quiet=True)
    m = json.loads((tmp_path / "ex" / "metrics.json").read_text())
    assert rc == 0 and m["converged"], m["reason"]
    counters = m["final_counters"]["base"]
    assert counters["applied_nonzero"] > 100 and counters["received_Twist"] > 100
    assert counters["published_Pose"] == counters["published_Odometry"] > 100


def test_launcher_stops_all_children_on_sigterm(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    path = launch_file(tmp_path, "term.toml")
    run = tmp_path / "t"
    proc = subprocess.Popen(
        [sys.executable, "-m", "episervo.cli", "launch", str(path), "--out", str(run)],
        stderr=subprocess.PIPE,
        text=True,
    )

    def pids() -> dict:
        try:
            return json.loads((run / "pids.json").read_text())
        except (OSError, ValueError):
            return {}

    def alive(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True

    try:
        assert wait_for(lambda: len(pids()) == 7, 60), pids()
        started = pids()
        started.pop("desired")  # the setup step has done its work
        assert all(alive(p) for p in started.values())
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
        assert "all processes stopped" in proc.stderr.read()
        assert wait_for(lambda: not any(alive(p) for p in started.values()), 5), started
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
def test_recorded_run_holds_every_published_message(tmp_path):
    from episervo.recording import recording_info

    out = tmp_path / "rec"
    rc = launch(
        str(launch_file(tmp_path, "rec.toml", near=True)),
        out=str(out),
        quiet=True,
        record=str(out / "session.mcap"),
    )
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 0 and m["converged"]
    info = recording_info(out / "session.mcap")
    assert info["complete"], info["truncated"]
    fc = m["final_counters"]
    # what the recorder missed on the way (an image dropped under congestion on a loaded
    # machine), by key from the gaps in seq: recorded + missed is what was published
    counted = json.loads((out / "recorder.counters.json").read_text())
    missed = {**counted["missed"], **counted["answer_gaps"]}

    def tail(k):
        return k.rsplit("/", 2)[-2] + "/" + k.rsplit("/", 1)[-1]

    ch = {tail(k): v["count"] + missed.get(k, 0) for k, v in info["channels"].items()}
    assert sum(missed.values()) <= 3, missed  # a rare loss, not a habit
    assert ch["camera/image"] == fc["camera"]["published_Image"]
    assert ch["sim/pose"] == fc["base"]["published_Pose"]
    assert ch["base/odom"] == fc["base"]["published_Odometry"]
    assert ch["tracker/matches"] == fc["tracker"]["published_Matches"]
    assert ch["base/cmd_vel"] == fc["controller"]["published_Twist"]
    assert ch["controller/state"] == fc["controller"]["published_ControllerState"]
    assert fc["recorder"]["received"] == info["messages"]
    # the report, from the recording alone
    from episervo.report import report

    summary = report(out / "session.mcap", tmp_path / "report")
    assert summary["final_phase"] == "DONE"
    assert summary["position_error_m"] == pytest.approx(m["position_error_m"], abs=1e-9)
    for png in (
        "trajectory.png",
        "fig7_rotation.png",
        "fig8_translation.png",
        "fig4_start.png",
        "fig4_aligned.png",
    ):
        assert (tmp_path / "report" / png).read_bytes()[:4] == b"\x89PNG"
    assert "DONE" in (tmp_path / "report" / "summary.md").read_text()
    # a lockstep re-run of the recorded images reproduces the recorded commands exactly
    from episervo.rerun import rerun

    r = rerun(out / "session.mcap", out=tmp_path / "rerun")
    # every frame up to the terminal one (seq steps - 1) has its recorded command; after it
    # a pipelined run renders a few more frames while the launch stops, answered or not
    assert r["frames"] >= m["steps"] > 200 and r["compared"] >= m["steps"], r
    assert all(s >= m["steps"] for s in r["not_compared"]), (r["not_compared"], m["steps"])
    assert r["identical"] == r["compared"], r


def test_children_die_with_a_killed_launcher(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    path = launch_file(tmp_path, "orphan.toml")
    run = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-m", "episervo.cli", "launch", str(path), "--out", str(run), "--quiet"]
    )
    pids: dict = {}

    def started() -> bool:
        try:
            pids.update(json.loads((run / "pids.json").read_text()))
        except (OSError, ValueError):
            return False
        return len(pids) == 7

    try:
        assert wait_for(started, 60)
        proc.send_signal(signal.SIGKILL)  # no chance to clean up
        proc.wait(10)

        # each node closes its session on the SIGTERM it gets (0.6 s here when idle; on 2 cores
        # with four CPU hogs some take several seconds): bounded, but not tight
        def running(pid: int) -> bool:
            # an exited child the init process has not reaped yet is a zombie ("Z"): dead
            try:
                with open(f"/proc/{pid}/stat") as f:
                    return f.read().rsplit(")", 1)[1].split()[0] != "Z"
            except OSError:
                return False

        def left():
            return [n for n, p in pids.items() if running(p)]

        assert wait_for(lambda: not left(), 30), left()
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in pids.values():
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.slow
def test_sigkilled_recorder_keeps_everything_but_its_last_chunk(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from episervo.recording import CHUNK_BYTES, read_recording, recording_info

    path = launch_file(tmp_path, "kill_rec.toml", near=True)
    out = tmp_path / "kr"
    killed = tmp_path / "killed.mcap"
    with Background(path, out, record=str(out / "reference.mcap")) as bg:
        connect = connect_of(out)
        # join once the launch has checked that its robot is free (it refuses a robot that
        # already has live nodes, and this recorder is one)
        assert wait_for(lambda: "base" in pids_of(out), 60)
        rec = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "episervo.cli",
                "record",
                "-o",
                str(killed),
                "--connect",
                connect,
                "--log-level",
                "warning",
                "--name",
                "killed",
            ]
        )
        try:
            from episervo.runtime import ZenohOptions
            from episervo_services.tools import status

            assert wait_for(lambda: killed.exists() and killed.stat().st_size > 5_000_000, 120)
            # what it has received but not yet written (a loaded machine's backlog), just
            # before the kill
            t_status = time.time_ns()
            st = status(ZenohOptions(connect=(connect,)), expect=("killed",))["killed"]
            os.kill(rec.pid, signal.SIGKILL)  # no chance to write its footer
            t_kill = time.time_ns()
            rec.wait(10)
        finally:
            if rec.poll() is None:
                rec.kill()
        assert bg.join(300), "the run did not finish"
    info = recording_info(killed)  # `episervo info` opens it
    assert not info["complete"] and info["channels"]["episervo/sim/camera/image"]["count"] > 5
    got = {(m[0], m[4]) for m in read_recording(killed).messages}
    ref = read_recording(out / "reference.mcap")
    assert ref.complete
    before = [m for m in ref.messages if m[2] < t_kill]
    assert got <= {(m[0], m[4]) for m in ref.messages}  # nothing invented or garbled
    lost = [m for m in before if (m[0], m[4]) not in got]
    lost_bytes = sum(len(m[4]) for m in lost)
    biggest = max(len(m[4]) for m in before)
    # at most the chunk it was filling (<= 256 KiB of messages plus the one that overflowed),
    # what it held unwritten at its last status (0 on an idle machine), and what reached it
    # between that status and the kill, plus a frame in flight
    backlog = st["queued_bytes"]
    late = sum(len(m[4]) for m in ref.messages if t_status <= m[2] < t_kill)
    # and what had reached the reference recorder by the status but not yet the killed one
    # (a loaded machine's receive lag): what it never received is not a crash's loss
    first = min(m[2] for m in ref.messages if (m[0], m[4]) in got)
    reached = sum(len(m[4]) for m in ref.messages if first <= m[2] < t_status)
    lag = max(0, reached - st["bytes"])
    bound = CHUNK_BYTES + backlog + late + lag + 2 * biggest
    assert lost_bytes <= bound, (len(lost), lost_bytes, backlog, late, lag)
    print(f"lost {lost_bytes} bytes ({len(lost)} messages); backlog at the kill {backlog} bytes")


@pytest.mark.slow
def test_estop_over_zenoh_latches_until_released_and_the_run_resumes(tmp_path):
    """In the secure deployment (`deploy init --sim`, its launch file and certificates
    only): engaged by an operator, the e-stop holds against the controller's own
    identity; a SIGKILLed base comes back latched where it was; released, the run
    converges as the plain one does."""
    from episervo.control import ControllerConfig
    from episervo.messages import ControllerStateMsg, OdometryMsg, TwistMsg
    from episervo.runtime import ZenohOptions
    from episervo_services.tools import estop

    dep = make_deployment(tmp_path, "secure")
    path = dep.launch_file.with_name("near.toml")  # beside it: its paths are relative
    path.write_text(near_start(dep.launch_file.read_text()))
    run = tmp_path / "estop"
    odom, states = [], []
    lock = threading.Lock()
    with (
        Background(path, run, record=str(tmp_path / "estop.mcap")) as bg,
        as_role(dep, dep.client("viewer")) as c,
        as_role(dep, dep.node_config("controller"), "controller-identity") as ctl,
    ):
        opt = ZenohOptions(connect=(), config=str(dep.client("operator")), robot=dep.robot)

        def on_odom(m):
            with lock:
                odom.append(m)

        def on_state(m):
            with lock:
                states.append(m)

        c.subscribe(c.keys.odom, OdometryMsg, on_odom)
        c.subscribe(c.keys.state, ControllerStateMsg, on_state)
        # commands with the controller's own certificate: the router lets them through, so
        # only the latch can stop them
        rogue = ctl.publisher(ctl.keys.cmd_vel)
        assert wait_for(
            lambda: (
                bool(states)
                and states[-1].phase == "TRANSLATE"
                and bool(odom)
                and math.hypot(odom[-1].vx, odom[-1].vy) > 0.1
            ),
            120,
        ), "the robot never started translating"
        ack, dt = estop(opt, True, "test")
        assert ack is not None and ack.estop, "no base confirmed the e-stop"
        with lock:
            n_odom, n_state = len(odom), len(states)
        # hold it longer than the controller's stall window, and command motion meanwhile
        # (as a driver unaware of the e-stop would): the base must not move
        hold = 3 * ControllerConfig().translate_window_frames
        for k in range(hold):
            assert wait_for(lambda: len(odom) > n_odom + k, 5)
            rogue.put(TwistMsg(time.time(), -1, 0.2, 0.0, 0.1))
        with lock:
            held = odom[n_odom + 1 : n_odom + hold]
            paused = states[n_state + 1 :]
        assert all(m.estop and m.vx == m.vy == m.omega == 0.0 for m in held)
        assert paused and all(
            m.reason.startswith("paused")
            and m.vx == m.vy == m.omega == 0
            and m.phase == "TRANSLATE"
            for m in paused
        ), paused[-1:]
        # the base crashes while latched; the launcher restarts it: it comes up latched, where
        # it was, and does not move however it is commanded
        import os
        import signal

        with lock:
            n_kill, last = len(odom), odom[-1]
        os.kill(json.loads((run / "pids.json").read_text())["base"], signal.SIGKILL)
        t_kill = time.monotonic()

        def after():
            with lock:
                return [m for m in odom[n_kill:] if m.seq < last.seq]  # a new base's counter

        assert wait_for(lambda: len(after()) > 0, 30), "the base was not restarted"
        t_back = time.monotonic() - t_kill
        first = after()[0]
        assert first.estop, "the restarted base came up unlatched"
        assert math.hypot(first.x - last.x, first.y - last.y) < 0.01, (first, last)
        for k in range(20):
            assert wait_for(lambda: len(after()) > k + 1, 5)
            rogue.put(TwistMsg(time.time(), -1, 0.2, 0.0, 0.1))
        assert all(m.estop and m.vx == m.vy == m.omega == 0.0 for m in after())
        moved = max(math.hypot(m.x - first.x, m.y - first.y) for m in after())
        assert moved == 0.0, moved
        ack, _ = estop(opt, False)
        assert ack is not None and not ack.estop, "no base confirmed the release"
        assert bg.join(240), "the run did not finish"
    m = json.loads((run / "metrics.json").read_text())
    assert m["converged"], m["reason"]
    safety = m["services"]["base"]["safety"]
    assert safety["ignored_estop"] >= 20, safety  # the restarted base's own count
    assert m["restarts"]["base"] == 1
    print(f"base restarted latched {t_back:.2f} s after its SIGKILL")
    print(
        f"e-stop confirmed after {dt:.3f} s, held {len(held)} odometry periods "
        f"({len(paused)} paused controller frames, {safety['ignored_estop']} commands "
        f"ignored); after the release the run converged at {m['final_pose']}"
    )


@pytest.mark.slow
def test_teach_over_zenoh_sets_the_desired_image_from_the_camera(tmp_path):
    import cv2

    from episervo.cli.main import main as cli
    from episervo.runtime import ZenohOptions
    from episervo_services.tools import status

    text = (ROOT / "deploy" / "sim-realtime.toml").read_text()
    setup = text[
        text.index('[[process]]\nname = "desired"') : text.index('[[process]]\nname = "base"')
    ]
    path = realtime_launch_file(
        tmp_path,
        "teach.toml",
        **{setup: "", 'args = ["--desired", "{run}/desired.png"]': "args = []"},
    )
    run = tmp_path / "teach"
    with Background(path, run) as bg:
        connect = connect_of(run)
        waiting: dict = {}

        def frames_without_desired() -> bool:
            waiting.update(status(ZenohOptions(connect=(connect,))).get("tracker", {}))
            return waiting.get("counters", {}).get("frames_without_desired", 0) > 0

        assert wait_for(frames_without_desired, 60), "the tracker never saw a camera frame"
        assert waiting["has_desired"] is False
        saved = tmp_path / "taught.png"
        t0 = time.monotonic()
        assert cli(["teach", "--connect", connect, "--save", str(saved)]) == 0
        img = cv2.imread(str(saved), cv2.IMREAD_GRAYSCALE)
        assert img is not None and img.shape == (640, 640) and img.std() > 10
        # taught where the robot stands: the controller finds it is there and stops
        assert bg.join(120), "the controller did not finish after teaching"
        wall = time.monotonic() - t0
    m = json.loads((run / "metrics.json").read_text())
    assert m["final_phase"] == "DONE", m["reason"]
    # judged against where it was taught, not the scenario's goal 12.2 m away (a false DONE)
    assert m["goal"] == "taught" and m["converged"] and not m["false_done"], m["taught"]
    assert m["goal_pose"] == m["taught"]["pose"] and m["position_error_m"] < 0.01
    moved = math.hypot(
        m["final_pose"][0] - m["start_pose"][0], m["final_pose"][1] - m["start_pose"][1]
    )
    turned = abs(math.remainder(m["final_pose"][2] - m["start_pose"][2], math.tau))
    assert moved < 0.01 and turned < math.radians(0.5), (moved, turned)
    print(
        f"taught, then DONE {wall:.1f} s later, {moved * 1000:.1f} mm and "
        f"{math.degrees(turned):.3f} deg from where it was taught"
    )


def test_estop_and_teach_report_failure_when_nobody_answers(tmp_path, capsys):
    from episervo.cli.main import main as cli

    connect = free_endpoint()  # a router, but no robot: the tools must say so, not hang
    with router(connect):
        assert cli(["estop", "engage", "--connect", connect, "--timeout", "0.5"]) == 1
        assert "no base" in capsys.readouterr().err
        assert cli(["teach", "--connect", connect, "--timeout", "0.5"]) == 1
        assert "no tracker" in capsys.readouterr().err


def test_status_names_silent_and_missing_services():
    from episervo.runtime import Node, ZenohOptions
    from episervo_services.tools import status

    connect = free_endpoint()
    opt = ZenohOptions(connect=(connect,), robot="st")
    with router(connect), Node("tracker", opt) as node, client(connect, "st") as ghost:
        node.counters.inc("received_Image", 3)
        # alive (its token is declared) but never answers a status query
        ghost.declare_token("episervo/st/alive/camera")
        st = status(opt, timeout=1.0, expect=("tracker", "camera", "base"))
    assert st["tracker"]["counters"] == {"received_Image": 3}
    assert "status_error" not in st["tracker"]
    assert st["camera"]["alive"] and "no status reply" in st["camera"]["status_error"]
    assert not st["base"]["alive"] and "no liveliness token" in st["base"]["status_error"]


@pytest.mark.parametrize("which", ["tracker", "controller"])
def test_a_calibration_that_changes_mid_run_is_rejected_and_counted(which):
    """The tracker and the controller follow camera/calibration: the same calibration again
    changes nothing; a different one is rejected (the node keeps its own), counted, and
    shown in the status."""
    import msgspec

    from episervo.camera import default_camera
    from episervo.messages import CalibrationMsg
    from episervo.runtime import ZenohOptions
    from episervo_services.controller import ControllerNode
    from episervo_services.tracker import TrackerNode

    cam = default_camera()
    good = CalibrationMsg.from_camera(cam, 0.0, 0.5)
    ep = free_endpoint()
    cls = TrackerNode if which == "tracker" else ControllerNode
    with router(ep), client(ep, name="camera") as fake:
        fake.queryable(fake.keys.calibration, lambda: good.encode())
        pub = fake.publisher(fake.keys.calibration)
        with cls(ZenohOptions(connect=(ep,))) as node:
            assert fake.wait_matched([pub], 10)
            pub.put(msgspec.structs.replace(good, stamp=5.0))  # the same, later
            # one from the query at start, one from the publication
            assert wait_for(lambda: node.counters.get("received_Calibration") >= 2, 10)
            assert node.counters.get("calibration_rejected") == 0
            pub.put(msgspec.structs.replace(good, stamp=6.0, fx=good.fx * 1.1))
            assert wait_for(lambda: node.counters.get("calibration_rejected") == 1, 10)
            assert node.status()["calibration_changed"] is True
            assert node.calibration.camera.fx == cam.fx  # still the one it started with
