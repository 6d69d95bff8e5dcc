"""Recording commands: record, info, replay, report, export, rerun (``export ros2`` and
``import ros2``: :mod:`.bag_cmds`)."""

from __future__ import annotations

import json
import sys

from pathlib import Path

from ..errors import ConfigError, EpiservoError
from ..argtypes import (
    pose_arg,
)


def cmd_recover(args) -> int:
    from ..recording import recover_recording

    r = recover_recording(args.file, args.output)
    print(
        f"recovered {r['messages']} messages into {args.output}; "
        f"{len(r['damaged_chunks'])} damaged chunk(s) left out"
        + ("" if r["source_complete"] else f" ({r['source_problem']})")
    )
    return 0


def cmd_info(args) -> int:
    from ..recording.loss import missed_line
    from ..recording.parts import recording_parts, set_info

    info = set_info(recording_parts(args.file), verify=args.verify)
    bad = info["damaged_chunks"]
    # --verify: 0 intact, 1 incomplete or damaged (an unreadable file is 1 too, from main)
    status = 1 if args.verify and (bad or not info["complete"]) else 0
    if args.json:
        print(json.dumps(info, indent=2))
        return status
    print(
        f"{info['path']}: {info['size_bytes'] / 1e6:.2f} MB, {info['messages']} messages, "
        f"{info['duration_s']:.2f} s"
        + ("" if info["complete"] else f"  [INCOMPLETE: {info['truncated']}]")
        + ("" if info["verified"] else "  (from its summary; chunks not checked: --verify)")
    )
    if len(info["parts"]) > 1:
        names = [Path(q).name for q in info["parts"]]
        print(f"  {len(names)} parts: {names[0]} ... {names[-1]}")
    print(f"  clocks: {info['clocks']}")
    print(f"  missed: {missed_line(info['missed'])}")
    for node, values in sorted((info.get("params") or {}).items()):  # what each ran with
        import textwrap

        text = ", ".join(f"{k}={json.dumps(v)}" for k, v in values.items())
        print(
            textwrap.fill(
                text, 92, initial_indent=f"  params of {node}: ", subsequent_indent="    "
            )
        )
    for key, c in sorted(info["channels"].items()):
        print(
            f"  {key:<40} {c['schema'] or '(no schema)':<26} {c['count']:>7}  "
            f"{c['rate_hz']:7.2f} Hz  {c.get('clock', '')}"
        )
    if info["unknown_schemas"]:
        print(
            f"  unknown schemas (stored, not decodable by this build): "
            f"{', '.join(info['unknown_schemas'])}"
        )
    if args.verify:
        for d in bad:
            print(
                f"  DAMAGED chunk {d['chunk']}"
                + (f" of {d['part']}" if "part" in d else "")
                + f": messages {d['start_ns'] / 1e9:.3f}-"
                f"{d['end_ns'] / 1e9:.3f} s, {d['bytes']} bytes: {d['reason']}"
            )
        if bad:
            print(f"  verify: {len(bad)} damaged chunk(s)")
        elif not info["complete"]:
            print(f"  verify: INCOMPLETE ({info['truncated']})")
        else:
            print("  verify: every chunk's CRC checks")
    return status


#: ``replay --with-router``: how long the replay waits for subscribers on its new router
WITH_ROUTER_WAIT_S = 60.0


def cmd_replay(args) -> int:
    import contextlib
    import threading

    from episervo_services.replay import replay

    from ..recording.parts import recording_parts
    from ..runtime import install_signal_handlers, zenoh_options

    stop = threading.Event()
    install_signal_handlers(stop)
    remap = []
    for r in args.remap or []:
        if "=" not in r:
            raise EpiservoError(f"--remap expects FROM=TO, got {r!r}")
        remap.append(tuple(r.split("=", 1)))

    def prog(k, n):
        if not args.quiet:
            print(f"\rreplayed {k}/{n}", end="", file=sys.stderr, flush=True)

    router = contextlib.nullcontext()
    if args.with_router:
        router, opt = _own_router(args, stop)
    else:
        opt = zenoh_options(args)
    parts = recording_parts(args.file)  # after the options: a bad --config is named first
    with router:
        if args.with_router:
            print(
                f"router: {opt.connect[0]} (connect the tools with --connect {opt.connect[0]}); "
                f"the replay waits up to {WITH_ROUTER_WAIT_S:g} s for subscribers",
                flush=True,
            )
        res = replay(
            parts,
            opt,
            rate=args.rate,
            loop=args.loop,
            keys=tuple(args.keys or ()),
            start_offset_s=args.start_offset,
            remap=tuple(remap),
            stop=stop,
            progress=prog,
            allow_commands=args.allow_commands,
            force=args.force,
            match_timeout_s=WITH_ROUTER_WAIT_S if args.with_router else 2.0,
        )
    if not args.quiet:
        print(file=sys.stderr)
    note = "" if res["complete_file"] else f" (file incomplete: {res['truncated']})"
    print(f"replayed {res['messages']} messages on {len(res['counts'])} keys{note}")
    if res["withheld_commands"]:
        print(
            f"withheld {res['withheld_commands']} command messages (base/cmd_vel, base/estop, "
            "tracker/teach); --allow-commands publishes them"
        )
    return 0


def _own_router(args, stop):
    """``--with-router``: a router of episervo_services.router on a free loopback port, and the
    options that connect the replay to it."""
    from episervo_services.router import RouterNode

    from ..launch.isolation import free_port
    from ..runtime import ZenohOptions

    if args.connect or args.config or args.listen:
        raise ConfigError(
            "--with-router starts its own router; leave out --connect, --config and --listen"
        )
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = RouterNode(ZenohOptions(connect=(), listen=(endpoint,)), stop)
    return router, ZenohOptions(connect=(endpoint,), robot=args.robot or "sim")


def cmd_report(args) -> int:
    from ..recording.parts import recording_parts
    from ..report import report

    parts = recording_parts(args.file)
    s = report(parts if len(parts) > 1 else parts[0], args.out, goal=args.goal)
    if not s.get("complete_file", True):
        print(
            f"note: {s.get('recording')} is incomplete ({s.get('truncated')}): the report "
            "covers the messages that could be read",
            file=sys.stderr,
        )
    print(
        f"wrote {len(s.get('figures', []))} figures and summary.md/json to {args.out}/"
        + (
            f"; {s['final_phase']}, error {s['position_error_m']:.4f} m / "
            f"{s['heading_error_deg']:+.4f} deg"
            if "position_error_m" in s and "final_phase" in s
            else ""
        )
    )
    return 0


def cmd_export(args) -> int:
    from ..foxglove import ViewOptions, export_foxglove
    from ..recording.parts import recording_parts

    if args.format == "ros2":
        from .bag_cmds import cmd_export_ros2

        return cmd_export_ros2(args)
    from ..route.folder import key_poses

    keys = key_poses(args.route) if args.route else ()
    try:
        opts = ViewOptions(
            image_format=args.images, jpeg_quality=args.jpeg_quality, route_keys=keys
        )
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if Path(args.output).exists() and not args.force:
        raise ConfigError(f"{args.output} exists; give another name, or --force to overwrite it")
    r = export_foxglove(recording_parts(args.file), args.output, opts, force=args.force)
    print(
        f"wrote {args.output}: {r['messages']} messages on {len(r['channels'])} "
        f"channels"
        + (f", {r['skipped']} skipped (unknown schema or undecodable)" if r["skipped"] else "")
    )
    return 0


def cmd_rerun(args) -> int:
    from ..recording.parts import recording_parts
    from ..rerun import rerun

    parts = recording_parts(args.file)
    r = rerun(
        parts if len(parts) > 1 else parts[0],
        controller=args.controller,
        dt=args.dt,
        out=args.out,
        max_pairs=args.max_pairs,
    )
    same = r["identical"] == r["compared"]
    print(
        f"re-ran {r['frames']} recorded frames ({r['controller']} controller): "
        f"{r['identical']}/{r['compared']} commands identical, max difference "
        f"{r['max_abs_diff']:.3g}; final phase {r['final_phase']}"
        + (f"; wrote {args.out}/" if args.out else "")
    )
    # a controller other than the recorded one is expected to differ
    return 0 if same or args.controller not in (None, "default") else 1


#: what a reading command's FILE may be (episervo.recording.parts.recording_parts)
RECORDING_HELP = (
    "the recording: a file (with its later split parts, FILE_001.mcap ..., when it is the "
    "first), the folder holding one split set, or several parts of one set"
)


def register(sub) -> None:
    sub.add_parser(
        "record",
        help="record messages to MCAP (Ctrl-C to stop); 'episervo record --help' for its options",
    )
    _add_info(sub)
    _add_recover(sub)
    _add_replay(sub)
    _add_report(sub)
    _add_export(sub)
    _add_rerun(sub)


def _add_info(sub) -> None:
    inf = sub.add_parser("info", help="channels, counts, rates and duration of a recording")
    inf.add_argument("file", nargs="+", help=RECORDING_HELP)
    inf.add_argument("--json", action="store_true")
    inf.add_argument(
        "--verify",
        action="store_true",
        help="read and check every chunk, name the damaged ones; exit status 0 intact, "
        "1 incomplete, damaged or unreadable, 2 bad arguments",
    )
    inf.set_defaults(func=cmd_info)


def _add_recover(sub) -> None:
    rc_ = sub.add_parser("recover", help="copy every intact message into a new recording")
    rc_.add_argument("file")
    rc_.add_argument("output", metavar="OUT.mcap")
    rc_.set_defaults(func=cmd_recover)


def _add_replay(sub) -> None:
    from ..runtime import add_zenoh_args

    rp = sub.add_parser("replay", help="republish a recording with its original timing")
    add_zenoh_args(rp)
    rp.set_defaults(prefer_kind="router")  # with no endpoint: an `episervo router` first
    rp.add_argument("file", nargs="+", help=RECORDING_HELP)
    rp.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="time scale; 0 = as fast as possible, nothing dropped",
    )
    rp.add_argument("--loop", action="store_true")
    rp.add_argument("--keys", nargs="*", default=None, metavar="KEYEXPR")
    rp.add_argument("--start-offset", type=float, default=0.0, metavar="S")
    rp.add_argument(
        "--remap",
        action="append",
        default=None,
        metavar="FROM=TO",
        help="publish keys starting with FROM under TO instead",
    )
    rp.add_argument(
        "--allow-commands",
        action="store_true",
        help="also publish base/cmd_vel, base/estop and tracker/teach (withheld by default)",
    )
    rp.add_argument(
        "--force", action="store_true", help="with --allow-commands: even if a base is live"
    )
    rp.add_argument(
        "--with-router",
        action="store_true",
        help="start a router for the replay on a free loopback port and print its endpoint "
        f"(the replay waits up to {WITH_ROUTER_WAIT_S:g} s for subscribers)",
    )
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=cmd_replay)


def _add_report(sub) -> None:
    rr = sub.add_parser("report", help="paper-style figures and a summary from a recording")
    rr.add_argument("file", nargs="+", help=RECORDING_HELP)
    rr.add_argument("-o", "--out", required=True, metavar="DIR")
    rr.add_argument(
        "--goal",
        type=pose_arg,
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,THETA",
        help="goal pose for the errors (default 0,0,0)",
    )
    rr.set_defaults(func=cmd_report)


def _add_export(sub) -> None:
    ex = sub.add_parser(
        "export",
        help="convert a recording for other tools: foxglove (an MCAP file), ros2 (a rosbag2 "
        "folder)",
    )
    ex.add_argument("format", choices=("foxglove", "ros2"))
    ex.add_argument("file", nargs="+", help=RECORDING_HELP)
    ex.add_argument("output", metavar="OUT", help="foxglove: OUT.mcap; ros2: a new folder")
    ex.add_argument(
        "--images",
        choices=("jpeg", "png"),
        default="jpeg",
        help="how raw recorded images are compressed (compressed ones pass through)",
    )
    ex.add_argument("--jpeg-quality", type=int, default=90, metavar="Q", help="1-100")
    ex.add_argument(
        "--route",
        default=None,
        metavar="ROUTE",
        help="foxglove: the repeated route's folder, its keys drawn in the scene",
    )
    ex.add_argument(
        "--force", action="store_true", help="overwrite OUT (ros2: an existing rosbag2 folder)"
    )
    ex.add_argument(
        "--msg-package",
        metavar="DIR",
        help="ros2: also write the episervo_msgs package there (colcon build it for ROS 2 "
        "tools to publish episervo's own topics)",
    )
    ex.set_defaults(func=cmd_export)


def _add_rerun(sub) -> None:
    rn = sub.add_parser(
        "rerun",
        help="re-run tracker and controller on a recording's images and compare the commands",
    )
    rn.add_argument("file", nargs="+", help=RECORDING_HELP)
    rn.add_argument(
        "--controller",
        choices=("default", "paper"),
        default=None,
        help="a preset instead of the parameters the recording says the controller started "
        "with (default: those, else the default preset)",
    )
    rn.add_argument("--dt", type=float, default=1 / 30, help="control period, s")
    rn.add_argument("--out", default=None, metavar="DIR")
    rn.add_argument(
        "--max-pairs",
        type=int,
        default=None,
        metavar="N",
        help="the tracker's cap instead of the recorded one (default: as the recording says "
        "the tracker started, else the tracker's default)",
    )
    rn.set_defaults(func=cmd_rerun)
