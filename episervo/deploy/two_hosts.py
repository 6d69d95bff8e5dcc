"""The two-host part of a deployment (``episervo deploy init --two-hosts``).

::

    DIR/robot.toml                 the robot host: its router, the base and the camera
    DIR/station.toml               the station host: a router linked to the robot's, the
                                   tracker, the controller (and the judge with --sim)
    DIR/certs/station.pem, .key    the station router's certificate (server and client)
    DIR/station-zenoh/<node>.json5 the station's configs: its router (listens on the
                                   station's loopback, dials the robot's router over TLS) and
                                   one client config per station node, and viewer.json5
                                   for the live view there (episervo view --config ...)

Each router checks its own clients against the roles' rights; over the link, each grants
the other router the rights of the roles on its side and nothing more (``linked`` of
``access_control``; :data:`STATION_CARRIES`, :data:`ROBOT_CARRIES`): a controller
certificate on the station may drive the base, a viewer certificate on the station may not,
and the station router's own key cannot release the e-stop. The link is mutual TLS with the
deployment's CA; a certificate from another deployment is refused at the handshake.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import pki
from .roles import ROLES, access_control, common_name

ROBOT_NODES = ("base", "camera")
STATION_NODES = ("tracker", "controller", "recorder", "judge")
#: the roles whose traffic each router carries over the link: the station's nodes (and a
#: viewer there) one way; the robot's nodes and the people and tools that connect to the
#: robot's router (clients/*.json5) the other. The station's key cannot release the e-stop.
STATION_CARRIES = (*STATION_NODES, "viewer")
ROBOT_CARRIES = (*ROBOT_NODES, "operator", "recorder", "viewer")


def station_router_config(root: Path, robot: str, listen: list[str], robot_router: str) -> dict:
    certs, ca = root / "certs", str(root / "ca" / "ca.pem")
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "connect": {
            "endpoints": [robot_router],
            "timeout_ms": -1,  # keep dialling the robot: it may start later or restart
            "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": ca,
                    "listen_private_key": str(certs / "station.key"),
                    "listen_certificate": str(certs / "station.pem"),
                    "connect_private_key": str(certs / "station.key"),
                    "connect_certificate": str(certs / "station.pem"),
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                }
            }
        },
        "access_control": access_control(
            robot, linked={common_name(robot, "router"): ROBOT_CARRIES}
        ),
    }


def _process(name: str, role: str, module: str, args: list[str], extra: str = "") -> str:
    return (
        f'\n[[process]]\nname = "{name}"\nrole = "{role}"\nmodule = "{module}"\n'
        f"args = {json.dumps(args)}\n{extra}"
    )


def launch_files(
    root: Path, robot: str, robot_connect: str, station_connect: str, sim: bool, scenario: str
) -> tuple[str, str]:
    """The text of DIR/robot.toml and DIR/station.toml (lockstep simulation with --sim)."""

    def head(side: str, connect: str, zenoh: str, how: str) -> str:
        return (
            f"# The {side} host of robot {robot!r} (written by `episervo deploy init --two-hosts`)."
            f"\n#   {how}\n"
            f'[launch]\nrobot = "{robot}"\nconnect = "{connect}"\n'
            f'zenoh_configs = "{root / zenoh}"\nmax_wall_s = 900\n'
            '\n[[process]]\nname = "router"\nrole = "router"\nmodule = "episervo_services.router"\n'
            'connect_args = false\nrestart = "always"\n'
        )

    robot_text = head(
        "robot", robot_connect, "zenoh", f"episervo launch {root / 'robot.toml'} --out runs/robot"
    )
    station_text = head(
        "station",
        station_connect,
        "station-zenoh",
        f"episervo launch {root / 'station.toml'} --out runs/station [--record run.mcap]",
    )
    if sim:
        sc = ["--scenario", scenario]
        robot_text += _process(
            "base",
            "base",
            "episervo_services.base",
            [*sc, "--clock", "lockstep", "--rate", "30", "--state", "{run}/base.state.json"],
        )
        robot_text += _process(
            "camera", "camera", "episervo_services.camera", [*sc, "--clock", "lockstep"]
        )
        station_text += _process(
            "desired",
            "setup",
            "episervo_sim.desired",
            [*sc, "--out", "{run}/desired.png"],
            "connect_args = false\n",
        )
        station_text += _process(
            "tracker", "tracker", "episervo_services.tracker", ["--desired", "{run}/desired.png"]
        )
        station_text += _process(
            "controller",
            "controller",
            "episervo_services.controller",
            ["--controller", "default", "--dt", str(1 / 30)],
            'restart = "always"\n',
        )
        station_text += _process(
            "judge",
            "judge",
            "episervo_sim.judge",
            [*sc, "--out", "{run}/metrics.json"],
            'restart = "never"\n',
        )
    else:
        robot_text += (
            "\n# your base and camera drivers (each gets --config zenoh/<name>.json5):\n"
            '# [[process]]\n# name = "base"\n# role = "base"\n# script = "/path/to/driver.py"\n'
        )
        station_text += _process("tracker", "tracker", "episervo_services.tracker", [])
        station_text += _process(
            "controller", "controller", "episervo_services.controller", [], 'restart = "always"\n'
        )
    return robot_text, station_text


def write_two_hosts(
    d, ca: pki.Issued, sim: bool, scenario: str, station_port: int, json5, client_config
) -> None:
    """Add the two-host files to deployment ``d`` (see the module docstring). The station
    dials the robot router's first address other than loopback (loopback if none: both
    "hosts" on one machine, as the tests do)."""
    root, robot = d.root, d.robot
    cn = common_name(robot, "station")
    pki.issue(ca, cn, [cn, "localhost", "127.0.0.1", "::1"], True).write(
        root / "certs" / "station.key", root / "certs" / "station.pem"
    )
    robot_router = (d.endpoints[1:] or d.endpoints)[0]
    station_ep = f"tls/127.0.0.1:{station_port}"
    sz = root / "station-zenoh"
    sz.mkdir(exist_ok=True)
    json5(
        sz / "router.json5",
        f"The station router of robot {robot!r}: linked to the robot's router over TLS.",
        station_router_config(root, robot, [station_ep], robot_router),
    )
    names = {r.name for r in ROLES}
    for name in (*STATION_NODES, "launch", "viewer"):
        as_role = name if name in names else "viewer"
        if name == "judge" and not sim:
            continue
        json5(
            sz / f"{name}.json5",
            f"The {name} node of robot {robot!r}, on the station.",
            client_config(root, as_role, [station_ep]),
        )
    robot_text, station_text = launch_files(root, robot, d.endpoints[0], station_ep, sim, scenario)
    (root / "robot.toml").write_text(robot_text)
    (root / "station.toml").write_text(station_text)
