"""The files of a deployment folder, written by :func:`init_deployment`.

::

    DIR/launch.toml              runs the robot from these files (episervo launch DIR/launch.toml)
    DIR/ca/ca.pem, ca.key        the deployment's CA (keep ca.key off the robot once done)
    DIR/certs/<role>.pem, .key   one certificate per role (router, controller, ...)
    DIR/zenoh/router.json5       the router: TLS listener, mutual authentication, access control
    DIR/zenoh/<node>.json5       one client config per node of the launch (and launch.json5,
                                 the launcher's own session, with the viewer's certificate)
    DIR/clients/operator.json5   for people and tools: e-stop release, teach
    DIR/clients/teleop.json5     for people and tools: drive the base by hand (episervo teleop)
    DIR/clients/viewer.json5     for people and tools: watch only

Every path inside the files is absolute, so they work from any working directory."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..runtime.discovery import PEOPLE
from ..runtime.options import CLIENT_CONNECT_TIMEOUT_MS
from . import pki
from .roles import ROLES, RoleRights, access_control, common_name

DEFAULT_PORT = 7447
#: the node processes of a launch and the roles whose certificates they use
LAUNCH_NODES = {"launch": "viewer"}


@dataclass
class Deployment:
    """What :func:`init_deployment` wrote: the folder, the router's endpoints and the files."""

    root: Path
    robot: str
    endpoints: list[str]
    files: list[Path] = field(default_factory=list)

    @property
    def launch_file(self) -> Path:
        return self.root / "launch.toml"

    def client(self, role: str) -> Path:
        return self.root / "clients" / f"{role}.json5"

    def node_config(self, name: str) -> Path:
        return self.root / "zenoh" / f"{name}.json5"


def _json5(path: Path, header: str, data: dict) -> None:
    lines = "".join(f"// {h}\n" for h in header.splitlines())
    path.write_text(lines + json.dumps(data, indent=2) + "\n")


def _tls_client(root: Path, role: str) -> dict:
    certs = root / "certs"
    return {
        "root_ca_certificate": str(root / "ca" / "ca.pem"),
        "enable_mtls": True,
        "connect_private_key": str(certs / f"{role}.key"),
        "connect_certificate": str(certs / f"{role}.pem"),
        "verify_name_on_connect": True,
    }


def client_config(root: Path, role: str, endpoints: list[str]) -> dict:
    """A Zenoh client of the router with ``role``'s certificate: no listener, no scouting."""
    return {
        "mode": "client",
        "connect": {
            "endpoints": endpoints,
            "timeout_ms": CLIENT_CONNECT_TIMEOUT_MS,
            "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2},
        },
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": _tls_client(root, role)}},
    }


def _station_link(robot: str) -> dict[str, tuple[str, ...]]:
    from .two_hosts import STATION_CARRIES

    return {common_name(robot, "station"): STATION_CARRIES}


def router_config(
    root: Path, robot: str, listen: list[str], linked: dict[str, tuple[str, ...]] | None = None
) -> dict:
    certs = root / "certs"
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(root / "ca" / "ca.pem"),
                    "listen_private_key": str(certs / "router.key"),
                    "listen_certificate": str(certs / "router.pem"),
                    "enable_mtls": True,
                }
            }
        },
        "access_control": access_control(robot, linked=linked),
    }


def _launch_toml(d: Deployment, sim: bool, scenario: str) -> str:
    """DIR/launch.toml: the router and, with ``sim``, the simulated robot of ``scenario``;
    else the tracker and controller, with the user's drivers to add."""
    return _launch_head(d) + (_sim_processes(scenario) if sim else _own_processes(d))


def _launch_head(d: Deployment) -> str:
    connect = d.endpoints[0]
    return f"""# The robot {d.robot!r} in its secure deployment (written by `episervo deploy init`).
#   episervo launch {d.launch_file} --out runs/{d.robot}
# Every node is a TLS client of the router (mutual authentication, access control by role);
# the launcher gives each process the config zenoh/<name>.json5 (docs/security.md).
[launch]
robot = "{d.robot}"
connect = "{connect}"
zenoh_configs = "{d.root / "zenoh"}"
max_wall_s = 600

[[process]]
name = "router"
role = "router"
module = "episervo_services.router"
connect_args = false
restart = "always"
"""


def _sim_processes(scenario: str) -> str:
    return f"""
[[process]]
name = "desired"
role = "setup"
module = "episervo_sim.desired"
args = ["--scenario", "{scenario}", "--out", "{{run}}/desired.png"]
connect_args = false

[[process]]
name = "base"
role = "base"
module = "episervo_services.base"
args = ["--scenario", "{scenario}", "--clock", "realtime", "--state", "{{run}}/base.state.json"]

[[process]]
name = "camera"
role = "camera"
module = "episervo_services.camera"
args = ["--scenario", "{scenario}", "--clock", "realtime", "--rate", "30"]

[[process]]
name = "tracker"
role = "tracker"
module = "episervo_services.tracker"
args = ["--desired", "{{run}}/desired.png"]

[[process]]
name = "controller"
role = "controller"
module = "episervo_services.controller"
restart = "always"

[[process]]
name = "judge"
role = "judge"
module = "episervo_sim.judge"
args = ["--scenario", "{scenario}", "--out", "{{run}}/metrics.json"]
restart = "never"
"""


def _own_processes(d: Deployment) -> str:
    return f"""
# Your base and camera drivers: each runs with --config {d.root / "zenoh"}/<name>.json5,
# which the launcher adds for a process named base or camera.
# [[process]]
# name = "base"
# role = "base"
# script = "/path/to/your_base_driver.py"
#
# [[process]]
# name = "camera"
# role = "camera"
# script = "/path/to/your_camera_driver.py"

[[process]]
name = "tracker"
role = "tracker"
module = "episervo_services.tracker"
# no --desired: teach the goal with
#   episervo teach --config {d.client("operator")} --robot {d.robot}

[[process]]
name = "controller"
role = "controller"
module = "episervo_services.controller"
restart = "always"
"""


def init_deployment(
    root: str | Path,
    robot: str,
    sim: bool = False,
    hosts: tuple[str, ...] = (),
    port: int = DEFAULT_PORT,
    force: bool = False,
    scenario: str = "paper",
    two_hosts: bool = False,
) -> Deployment:
    """Write a deployment for ``robot`` into ``root`` (see the module docstring).

    hosts: addresses (IP or DNS name) other hosts reach the router at, besides loopback; the
    router listens there too and its certificate names them. An existing non-empty folder is
    refused unless ``force`` (it would replace a CA whose certificates are in use).
    two_hosts: also the robot/station layout (:mod:`.two_hosts`); the station dials the
    first of ``hosts`` and its router listens on its loopback at ``port + 1``."""
    root = Path(root).expanduser().resolve()
    _check_target(root, robot, port, force, two_hosts)
    addrs = ["127.0.0.1", *hosts]
    endpoints = [f"tls/{h if ':' not in h else f'[{h}]'}:{port}" for h in addrs]
    d = Deployment(root, robot, endpoints)
    for sub in ("ca", "certs", "zenoh", "clients"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    (root / "ca").chmod(0o700)
    roles = [r for r in ROLES if sim or r.name != "judge"]
    ca = _write_pki(d, addrs, roles)
    _write_configs(d, roles, two_hosts)
    d.launch_file.write_text(_launch_toml(d, sim, scenario))
    if two_hosts:
        from .two_hosts import write_two_hosts

        write_two_hosts(d, ca, sim, scenario, port + 1, _json5, client_config)
    d.files = sorted(p for p in root.rglob("*") if p.is_file())
    return d


def _check_target(root: Path, robot: str, port: int, force: bool, two_hosts: bool) -> None:
    """Refuse a bad robot name or port, or a non-empty folder without ``force`` (with it,
    the folder's old deployment is removed)."""
    if not robot or "/" in robot or "*" in robot or "$" in robot:
        raise ConfigError(f"a robot name is one key chunk without / * $, got {robot!r}")
    if not 0 < port < (65535 if two_hosts else 65536):
        raise ConfigError(f"port must be 1-65535 (1-65534 with two hosts), got {port}")
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        if not force:
            raise ConfigError(
                "exists and is not empty; give --force to replace the deployment there "
                "(its CA and certificates are replaced too)",
                str(root),
            )
        for sub in ("ca", "certs", "zenoh", "clients", "station-zenoh"):
            shutil.rmtree(root / sub, ignore_errors=True)


def _write_pki(d: Deployment, addrs: list[str], roles: list[RoleRights]) -> pki.Issued:
    """The CA (DIR/ca), the router's certificate for ``addrs`` and one per role (DIR/certs);
    returns the CA."""
    root, robot = d.root, d.robot
    ca = pki.make_ca(f"episervo deployment CA ({robot})")
    ca.write(root / "ca" / "ca.key", root / "ca" / "ca.pem")
    router = pki.issue(ca, common_name(robot, "router"), ["localhost", "::1", *addrs], True)
    router.write(root / "certs" / "router.key", root / "certs" / "router.pem")
    for r in roles:
        cn = common_name(robot, r.name)
        pki.issue(ca, cn, [cn], False).write(
            root / "certs" / f"{r.name}.key", root / "certs" / f"{r.name}.pem"
        )
    return ca


def _write_configs(d: Deployment, roles: list[RoleRights], two_hosts: bool) -> None:
    """The Zenoh configs: the router's, one per node and the launcher's (DIR/zenoh), and the
    people's (DIR/clients)."""
    root, robot, endpoints = d.root, d.robot, d.endpoints
    _json5(
        d.node_config("router"),
        f"Router of robot {robot!r}: TLS with mutual authentication, access control by role.\n"
        f"python -m episervo_services.router --config {d.node_config('router')}"
        "  (or zenohd -c ...)",
        router_config(root, robot, endpoints, _station_link(robot) if two_hosts else None),
    )
    # a client on another host dials the router's other addresses first, then loopback
    dial = endpoints[1:] + endpoints[:1]
    for r in roles:
        if r.node:
            _json5(
                d.node_config(r.name),
                f"The {r.name} node of robot {robot!r} ({r.does}).",
                client_config(root, r.name, endpoints[:1]),
            )
    for name, as_role in LAUNCH_NODES.items():
        _json5(
            d.node_config(name),
            f"The launcher's own session (the {as_role} role: watch only).",
            client_config(root, as_role, endpoints[:1]),
        )
    for who in PEOPLE:
        _json5(
            d.client(who),
            f"For people and tools: the {who} of robot {robot!r}, e.g.\n"
            f"episervo status --config {d.client(who)} --robot {robot}",
            client_config(root, who, dial),
        )
