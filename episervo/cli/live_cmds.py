"""Commands that look at the live wire: topics, echo, hz."""

from __future__ import annotations

import json
import sys

from ..argtypes import nonneg_arg, positive_arg

#: echo and hz: how long to wait for a first message before giving up (--timeout)
WAIT_FIRST_S = 10.0


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GB"


def cmd_topics(args) -> int:
    from episervo.runtime import zenoh_options
    from episervo_services.live import topics

    opt = zenoh_options(args)
    robot = "*" if args.all_robots else opt.robot
    found = topics(opt, args.duration, robot)
    if args.json:
        print(json.dumps(found, indent=2))
        return 0 if found else 1
    if not found:
        print(
            f"nothing published under episervo/{robot}/ within {args.duration:g} s "
            f"(connect: {', '.join(opt.connect) or opt.config})"
        )
        return 1
    w = max(len(k) for k in found)
    print(f"{'key':<{w}}  {'type':<28} {'rate':>10} {'bandwidth':>12} {'messages':>9}")
    for k, st in found.items():
        rate = f"{st['rate_hz']:.1f} Hz" if st["rate_hz"] else "-"
        print(
            f"{k:<{w}}  {st['schema']:<28} {rate:>10} {_size(st['bytes_per_s']) + '/s':>12} "
            f"{st['count']:>9}"
        )
    print(
        f"(over {args.duration:g} s; keys served only by query, e.g. tracker/desired, "
        "show when they are published)"
    )
    return 0


def cmd_echo(args) -> int:
    from episervo.messages import Message
    from episervo.runtime import zenoh_options
    from episervo_services.live import echo, readable

    def show(key: str, m) -> None:
        if isinstance(m, Message):
            d = readable(m)
            if args.json:
                print(json.dumps({"key": key, **d}, default=str), flush=True)
                return
            print(f"--- {key}  {d.pop('schema')}")
            for k, v in d.items():
                print(f"{k}: {v}")
        else:
            print(f"--- {key}  {m}")
        sys.stdout.flush()

    count = 1 if args.once else args.count
    opt = zenoh_options(args)
    n = echo(opt, args.key, count=count, on_message=show, first_within=args.timeout or None)
    if n == 0:
        return _nothing_on("echo", opt, args.key, args.timeout)
    return 0


def _nothing_on(command: str, opt, key: str, waited_s: float) -> int:
    """No message came on ``key``: say so in one line with the live keys close to it."""
    from episervo_services.live import full_key, missing_key_hint

    print(
        f"episervo {command}: no message on {full_key(opt.robot, key)} within {waited_s:g} s; "
        f"{missing_key_hint(opt, key)}",
        file=sys.stderr,
    )
    return 1


def cmd_hz(args) -> int:
    from episervo.runtime import zenoh_options
    from episervo_services.live import full_key, hz

    opt = zenoh_options(args)
    key = full_key(opt.robot, args.key)

    def show(st: dict) -> None:
        if st["rate_hz"] is None:
            print(f"{key}: no messages yet ({st['count']} received)", flush=True)
            return
        iv = st["interval_ms"]
        print(
            f"{key}: {st['rate_hz']:.2f} Hz  interval mean {iv['mean']:.1f} ms, min "
            f"{iv['min']:.1f}, max {iv['max']:.1f}, std {iv['std']:.1f}  "
            f"(last {st['window']} of {st['count']})",
            flush=True,
        )

    st = hz(
        opt,
        args.key,
        window=args.window,
        duration_s=args.duration,
        on_stats=show,
        first_within=args.timeout or None,
    )
    if not st["count"]:
        return _nothing_on("hz", opt, args.key, min(t for t in (args.timeout, args.duration) if t))
    return 0


def _add_wait_first(p) -> None:
    """echo's and hz's --timeout: how long to wait for the first message."""
    p.add_argument(
        "--timeout",
        type=nonneg_arg,
        default=WAIT_FIRST_S,
        metavar="S",
        help=f"give up when no message came within S seconds, naming the live keys close to "
        f"KEY (default {WAIT_FIRST_S:g}; 0: wait for ever)",
    )


def register(sub) -> None:
    from ..runtime import add_zenoh_args

    tp = sub.add_parser(
        "topics",
        help="the live keys of a robot: type, rate, bandwidth",
        description=(
            "Listens to episervo/<robot>/** for --duration seconds and lists every key "
            "that published, with its message type, rate and bandwidth."
        ),
    )
    add_zenoh_args(tp)
    tp.add_argument("--duration", type=positive_arg, default=2.0, metavar="S")
    tp.add_argument("--all-robots", action="store_true", help="every robot on the network")
    tp.add_argument("--json", action="store_true")
    tp.set_defaults(func=cmd_topics)

    ec = sub.add_parser(
        "echo",
        help="print the messages on a key, decoded",
        description=(
            "KEY is relative to the robot (base/odom) or a full key (episervo/r2/base/odom). "
            "Images and arrays are shown by their size and first values."
        ),
    )
    add_zenoh_args(ec)
    ec.add_argument("key", metavar="KEY")
    ec.add_argument("--once", action="store_true", help="the first message, then exit")
    ec.add_argument("--count", type=int, default=None, metavar="N", help="N messages, then exit")
    _add_wait_first(ec)
    ec.add_argument("--json", action="store_true", help="one JSON object per message")
    ec.set_defaults(func=cmd_echo)

    sub.add_parser(
        "view",
        help="serve the robot live to Foxglove (ws://127.0.0.1:8765); "
        "'episervo view --help' for its options",
    )

    h = sub.add_parser("hz", help="the rate of a key, printed every second")
    add_zenoh_args(h)
    h.add_argument("key", metavar="KEY")
    h.add_argument("--window", type=int, default=300, help="messages the rate is taken over")
    h.add_argument("--duration", type=positive_arg, default=None, metavar="S")
    _add_wait_first(h)
    h.set_defaults(func=cmd_hz)
