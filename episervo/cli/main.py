"""``episervo`` console script: one entry point, one subcommand per job.

Argument parsing lives here only; every subcommand calls a typed function.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..errors import ConfigError, EpiservoError


def _pose_arg(text: str) -> tuple[float, float, float]:
    """x,y,theta with theta in radians, or with a 'deg' suffix in degrees."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,theta, got {text!r}")
    try:
        x, y = float(parts[0]), float(parts[1])
        th = parts[2].strip()
        theta = math.radians(float(th[:-3])) if th.endswith("deg") else float(th)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers in x,y,theta, got {text!r}") from None
    if not all(map(math.isfinite, (x, y, theta))):
        raise argparse.ArgumentTypeError(f"pose must be finite, got {text!r}")
    return (x, y, theta)


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")


def _nonneg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def _positive(text: str) -> float:
    v = _nonneg(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def _fraction(text: str) -> float:
    v = _nonneg(text)
    if v >= 1:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text!r}")
    return v


def _frames(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of frames, got {text!r}"
        ) from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a number of frames >= 0, got {text!r}")
    return v


def _tolerance(text: str) -> tuple[float, float]:
    v = _floats(text)
    if len(v) != 2 or not all(math.isfinite(x) and x > 0 for x in v):
        raise argparse.ArgumentTypeError(f"expected M,DEG (two numbers > 0), got {text!r}")
    return (v[0], v[1])


def _add_sim_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="paper",
        help="built-in scenario name (see sim/scenarios/) or a .toml path (default: paper)",
    )
    p.add_argument("--seed", type=int, default=None, help="noise / calibration-error seed")
    p.add_argument(
        "--noise-px",
        type=_nonneg,
        default=None,
        help="Gaussian pixel noise, standard deviation in pixels",
    )
    p.add_argument(
        "--calib-error",
        type=_nonneg,
        default=None,
        metavar="PCT",
        help="calibration error handed to the controller, percent",
    )
    p.add_argument(
        "--controller",
        choices=("default", "paper"),
        default=None,
        help="default: with initial alignment and the robust laws; paper: the paper's laws exactly",
    )
    p.add_argument("--max-time", type=float, default=None, help="simulated seconds allowed")
    p.add_argument(
        "--features",
        choices=("ideal", "rendered"),
        default=None,
        help="ideal: projected scene points; rendered: rendered images through the OpenCV tracker",
    )
    p.add_argument(
        "--frame-rate",
        type=_positive,
        default=None,
        metavar="HZ",
        help="camera frame rate (default: the scenario's, 30)",
    )
    p.add_argument(
        "--dt-jitter",
        type=_fraction,
        default=None,
        metavar="FRAC",
        help="jitter every frame interval by up to +/- this fraction (e.g. 0.5)",
    )
    p.add_argument(
        "--drop",
        type=_fraction,
        default=None,
        metavar="FRAC",
        help="lose this fraction of frames at random (e.g. 0.2)",
    )
    p.add_argument(
        "--delay",
        type=_frames,
        default=None,
        metavar="FRAMES",
        help="apply every command this many frames late (actuation delay)",
    )
    p.add_argument(
        "--tolerance",
        type=_tolerance,
        default=None,
        metavar="M,DEG",
        help="ground-truth tolerance of 'converged' (default 0.02,0.2)",
    )


def _scenario_from_args(args):
    from sim.scenario import load_scenario

    sc = load_scenario(args.scenario)
    kw = {}
    for a, k in (
        ("seed", "seed"),
        ("noise_px", "noise_px"),
        ("calib_error", "calib_error_pct"),
        ("controller", "controller"),
        ("max_time", "max_time_s"),
        ("features", "features"),
        ("frame_rate", "rate_hz"),
        ("dt_jitter", "dt_jitter"),
        ("drop", "drop"),
        ("delay", "delay_frames"),
    ):
        v = getattr(args, a, None)
        if v is not None:
            kw[k] = v
    tol = getattr(args, "tolerance", None)
    if tol is not None:
        kw["tol_position_m"], kw["tol_heading_deg"] = tol
    return sc.with_run(**kw) if kw else sc


def cmd_simulate(args) -> int:
    from dataclasses import replace

    from sim.outputs import write_run
    from sim.runner import run_scenario

    sc = _scenario_from_args(args)
    if args.start is not None:
        sc = replace(sc, start=args.start)
    prog = None if args.quiet else (lambda s: print("\r" + s, end="", file=sys.stderr, flush=True))
    res = run_scenario(sc, progress=prog)
    if prog:
        print(file=sys.stderr)
    out = Path(args.out)
    paths = write_run(res, out, figures=not args.no_figures)
    m = res.metrics
    print(
        f"{sc.name} [{m['controller']}]: verdict {m['verdict']} ({m['reason']}) after "
        f"{m['sim_time_s']:.2f} s simulated, {m['steps']} steps, {m['wall_time_s']:.2f} s wall"
    )
    tol = m["tolerance"]
    print(
        f"  ground truth: position error {m['position_error_m']:.5f} m, heading error "
        f"{m['heading_error_deg']:+.5f} deg: "
        f"{'converged' if m['converged'] else 'NOT converged'} (tolerance "
        f"{tol['position_m']:g} m, {tol['heading_deg']:g} deg)"
        + ("; FALSE DONE" if m["false_done"] else "")
    )
    print("  phases " + ", ".join(f"{k} {v:.2f} s" for k, v in m["phases"].items()))
    print(f"  wrote {len(paths)} files to {out}/")
    return 0 if m["converged"] else 1


def cmd_sweep(args) -> int:
    from sim.sweep import SweepSpec, format_table, run_sweep

    sc = _scenario_from_args(args)
    spec = SweepSpec(
        starts=args.starts,
        half_extent=args.half_extent,
        seed=args.sweep_seed,
        noise_levels=args.noise_levels,
        calib_errors=args.calib_errors,
        tol_position_m=args.tol_position,
        tol_heading_deg=args.tol_heading,
    )
    return _study(
        args,
        lambda prog: run_sweep(sc, spec, workers=args.workers, progress=prog),
        format_table,
        "sweep",
        lambda res: 0,
    )


def _study(args, run, fmt, name: str, status) -> int:
    """Run a study with a progress line, print its table, write DIR/<name>.json and .txt."""

    def prog(k, n):
        if not args.quiet:
            print(f"\rrun {k}/{n}", end="", file=sys.stderr, flush=True)

    res = run(prog)
    if not args.quiet:
        print(file=sys.stderr)
    print(fmt(res))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
        (out / f"{name}.txt").write_text(fmt(res) + "\n")
        print(f"wrote {out}/{name}.json")
    return status(res)


def cmd_matrix(args) -> int:
    from sim.studies import MatrixSpec, condition_matrix, format_matrix

    sc = _scenario_from_args(args)
    spec = MatrixSpec(
        rates_hz=args.rates,
        delays=tuple(int(d) for d in args.delays),
        drops=args.drops,
        dt_jitter=args.jitter,
        starts=args.starts,
        tol_position_m=args.tol_position,
        tol_heading_deg=args.tol_heading,
    )

    return _study(
        args,
        lambda prog: condition_matrix(sc, spec, workers=args.workers, progress=prog),
        format_matrix,
        "matrix",
        lambda res: 0 if res["passed"] else 1,
    )


def cmd_render(args) -> int:
    import cv2
    import numpy as np

    from sim.virtual_camera import VirtualCamera

    sc = _scenario_from_args(args)
    vcam = VirtualCamera(sc, colour=args.colour)
    rend = vcam.renderer
    img = vcam.image(args.pose)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), img):
        raise EpiservoError(f"could not write image {out} (unknown extension?)")
    print(f"wrote {out} ({img.shape[1]}x{img.shape[0]}, {'bgr8' if args.colour else 'mono8'})")
    if args.ground_truth:
        np.save(args.ground_truth, rend.ground_truth(args.pose).astype(np.float32))
        print(f"wrote {args.ground_truth} (H, W, 3) world points in metres, NaN off-mirror")
    return 0


def cmd_track_eval(args) -> int:
    from sim.track_eval import evaluate

    sc = _scenario_from_args(args)

    def prog(k, n):
        if not args.quiet:
            print(f"\rpose {k}/{n}", end="", file=sys.stderr, flush=True)

    r = evaluate(
        sc, poses=args.poses, seed=args.sweep_seed, half_extent=args.half_extent, progress=prog
    )
    if not args.quiet:
        print(file=sys.stderr)
    st, rnd = r["start"], r["random"]
    print(f"desired image: {r['desired_features']} SIFT features")
    print(
        f"scenario start {tuple(round(v, 3) for v in st['pose'])}: {st['n_pairs']} verified "
        f"pairs, {100 * st['within_2px']:.1f} % within 2 px, median {st['median_px']:.2f} px"
        f" -> {'OK' if st['ok'] else 'FAIL'}"
    )
    print(
        f"{rnd['poses']} random starts: success {100 * rnd['success_rate']:.1f} % "
        f"({rnd['criteria']}), median pairs {rnd['pairs_median']:.0f}, median precision "
        f"{100 * rnd['precision_median']:.1f} %, median error {rnd['median_error_px']:.2f} px"
    )
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "track_eval.json").write_text(json.dumps(r, indent=2, default=float) + "\n")
        print(f"wrote {out}/track_eval.json")
    return 0


def cmd_status(args) -> int:
    from episervo.runtime import zenoh_options
    from services.tools import status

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
            f"{args.action} within {args.timeout:g} s (is the base running?)",
            file=sys.stderr,
        )
        return 1
    print(
        f"e-stop {'engaged' if engage else 'released'}: the base reports estop="
        f"{str(odom.estop).lower()} ({dt:.2f} s)"
    )
    return 0


def cmd_schemas(args) -> int:
    from ..messages import ALL_MESSAGES, markdown_reference

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for cls in ALL_MESSAGES:
        (out / f"{cls.SCHEMA}.json").write_text(json.dumps(cls.json_schema(), indent=2) + "\n")
    print(f"wrote {len(ALL_MESSAGES)} JSON Schemas to {out}/")
    if args.doc:
        doc = Path(args.doc)
        text = doc.read_text()
        try:
            a = text.index(DOC_BEGIN) + len(DOC_BEGIN)
            b = text.index(DOC_END)
        except ValueError:
            raise ConfigError(
                f"{doc}: no payload reference markers ({DOC_BEGIN.strip()!r} "
                f"... {DOC_END.strip()!r})"
            ) from None
        doc.write_text(text[:a] + "\n" + markdown_reference() + "\n" + text[b:])
        print(f"updated the payload reference in {doc}")
    return 0


DOC_BEGIN = (
    "<!-- payload reference: generated from episervo/messages.py by `episervo schemas`; "
    "do not edit -->\n"
)
DOC_END = "<!-- end of payload reference -->\n"


def cmd_info(args) -> int:
    from ..recording import recording_info

    info = recording_info(args.file)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(
        f"{info['path']}: {info['size_bytes'] / 1e6:.2f} MB, {info['messages']} messages, "
        f"{info['duration_s']:.2f} s"
        + ("" if info["complete"] else f"  [INCOMPLETE: {info['truncated']}]")
    )
    for key, c in sorted(info["channels"].items()):
        print(
            f"  {key:<40} {c['schema'] or '(no schema)':<26} {c['count']:>7}  "
            f"{c['rate_hz']:7.2f} Hz"
        )
    if info["unknown_schemas"]:
        print(
            f"  unknown schemas (stored, not decodable by this build): "
            f"{', '.join(info['unknown_schemas'])}"
        )
    return 0


def cmd_replay(args) -> int:
    import threading

    from services.replay import replay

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

    res = replay(
        args.file,
        zenoh_options(args),
        rate=args.rate,
        loop=args.loop,
        keys=tuple(args.keys or ()),
        start_offset_s=args.start_offset,
        remap=tuple(remap),
        stop=stop,
        progress=prog,
    )
    if not args.quiet:
        print(file=sys.stderr)
    note = "" if res["complete_file"] else f" (file incomplete: {res['truncated']})"
    print(f"replayed {res['messages']} messages on {len(res['counts'])} keys{note}")
    return 0


def cmd_report(args) -> int:
    from ..report import report

    s = report(args.file, args.out, goal=args.goal)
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
    from ..foxglove import export_foxglove

    r = export_foxglove(args.file, args.output)
    print(
        f"wrote {args.output}: {r['messages']} JSON messages on {len(r['channels'])} "
        f"channels"
        + (f", {r['skipped']} skipped (unknown schema or undecodable)" if r["skipped"] else "")
    )
    return 0


def cmd_rerun(args) -> int:
    from ..rerun import rerun

    r = rerun(args.file, controller=args.controller, dt=args.dt, out=args.out)
    same = r["identical"] == r["compared"]
    print(
        f"re-ran {r['frames']} recorded frames ({args.controller} controller): "
        f"{r['identical']}/{r['compared']} commands identical, max difference "
        f"{r['max_abs_diff']:.3g}; final phase {r['final_phase']}"
        + (f"; wrote {args.out}/" if args.out else "")
    )
    return 0 if same or args.controller != "default" else 1


def cmd_launch(args) -> int:
    import threading

    from ..launch import launch
    from ..runtime import install_signal_handlers

    stop = threading.Event()
    install_signal_handlers(stop)  # Ctrl-C / SIGTERM: stop every child cleanly
    return launch(args.file, out=args.out, quiet=args.quiet, stop=stop, record=args.record)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="episervo",
        description="Epipolar visual servoing with "
        "panoramic cameras: simulation, services and tools.",
    )
    from .. import __version__

    p.add_argument("--version", action="version", version=f"episervo {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    s = sub.add_parser(
        "simulate",
        help="run one closed-loop simulation (ideal features)",
        description="Closed loop in one process: ideal virtual camera -> "
        "controller -> holonomic kinematics. Writes DIR/metrics.json, "
        "DIR/timeseries.csv and PNG figures. Prints the controller's "
        "verdict (DONE, STALLED, FAILED) and, apart from it, the "
        "ground truth. Exit status 1 when the run does not converge "
        "(ground truth outside --tolerance).",
    )
    _add_sim_args(s)
    s.add_argument(
        "--start",
        type=_pose_arg,
        default=None,
        metavar="X,Y,THETA",
        help="start pose override: metres and radians, or e.g. 10,7,45deg "
        "(write --start=-3,2,0 for a negative x)",
    )
    s.add_argument("--out", required=True, metavar="DIR", help="output folder")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.set_defaults(func=cmd_simulate)

    w = sub.add_parser(
        "sweep",
        help="many random starts: convergence rate and errors",
        description="Runs random starts (uniform in a square around the goal, "
        "any heading) at each noise level and calibration error; "
        "prints a table and writes DIR/sweep.json.",
    )
    _add_sim_args(w)
    w.add_argument("--starts", type=int, default=200)
    w.add_argument("--half-extent", type=float, default=10.0, help="metres (default 10)")
    w.add_argument("--sweep-seed", type=int, default=1, help="seed of the start layout")
    w.add_argument("--noise-levels", type=_floats, default=(0.0,), metavar="PX,...")
    w.add_argument("--calib-errors", type=_floats, default=(0.0,), metavar="PCT,...")
    w.add_argument(
        "--tol-position",
        type=float,
        default=0.01,
        help="'ok' when within this, metres (default 0.01)",
    )
    w.add_argument("--tol-heading", type=float, default=0.1, help="and this, degrees (default 0.1)")
    w.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    w.add_argument("--out", default=None, metavar="DIR")
    w.add_argument("--quiet", action="store_true")
    w.set_defaults(func=cmd_sweep)
    mx = sub.add_parser(
        "matrix",
        help="the frame-rate x delay x drop study of the loop",
        description="Runs the scenario under every combination of frame rate, "
        "actuation delay and frame drops (with dt jitter); prints "
        "a table and writes DIR/matrix.json. Exit status 1 if a "
        "cell fails.",
    )
    _add_sim_args(mx)
    mx.add_argument("--rates", type=_floats, default=(5.0, 10.0, 30.0, 60.0), metavar="HZ,...")
    mx.add_argument("--delays", type=_floats, default=(0, 2, 5), metavar="FRAMES,...")
    mx.add_argument("--drops", type=_floats, default=(0.0, 0.2), metavar="FRAC,...")
    mx.add_argument("--jitter", type=_fraction, default=0.5, metavar="FRAC")
    mx.add_argument("--starts", type=int, default=1, help="runs per cell (default 1)")
    mx.add_argument("--tol-position", type=float, default=0.01, help="metres (default 0.01)")
    mx.add_argument("--tol-heading", type=float, default=0.1, help="degrees (default 0.1)")
    mx.add_argument("--workers", type=int, default=None)
    mx.add_argument("--out", default=None, metavar="DIR")
    mx.add_argument("--quiet", action="store_true")
    mx.set_defaults(func=cmd_matrix)

    r = sub.add_parser(
        "render",
        help="render the catadioptric image at a pose",
        description="Renders the scenario's textured hall through the camera "
        "model from one robot pose.",
    )
    _add_sim_args(r)
    r.add_argument(
        "--pose",
        type=_pose_arg,
        required=True,
        metavar="X,Y,THETA",
        help="robot pose: metres and radians, or e.g. 10,7,45deg",
    )
    r.add_argument("-o", "--output", required=True, help="image file (.png, .jpg, ...)")
    r.add_argument("--colour", action="store_true", help="bgr8 instead of mono8")
    r.add_argument(
        "--ground-truth", metavar="FILE.npy", help="also save the world point seen at every pixel"
    )
    r.set_defaults(func=cmd_render)

    e = sub.add_parser(
        "track-eval",
        help="score the tracker's initial matching against ground truth",
        description="Matches the desired image (at the goal) to images at the "
        "scenario start and at random starts, and scores every pair "
        "against the renderer's ground truth.",
    )
    _add_sim_args(e)
    e.add_argument("--poses", type=int, default=50)
    e.add_argument("--half-extent", type=float, default=10.0)
    e.add_argument("--sweep-seed", type=int, default=1)
    e.add_argument("--out", default=None, metavar="DIR")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=cmd_track_eval)
    from episervo.runtime import add_zenoh_args

    stt = sub.add_parser("status", help="list the services alive and their counters")
    add_zenoh_args(stt)
    stt.add_argument("--json", action="store_true")
    stt.add_argument("--timeout", type=float, default=2.0)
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

    sub.add_parser(
        "record",
        help="record messages to MCAP (Ctrl-C to stop); 'episervo record --help' for its options",
    )
    inf = sub.add_parser("info", help="channels, counts, rates and duration of a recording")
    inf.add_argument("file")
    inf.add_argument("--json", action="store_true")
    inf.set_defaults(func=cmd_info)

    rp = sub.add_parser("replay", help="republish a recording with its original timing")
    add_zenoh_args(rp)
    rp.add_argument("file")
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
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=cmd_replay)

    rr = sub.add_parser("report", help="paper-style figures and a summary from a recording")
    rr.add_argument("file")
    rr.add_argument("-o", "--out", required=True, metavar="DIR")
    rr.add_argument(
        "--goal",
        type=_pose_arg,
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,THETA",
        help="goal pose for the errors (default 0,0,0)",
    )
    rr.set_defaults(func=cmd_report)

    ex = sub.add_parser("export", help="convert a recording for other tools")
    ex.add_argument("format", choices=("foxglove",))
    ex.add_argument("file")
    ex.add_argument("output", metavar="OUT.mcap")
    ex.set_defaults(func=cmd_export)

    rn = sub.add_parser(
        "rerun",
        help="re-run tracker and controller on a recording's images and compare the commands",
    )
    rn.add_argument("file")
    rn.add_argument("--controller", choices=("default", "paper"), default="default")
    rn.add_argument("--dt", type=float, default=1 / 30, help="control period, s")
    rn.add_argument("--out", default=None, metavar="DIR")
    rn.set_defaults(func=cmd_rerun)

    sc_ = sub.add_parser("schemas", help="write the JSON Schema of every wire message")
    sc_.add_argument("--out", default="docs/schemas", metavar="DIR")
    sc_.add_argument(
        "--doc",
        default="docs/protocol.md",
        metavar="FILE",
        help="markdown file whose payload reference to regenerate ('' = none)",
    )
    sc_.set_defaults(func=cmd_schemas)

    la = sub.add_parser(
        "launch",
        help="run the services of a launch file",
        description="Starts each [[process]] of the launch file as a child "
        "process, restarts crashed ones by their policy, stops all "
        "on Ctrl-C/SIGTERM. With --out, writes metrics.json when "
        "the controller is DONE or FAILED, then exits.",
    )
    la.add_argument("file", help="launch file, e.g. deploy/sim.toml")
    la.add_argument("--out", default=None, metavar="DIR", help="run folder (logs, metrics)")
    la.add_argument(
        "--record",
        default=None,
        metavar="FILE.mcap",
        help="record every message of the run to MCAP",
    )
    la.add_argument("--quiet", action="store_true")
    la.set_defaults(func=cmd_launch)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["record"]:  # the recorder service owns its arguments
        from services import recorder

        p = recorder.parser()
        p.prog = "episervo record"
        return recorder.entry_with(p, argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except EpiservoError as exc:
        print(f"episervo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nepiservo {args.command}: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    sys.exit(main())


if __name__ == "__main__":
    entry()
