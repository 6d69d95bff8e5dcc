"""Commands for a running robot: launch, status, teach, estop."""

from __future__ import annotations

import json
import sys

from ..errors import EpiservoError
from ..recording import IMAGE_FORMATS


def fleet_rows(fleet: dict[str, dict[str, dict]]) -> list[dict]:
    """One row per robot of :func:`services.tools.fleet_status`: phase, distance, rates, and
    which nodes are alive and which are silent (alive, no status reply)."""

    def rate(d: dict) -> float | None:
        return d.get("frames_per_s") if "status_error" not in d else None

    rows = []
    for robot, nodes in sorted(fleet.items()):
        ctrl, cam, trk = (nodes.get(n, {}) for n in ("controller", "camera", "tracker"))
        rows.append(
            {
                "robot": robot,
                "phase": ctrl.get("phase"),
                "distance_m": ctrl.get("distance_m"),
                "camera_hz": rate(cam),
                "tracker_hz": rate(trk),
                "controller_hz": rate(ctrl),
                "alive": sorted(n for n, d in nodes.items() if "status_error" not in d),
                "silent": sorted(n for n, d in nodes.items() if "status_error" in d),
            }
        )
    return rows


def _fleet(args) -> int:
    from episervo.runtime import zenoh_options
    from services.tools import fleet_status

    rows = fleet_rows(fleet_status(zenoh_options(args), timeout=args.timeout))
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0 if rows else 1
    if not rows:
        print("no episervo robot alive on the network")
        return 1

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    print(
        f"{'robot':<12} {'phase':<10} {'distance':>9} {'camera':>8} {'tracker':>8} "
        f"{'control':>8}  nodes"
    )
    for r in rows:
        silent = f"; SILENT: {', '.join(r['silent'])}" if r["silent"] else ""
        print(
            f"{r['robot']:<12} {r['phase'] or '-':<10} {num(r['distance_m'], '.3f') + ' m':>9} "
            f"{num(r['camera_hz'], '.1f'):>6} Hz {num(r['tracker_hz'], '.1f'):>5} Hz "
            f"{num(r['controller_hz'], '.1f'):>5} Hz  {', '.join(r['alive'])}{silent}"
        )
    return 0


def cmd_status(args) -> int:
    from episervo.runtime import zenoh_options
    from services.tools import status

    if args.all_robots:
        return _fleet(args)
    st = status(zenoh_options(args), timeout=args.timeout)
    if args.json:
        print(json.dumps(st, indent=2))
        return 0 if st else 1
    if not st:
        print(
            f"no episervo services alive under episervo/{args.robot} "
            f"(connect: {', '.join(args.connect or ['tcp/127.0.0.1:7447'])})"
        )
        return 1
    for name, d in sorted(st.items()):
        counters = d.get("counters", {})
        bad = {k: v for k, v in counters.items() if k.startswith("malformed")}
        extra = {k: v for k, v in d.items() if k not in ("alive", "service", "counters")}
        print(f"{name:<11} alive  " + "  ".join(f"{k}={v}" for k, v in extra.items()))
        if bad:
            print(f"{'':<11} malformed: " + ", ".join(f"{k[10:]}={v}" for k, v in bad.items()))
    return 0


def cmd_teach(args) -> int:
    from episervo.runtime import zenoh_options
    from services.tools import teach

    opt = zenoh_options(args)
    img, dt = teach(opt, args.timeout)
    if img is None:
        print(
            f"error: no tracker on episervo/{opt.robot}/tracker/teach announced a new desired "
            f"image within {args.timeout:g} s (is the tracker running? is the camera "
            f"publishing?)",
            file=sys.stderr,
        )
        return 1
    print(f"the tracker took a {img.width} x {img.height} image as the desired one ({dt:.2f} s)")
    if args.save:
        import cv2

        if not cv2.imwrite(args.save, img.to_array()):
            raise EpiservoError(f"could not write image {args.save} (unknown extension?)")
        print(f"saved it to {args.save}")
    return 0


def cmd_estop(args) -> int:
    from episervo.runtime import zenoh_options
    from services.tools import estop

    opt = zenoh_options(args)
    engage = args.action == "engage"
    odom, dt = estop(opt, engage, args.reason, args.timeout)
    if odom is None:
        print(
            f"error: no base on episervo/{opt.robot}/base/odom confirmed the e-stop "
            f"{args.action} within {args.timeout:g} s (is the base running? In a secure "
            "deployment only an operator's certificate may release it: docs/security.md)",
            file=sys.stderr,
        )
        return 1
    print(
        f"e-stop {'engaged' if engage else 'released'}: the base reports estop="
        f"{str(odom.estop).lower()} ({dt:.2f} s)"
    )
    return 0


def cmd_launch(args) -> int:
    import threading

    from ..launch import launch
    from ..runtime import install_signal_handlers

    if args.detach:
        from ..launch.background import detach

        extra = [*(["--robot", args.robot] if args.robot else [])]
        extra += ["--connect", args.connect] if args.connect else []
        extra += ["--record-images", args.record_images] if args.record_images else []
        rec = detach(args.file, args.out, args.record, extra)
        print(
            f"launched in the background (pid {rec['pid']}), run folder {rec['run']}\n"
            f"  follow it:  episervo logs -f        stop it:  episervo stop"
        )
        return 0
    stop = threading.Event()
    # Ctrl-C / SIGTERM: stop every child cleanly, however long that takes (each child has
    # its own bounded stop); a second Ctrl-C exits at once
    install_signal_handlers(stop, grace_s=None)
    return launch(
        args.file,
        out=args.out,
        quiet=args.quiet,
        stop=stop,
        record=args.record,
        robot=args.robot,
        connect=args.connect,
        record_images=args.record_images,
    )


def cmd_logs(args) -> int:
    from ..launch.background import alive, find, log_path

    rec = find(args.run)
    path = log_path(rec, args.name)
    with open(path, errors="replace") as f:
        for ln in f.readlines()[-args.lines :]:
            sys.stdout.write(ln)
        sys.stdout.flush()
        if not args.follow:
            return 0
        import time

        try:  # until the launch ends (or Ctrl-C)
            while rec.get("pid") and alive(rec["pid"]):
                ln = f.readline()
                if ln:
                    sys.stdout.write(ln)
                    sys.stdout.flush()
                else:
                    time.sleep(0.2)
            sys.stdout.write(f.read())
        except KeyboardInterrupt:
            pass
    return 0


def cmd_stop(args) -> int:
    from ..launch.background import find, launches, stop

    recs = launches() if args.all else [find(args.run)]
    rc = 0
    for rec in recs:
        if rec.get("pid") is None:
            print(f"nothing to stop: no live launch uses the run folder {rec['run']}")
            continue
        ok = stop(rec, args.timeout)
        print(f"{'stopped' if ok else 'STILL RUNNING'}: pid {rec.get('pid')}, run {rec['run']}")
        rc |= 0 if ok else 1
    if not recs:
        print("no background launch is running")
    return rc


def register(sub) -> None:
    from ..runtime import add_zenoh_args

    la = sub.add_parser(
        "launch",
        help="run the services of a launch file",
        description="Starts each [[process]] of the launch file as a child "
        "process, restarts crashed ones by their policy, stops all "
        "on Ctrl-C/SIGTERM, and ends at the controller's terminal phase "
        "(docs/launch.md).",
    )
    la.add_argument("file", help="launch file, e.g. deploy/sim.toml")
    la.add_argument("--out", default=None, metavar="DIR", help="run folder (logs, metrics)")
    la.add_argument(
        "--record",
        default=None,
        metavar="FILE.mcap",
        help="record every message of the run to MCAP",
    )
    la.add_argument(
        "--record-images",
        choices=IMAGE_FORMATS,
        default=None,
        help="how the recording keeps camera images: raw (default, lossless), png, jpeg, or "
        "h264 (a video stream: under 1 GB an hour at 30 Hz, docs/recording.md)",
    )
    la.add_argument(
        "--robot", default=None, metavar="NAME", help="the robot's name instead of the file's"
    )
    la.add_argument(
        "--connect",
        default=None,
        metavar="ENDPOINT",
        help="join this router instead of starting the file's own (one router, many robots)",
    )
    la.add_argument("--quiet", action="store_true")
    la.add_argument(
        "--detach",
        action="store_true",
        help="run in the background (console to DIR/launch.log); see logs, stop",
    )
    la.set_defaults(func=cmd_launch)

    lg = sub.add_parser("logs", help="the log of a background launch or of one of its nodes")
    lg.add_argument(
        "name", nargs="?", default=None, help="process name (default: the launcher's own console)"
    )
    lg.add_argument(
        "--run",
        default=None,
        metavar="DIR",
        help="the launch's run folder (default: the newest background launch)",
    )
    lg.add_argument("-n", "--lines", type=int, default=40)
    lg.add_argument("-f", "--follow", action="store_true", help="until the launch ends")
    lg.set_defaults(func=cmd_logs)

    sp = sub.add_parser("stop", help="stop a background launch (all its processes)")
    sp.add_argument(
        "--run",
        default=None,
        metavar="DIR",
        help="the launch's run folder (default: the newest background launch)",
    )
    sp.add_argument("--all", action="store_true", help="every background launch")
    sp.add_argument("--timeout", type=float, default=30.0)
    sp.set_defaults(func=cmd_stop)

    stt = sub.add_parser("status", help="list the services alive and their counters")
    add_zenoh_args(stt)
    stt.add_argument("--json", action="store_true")
    stt.add_argument("--timeout", type=float, default=2.0)
    stt.add_argument(
        "--all-robots",
        action="store_true",
        help="every robot on the network, one row each: phase, distance, rates, nodes",
    )
    stt.set_defaults(func=cmd_status)

    te = sub.add_parser("teach", help="make the next camera image the desired image")
    add_zenoh_args(te)
    te.add_argument("--save", metavar="FILE", help="also write the taught image to FILE (.png)")
    te.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the tracker's new desired image",
    )
    te.set_defaults(func=cmd_teach)

    es = sub.add_parser("estop", help="engage or release the base's latched e-stop")
    add_zenoh_args(es)
    es.add_argument("action", choices=("engage", "release"))
    es.add_argument("--reason", default="")
    es.add_argument(
        "--timeout",
        type=float,
        default=2.0,
        help="seconds to wait for the base's odometry to confirm",
    )
    es.set_defaults(func=cmd_estop)
