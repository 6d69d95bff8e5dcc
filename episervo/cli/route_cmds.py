"""Route commands: ``route teach``, ``route show``, ``route repeat`` (issue 27; docs/routes.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..argtypes import pose_arg, positive_arg
from ..route import KeyPolicy
from ..errors import ConfigError
from ..runtime import add_zenoh_args
from .sim_args import add_sim_args, scenario_from_args
from .sim_cmds import CLUSTER_HELP


def _progress(args):
    if getattr(args, "quiet", False):
        return None
    return lambda s: print("\r" + s, end="", file=sys.stderr, flush=True)


def parse_via(text: str, scenario) -> list[tuple[float, float]]:
    """``--via "x,y;x,y;..."`` (metres) or ``scenario`` (the scenario's own [route] via)."""
    if text.strip() == "scenario":
        if not scenario.route:
            raise ConfigError(
                f"--via scenario: the scenario {scenario.name!r} names no tour ([route] via); "
                'give the points: --via "x,y;x,y;..."',
                key="via",
            )
        return [tuple(p) for p in scenario.route]
    pts = []
    for i, part in enumerate(p for p in text.split(";") if p.strip()):
        try:
            x, y = (float(c) for c in part.split(","))
        except ValueError:
            raise ConfigError(
                f'--via point {i + 1} is {part.strip()!r}: expected x,y in metres ("x,y;x,y;...")',
                key="via",
            ) from None
        pts.append((x, y))
    if len(pts) < 2:
        raise ConfigError(f"--via needs at least two points, got {len(pts)}", key="via")
    return pts


def cmd_teach(args) -> int:
    if args.via is None:
        return _teach_live(args)
    from episervo_sim.route_run import teach_route

    sc = scenario_from_args(args)
    via = parse_via(args.via, sc)
    prog = _progress(args)
    policy = KeyPolicy(max_spacing_m=args.max_spacing, min_shared_fraction=args.min_shared)
    route = teach_route(
        sc, via, args.out, features=sc.run.features, speed=args.speed, policy=policy, progress=prog
    )
    if prog:
        print(file=sys.stderr)
    print(
        f"route {route.name}: {len(route.keys)} keys over {route.length_m:.1f} m "
        f"({route.teach_time_s:.1f} s at {args.speed:g} m/s) in {sc.name}, "
        f"{route.features} features -> {args.out}/"
    )
    return 0


def _teach_live(args) -> int:
    """``route teach --out ROUTE`` without ``--via``: from the running robot over Zenoh, while
    it is driven (``episervo teleop``), until Ctrl-C or ``--duration``."""
    import signal
    import threading

    from episervo.runtime import zenoh_options
    from episervo_services.route_teach import teach_live

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    prog = _progress(args)
    policy = KeyPolicy(max_spacing_m=args.max_spacing, min_shared_fraction=args.min_shared)
    opt = zenoh_options(args)

    def started() -> None:
        print(
            f"teaching a route from robot {opt.robot!r}: drive it (episervo teleop); Ctrl-C "
            "ends the route where the robot is",
            file=sys.stderr,
        )

    route = teach_live(
        opt,
        args.out,
        policy=policy,
        stop=stop,
        max_time_s=args.duration,
        progress=prog,
        started=started,
    )
    if prog:
        print(file=sys.stderr)
    print(
        f"route {route.name}: {len(route.keys)} keys over {route.length_m:.1f} m of odometry "
        f"({route.teach_time_s:.1f} s) from robot {opt.robot!r} -> {args.out}/"
    )
    return 0


def cmd_show(args) -> int:
    from episervo.route.folder import load_route
    from episervo_sim.route_plot import key_table, route_figure
    from episervo.route.folder import load_truth_path
    from episervo_sim.scenario import load_scenario

    route = load_route(args.route)
    print(
        f"route {route.name}: {len(route.keys)} keys, {route.length_m:.1f} m taught in "
        f"{route.teach_time_s:.1f} s ({route.scenario or 'a robot'}, {route.features} features)"
    )
    for line in key_table(route):
        print(line)
    name = args.scenario or route.scenario
    if not name:
        print("no floor plan: the route names no scenario (give --scenario to draw it on one)")
        return 0
    out = Path(args.out) if args.out else Path(args.route) / "route.png"
    truth = load_truth_path(args.route)
    taught = None if truth is None else truth[:, 1:3]
    route_figure(route, load_scenario(name).world, out, taught=taught)
    print(f"wrote {out}")
    return 0


def _route_and_scenario(args):
    """The route of ``args.route`` and the scenario to repeat it in: --scenario, else the
    route's own; --features, else those it was taught with."""
    from episervo.route.folder import load_route

    route = load_route(args.route)
    if args.scenario is None:
        if not route.scenario:
            raise ConfigError("the route names no scenario: give --scenario", key="scenario")
        args.scenario = route.scenario
    if args.features is None:
        args.features = route.features
    return route, scenario_from_args(args)


def cmd_repeat(args) -> int:
    from episervo_sim.route_plot import route_figure
    from episervo_sim.route_repeat import repeat_route
    from episervo.route.folder import load_truth_path

    route, sc = _route_and_scenario(args)
    prog = _progress(args)
    res = repeat_route(sc, route, start=args.start, progress=prog)
    if prog:
        print(file=sys.stderr)
    m, r = res.metrics, res.metrics["route"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(m, indent=2, default=float) + "\n")
    _save_path(out / "path.csv", res.path, sc.run.rate_hz)
    truth = load_truth_path(args.route)
    route_figure(
        route,
        sc.world,
        out / "route_repeat.png",
        taught=None if truth is None else truth[:, 1:3],
        repeats=[res.path],
        title=f"repeat of {route.name}: {m['verdict']}",
    )
    lat = (
        "n/a"
        if r["lateral_rms_m"] is None
        else (f"{100 * r['lateral_rms_m']:.1f} cm RMS, {100 * r['lateral_max_m']:.1f} cm max")
    )
    print(
        f"route {route.name}: {m['verdict']} ({m['reason']}); keys {r['keys_reached']}/"
        f"{r['keys_total']}, lateral {lat}, speed {r['mean_speed_ratio']:.2f} of the teach run's"
    )
    print(
        f"  ground truth at the last key: {1000 * m['position_error_m']:.2f} mm, "
        f"{m['heading_error_deg']:+.4f} deg: {'converged' if m['converged'] else 'NOT converged'}"
        + ("; FALSE DONE" if m["false_done"] else "")
    )
    print(f"  wrote {out}/metrics.json, path.csv and route_repeat.png")
    return 0 if m["converged"] else 1


def _save_path(path: Path, poses, rate_hz: float) -> None:
    """The repeat's ground-truth path: one row per frame, t s, x m, y m, theta rad."""
    import numpy as np

    t = np.arange(len(poses)) / rate_hz
    np.savetxt(
        path,
        np.column_stack([t, poses]),
        delimiter=",",
        header="t_s,x_m,y_m,theta_rad",
        comments="# ",
    )


def cmd_sweep(args) -> int:
    import numpy as np

    from episervo_sim.route_plot import route_figure
    from episervo.route.folder import load_truth_path
    from episervo_sim.route_sweep import RouteSweepSpec, format_table, run_route_sweep

    route, sc = _route_and_scenario(args)
    spec = RouteSweepSpec(
        repeats=args.repeats,
        radius_m=args.start_radius,
        heading_spread_deg=args.heading_spread,
        along=args.along_route,
        seed=args.sweep_seed,
        tol_position_m=args.tol_position,
        tol_heading_deg=args.tol_heading,
    )
    prog = None
    if not args.quiet:
        prog = lambda k, n: print(f"\r{k}/{n} repeats", end="", file=sys.stderr, flush=True)  # noqa: E731
    result = run_route_sweep(
        sc, args.route, spec, workers=args.workers, progress=prog, cluster=args.cluster
    )
    if prog:
        print(file=sys.stderr)
    print(format_table(result))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [np.array(r.pop("path_xy")) for r in result["runs"]]
    (out / "route_sweep.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    truth = load_truth_path(args.route)
    route_figure(
        route,
        sc.world,
        out / "route_sweep.png",
        taught=None if truth is None else truth[:, 1:3],
        repeats=paths,
        title=f"{len(paths)} repeats of {route.name}",
    )
    print(f"  wrote {out}/route_sweep.json and route_sweep.png")
    s = result["summary"]
    return 0 if s["within_tolerance"] == s["repeats"] and not s["false_done"] else 1


def register(sub) -> None:
    r = sub.add_parser(
        "route",
        help="teach a route of key images once, then repeat it (docs/routes.md)",
        description="Routes: a folder of key images taught along a path, repeated by "
        "servoing to each key in turn.",
    )
    rs = r.add_subparsers(dest="route_command", metavar="SUBCOMMAND")
    rs.required = True
    _add_teach(rs)
    _add_show(rs)
    _add_repeat(rs)
    _add_sweep(rs)


def _add_teach(rs) -> None:
    t = rs.add_parser(
        "teach",
        help="teach a route from the running robot while it is driven, or in simulation",
        description="Takes key images where the view has changed enough (docs/routes.md). "
        "Without --via: from the running robot over Zenoh while it is driven (episervo "
        "teleop), until Ctrl-C or --duration. With --via: drives a smooth path through the "
        "via points in the scenario's world, in process.",
    )
    add_sim_args(t)
    add_zenoh_args(t, identity="viewer")
    t.add_argument(
        "--via", default=None, help='simulation: "x,y;x,y;..." metres, or "scenario" (its tour)'
    )
    t.add_argument(
        "--duration",
        type=positive_arg,
        default=None,
        metavar="S",
        help="from the robot: end after S s (default: at Ctrl-C)",
    )
    t.add_argument("--out", required=True, metavar="ROUTE", help="the route folder to write")
    t.add_argument("--speed", type=float, default=0.4, help="teach speed, m/s (default 0.4)")
    t.add_argument("--max-spacing", type=float, default=3.0, help="metres between keys at most")
    t.add_argument(
        "--min-shared",
        type=float,
        default=KeyPolicy().min_shared_fraction,
        metavar="FRAC",
        help="a key when fewer of the last key's pairs than this are still matched (0-1)",
    )
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_teach)


def _add_show(rs) -> None:
    s = rs.add_parser("show", help="list a route's keys and draw them on the floor plan")
    s.add_argument("route", metavar="ROUTE")
    s.add_argument("--scenario", default=None, help="the world to draw (default: the route's)")
    s.add_argument("--out", default=None, metavar="PNG", help="default: ROUTE/route.png")
    s.set_defaults(func=cmd_show)


def _route_in_a_world(p) -> None:
    """ROUTE and the simulation flags of repeat and sweep: the scenario and the features
    default to the route's own (:func:`_route_and_scenario`)."""
    p.add_argument("route", metavar="ROUTE")
    add_sim_args(p)
    p.set_defaults(scenario=None, features=None)


def _add_repeat(rs) -> None:
    p = rs.add_parser(
        "repeat",
        help="repeat a route in simulation",
        description="Servoes to each key image of the route in turn, in process; writes "
        "DIR/metrics.json (the last key's verdict and the route's figures) and a figure. "
        "Exit status 1 when the last key is not reached within --tolerance.",
    )
    _route_in_a_world(p)
    p.add_argument(
        "--start",
        type=pose_arg,
        default=None,
        metavar="X,Y,THETA",
        help="start pose (default: the first key's)",
    )
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_repeat)


def _add_sweep(rs) -> None:
    w = rs.add_parser(
        "sweep",
        help="repeat a route from perturbed starts: the table and a figure of every path",
        description="Repeats the route from --repeats starts within --start-radius of its "
        "start and --heading-spread of its heading; prints the table (within tolerance at "
        "the last key, lateral deviation, collisions, false DONE, speed) and writes "
        "DIR/route_sweep.json and DIR/route_sweep.png. Exit status 1 unless every repeat "
        "ends within tolerance.",
    )
    _route_in_a_world(w)
    w.add_argument("--repeats", type=int, default=20)
    w.add_argument("--start-radius", type=float, default=0.5, help="metres (default 0.5)")
    w.add_argument("--heading-spread", type=float, default=20.0, help="+/- deg (default 20)")
    w.add_argument(
        "--along-route",
        action="store_true",
        help="starts within --start-radius of points anywhere along the route, any heading "
        "(the repeat joins at the best key)",
    )
    w.add_argument("--sweep-seed", type=int, default=1, help="seed of the starts")
    w.add_argument("--tol-position", type=float, default=0.01, help="metres (default 0.01)")
    w.add_argument("--tol-heading", type=float, default=0.1, help="degrees (default 0.1)")
    w.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    w.add_argument("--cluster", default=None, metavar="ADDRESS", help=CLUSTER_HELP)
    w.add_argument("--out", required=True, metavar="DIR")
    w.add_argument("--quiet", action="store_true")
    w.set_defaults(func=cmd_sweep)
