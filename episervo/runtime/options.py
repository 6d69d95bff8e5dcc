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

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: environment variable the launcher sets for its children: the run folder, where each node
#: writes ``<name>.counters.json`` when it exits
RUN_DIR_ENV = "EPISERVO_RUN_DIR"
#: how long a client node keeps trying to reach its router before it gives up
CLIENT_CONNECT_TIMEOUT_MS = 10000


@dataclass(frozen=True)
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


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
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
    g.add_argument("--robot", default="sim", help="robot namespace (default: sim)")
    g.add_argument(
        "--run-dir",
        default=None,
        metavar="DIR",
        help=f"write <name>.counters.json here at exit (default: ${RUN_DIR_ENV})",
    )


def zenoh_options(args) -> ZenohOptions:
    default = () if args.config else (DEFAULT_ROUTER,)
    return ZenohOptions(
        connect=tuple(args.connect) if args.connect else default,
        listen=tuple(args.listen or ()),
        config=args.config,
        mode=args.mode,
        robot=args.robot,
        run_dir=getattr(args, "run_dir", None) or os.environ.get(RUN_DIR_ENV),
    )


def effective_mode(opt: ZenohOptions) -> str:
    """peer, client or router: the flag, else the config file's ``mode``, else peer."""
    if opt.mode is not None:
        return opt.mode
    if opt.config:
        mode = json.loads(zenoh.Config.from_file(opt.config).get_json("mode"))
        return mode or "peer"
    return "peer"


def zenoh_config(opt: ZenohOptions) -> zenoh.Config:
    """Loopback-friendly defaults: explicit endpoints, multicast scouting off, a peer's
    listener on loopback. A config file, when given, is the base and the flags are applied on
    top."""
    conf = zenoh.Config.from_file(opt.config) if opt.config else zenoh.Config()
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
    if opt.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(opt.listen)))
    return conf


def as_tool(opt: ZenohOptions) -> ZenohOptions:
    """The options of a tool node (status, e-stop, teach, replay, the launcher's monitor): a
    Zenoh client of the router rather than a peer, so that it sees every token and reply the
    router knows at once instead of racing the peer mesh it would join."""
    import dataclasses

    return dataclasses.replace(opt, mode="client") if effective_mode(opt) == "peer" else opt
