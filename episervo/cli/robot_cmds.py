"""Commands for a running robot: status, teach, estop, teleop (launch, ps, logs, stop:
run_cmds)."""

from __future__ import annotations

import json
import sys
import threading

from ..argtypes import positive_arg
from ..errors import EpiservoError


def fleet_rows(fleet: dict[str, dict[str, dict]]) -> list[dict]:
    """One row per robot of :func:`episervo_services.tools.fleet_status`: phase, distance,
    rates, and which nodes are alive and which are silent (alive, no status reply)."""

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
    from episervo_services.tools import fleet_status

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
    from episervo_services.tools import status

    if args.all_robots:
        return _fleet(args)
    opt = zenoh_options(args)
    st = status(opt, timeout=args.timeout)
    if args.json:
        print(json.dumps(st, indent=2))
        return 0 if st else 1
    if not st:
        print(
            f"no episervo services alive under episervo/{opt.robot} "
            f"(connect: {', '.join(opt.connect) or opt.config})"
        )
        return 1
    print_status_table(st)
    return 0


def _state_of(d: dict) -> str:
    """The one word that says how a node is: the controller's phase, the camera's state,
    the base's e-stop."""
    if "phase" in d:
        return str(d["phase"])
    if "estop" in d:
        return "E-STOP" if d["estop"] else "driving"
    if "state" in d:
        return str(d["state"])
    if "has_desired" in d:
        return "tracking" if d["has_desired"] else "no goal"
    return "alive"


def _detail_of(d: dict) -> str:
    if d.get("reason"):
        return str(d["reason"])
    if d.get("estop_reason"):
        return str(d["estop_reason"])
    if isinstance(d.get("pose"), list):
        x, y, th = d["pose"]
        return f"pose {x:.3f} m, {y:.3f} m, {th:.3f} rad"
    return ""


def print_status_table(st: dict[str, dict]) -> None:
    """One row per node: pid, rate, step time, state, malformed messages, detail (the
    controller's reason, the base's pose); ``--json`` has every field."""
    print(
        f"{'node':<11} {'pid':>7} {'rate':>9} {'step p50':>9} {'state':<10} {'malformed':>9}  "
        "detail"
    )
    for name, d in sorted(st.items()):
        bad = sum(v for k, v in d.get("counters", {}).items() if k.startswith("malformed"))
        rate = d.get("frames_per_s")
        step = d.get("step_ms_p50")
        print(
            f"{name:<11} {d.get('pid', '-'):>7} "
            f"{(f'{rate:.1f} Hz' if isinstance(rate, (int, float)) else '-'):>9} "
            f"{(f'{step:.1f} ms' if isinstance(step, (int, float)) else '-'):>9} "
            f"{_state_of(d):<10} {bad:>9}  {_detail_of(d)}"
        )


def cmd_teach(args) -> int:
    from episervo.runtime import zenoh_options
    from episervo_services.tools import teach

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
    from episervo_services.tools import estop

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


def cmd_teleop(args) -> int:
    import signal

    from episervo.runtime import zenoh_options
    from episervo.teleop import HeldKeys
    from episervo_services.teleop import teleop

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGHUP):  # a closed terminal too: stop the robot
        signal.signal(sig, lambda *_: stop.set())
    keys = HeldKeys(speed_mps=args.speed, turn_radps=args.turn)
    return teleop(zenoh_options(args), keys, rate_hz=args.rate, stop=stop)


def register(sub) -> None:
    from ..runtime import add_zenoh_args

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
    add_zenoh_args(te, identity="operator")
    te.add_argument("--save", metavar="FILE", help="also write the taught image to FILE (.png)")
    te.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the tracker's new desired image",
    )
    te.set_defaults(func=cmd_teach)

    es = sub.add_parser("estop", help="engage or release the base's latched e-stop")
    add_zenoh_args(es, identity="operator")
    es.add_argument("action", choices=("engage", "release"))
    es.add_argument("--reason", default="")
    es.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="seconds to wait for the base's odometry to confirm (default 5)",
    )
    es.set_defaults(func=cmd_estop)

    tp = sub.add_parser(
        "teleop",
        help="drive the base by hand from the keyboard (first while its commands flow)",
        description="w/s forward/back, a/d left/right, q/e turn, space stops, +/- speed, x or "
        "Esc ends. The robot stops when a key is released or the terminal loses focus.",
    )
    add_zenoh_args(tp, identity="teleop")
    tp.add_argument("--speed", type=positive_arg, default=0.3, help="m/s of a key")
    tp.add_argument("--turn", type=positive_arg, default=0.6, help="rad/s of a key")
    tp.add_argument("--rate", type=positive_arg, default=20.0, help="Hz while a key is held")
    tp.set_defaults(func=cmd_teleop)
