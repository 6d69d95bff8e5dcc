"""The launcher: launch-file checks, isolation of launches, failing loudly and at once."""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import free_endpoint, router
from episervo.errors import ConfigError
from episervo.launch import load_launch
from episervo.launch.spec import LAUNCH_KEYS, PROCESS_KEYS, Restart, Role

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[1]
TRIVIAL = """
[launch]
robot = "{robot}"
{connect}
max_wall_s = 60

{router}
[[process]]
name = "{name}"
role = "tracker"
{what}
"""
ROUTER = """[[process]]
name = "router"
role = "router"
module = "episervo_services.router"
args = ["--listen", "{connect}"]
"""


def write(
    tmp_path: Path,
    what: str,
    name: str = "tracker",
    robot: str = "sim",
    connect: str | None = None,
    with_router: bool = True,
) -> Path:
    p = tmp_path / "l.toml"
    p.write_text(
        TRIVIAL.format(
            robot=robot,
            name=name,
            what=what,
            connect=f'connect = "{connect}"' if connect else "",
            router=ROUTER if with_router else "",
        )
    )
    return p


def episervo_cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """`episervo ARGS` with its background-launch registry in ``tmp_path/state``."""
    import os

    return subprocess.run(
        [sys.executable, "-m", "episervo.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, XDG_STATE_HOME=str(tmp_path / "state")),
    )


def cli_launch(path: Path, out: Path, timeout: float = 60.0):
    t0 = time.monotonic()
    r = subprocess.run(
        [sys.executable, "-m", "episervo.cli", "launch", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return r.returncode, r.stderr, time.monotonic() - t0


def test_deploy_files_declare_roles_and_load(tmp_path):
    for f in (
        "sim.toml",
        "sim-realtime.toml",
        "examples/example-driver.toml",
        "examples/real-camera.toml",
        "examples/ros2-robot.toml",
    ):
        spec = load_launch(ROOT / "deploy" / f)
        roles = {p.role for p in spec.processes}
        assert {Role.ROUTER, Role.BASE, Role.CAMERA, Role.TRACKER, Role.CONTROLLER} <= roles, f
        assert all(isinstance(p.restart, Restart) for p in spec.processes)
        assert spec.connect is None  # a free port for every launch


@pytest.mark.parametrize(
    "what,expect",
    [
        ('module = "episervo_services.tracker"\nrole2 = "x"', "unknown key"),
        ('module = "episervo_services.tracker"\nrestart = "sometimes"', "restart must be one of"),
        ('module = "episervo_services.trackr"', "No module named 'episervo_services.trackr'"),
        ('script = "nowhere.py"', "no script"),
        (
            'module = "episervo_services.tracker"\nscript = "x.py"',
            "exactly one of module or script",
        ),
    ],
)
def test_bad_process_entries_are_refused_naming_the_process(tmp_path, what, expect):
    with pytest.raises(ConfigError, match=expect) as e:
        load_launch(write(tmp_path, what))
    assert "tracker" in str(e.value)


def test_a_misspelt_module_exits_at_once_with_the_import_error_on_the_console(tmp_path):
    rc, err, wall = cli_launch(
        write(tmp_path, 'module = "episervo_services.trackr"'), tmp_path / "r"
    )
    assert rc != 0 and "No module named 'episervo_services.trackr'" in err, err
    assert wall < 30, wall


def test_a_child_that_cannot_import_aborts_the_launch_with_its_log(tmp_path):
    """A module that exists but fails at import (a missing dependency): found only when it
    runs. The launch aborts at once, shows the end of its log, exits nonzero."""
    bad = tmp_path / "broken_driver.py"
    bad.write_text("import definitely_not_installed_xyz\n")
    rc, err, wall = cli_launch(write(tmp_path, f'script = "{bad.name}"'), tmp_path / "r")
    assert rc == 5, (rc, err)
    assert "ABORTED" in err and "definitely_not_installed_xyz" in err, err
    assert "restart 1/" not in err  # not retried: it cannot work
    assert wall < 30, wall


def test_a_child_that_keeps_failing_at_start_aborts_after_max_start_failures(tmp_path):
    bad = tmp_path / "flaky.py"
    bad.write_text("import sys\nprint('cannot open /dev/ttyUSB0')\nsys.exit(1)\n")
    p = write(tmp_path, f'script = "{bad.name}"\nrestart_delay_s = 0.1')
    rc, err, wall = cli_launch(p, tmp_path / "r")
    assert rc == 5 and "3 exits at start" in err and "ttyUSB0" in err, err


def test_a_taken_endpoint_is_refused(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        rc, err, _ = cli_launch(
            write(tmp_path, 'module = "episervo_services.tracker"', connect=ep), tmp_path / "r"
        )
    assert rc == 4 and "is taken" in err, err


def test_a_robot_name_with_live_nodes_is_refused(tmp_path):
    """The same node of the same robot twice is refused; the robot's other nodes (its
    other host's) are not in the way."""
    from conftest import client

    ep = free_endpoint()
    with router(ep), client(ep, robot="busy") as other:
        other.declare_token("episervo/busy/alive/tracker")  # another launch's tracker
        other.declare_token("episervo/busy/alive/base")
        p = write(
            tmp_path,
            'module = "episervo_services.tracker"',
            robot="busy",
            connect=ep,
            with_router=False,
        )
        rc, err, _ = cli_launch(p, tmp_path / "r")
    assert rc == 4 and "already has live nodes" in err and "tracker" in err, err
    assert "base" not in err.split("already has live nodes")[1].split("(")[0], err


def test_no_router_and_no_endpoint_is_a_config_error(tmp_path):
    rc, err, _ = cli_launch(
        write(tmp_path, 'module = "episervo_services.tracker"', with_router=False), tmp_path / "r"
    )
    assert rc == 2 and "give [launch] connect" in err, err


def test_docs_describe_every_launch_key():
    doc = (ROOT / "docs" / "launch.md").read_text()
    missing = [k for k in list(LAUNCH_KEYS) + list(PROCESS_KEYS) if f"`{k}`" not in doc]
    missing += [r.value for r in Role if f"`{r.value}`" not in doc]
    missing += [r.value for r in Restart if f"`{r.value}`" not in doc]
    assert not missing, missing
    for flag in ("--connect", "--robot", "{run}", "{connect}", "{robot}", "EPISERVO_RUN_DIR"):
        assert flag in doc, flag


def test_detach_logs_and_stop(tmp_path, monkeypatch):
    """A launch in the background is found by `logs` and `stop` without being named, and
    `stop` ends it with all its processes."""
    import os

    from conftest import wait_for

    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    idle = tmp_path / "idle_node.py"
    idle.write_text(
        "from episervo.runtime import Node, node_parser, run_node\n"
        "p = node_parser('idle', 'an idle node')\n"
        "raise SystemExit(run_node(lambda a, opt, stop: Node('idle', opt, stop), p))\n"
    )
    lf = write(tmp_path, f'script = "{idle.name}"', name="idle")
    run = tmp_path / "run"

    def cli(*a):
        return episervo_cli(tmp_path, *a)

    r = cli("launch", str(lf), "--out", str(run), "--detach")
    assert r.returncode == 0 and "launched robot 'sim' on tls/127.0.0.1:" in r.stdout, r.stderr
    pids = run / "pids.json"
    assert wait_for(lambda: pids.exists() and "idle" in pids.read_text(), 30)
    children = json.loads(pids.read_text())
    assert wait_for(lambda: "started idle" in cli("logs").stdout, 20)
    r = cli("stop")
    assert r.returncode == 0 and "stopped" in r.stdout, (r.stdout, r.stderr)

    def gone():
        return not any(os.path.exists(f"/proc/{p}") for p in children.values())

    assert wait_for(gone, 10), children
    assert "all processes stopped" in (run / "launch.log").read_text()
    r = cli("stop")
    assert r.returncode == 2 and "no launch is running" in r.stderr
    # the ended run stays listed, and its logs stay readable by its id
    r = cli("ps")
    assert r.returncode == 0 and "ended" in r.stdout and run.name in r.stdout, r.stdout
    assert "started idle" in cli("logs", "--run", run.name).stdout


def test_stop_by_run_folder_ends_a_foreground_launch_and_says_when_none_runs(tmp_path):
    """`stop --run DIR` for a launch started in another terminal: the run folder's
    launch.json names the launcher, which gets SIGTERM. A folder whose launch has ended is
    reported as such, not as stopped."""

    from conftest import wait_for

    # a stand-in launcher: it waits for a signal (SIGTERM ends it)
    sleeper = subprocess.Popen([sys.executable, "-c", "import signal; signal.pause()"])
    run = tmp_path / "run"
    run.mkdir()
    (run / "launch.json").write_text(json.dumps({"pid": sleeper.pid, "connect": "x"}))

    def cli(*a):
        return episervo_cli(tmp_path, *a)

    try:
        r = cli("stop", "--run", str(run))
        assert r.returncode == 0 and f"(pid {sleeper.pid})" in r.stdout, r.stdout
        assert r.stdout.startswith("stopped:"), r.stdout
        assert wait_for(lambda: sleeper.poll() is not None, 20)
        r = cli("stop", "--run", str(run))
        assert r.returncode == 0 and "nothing to stop" in r.stdout, r.stdout
    finally:
        sleeper.kill()
        sleeper.wait(10)


def test_a_run_folder_in_use_by_a_live_launch_is_refused(tmp_path):
    """Two `make demo` at once share runs/demo: the second must not clobber the first's logs
    and metrics."""
    import os

    run = tmp_path / "r"
    run.mkdir()
    # a live process to own the folder: it waits on its stdin until the test closes it
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE
    )
    try:
        (run / "launch.json").write_text(json.dumps({"pid": holder.pid}))
        rc, err, _ = cli_launch(write(tmp_path, 'module = "episervo_services.tracker"'), run)
    finally:
        holder.kill()
        holder.wait()
    assert rc == 4 and f"pid {holder.pid}" in err, err
    assert not (run / "pids.json").exists() and os.listdir(run) == ["launch.json"]


def test_sigterm_landing_on_another_thread_still_stops_a_node_waiting_forever():
    """Linux hands a process's SIGTERM to any of its threads. The main thread here blocks
    it and waits with no timeout (as a node's run() does, or a thread inside Zenoh): the
    stop event must still be set (a router once outlived its killed launcher so)."""
    import signal
    import subprocess
    import sys

    code = (
        "import signal, threading\n"
        "from episervo.runtime.entry import install_signal_handlers\n"
        "stop = threading.Event()\n"
        "install_signal_handlers(stop)\n"
        "signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})  # never this thread\n"
        "print('ready', flush=True)\n"
        "stop.wait()\n"
        "print('stopped', flush=True)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(signal.SIGTERM)
        assert p.wait(30) == 0
        assert p.stdout.read().strip() == "stopped"
    finally:
        if p.poll() is None:
            p.kill()


def test_a_node_whose_close_hangs_still_exits_after_sigterm(tmp_path):
    """SIGTERM sets the stop event; a process that then hangs (a session close that never
    returns) exits by itself after the grace time, with status 124, so no node outlives its
    launcher."""
    import signal
    import subprocess
    import sys

    code = (
        "import threading, sys\n"
        "from episervo.runtime.entry import install_signal_handlers\n"
        "stop = threading.Event()\n"
        "install_signal_handlers(stop, grace_s=0.5)\n"
        "print('ready', flush=True)\n"
        "stop.wait()\n"
        "threading.Event().wait()  # the hang: nothing sets this\n"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(signal.SIGTERM)
        assert p.wait(30) == 124
        assert "still running 0.5 s after SIGTERM" in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()


def test_a_process_option_is_read_as_argparse_reads_it():
    from episervo.launch import ProcessSpec, Role

    p = ProcessSpec(
        name="base",
        role=Role.BASE,
        args=["--delay-frames", "1", "--rate=30", "--delay-frames", "2"],
    )
    assert p.option("--delay-frames") == "2"  # the last one given wins
    assert p.option("--rate") == "30" and p.option("--state", "none") == "none"


def test_a_free_ros_domain_is_one_no_participant_of_this_host_is_in(tmp_path):
    """``ros_domain = "free"``: a domain whose RTPS discovery ports are free (a socket bound on
    one, as a DDS participant binds it, takes its domain out); a ROS_DOMAIN_ID in the
    environment wins; a number is that domain; other values are refused in one line."""
    import random
    import socket

    from episervo.launch.ros_domain import FREE_DOMAINS, discovery_port, domain_in_use, ros_env

    rng = random.Random(3)
    taken = [d for d in rng.sample(list(FREE_DOMAINS), 40) if not domain_in_use(d)][:3]
    socks = []
    try:
        for i, d in enumerate(taken):  # participant 0, 1, 2 of three domains
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("0.0.0.0", discovery_port(d, i)))
            socks.append(s)
        assert all(domain_in_use(d) for d in taken)
        drawn = {int(ros_env("free", {})["ROS_DOMAIN_ID"]) for _ in range(60)}
        assert drawn and not drawn & set(taken) and drawn <= set(FREE_DOMAINS)
    finally:
        for s in socks:
            s.close()
    assert not any(domain_in_use(d) for d in taken)
    env = ros_env("free", {})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert ros_env("free", {"ROS_DOMAIN_ID": "7"}) == {}
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in ros_env(
        "free", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    )
    assert ros_env(12, {}) == {"ROS_DOMAIN_ID": "12"}
    assert ros_env(None, {}) == {}
    for bad in ('"any"', "233", "-1", "1.5"):
        f = tmp_path / "bad.toml"
        f.write_text(
            f'[launch]\nros_domain = {bad}\n[[process]]\nname = "router"\nrole = "router"\n'
            'module = "episervo_services.router"\n'
        )
        with pytest.raises(ConfigError, match=r"ros_domain: expected \"free\" or a ROS domain id"):
            load_launch(f)
