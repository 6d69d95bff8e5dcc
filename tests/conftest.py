from pathlib import Path

import numpy as np
import pytest

from episervo.camera import default_camera

pytest_plugins = ["tiers", "schedule"]  # tests/tiers.py: the fast tier's guard, child logs on
# failure; tests/schedule.py: the longest files first


@pytest.fixture(autouse=True)
def own_state_folder(tmp_path_factory, monkeypatch):
    """Every test has its own per-user state folder (the run list that tools discover
    launches by, and what else episervo keeps there): no test finds another's launch, and
    none touches the user's own."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("state")))


@pytest.fixture(scope="session")
def camera():
    return default_camera()


def random_scene_points(rng: np.random.Generator, n: int, camera) -> np.ndarray:
    """(n, 3) points in the mirror frame, metres, all with an image: directions below the rim
    elevation, distances 1-20 m."""
    el_max = camera.elevation_at_radius(camera.rim_px * 0.98)
    el = rng.uniform(np.radians(-60), el_max, n)
    az = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(1.0, 20.0, n)
    return np.column_stack(
        [r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)]
    )


def wait_for(pred, timeout: float, poll: float = 0.02) -> bool:
    """Wait until ``pred()`` holds, re-checking every ``poll`` s, at most ``timeout`` s."""
    import threading
    import time

    tick = threading.Event()  # never set: its wait() is a bounded pause between checks
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        tick.wait(poll)
    return pred()


def free_endpoint() -> str:
    """A loopback endpoint on a port free now (below the ephemeral range: free_port)."""
    from episervo.launch.isolation import free_port

    return f"tcp/127.0.0.1:{free_port()}"


def router(endpoint: str):
    """A router node listening on ``endpoint`` (a context manager)."""
    from episervo.runtime import ZenohOptions
    from episervo_services.router import RouterNode

    return RouterNode(ZenohOptions(connect=(), listen=(endpoint,)))


def client(endpoint: str, robot: str = "sim", name: str = "test-client"):
    """A tool node (no liveliness token) connected to ``endpoint`` (a context manager)."""
    from episervo.runtime import Node, ZenohOptions

    return Node(name, ZenohOptions(connect=(endpoint,), robot=robot), liveliness=False)


def routed(endpoint: str, keys, timeout: float = 30.0) -> bool:
    """True once the router at ``endpoint`` routes every key of ``keys`` to a subscriber (a
    probe publisher's matching status), False at ``timeout``: a subscription just declared
    has reached the router, so a new session that publishes at once (a replay waits 2 s for
    its subscribers, then goes on) loses nothing on a loaded machine."""
    with client(endpoint, name="route-probe") as probe:
        return probe.wait_matched([probe.publisher(k) for k in keys], timeout)


def make_deployment(tmp_path, robot: str = "sec", sim: bool = True, **kw):
    """``episervo deploy init`` into tmp_path/deploy-<robot>, its router on a free port."""
    from episervo.deploy import init_deployment
    from episervo.launch.isolation import free_port

    return init_deployment(tmp_path / f"deploy-{robot}", robot, sim=sim, port=free_port(), **kw)


def as_role(dep, config, name: str = "test-client"):
    """A tool node (no token) that connects with ``config`` (one of the deployment's)."""
    from episervo.runtime import Node, ZenohOptions

    opt = ZenohOptions(connect=(), config=str(config), robot=dep.robot)
    return Node(name, opt, liveliness=False)


def listening(pid: int) -> list[str]:
    """The addresses ``pid`` listens on: TCP sockets in LISTEN and every UDP socket."""
    import psutil

    out = []
    for c in psutil.Process(pid).net_connections(kind="inet"):
        if c.status == psutil.CONN_LISTEN or c.type == 2:  # SOCK_DGRAM
            out.append(f"{c.laddr.ip}:{c.laddr.port}")
    return out


def status_of(node, name: str, timeout: float = 5.0) -> dict:
    """The status reply of node ``name`` ({} if none within ``timeout``)."""
    import json

    for _, data in node.query(node.keys.status(name), timeout):
        return json.loads(data)
    return {}


#: a start nearer the paper's goal than the paper's own (2.5 m and 20 deg off, against 12.2 m
#: and 45 deg): every phase of the loop in under half the paper run's frames (about 310
#: against 680 on rendered images), for the tests of processes, latches and recordings rather
#: than of the paper's figures
NEAR_START = "2,1.5,20deg"


def near_start(text: str) -> str:
    """A launch file's text whose every base (simulated or the example driver) starts at
    :data:`NEAR_START` instead of the paper's start."""
    import re

    out = re.sub(
        r'(module = "episervo_services\.base"\s*\nargs = \[)',
        rf'\1"--start", "{NEAR_START}", ',
        text,
    )
    out = out.replace('"--start", "10,7,0.7853981633974483"', f'"--start", "{NEAR_START}"')
    assert out != text, "no base process to start nearer the goal"
    return out


def sim_delay_frames() -> int:
    """The pipeline depth of deploy/sim.toml: its base's --delay-frames."""
    from episervo.launch import load_launch

    return load_launch(Path(__file__).parents[1] / "deploy" / "sim.toml").pipeline_depth()


@pytest.fixture(scope="session")
def paper_rendered_metrics():
    """metrics of the in-process paper run on rendered images, each command applied as many
    frames late as deploy/sim.toml's pipelined base does (run once per session: the
    rendered-loop test checks it, the Zenoh lockstep test compares with it)."""
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("paper").with_run(features="rendered", delay_frames=sim_delay_frames())
    return run_scenario(sc).metrics


def write_command_recording(path, robot: str, n: int = 20) -> None:
    """An MCAP file of ``n`` steps, each a Twist, an e-stop (engage and release in turn), a
    Teach and an Odometry under ``episervo/<robot>/``: what a replay must not send back."""
    from episervo.messages import EstopMsg, TeachMsg, TwistMsg
    from episervo.recording import McapRecorder

    root = f"episervo/{robot}"
    rec = McapRecorder(path)
    for i in range(n):
        t = (i + 1) * 10_000_000
        rec.write(f"{root}/base/cmd_vel", TwistMsg(t / 1e9, i, 0.5, 0.0, 0.0).encode(), t)
        tail = "release" if i % 2 else "engage"
        rec.write(f"{root}/base/estop/{tail}", EstopMsg(t / 1e9, False, None).encode(), t + 1)
        rec.write(f"{root}/tracker/teach", TeachMsg(t / 1e9).encode(), t + 2)
        odo = odometry(t / 1e9, i)
        rec.write(f"{root}/base/odom", odo.encode(), t + 3)
    rec.close()


def count_commands(node, robot: str, odometry: bool = True) -> dict:
    """Subscribe ``node`` to ``robot``'s command keys (and odometry): a dict of counts by key
    tail (``base/cmd_vel``, ``base/estop/*``, ``tracker/teach``, ``base/odom``), kept up to date."""
    import threading

    from episervo.messages import EstopMsg, OdometryMsg, TeachMsg, TwistMsg

    got: dict[str, int] = {}
    lock = threading.Lock()
    keys = [("base/cmd_vel", TwistMsg), ("base/estop/*", EstopMsg), ("tracker/teach", TeachMsg)]
    for k, cls in keys + ([("base/odom", OdometryMsg)] if odometry else []):

        def count(m, k=k):
            with lock:
                got[k] = got.get(k, 0) + 1

        node.subscribe(f"episervo/{robot}/{k}", cls, count)
    return got


def odometry(stamp: float, seq: int, **fields):
    """An OdometryMsg at ``stamp`` (s) numbered ``seq``: at rest at the origin, not stopped,
    unless ``fields`` (x, y, theta, vx, vy, omega, estop, timed_out, ...) say otherwise."""
    from episervo.messages import OdometryMsg

    rest = dict(x=0.0, y=0.0, theta=0.0, vx=0.0, vy=0.0, omega=0.0, estop=False, timed_out=False)
    return OdometryMsg(stamp=stamp, seq=seq, **{**rest, **fields})
