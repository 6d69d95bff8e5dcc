"""``episervo launch FILE.toml``: run the processes of a launch file (docs/launch.md).

Order: the router (the launch waits until it listens), setup steps (each to completion),
the recorder (the launch waits for its token), then the rest in file order. A child that
exits is restarted by its policy; one that cannot run at all (an import or usage error, or
``max_start_failures`` exits at start) aborts the launch at once, with the end of its log on
the console. The run ends at the controller's first terminal phase (after the judge, if
any, has written metrics.json), at ``max_wall_s``, or on Ctrl-C / SIGTERM. Processes stop
in reverse order, the recorder and the router last; each node then leaves its counters in
``{run}/<node>.counters.json``, and the launcher gathers them into ``{run}/summary.json``
(and metrics.json).

Exit status: 0 converged (with a judge) or DONE; 1 not; 3 max_wall_s; 4 refused to start
(taken endpoint, robot already live); 5 aborted (a child cannot run); 2 a bad launch file.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from ..runtime import RUN_DIR_ENV, ZenohOptions, read_counters
from ..runtime.files import save_json
from ..runtime.params import param_args
from ..runtime.runs import new_record, process_identity, update_record, write_record
from .children import Child
from ..runtime.keys import check_robot_name
from .isolation import free_port, port_in_use, tcp_host_port, wait_listening
from .ros_domain import ros_env
from .monitor import MonitorNode, ProgressLine
from .outcome import finish
from .params import apply_sets
from .run_folder import clear_previous, default_run_dir, record_end, run_owner
from .secure import deployment_clients, secure_spec, wants_deployment
from .spec import LaunchSpec, ProcessSpec, Role, load_launch, script_path, zenoh_config_of

EXIT_REFUSED, EXIT_ABORTED, EXIT_WALL = 4, 5, 3
#: ``launch --record FILE``: a new file every 30 minutes or 1000 MB (FILE.mcap, FILE_001.mcap...)
RECORD_SPLIT = ("--split-duration", "1800", "--split-size", "1000")


class LaunchRefused(ConfigError):
    """The launch would collide with another one (endpoint taken, robot already live)."""


class LaunchAborted(RuntimeError):
    """A child cannot run; ``child`` is its name."""

    def __init__(self, child: Child, why: str):
        self.child, self.why = child, why
        super().__init__(f"{child.name} cannot run ({why})")


def _argv(spec: LaunchSpec, ps: ProcessSpec, subst: dict) -> list[str]:
    args = [a.format(**subst) for a in ps.args]
    head = (
        [sys.executable, "-m", ps.module]
        if ps.module
        else [sys.executable, str(script_path(spec, ps))]
    )
    tail = ["--connect", subst["connect"], "--robot", spec.robot] if ps.connect_args else []
    config = zenoh_config_of(spec, ps.name)
    params = param_args(ps.params)  # [process.params] and --set
    return head + args + params + tail + (["--config", config] if config else [])


class Launch:
    """One launch: its children, its run folder, its console."""

    def __init__(
        self,
        spec: LaunchSpec,
        run: Path,
        quiet: bool,
        stop: threading.Event,
        record: str | None,
        record_images: str | None = None,
        keep_alive: bool = False,
    ):
        self.spec, self.run, self.stop, self.keep_alive = spec, run, stop, keep_alive
        self.out = ProgressLine(quiet)
        self.unwritten: set[str] = set()  # run files that could not be written (said once)
        if record:
            # a recording inside this launch's own run folder is replaced, as its logs and
            # metrics are; anywhere else an existing file is kept (the recorder refuses)
            own = Path(record).resolve().is_relative_to(run.resolve())
            args = ["-o", record, *RECORD_SPLIT] + (["--force"] if own else [])
            args += ["--images", record_images] if record_images else []
            recorder = ProcessSpec(
                name="recorder", role=Role.RECORDER, module="episervo_services.recorder", args=args
            )
            spec.processes.insert(0, recorder)
        self.connect = spec.connect or f"tcp/127.0.0.1:{free_port()}"
        self.bridge = f"tcp/127.0.0.1:{free_port()}"
        subst = {"run": str(run), "robot": spec.robot, "connect": self.connect}
        subst["bridge"] = self.bridge
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{RUN_DIR_ENV: str(run)})
        self.ros_env = ros_env(spec.ros_domain, os.environ)
        env.update(self.ros_env)
        order = [Role.ROUTER, Role.SETUP, Role.RECORDER]
        procs = sorted(
            spec.processes, key=lambda p: order.index(p.role) if p.role in order else len(order)
        )
        self.children = [Child(ps, _argv(spec, ps, subst), run, env) for ps in procs]
        self.monitor: MonitorNode | None = None

    # ------------------------------------------------------------------ start
    def check_isolation(self) -> None:
        host, port = tcp_host_port(self.connect)
        if not self.spec.with_role(Role.ROUTER) and not self.spec.connect:
            raise ConfigError(
                'no process has role = "router": give [launch] connect, the '
                "endpoint of the router to join",
                self.spec.source,
            )
        if self.spec.with_role(Role.ROUTER) and port_in_use(host, port):
            raise LaunchRefused(
                f"the router's endpoint {self.connect} is taken (another "
                "launch?); leave [launch] connect out to get a free port"
            )

    def open_monitor(self) -> MonitorNode:
        """The launcher's one session (the router listens by now): it checks the robot name,
        waits for tokens and follows the controller."""
        self.monitor = MonitorNode(
            ZenohOptions(
                connect=(self.connect,),
                robot=self.spec.robot,
                config=zenoh_config_of(self.spec, "launch"),
            )
        )
        self.monitor.__enter__()
        if not self.monitor.wait_router(5.0):
            raise LaunchRefused(f"no router answers at {self.connect}")
        return self.monitor

    def check_robot_free(self) -> None:
        """Refuse when a node of this launch's already lives under the robot's name (the
        same launch twice); other nodes of the robot (its other host's) are welcome."""
        live = self.open_monitor().alive("*", timeout=1.0)
        ours = {c.name for c in self.children if c.spec.role != Role.ROUTER}
        clash = sorted(set(live) & ours)
        if clash:
            raise LaunchRefused(
                f"robot {self.spec.robot!r} already has live nodes at "
                f"{self.connect}: {', '.join(clash)} (another launch?); give "
                "this one another robot name"
            )

    def start_all(self) -> None:
        checked = False
        for c in self.children:
            if c.spec.role != Role.ROUTER and not checked:
                self.check_robot_free()
                checked = True
            c.start()
            self.write_pids()
            self.out.say(f"started {c.name} (pid {c.proc.pid})")
            if c.spec.role == Role.ROUTER:
                host, port = tcp_host_port(self.connect)
                if not wait_listening(host, port, 20.0, lambda: c.alive):
                    raise LaunchAborted(c, f"not listening on {self.connect}")
            elif c.spec.role == Role.SETUP:
                code = c.proc.wait()
                if code != 0:
                    raise LaunchAborted(c, f"setup step exited with {code}")
            elif c.spec.role == Role.RECORDER:
                self.wait_token("recorder", c, 20.0)

    def wait_token(self, name: str, c: Child, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.stop.is_set():
            if not c.alive:
                self.check_exit(c, c.poll())
                return
            if name in self.monitor.alive(name, timeout=0.5):
                return
        self.out.say(f"{name}: no liveliness token within {timeout:g} s; going on")

    def save(self, name: str, obj, indent: int | None = 2) -> bool:
        """``{run}/name`` as JSON, whole or not at all; one that cannot be written (a full
        disk) is said in one line, once, and the launch goes on."""

        def say(line: str) -> None:
            if name not in self.unwritten:
                self.unwritten.add(name)
                self.out.say(line)

        return save_json(self.run / name, obj, say, indent)

    def write_pids(self) -> None:
        self.save(
            "pids.json",
            {c.name: c.proc.pid for c in self.children if c.proc is not None},
            indent=None,
        )

    # ------------------------------------------------------------------ watch
    def check_exit(self, c: Child, code: int) -> None:
        """Decide about a child that exited with ``code``: abort, restart later, or report."""
        if c.spec.role == Role.SETUP or (c.spec.role == Role.JUDGE and code == 0):
            return  # done with its work
        if not c.exit_seen:  # judge this exit once
            c.exit_seen = True
            at_start = c.exited_at - c.started < self.spec.start_window_s
            fatal = c.fatal(code)
            if code != 0 and at_start:
                c.start_failures += 1
            if code != 0 and (fatal or c.start_failures >= self.spec.max_start_failures):
                raise LaunchAborted(c, fatal or f"{c.start_failures} exits at start, last {code}")
        if c.wants_restart(code):
            if c.restart_due is None:
                c.restart_due = time.monotonic() + c.spec.restart_delay_s
                self.out.say(
                    f"{c.name} exited with {code}; restarting in {c.spec.restart_delay_s:g} s"
                )
            if time.monotonic() >= c.restart_due:
                c.restart_due = None
                c.restarts += 1
                self.out.say(f"{c.name}: restart {c.restarts}/{c.spec.max_restarts}")
                c.start()
                self.write_pids()
        elif not c.reported:
            c.reported = True
            self.out.say(f"{c.name} exited with {code}; not restarted ({c.spec.restart.value})")

    def watch(self, monitor: MonitorNode) -> int | None:
        """Until the run ends: None when it ended by its controller, else an exit status."""
        t0 = time.monotonic()
        judges = [c for c in self.children if c.spec.role == Role.JUDGE]
        serving = False  # --keep-alive, after the verdict
        while not self.stop.is_set():
            if monitor.terminal.is_set() and not serving:
                end = time.monotonic() + 30.0
                while any(j.alive for j in judges) and time.monotonic() < end:
                    self.stop.wait(0.05)
                if not self.keep_alive:
                    return None
                serving = True
                try:  # `episervo ps` shows the verdict while the run serves on
                    update_record(self.run, verdict=monitor.final.phase if monitor.final else None)
                except OSError:
                    pass
                self.out.say(
                    f"verdict {monitor.final.phase if monitor.final else '?'}; --keep-alive: "
                    "still serving (teach, estop, view) until `episervo stop` or Ctrl-C"
                )
            if not serving and time.monotonic() - t0 > self.spec.max_wall_s:
                self.out.say(f"giving up after {self.spec.max_wall_s:g} s (max_wall_s)")
                return EXIT_WALL
            for c in self.children:
                code = c.poll()
                if code is not None:
                    self.check_exit(c, code)
            if not serving:
                self.out.update(monitor.progress())
            self.stop.wait(0.1)
        return None if serving else 0

    # ------------------------------------------------------------------ stop
    def stop_all(self) -> None:
        late = [c for c in self.children if c.spec.role in (Role.RECORDER, Role.ROUTER)]
        for c in reversed([c for c in self.children if c not in late]):
            c.stop()
        if any(c.spec.role == Role.RECORDER for c in late):
            time.sleep(0.5)  # drain: let the router deliver the publishers' last words
        for c in sorted(late, key=lambda c: c.spec.role == Role.ROUTER):
            # publishers first, then the recorder (time to write its queue), then the router
            c.stop(timeout=30.0 if c.spec.role == Role.RECORDER else 5.0)
        self.out.say("all processes stopped")

    def summary(self, monitor: MonitorNode, services: dict) -> dict:
        counters = {}
        for f in sorted(self.run.glob("*.counters.json")):
            rec = read_counters(self.run, f.name[: -len(".counters.json")])
            if rec is not None:
                counters[rec.get("service", f.name)] = rec
        st = monitor.final or monitor.state
        return {
            "robot": self.spec.robot,
            "connect": self.connect,
            "verdict": monitor.final.phase if monitor.final else None,
            "reason": st.reason if st else None,
            "restarts": {c.name: c.restarts for c in self.children},
            "services": services,
            "final_counters": {k: v.get("counters", {}) for k, v in counters.items()},
            "final_status": counters,
        }


@dataclass(frozen=True, kw_only=True)
class LaunchOptions:
    """How :func:`launch` runs a file. robot: the key namespace instead of the file's;
    connect: join that router instead of starting the file's own (a fleet: one router, one
    launch per robot). record: record every message to this MCAP file; record_images: how
    the recording keeps camera images (the recorder's ``--images``). keep_alive: after the
    verdict, keep serving until stopped. insecure: the plain loopback setup instead of a
    deployment made for this run (:mod:`episervo.deploy.run_deployment`). detached: started
    by ``--detach`` (for the run list). sets: ``NAME.KEY=VALUE`` parameters over the file's
    ``[process.params]`` (docs/parameters.md). stop: set it to end the launch."""

    quiet: bool = False
    stop: threading.Event | None = None
    record: str | None = None
    robot: str | None = None
    connect: str | None = None
    record_images: str | None = None
    keep_alive: bool = False
    insecure: bool = False
    detached: bool = False
    sets: tuple[str, ...] = ()


def launch(path: str, out: str | None = None, **options) -> int:
    """Run a launch file; returns the exit status (see the module docstring). out: the run
    folder (default :func:`default_run_dir`); options: the fields of :class:`LaunchOptions`
    (an unknown one is a TypeError). Every launch leaves its record in this checkout's run
    list (:mod:`episervo.runtime.runs`), updated when it ends."""
    o = LaunchOptions(**options)
    run = Path(out) if out else default_run_dir(path)
    rc = EXIT_REFUSED
    try:
        rc = _launch(path, run, o)
        return rc
    finally:
        record_end(run, rc)


def _launch(path: str, run: Path, o: LaunchOptions) -> int:
    """The stages of one launch: the file with the command's overrides, the run folder,
    the secure deployment, the isolation checks, the run's record, the run itself and its
    outcome (:mod:`.outcome`)."""
    spec = _load_spec(path, o)
    stop = o.stop or threading.Event()
    run.mkdir(parents=True, exist_ok=True)
    owner = run_owner(run)
    if owner is not None:
        ProgressLine(o.quiet).say(
            f"refused: the run folder {run} belongs to a launch that is "
            f"still running (pid {owner}); give another --out"
        )
        return EXIT_REFUSED
    clear_previous(run)
    clients = secure_spec(spec, run) if wants_deployment(spec, o.insecure) else None
    la = Launch(spec, run, o.quiet, stop, o.record, o.record_images, o.keep_alive)
    try:
        la.check_isolation()
    except LaunchRefused as exc:
        la.out.say(f"refused: {exc}")
        return EXIT_REFUSED
    if clients is None:
        clients = deployment_clients(spec)
    _announce(la, path, clients, o)
    rc, services = _run(la)
    return finish(la, rc, services)


def _load_spec(path: str, o: LaunchOptions) -> LaunchSpec:
    """The launch file with the command's ``--set``, ``--robot`` and ``--connect`` (which
    drops the file's own router)."""
    spec = load_launch(path)
    apply_sets(spec, o.sets)  # --set NAME.KEY=VALUE, over the file's [process.params]
    if o.robot is not None:
        check_robot_name(o.robot)
        spec.robot = o.robot
    if o.connect is not None:
        tcp_host_port(o.connect)  # a clear error for a malformed endpoint
        spec.connect = o.connect
        spec.processes = [p for p in spec.processes if p.role != Role.ROUTER]
    return spec


def _announce(la: Launch, path: str, clients: str | None, o: LaunchOptions) -> None:
    """The run's record in the run list, ``{run}/launch.json`` (whose launch owns the
    folder) and the console's first line."""
    spec, run = la.spec, la.run
    alone = all(p.role == Role.ROUTER for p in spec.processes)
    kind = "router" if alone else "launch"
    rec = new_record(run, path, spec.robot, la.connect, clients, o.detached, o.keep_alive, kind)
    try:
        write_record(rec)
    except OSError as exc:  # the run list is a convenience: the run goes on without it
        la.out.say(f"could not add this run to the run list (ps, the tools' discovery): {exc}")
    la.save(
        "launch.json",
        {
            "file": str(Path(path).resolve()),
            "robot": spec.robot,
            "connect": la.connect,
            "ros_domain_id": la.ros_env.get("ROS_DOMAIN_ID"),
            "pid": os.getpid(),
            "pid_id": process_identity(os.getpid()),
        },
        indent=None,
    )
    la.out.say(
        f"robot {spec.robot!r} on {la.connect}"
        + (" (secure: TLS, a certificate per role)" if clients else " (plain, --insecure)")
        + f"; run folder {run}"
    )


def _run(la: Launch) -> tuple[int | None, dict]:
    """Start every child, watch until the run ends, stop them all: (:meth:`Launch.watch`'s
    status, or the refusal or abort status; the nodes' status at the end, when the run
    ended by its controller)."""
    from episervo_services.tools import node_status

    rc, services = 0, {}
    try:
        la.start_all()
        monitor = la.monitor or la.open_monitor()
        rc = la.watch(monitor)
        if rc is None:
            expect = tuple(
                c.spec.role.value
                for c in la.children
                if c.spec.role in (Role.BASE, Role.CAMERA, Role.TRACKER, Role.CONTROLLER)
            )
            services = node_status(monitor, timeout=3.0, expect=expect)
    except LaunchRefused as exc:
        la.out.say(f"refused: {exc}")
        rc = EXIT_REFUSED
    except LaunchAborted as exc:
        la.out.say(f"ABORTED: {exc}; the end of {exc.child.log_path}:")
        for ln in exc.child.tail(15):
            la.out.say(f"  {exc.child.name}| {ln}")
        rc = EXIT_ABORTED
    finally:
        if la.monitor is not None:
            la.monitor.__exit__(None, None, None)
        la.stop_all()
    return rc, services
