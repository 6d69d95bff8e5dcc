"""Where a node connects and how: Zenoh options, their command-line flags, the Zenoh config.

Loopback by default, multicast scouting always off (nothing is discovered by accident). A
peer without ``--listen`` listens on an ephemeral loopback port only (Zenoh's own default is
every interface). A deployment (``episervo deploy init``) gives each node a config file that
makes it a TLS client of its router: no listener at all."""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass

import zenoh

from .zenoh_errors import read_config

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: environment variable the launcher sets for its children: the run folder, where each node
#: writes ``<name>.counters.json`` when it exits
RUN_DIR_ENV = "EPISERVO_RUN_DIR"
#: how long a client node keeps trying to reach its router before it gives up
CLIENT_CONNECT_TIMEOUT_MS = 10000


@dataclass(frozen=True, kw_only=True)
class ZenohOptions:
    """connect / listen: endpoints (e.g. tcp/127.0.0.1:7447). config: a Zenoh JSON5 file
    (for a robot install: TLS, users, access control); mode: peer, client or router.
    robot: the namespace, keys are episervo/<robot>/... run_dir: where the node writes its
    counters at exit (default: $EPISERVO_RUN_DIR, else nowhere)."""

    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ()
    config: str | None = None
    mode: str | None = None  # None: the config file's mode, else peer
    robot: str = "sim"
    run_dir: str | None = None
    #: the run folder of the live launch this node or tool found by itself (no endpoint
    #: given), else None
    joined: str | None = None
    #: how long a client keeps trying to reach its router, s (None: a node's
    #: CLIENT_CONNECT_TIMEOUT_MS, or what its config file says); a tool's follows its
    #: --timeout (:func:`as_tool`)
    connect_timeout_s: float | None = None


#: node programs whose identity in a secure launch is not their name without "episervo-"
_IDENTITY_OF_PROG = {"episervo-view": "viewer", "episervo-record": "recorder"}


def add_zenoh_args(p: argparse.ArgumentParser, identity: str | None = None) -> None:
    """The Zenoh flags. With none of --connect, --config, --listen given, the node or tool
    joins the live launch of this checkout (:mod:`.discovery`; --run, --robot name one) as
    ``identity`` (``--as``; default: a node's own name, taken from its program name)."""
    if identity is None:  # a tool (``episervo status``...) watches; a node is itself
        prog = p.prog.split()[0]
        tool = " " in p.prog.strip()
        identity = "viewer" if tool else _IDENTITY_OF_PROG.get(prog, prog.removeprefix("episervo-"))
    g = p.add_argument_group("zenoh")
    g.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER}, or the "
        "config file's endpoints when --config is given)",
    )
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT")
    g.add_argument(
        "--config",
        default=None,
        metavar="FILE.json5",
        help="Zenoh configuration file, e.g. a deployment's DIR/clients/operator.json5 "
        "(its mode and endpoints apply unless the flags say otherwise)",
    )
    g.add_argument(
        "--mode",
        choices=("peer", "client", "router"),
        default=None,
        help="default: the config file's mode, else peer",
    )
    g.add_argument(
        "--robot",
        default=None,
        metavar="NAME",
        help="robot namespace; with no endpoint given, the live launch of that robot "
        "(default: the newest live launch's robot, else sim)",
    )
    g.add_argument(
        "--run",
        default=None,
        metavar="DIR",
        help="with no endpoint given: join the live launch of this run folder "
        "(default: the newest; `episervo ps` lists them)",
    )
    g.add_argument(
        "--as",
        dest="identity",
        default=identity,
        metavar="ROLE",
        help="in a secure launch, the identity to join as: operator, teleop or viewer for people "
        f"and tools, a node's name for a node (default: {identity})",
    )
    g.add_argument(
        "--run-dir",
        default=None,
        metavar="DIR",
        help=f"write <name>.counters.json here at exit (default: ${RUN_DIR_ENV})",
    )


def zenoh_options(args) -> ZenohOptions:
    """The options of parsed ``args``. Given no endpoint and no config (and not a router), a
    node or tool joins the live launch that :func:`.discovery.discover` finds; with none
    running, a router on the default endpoint (a systemd install) if one listens there, else
    :class:`.discovery.NoLaunchFound` (one line: how to start or name a launch)."""
    connect = tuple(args.connect or ())
    config, robot, joined, mode = args.config, args.robot, None, args.mode
    named_run = getattr(args, "run", None)
    wants_discovery = getattr(args, "discover", True) and args.mode != "router"
    if not connect and not config and not args.listen and wants_discovery:
        found = _discover(
            named_run,
            robot,
            getattr(args, "identity", None) or "viewer",
            getattr(args, "prefer_kind", None),
        )
        if found is not None:
            connect, config, robot = (found.connect,), found.config, found.robot
            joined = found.run
            # a client of the launch's router, as a deployment's nodes are: it sees every
            # token the router knows at once (a peer would race the mesh it joins)
            mode = mode or "client"
            if config is not None:
                connect = ()  # the client config names the endpoint (and its TLS)
        else:
            connect = (DEFAULT_ROUTER,)
    elif not connect and not config:
        connect = (DEFAULT_ROUTER,)
    return ZenohOptions(
        connect=connect,
        listen=tuple(args.listen or ()),
        config=config,
        mode=mode,
        robot=robot or "sim",
        run_dir=getattr(args, "run_dir", None) or os.environ.get(RUN_DIR_ENV),
        joined=joined,
    )


def _discover(run: str | None, robot: str | None, identity: str, prefer: str | None = None):
    """The live launch to join, or None to fall back on a router listening at the default
    endpoint (only when no launch was named). prefer: a kind of run to take first (replay
    takes an ``episervo router`` before a robot's launch)."""
    from .discovery import NoLaunchFound, discover

    try:
        return discover(run, robot, identity, prefer)
    except NoLaunchFound:
        if run is None and robot is None and prefer is None and _default_router_listens():
            import sys

            print(
                f"(no launch of this checkout is running: joining the router at "
                f"{DEFAULT_ROUTER}, plain, as robot sim unless --robot; `episervo ps` lists "
                "the runs)",
                file=sys.stderr,
            )
            return None
        raise


def _default_router_listens() -> bool:
    import socket

    try:
        with socket.create_connection(("127.0.0.1", 7447), timeout=0.3):
            return True
    except OSError:
        return False


def effective_mode(opt: ZenohOptions) -> str:
    """peer, client or router: the flag, else the config file's ``mode``, else peer."""
    if opt.mode is not None:
        return opt.mode
    if opt.config:
        mode = json.loads(read_config(opt.config).get_json("mode"))
        return mode or "peer"
    return "peer"


def zenoh_config(opt: ZenohOptions) -> zenoh.Config:
    """Loopback-friendly defaults: explicit endpoints, multicast scouting off, a peer's
    listener on loopback. A config file, when given, is the base and the flags are applied on
    top."""
    conf = read_config(opt.config) if opt.config else zenoh.Config()
    mode = effective_mode(opt)
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if opt.connect:  # a router's: the other routers it links to
        conf.insert_json5("connect/endpoints", json.dumps(list(opt.connect)))
    if mode == "peer" and not opt.listen and not opt.config:
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    if mode == "client" and not opt.config:
        # a client tries its router once by default: on a loaded machine, or right after a
        # launch started its router, keep trying for a bounded time instead
        conf.insert_json5("connect/timeout_ms", str(CLIENT_CONNECT_TIMEOUT_MS))
        conf.insert_json5(
            "connect/retry",
            '{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}',
        )
    if mode == "client" and opt.connect_timeout_s is not None:
        conf.insert_json5("connect/timeout_ms", str(round(opt.connect_timeout_s * 1000)))
    if opt.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(opt.listen)))
    return conf


#: a tool's bounds on how long it tries to reach its router, s: at least this long whatever
#: its --timeout (a loaded machine), at most a node's
TOOL_CONNECT_S = (2.0, CLIENT_CONNECT_TIMEOUT_MS / 1000)


def as_tool(opt: ZenohOptions, timeout: float | None = None) -> ZenohOptions:
    """The options of a tool node (status, e-stop, teach, replay, the launcher's monitor): a
    Zenoh client of the router rather than a peer, so that it sees every token and reply the
    router knows at once instead of racing the peer mesh it would join. timeout: the tool's
    own (s), which also bounds how long it tries to reach the router (within
    :data:`TOOL_CONNECT_S`): `estop release --timeout 3` against a router that refuses it
    gives up after 3 s, not a node's 10."""
    import dataclasses

    if effective_mode(opt) == "peer":
        opt = dataclasses.replace(opt, mode="client")
    if timeout is not None:
        lo, hi = TOOL_CONNECT_S
        opt = dataclasses.replace(opt, connect_timeout_s=min(hi, max(lo, timeout)))
    return opt
