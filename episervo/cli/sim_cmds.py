"""Simulation commands: simulate, sweep, matrix, render, track-eval."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import EpiservoError
from ..argtypes import (
    floats_arg,
    fraction_arg,
    pose_arg,
)
from .sim_args import add_sim_args, scenario_from_args


def cmd_simulate(args) -> int:
    from dataclasses import replace

    from episervo_sim.outputs import write_run
    from episervo_sim.runner import run_scenario

    sc = scenario_from_args(args)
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
    if "selfcal" in m:
        c = m["selfcal"]
        g, r = c["truth"]["given"], c["truth"]["refined"]
        print(
            f"  online calibration: {c['applied']} refinement(s); {c['centre_note']}; "
            f"{c['shape_note']}\n  against the truth: image centre {g['centre_error_px']:.2f} -> "
            f"{r['centre_error_px']:.2f} px, azimuth RMS {g['azimuth_rms_deg']:.3f} -> "
            f"{r['azimuth_rms_deg']:.3f} deg (given -> refined)"
        )
    print(f"  wrote {len(paths)} files to {out}/")
    return 0 if m["converged"] else 1


#: --cluster of sweep, matrix and route sweep
CLUSTER_HELP = (
    "run the runs on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:8786) instead "
    "of local processes; pip install 'episervo[cluster]'"
)


def cmd_sweep(args) -> int:
    from episervo_sim.sweep import SweepSpec, format_table, run_sweep

    sc = scenario_from_args(args)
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
        lambda prog: run_sweep(sc, spec, workers=args.workers, progress=prog, cluster=args.cluster),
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
    from episervo_sim.studies import MatrixSpec, condition_matrix, format_matrix

    sc = scenario_from_args(args)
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
        lambda prog: condition_matrix(
            sc, spec, workers=args.workers, progress=prog, cluster=args.cluster
        ),
        format_matrix,
        "matrix",
        lambda res: 0 if res["passed"] else 1,
    )


def cmd_render(args) -> int:
    import cv2
    import numpy as np

    from episervo_sim.virtual_camera import VirtualCamera

    sc = scenario_from_args(args)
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
    from episervo_sim.track_eval import evaluate, evaluate_each_imperfection

    sc = scenario_from_args(args)
    if args.each_imperfection:
        preset = args.realism or "realistic"

        def prog_each(k, n):
            if not args.quiet:
                print(f"\rcase {k}/{n}", end="", file=sys.stderr, flush=True)

        rows = evaluate_each_imperfection(
            sc, preset, args.poses, args.sweep_seed, args.half_extent, prog_each
        )
        if not args.quiet:
            print(file=sys.stderr)
        print(f"{'imperfection':<22} {'success':>8} {'pairs':>6} {'within 2 px':>11} {'error':>8}")
        for r in rows:
            print(
                f"{r['imperfection']:<22} {100 * r['success_rate']:7.1f}% {r['pairs_median']:6.0f}"
                f" {100 * r['precision_median']:10.1f}% {r['median_error_px']:6.2f} px"
            )
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            (out / "track_eval_realism.json").write_text(json.dumps(rows, indent=2) + "\n")
            print(f"wrote {out}/track_eval_realism.json")
        return 0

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


def register(sub) -> None:
    _add_simulate(sub)
    _add_sweep(sub)
    _add_matrix(sub)
    _add_render(sub)
    _add_track_eval(sub)


def _add_simulate(sub) -> None:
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
    add_sim_args(s)
    s.add_argument(
        "--start",
        type=pose_arg,
        default=None,
        metavar="X,Y,THETA",
        help="start pose override: metres and radians, or e.g. 10,7,45deg "
        "(write --start=-3,2,0 for a negative x)",
    )
    s.add_argument("--out", required=True, metavar="DIR", help="output folder")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.set_defaults(func=cmd_simulate)


def _add_sweep(sub) -> None:
    w = sub.add_parser(
        "sweep",
        help="many random starts: convergence rate and errors",
        description="Runs random starts (uniform in a square around the goal, "
        "any heading) at each noise level and calibration error; "
        "prints a table and writes DIR/sweep.json.",
    )
    add_sim_args(w)
    w.add_argument("--starts", type=int, default=200)
    w.add_argument("--half-extent", type=float, default=10.0, help="metres (default 10)")
    w.add_argument("--sweep-seed", type=int, default=1, help="seed of the start layout")
    w.add_argument("--noise-levels", type=floats_arg, default=(0.0,), metavar="PX,...")
    w.add_argument("--calib-errors", type=floats_arg, default=(0.0,), metavar="PCT,...")
    w.add_argument(
        "--tol-position",
        type=float,
        default=0.01,
        help="'ok' when within this, metres (default 0.01)",
    )
    w.add_argument("--tol-heading", type=float, default=0.1, help="and this, degrees (default 0.1)")
    w.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    w.add_argument("--cluster", default=None, metavar="ADDRESS", help=CLUSTER_HELP)
    w.add_argument("--out", default=None, metavar="DIR")
    w.add_argument("--quiet", action="store_true")
    w.set_defaults(func=cmd_sweep)


def _add_matrix(sub) -> None:
    mx = sub.add_parser(
        "matrix",
        help="the frame-rate x delay x drop study of the loop",
        description="Runs the scenario under every combination of frame rate, "
        "actuation delay and frame drops (with dt jitter); prints "
        "a table and writes DIR/matrix.json. Exit status 1 if a "
        "cell fails.",
    )
    add_sim_args(mx)
    mx.add_argument("--rates", type=floats_arg, default=(5.0, 10.0, 30.0, 60.0), metavar="HZ,...")
    mx.add_argument("--delays", type=floats_arg, default=(0, 2, 5), metavar="FRAMES,...")
    mx.add_argument("--drops", type=floats_arg, default=(0.0, 0.2), metavar="FRAC,...")
    mx.add_argument("--jitter", type=fraction_arg, default=0.5, metavar="FRAC")
    mx.add_argument("--starts", type=int, default=1, help="runs per cell (default 1)")
    mx.add_argument("--tol-position", type=float, default=0.01, help="metres (default 0.01)")
    mx.add_argument("--tol-heading", type=float, default=0.1, help="degrees (default 0.1)")
    mx.add_argument("--workers", type=int, default=None)
    mx.add_argument("--cluster", default=None, metavar="ADDRESS", help=CLUSTER_HELP)
    mx.add_argument("--out", default=None, metavar="DIR")
    mx.add_argument("--quiet", action="store_true")
    mx.set_defaults(func=cmd_matrix)


def _add_render(sub) -> None:
    r = sub.add_parser(
        "render",
        help="render the catadioptric image at a pose",
        description="Renders the scenario's textured hall through the camera "
        "model from one robot pose.",
    )
    add_sim_args(r)
    r.add_argument(
        "--pose",
        type=pose_arg,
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


def _add_track_eval(sub) -> None:
    e = sub.add_parser(
        "track-eval",
        help="score the tracker's initial matching against ground truth",
        description="Matches the desired image (at the goal) to images at the "
        "scenario start and at random starts, and scores every pair "
        "against the renderer's ground truth.",
    )
    add_sim_args(e)
    e.add_argument("--poses", type=int, default=50)
    e.add_argument(
        "--each-imperfection",
        action="store_true",
        help="score with each imperfection of --realism (default realistic) alone, then all",
    )
    e.add_argument("--half-extent", type=float, default=10.0)
    e.add_argument("--sweep-seed", type=int, default=1)
    e.add_argument("--out", default=None, metavar="DIR")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=cmd_track_eval)
