"""Commands for runs: launch, ps, logs, stop, router."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ..recording import IMAGE_FORMATS

#: ``ps`` shows this many runs unless ``-a``
PS_RECENT = 10


def cmd_launch(args) -> int:
    import threading

    from ..launch import launch
    from ..runtime import install_signal_handlers

    if args.detach:
        from ..launch.background import detach, wait_started
        from ..launch.spec import load_launch

        load_launch(args.file)  # a bad file is said here, before any run folder is made

        extra = [*(["--robot", args.robot] if args.robot else [])]
        extra += ["--connect", args.connect] if args.connect else []
        extra += ["--record-images", args.record_images] if args.record_images else []
        extra += ["--keep-alive"] if args.keep_alive else []
        extra += ["--insecure"] if args.insecure else []
        extra += [f"--set={v}" for v in args.set or ()]
        proc, run = detach(args.file, args.out, args.record, extra)
        rec = wait_started(proc, run)
        if rec is None:
            code = proc.poll()
            print(
                f"the launch did not start (exit {code}); its console: {run / 'launch.log'}"
                if code is not None
                else f"launched (pid {proc.pid}), still starting; run folder {run}",
                file=sys.stderr,
            )
            if code is not None:
                tail = (run / "launch.log").read_text(errors="replace").splitlines()[-5:]
                for ln in tail:
                    print(f"  {ln}", file=sys.stderr)
            return code if code else 0
        how = "secure" if rec.get("clients") else "plain (--insecure)"
        print(
            f"launched robot {rec['robot']!r} on {rec['connect']}, {how} (pid {proc.pid})\n"
            f"  run folder  {rec['run']}\n"
            "  look:  episervo status | topics | view        follow:  episervo logs -f\n"
            "  stop:  episervo stop                           list:    episervo ps"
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
        keep_alive=args.keep_alive,
        insecure=args.insecure,
        detached=args.detached_child,
        sets=tuple(args.set or ()),
    )


def _ago(t: float | None) -> str:
    if not t:
        return "-"
    return time.strftime("%m-%d %H:%M:%S", time.localtime(t))


def cmd_ps(args) -> int:
    from ..launch.background import list_dir
    from ..runtime.runs import records

    recs = records()
    shown = (
        recs
        if args.all
        else [r for r in recs if r["state"] == "running"]
        + [r for r in recs if r["state"] != "running"][
            : max(0, PS_RECENT - sum(r["state"] == "running" for r in recs))
        ]
    )
    if args.json:
        print(json.dumps(shown, indent=2))
        return 0
    if not shown:
        print("no runs in this checkout yet (episervo launch deploy/sim.toml --detach)")
        return 0
    cols = ("robot", "launch", "endpoint", "started", "state", "verdict", "run folder")
    rows = [
        (
            str(r.get("robot") or "-"),
            Path(r.get("file") or "-").name,
            str(r.get("connect") or "-"),
            _ago(r.get("started")),
            str(r["state"])
            + (" (kept alive)" if r.get("keep_alive") and r["state"] == "running" else ""),
            str(r.get("verdict") or "-"),
            _short(r["run"]),
        )
        for r in shown
    ]
    w = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w[i]) for i, c in enumerate(cols)).rstrip())
    for row in rows:
        print("  ".join(v.ljust(w[i]) for i, v in enumerate(row)).rstrip())
    hidden = len(recs) - len(shown)
    if hidden > 0:
        print(f"({hidden} older runs: episervo ps -a; the list is kept in {list_dir()})")
    return 0


def _short(run: str) -> str:
    p = Path(run)
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return str(p)


def cmd_logs(args) -> int:
    from ..launch.background import find, log_path
    from ..runtime.runs import alive

    rec = find(args.run)
    path = log_path(rec, args.name)
    with open(path, errors="replace") as f:
        for ln in f.readlines()[-args.lines :]:
            sys.stdout.write(ln)
        sys.stdout.flush()
        if not args.follow:
            return 0
        try:  # until the launch ends (or Ctrl-C)
            while rec.get("pid") and rec["state"] == "running" and alive(rec["pid"]):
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
    from ..launch.background import find, stop
    from ..runtime.runs import live_records

    recs = live_records() if args.all else [find(args.run, live_only=args.run is None)]
    rc = 0
    for rec in recs:
        if rec["state"] != "running":
            print(
                f"nothing to stop: the run {rec['id']} has {rec['state']}"
                + (f" (verdict {rec['verdict']})" if rec.get("verdict") else "")
            )
            continue
        ok = stop(rec, args.timeout)
        print(
            f"{'stopped' if ok else 'STILL RUNNING'}: {rec['robot']} (pid {rec['pid']}), "
            f"run {_short(rec['run'])}"
        )
        rc |= 0 if ok else 1
    if not recs:
        print("no launch is running in this checkout (episervo ps lists the runs)")
    return rc


ROUTER_TOML = """# A plain loopback router on a free port (episervo router), for replays and tools.
[launch]
robot = "{robot}"
max_wall_s = 31536000

[[process]]
name = "router"
role = "router"
module = "episervo_services.router"
args = ["--listen", "{{connect}}"]
restart = "always"
"""


def cmd_router(args) -> int:
    """A router alone, as a launch of its own (listed by ps, found by the tools, stopped by
    stop). Plain: a replay republishes the keys of every role, which a deployment's access
    control would refuse, and no robot joins it."""
    from ..launch.launcher import default_run_dir
    from ..runtime.keys import check_robot_name

    robot = args.robot or "sim"
    check_robot_name(robot)
    run = Path(args.out) if args.out else default_run_dir("router")
    run.mkdir(parents=True, exist_ok=True)
    (run / "router.toml").write_text(ROUTER_TOML.format(robot=robot))
    args.file, args.insecure, args.keep_alive = str(run / "router.toml"), True, False
    args.out, args.record, args.record_images, args.connect = str(run), None, None, None
    args.set = []
    return cmd_launch(args)


def register(sub) -> None:
    _add_launch(sub)
    _add_ps(sub)
    _add_logs(sub)
    _add_stop(sub)
    _add_router(sub)


def _add_launch(sub) -> None:
    la = sub.add_parser(
        "launch",
        help="run the services of a launch file",
        description="Starts each [[process]] of the launch file as a child "
        "process, restarts crashed ones by their policy, stops all "
        "on Ctrl-C/SIGTERM, and ends at the controller's terminal phase "
        "(docs/launch.md). Secure by default: a CA and certificates made for the run.",
    )
    la.add_argument("file", help="launch file, e.g. deploy/sim.toml")
    la.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="run folder (logs, metrics; default runs/<time>-<launch file>/)",
    )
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
        help="run in the background (console to DIR/launch.log); prints the endpoint and "
        "robot; see ps, logs, stop",
    )
    la.add_argument(
        "--keep-alive",
        action="store_true",
        help="after the verdict, keep every node serving (teach, estop, view) until "
        "`episervo stop` or Ctrl-C",
    )
    la.add_argument(
        "--insecure",
        action="store_true",
        help="the plain loopback setup (no TLS, no access control: any local user can move "
        "the robot) instead of a deployment made for this run",
    )
    la.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="NAME.KEY=VALUE",
        help="a parameter of process NAME, over the file's [process.params] (repeatable; "
        "e.g. controller.alpha=2, tracker.max_pairs=300; docs/parameters.md)",
    )
    la.add_argument("--detached-child", action="store_true", help=argparse.SUPPRESS)
    la.set_defaults(func=cmd_launch)


def _add_ps(sub) -> None:
    ps = sub.add_parser("ps", help="the running and recent runs of this checkout")
    ps.add_argument("-a", "--all", action="store_true", help="every run the list keeps")
    ps.add_argument("--json", action="store_true")
    ps.set_defaults(func=cmd_ps)


def _add_logs(sub) -> None:
    lg = sub.add_parser("logs", help="the log of a run or of one of its nodes")
    lg.add_argument(
        "name", nargs="?", default=None, help="process name (default: the launcher's own console)"
    )
    lg.add_argument(
        "--run",
        default=None,
        metavar="RUN",
        help="the run: its id or folder (as `episervo ps` shows), or its robot "
        "(default: the newest run, running or ended)",
    )
    lg.add_argument("-n", "--lines", type=int, default=40)
    lg.add_argument("-f", "--follow", action="store_true", help="until the launch ends")
    lg.set_defaults(func=cmd_logs)


def _add_stop(sub) -> None:
    sp = sub.add_parser("stop", help="stop a launch (all its processes)")
    sp.add_argument(
        "--run",
        default=None,
        metavar="RUN",
        help="the run: its id or folder, or its robot (default: the newest running launch "
        "of this checkout)",
    )
    sp.add_argument("--all", action="store_true", help="every running launch of this checkout")
    sp.add_argument("--timeout", type=float, default=30.0)
    sp.set_defaults(func=cmd_stop)


def _add_router(sub) -> None:
    ro = sub.add_parser(
        "router",
        help="a loopback router on a free port, for replays and tools (found by them)",
    )
    ro.add_argument("--robot", default=None, metavar="NAME", help="namespace tools use on it")
    ro.add_argument("--out", default=None, metavar="DIR", help="its run folder")
    ro.add_argument("--detach", action="store_true", help="run in the background")
    ro.add_argument("--quiet", action="store_true")
    ro.set_defaults(func=cmd_router, detached_child=False)
