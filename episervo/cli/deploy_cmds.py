"""``episervo deploy init``: a secure deployment folder (docs/security.md)."""

from __future__ import annotations

import sys

from ..errors import ConfigError


def cmd_deploy_init(args) -> int:
    from ..deploy import ROLES, init_deployment

    if args.two_hosts and not args.host:
        raise ConfigError(
            "--two-hosts needs --host ADDR: the robot's address, which the station dials"
        )
    d = init_deployment(
        args.dir,
        args.robot,
        sim=args.sim,
        hosts=tuple(args.host or ()),
        port=args.port,
        force=args.force,
        scenario=args.scenario,
        two_hosts=args.two_hosts,
    )
    print(f"deployment of robot {d.robot!r} in {d.root} ({len(d.files)} files)")
    print(f"  router endpoints: {', '.join(d.endpoints)} (TLS, mutual authentication)")
    for r in ROLES:
        if args.sim or r.name != "judge":
            print(f"  {r.name:<10} {r.does}")
    print("run it:")
    print(f"  episervo launch {d.launch_file} --out runs/{d.robot}")
    if args.two_hosts:
        print("or on two hosts (docs/security.md says which files each host needs):")
        print(f"  robot:    episervo launch {d.root / 'robot.toml'} --out runs/robot")
        print(f"  station:  episervo launch {d.root / 'station.toml'} --out runs/station")
    print("people and tools:")
    print(f"  episervo status --config {d.client('viewer')} --robot {d.robot}")
    print(f"  episervo estop release --config {d.client('operator')} --robot {d.robot}")
    print(f"keep {d.root / 'ca' / 'ca.key'} off the robot once the certificates are issued")
    sys.stdout.flush()
    return 0


def register(sub) -> None:
    dp = sub.add_parser("deploy", help="secure deployments (certificates, access control)")
    dsub = dp.add_subparsers(dest="deploy_command", metavar="ACTION")
    dsub.required = True
    init = dsub.add_parser(
        "init",
        help="write a deployment: CA, a certificate per role, router and client configs, "
        "launch.toml",
    )
    init.add_argument("dir", metavar="DIR")
    init.add_argument("--robot", required=True, help="the robot's name (key namespace)")
    init.add_argument(
        "--sim", action="store_true", help="launch.toml runs the simulated base and camera"
    )
    init.add_argument(
        "--host",
        action="append",
        metavar="ADDR",
        help="an address other hosts reach the router at (repeatable; loopback always)",
    )
    init.add_argument("--port", type=int, default=7447, help="the router's TLS port")
    init.add_argument("--scenario", default="paper", help="the --sim scenario (default paper)")
    init.add_argument("--force", action="store_true", help="replace a deployment in DIR")
    init.add_argument(
        "--two-hosts",
        action="store_true",
        help="also robot.toml and station.toml: the robot host (router, base, camera) and a "
        "station (a router linked over TLS to the robot's first --host, tracker, "
        "controller); with --sim, lockstep",
    )
    init.set_defaults(func=cmd_deploy_init)
