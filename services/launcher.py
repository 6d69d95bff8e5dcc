"""``episervo launch FILE.toml``: start the services of a launch file as child processes,
show their status, restart crashed ones by policy, stop all cleanly on Ctrl-C / SIGTERM, and
(with ``--out``) write the run's metrics.json once the controller is DONE or FAILED.

Launch file (see deploy/sim.toml)::

    [launch]
    robot = "sim"                          # key namespace
    connect = "tcp/127.0.0.1:7447"         # where every service connects
    scenario = "paper"                     # goal and metrics (simulation)
    desired = "{run}/desired.png"          # optional: render the desired image first (sim)
    max_wall_s = 600                       # give up after this long

    [[process]]
    name = "router"
    module = "services.router"             # python -m <module>
    args = ["--listen", "tcp/127.0.0.1:7447"]
    restart = "always"                     # never | on-failure | always
    restart_delay_s = 1.0                  # wait before a restart

``{run}`` is the run folder (``--out`` or a temporary one), ``{robot}`` and ``{connect}`` the
values above.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from episervo.errors import ConfigError

RESTART = ("never", "on-failure", "always")


@dataclass
class ProcessSpec:
    """module: run as ``python -m module``; or script: a Python file (relative paths from the
    project root)."""

    name: str
    module: str | None = None
    script: str | None = None
    args: list[str] = field(default_factory=list)
    restart: str = "on-failure"
    max_restarts: int = 5
    restart_delay_s: float = 1.0


@dataclass
class LaunchSpec:
    robot: str = "sim"
    connect: str = "tcp/127.0.0.1:7447"
    scenario: str | None = None
    desired: str | None = None
    max_wall_s: float = 600.0
    processes: list[ProcessSpec] = field(default_factory=list)
    source: str = ""


def load_launch(path: str) -> LaunchSpec:
    p = Path(path)
    try:
        d = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read launch file: {exc.strerror}", str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(p)) from None
    top = d.get("launch", {})
    known = {"robot", "connect", "scenario", "desired", "max_wall_s"}
    bad = sorted(set(top) - known)
    if bad:
        raise ConfigError(f"unknown [launch] key(s) {bad}; known {sorted(known)}", str(p))
    spec = LaunchSpec(**top, source=str(p))
    procs = d.get("process", [])
    if not procs:
        raise ConfigError("no [[process]] entries", str(p))
    for i, pr in enumerate(procs):
        try:
            ps = ProcessSpec(**pr)
        except TypeError as exc:
            raise ConfigError(f"[[process]] #{i + 1}: {exc}", str(p)) from None
        if (ps.module is None) == (ps.script is None):
            raise ConfigError(f"{ps.name}: give exactly one of module or script", str(p))
        if ps.restart not in RESTART:
            raise ConfigError(f"{ps.name}: restart must be one of {RESTART}", str(p))
        spec.processes.append(ps)
    return spec


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM when the launcher dies, however it dies (Linux
    prctl PR_SET_PDEATHSIG), so no service outlives its launcher."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


class Child:
    def __init__(self, spec: ProcessSpec, argv: list[str], log_dir: Path, env: dict):
        self.spec, self.argv, self.log_dir, self.env = spec, argv, log_dir, env
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.started = 0.0

    def start(self) -> None:
        log = open(self.log_dir / f"{self.spec.name}.log", "ab")
        self.proc = subprocess.Popen(self.argv, stdout=log, stderr=subprocess.STDOUT,
                                     env=self.env, start_new_session=True,
                                     preexec_fn=_die_with_parent)
        log.close()
        self.started = time.monotonic()

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def stop(self, timeout: float = 5.0) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(2)


TERMINAL = ("DONE", "STALLED", "FAILED")

# modules whose service declares a liveliness token named after the module
_TOKEN_MODULES = ("services.base", "services.camera", "services.tracker",
                  "services.controller", "services.recorder")


def render_desired(scenario: str, out: Path) -> None:
    import cv2

    from sim.scenario import load_scenario
    from sim.virtual_camera import VirtualCamera

    sc = load_scenario(scenario)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), VirtualCamera(sc).image(sc.goal))


class RunWatcher:
    """Follows controller state and ground-truth pose over Zenoh to write metrics.json."""

    def __init__(self, spec: LaunchSpec):
        import zenoh

        from episervo.messages import ControllerStateMsg, PoseMsg

        from episervo.transport import Keys, ZenohOptions, zenoh_config

        self.keys = Keys(spec.robot)
        self.session = zenoh.open(zenoh_config(ZenohOptions(connect=(spec.connect,),
                                                            robot=spec.robot)))
        self.done = threading.Event()
        self.pose = None
        self.states: list = []
        self.phase_changes: list = []
        self.lock = threading.Lock()

        def on_state(sample):
            try:
                m = ControllerStateMsg.decode(sample.payload.to_bytes())
            except Exception:
                return
            with self.lock:
                if not self.phase_changes or self.phase_changes[-1][1] != m.phase:
                    self.phase_changes.append((m.stamp, m.phase, m.reason))
                if not self.done.is_set():
                    self.last_state = m          # frozen at the first terminal phase
                if m.phase in TERMINAL:
                    self.done.set()

        def on_pose(sample):
            try:
                m = PoseMsg.decode(sample.payload.to_bytes())
            except Exception:
                return
            with self.lock:
                self.pose = m
                if self.first_pose is None:
                    self.first_pose = m          # where the base really started

        self.first_pose = None
        self.subs = [self.session.declare_subscriber(self.keys.state, on_state),
                     self.session.declare_subscriber(self.keys.pose, on_pose)]

    def metrics(self, scenario, wall: float) -> dict:
        """metrics.json: the controller's verdict next to the ground truth (as the in-process
        runner writes it). Times are seconds since the first controller state; start_pose is
        the first pose the base published."""
        from sim.runner import pose_errors

        with self.lock:
            st, pose, changes = getattr(self, "last_state", None), self.pose, \
                list(self.phase_changes)
            first = self.first_pose
        phases: dict[str, float] = {}
        t_first = changes[0][0] if changes else 0.0
        t_end = st.stamp if st else t_first
        for (ta, name, _), nxt in zip(changes, changes[1:] + [(t_end, None, None)]):
            if name not in TERMINAL:
                phases[name] = round(phases.get(name, 0.0) + nxt[0] - ta, 6)
        fp = [pose.x, pose.y, pose.theta] if pose else [math.nan] * 3
        start = [first.x, first.y, first.theta] if first else list(scenario.start)
        err = pose_errors(scenario.goal, fp)
        run = scenario.run
        converged = (err["position_error_m"] <= run.tol_position_m
                     and abs(err["heading_error_deg"]) <= run.tol_heading_deg)
        verdict = st.phase if st and st.phase in TERMINAL else "TIMEOUT"
        gx, gy, _ = scenario.goal
        return {"scenario": scenario.name, "verdict": verdict, "converged": converged,
                "false_done": verdict == "DONE" and not converged,
                "tolerance": {"position_m": run.tol_position_m,
                              "heading_deg": run.tol_heading_deg},
                "final_phase": st.phase if st else None, "reason": st.reason if st else "",
                **err,
                "distance_estimate_m": st.distance_estimate if st else None,
                "noise_estimate_px": st.noise_px if st else None,
                "final_pose": fp, "start_pose": start,
                "goal_pose": list(scenario.goal),
                "start_distance_m": math.hypot(start[0] - gx, start[1] - gy),
                "steps": st.seq + 1 if st else 0, "sim_time_s": t_end - t_first,
                "wall_time_s": wall,
                "phases": phases, "features": "rendered", "transport": "zenoh",
                "phase_changes": [{"t": round(t - t_first, 6), "phase": p, "reason": r}
                                  for t, p, r in changes]}

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def timing_summary(m: dict) -> dict:
    """The run's frame timing from the services' status at the end: the camera's effective
    rate (images published over the run's duration), the image age at the controller and the
    frames the tracker skipped (None where a service did not answer)."""
    sv = m.get("services", {})

    def get(name, *keys):
        d = sv.get(name, {})
        for k in keys:
            d = d.get(k) if isinstance(d, dict) else None
        return d

    images = get("camera", "counters", "published_Image")
    dur = m.get("sim_time_s") or 0.0
    return {"camera_rate_hz": images / dur if images and dur > 0 else None,
            "image_age_ms_p50": get("controller", "image_age_ms_p50"),
            "image_age_ms_p95": get("controller", "image_age_ms_p95"),
            "tracker_frames_skipped": get("tracker", "counters", "frames_skipped") or 0,
            "tracker_frames": get("tracker", "counters", "published_Matches")}


def final_counters(log_path: Path) -> dict | None:
    """The last 'final counters {...}' line a service logged at exit."""
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except OSError:
        return None
    for ln in reversed(lines):
        if " final counters " in ln:
            try:
                return json.loads(ln.split(" final counters ", 1)[1])
            except ValueError:
                return None
    return None


def launch(path: str, out: str | None = None, quiet: bool = False,
           stop: threading.Event | None = None, record: str | None = None) -> int:
    spec = load_launch(path)
    if record:
        # the recorder starts right after the router and stops after every publisher
        spec.processes.insert(1 if spec.processes[0].module == "services.router" else 0,
                              ProcessSpec("recorder", "services.recorder",
                                          args=["-o", record], restart="on-failure"))
    stop = stop or threading.Event()
    run = Path(out) if out else Path(tempfile.mkdtemp(prefix="episervo-run-"))
    run.mkdir(parents=True, exist_ok=True)
    subst = {"run": str(run), "robot": spec.robot, "connect": spec.connect}

    def fmt(s: str) -> str:
        return s.format(**subst)

    def say(msg: str) -> None:
        if not quiet:
            print(f"[launch] {msg}", file=sys.stderr, flush=True)

    if spec.desired:
        say(f"rendering the desired image of {spec.scenario} -> {fmt(spec.desired)}")
        render_desired(spec.scenario or "paper", Path(fmt(spec.desired)))
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    children = []
    for ps in spec.processes:
        if ps.module:
            argv = [sys.executable, "-m", ps.module, *[fmt(a) for a in ps.args]]
        else:
            script = Path(fmt(ps.script))
            script = script if script.is_absolute() else Path(root) / script
            argv = [sys.executable, str(script), *[fmt(a) for a in ps.args]]
        if ps.module != "services.router":
            argv += ["--connect", spec.connect, "--robot", spec.robot]
        children.append(Child(ps, argv, run, env))
    watcher = None
    t0 = time.monotonic()
    rc = 0
    try:
        def write_pids() -> None:
            (run / "pids.json").write_text(json.dumps(
                {c.spec.name: c.proc.pid for c in children if c.proc is not None}) + "\n")

        for c in children:
            c.start()
            write_pids()
            say(f"started {c.spec.name} (pid {c.proc.pid})")
            if c.spec.module == "services.router":
                time.sleep(0.3)  # the router must listen before peers connect to it
            if c.spec.name == "recorder":
                _wait_token(spec, "recorder", 15.0)   # record from the first message on
        if out:
            watcher = RunWatcher(spec)
        last_status = 0.0
        while not stop.is_set():
            if watcher is not None and watcher.done.is_set():
                break
            if time.monotonic() - t0 > spec.max_wall_s:
                say(f"giving up after {spec.max_wall_s:g} s")
                rc = 3
                break
            for c in children:
                code = c.poll()
                if code is None:
                    continue
                pol = c.spec.restart
                again = pol == "always" or (pol == "on-failure" and code != 0)
                if again and c.restarts < c.spec.max_restarts:
                    # like systemd's RestartSec: a crash loop cannot spin, and the others see
                    # the outage (a base's deadman fires before a new controller takes over)
                    if getattr(c, "due", None) is None:
                        c.due = time.monotonic() + c.spec.restart_delay_s
                        say(f"{c.spec.name} exited with {code}; restarting in "
                            f"{c.spec.restart_delay_s:g} s")
                    if time.monotonic() < c.due:
                        continue
                    c.due = None
                    c.restarts += 1
                    say(f"{c.spec.name}: restart {c.restarts}/{c.spec.max_restarts}")
                    c.start()
                    write_pids()
                elif c.proc is not None and c.proc.returncode is not None and not getattr(
                        c, "reported", False):
                    c.reported = True
                    say(f"{c.spec.name} exited with {code}; not restarted ({pol})")
            if time.monotonic() - last_status > 5.0:
                last_status = time.monotonic()
                say("status: " + ", ".join(
                    f"{c.spec.name}={'up' if c.poll() is None else 'down'}"
                    + (f"(r{c.restarts})" if c.restarts else "") for c in children))
            stop.wait(0.1)
        if watcher is not None and watcher.done.is_set():
            from sim.scenario import load_scenario

            m = watcher.metrics(load_scenario(spec.scenario or "paper"), time.monotonic() - t0)
            m["restarts"] = {c.spec.name: c.restarts for c in children}
            try:  # the services' own counters, before they stop
                from episervo.transport import ZenohOptions
                from .tools import status

                # the project's services declare their process name as their token; a
                # service busy with a backlog may be slow to answer, not absent
                expect = tuple(c.spec.name for c in children
                               if c.spec.module in _TOKEN_MODULES and
                               c.spec.name == c.spec.module.rsplit(".", 1)[-1])
                m["services"] = status(ZenohOptions(connect=(spec.connect,), robot=spec.robot),
                                       timeout=3.0, expect=expect)
            except Exception as exc:
                m["services"] = {"error": str(exc)}
            m["timing"] = timing_summary(m)
            (run / "metrics.json").write_text(json.dumps(m, indent=2, default=float) + "\n")
            say(f"verdict {m['verdict']}; ground truth: position error "
                f"{m['position_error_m']:.4f} m, heading error {m['heading_error_deg']:+.4f} deg"
                f" ({'converged' if m['converged'] else 'NOT converged'}"
                f"{', FALSE DONE' if m['false_done'] else ''}), {m['sim_time_s']:.1f} s of run "
                f"in {m['wall_time_s']:.1f} s; wrote {run}/metrics.json")
            rc = 0 if m["converged"] else 1
    finally:
        if watcher is not None:
            watcher.close()
        last = [c for c in children if c.spec.name == "recorder" or
                c.spec.module == "services.router"]
        for c in reversed([c for c in children if c not in last]):
            c.stop()
        if any(c.spec.name == "recorder" for c in last):
            time.sleep(0.5)            # drain: let the router deliver the publishers' last words
        for c in reversed(last):       # publishers first, then the recorder, then the router
            c.stop()
        say("all processes stopped")
        if out:
            counters = {c.spec.name: final_counters(run / f"{c.spec.name}.log") for c in children}
            mp = run / "metrics.json"
            if mp.exists():
                m = json.loads(mp.read_text())
                m["final_counters"] = counters
                mp.write_text(json.dumps(m, indent=2, default=float) + "\n")
    return rc


def _wait_token(spec: LaunchSpec, name: str, timeout: float) -> bool:
    import zenoh

    from episervo.transport import Keys, ZenohOptions, zenoh_config

    key = f"{Keys(spec.robot).alive}/{name}"
    with zenoh.open(zenoh_config(ZenohOptions(connect=(spec.connect,)))) as s:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(r.ok is not None for r in s.liveliness().get(key, timeout=0.5)):
                return True
            time.sleep(0.05)
    return False
