"""Benchmark: cost of one controller step with N pairs, per phase. Prints figures, writes JSON.

    python benchmarks/bench_controller.py [--pairs 100] [--repeats 2000] [--out DIR]

Targets: a step with 100 pairs costs <= 200 microseconds (issue 2); TRANSLATE with 100 pairs
<= 300 us on the machine that measured 1095 us before the arrival estimate's desired-view part
was kept from frame to frame (issue 25). The figures are medians of ``repeats`` steps on a
copy of a controller that is in the phase being measured and has stepped at least once (what
it keeps of the desired view is there, as in a running loop from its second frame). The
"run" cases are TRANSLATE steps of the paper run itself, 10 frames after the arrival
estimate's kappa window filled: the kappa fit runs in them, as in most of a run's
translation, where the still cases (a controller that reached TRANSLATE on fixed pairs) never
fill it. The machine is shared, so compare figures of one run (or alternate two trees)
rather than across days.
"""

from __future__ import annotations

import argparse
import copy
import math
import time

import numpy as np

from episervo.control import ControllerConfig, EpipolarController, Phase
from episervo.frames import integrate_body_twist
from episervo_sim.ideal_camera import IdealCamera
from episervo_sim.scenario import load_scenario
from episervo_sim.world import hall_points
from _results import write_results  # noqa: E402


def pairs(eye, goal, pose, n, rng):
    md, ma = eye.observe(goal), eye.observe(pose)
    ok = np.flatnonzero(np.isfinite(md[:, 0]) & np.isfinite(ma[:, 0]))
    pick = rng.choice(ok, size=min(n, len(ok)), replace=False)
    return md[pick], ma[pick]


def controller_in(phase: Phase, cam, md, ma, cfg) -> EpipolarController:
    """A controller in ``phase`` that has stepped at least once on these pairs (as in a
    running loop: what it keeps of the desired view is there, as from the second frame on)."""
    c = EpipolarController(cam, cfg)
    for _ in range(2000):
        c.step(md, ma, 1 / 30, ids=np.arange(len(md)))
        if c.phase is phase:
            return c
    raise RuntimeError(f"controller never reached {phase} (at {c.phase}: {c.state.reason})")


def translating(cam, eye, sc, cfg, n, rng, after: int = 10):
    """(controller, md, ma): a controller ``after`` frames into TRANSLATE with its arrival
    estimate's kappa window full (as for most of a run's translation), on the paper run from
    its start with ``n`` features seen at the start and the goal, and the next frame's pairs.
    """
    md_all, ma_all = eye.observe(sc.goal), eye.observe(sc.start)
    ok = np.flatnonzero(np.isfinite(md_all[:, 0]) & np.isfinite(ma_all[:, 0]))
    pick = np.sort(rng.choice(ok, size=min(n, len(ok)), replace=False))
    md, ids, dt = md_all[pick], np.arange(len(pick)), 1 / 30
    c, pose, full = EpipolarController(cam, cfg), tuple(sc.start), 0
    for _ in range(3000):
        cmd = c.step(md, eye.observe(pose)[pick], dt, ids=ids)
        pose = integrate_body_twist(pose, cmd.vx, cmd.vy, cmd.omega, dt)
        arrival = c.ctx.run.arrival
        if c.phase is Phase.TRANSLATE and len(arrival.window) == arrival.window_len:
            full += 1
            if full > after:
                return c, md, eye.observe(pose)[pick]
        if c.phase.terminal:
            break
    raise RuntimeError(f"no full kappa window in TRANSLATE (at {c.phase}: {c.state.reason})")


def time_steps(c: EpipolarController, md, ma, repeats: int) -> np.ndarray:
    """Median cost of a step as the loop makes it: with track ids (sorted)."""
    ids = np.arange(len(md))
    out = np.empty(repeats)
    for i in range(repeats):
        cc = copy.deepcopy(c)
        t0 = time.perf_counter_ns()
        cc.step(md, ma, 1 / 30, ids=ids)
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2000)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    sc = load_scenario("paper")
    cam = sc.camera.build()
    eye = IdealCamera(cam, hall_points(sc.world), sc.camera.height)
    rng = np.random.default_rng(0)
    cases = {
        "ALIGN (rotation scan)": (Phase.ALIGN, (10, 7, math.radians(60)), ControllerConfig()),
        "ROTATE 10 deg (newton)": (Phase.ROTATE, (10, 7, math.radians(10)), ControllerConfig()),
        "ROTATE 1 deg (newton)": (Phase.ROTATE, (10, 7, math.radians(1)), ControllerConfig()),
        "ROTATE (paper law)": (Phase.ROTATE, (10, 7, math.radians(10)), ControllerConfig.paper()),
        "TRANSLATE (default)": (Phase.TRANSLATE, (10, 7, 0.0), ControllerConfig()),
        "TRANSLATE (paper)": (Phase.TRANSLATE, (10, 7, 0.0), ControllerConfig.paper()),
        # the paper run's translation: the arrival estimate's kappa window full
        "TRANSLATE (default, run)": (Phase.TRANSLATE, None, ControllerConfig()),
        "TRANSLATE (paper, run)": (Phase.TRANSLATE, None, ControllerConfig.paper()),
    }
    results = {}
    print(f"controller step cost, {args.pairs} pairs, median of {args.repeats} steps")
    for name, (phase, pose, cfg) in cases.items():
        if pose is None:
            c, md, ma = translating(cam, eye, sc, cfg, args.pairs, rng)
        else:
            md, ma = pairs(eye, sc.goal, pose, args.pairs, rng)
            c = controller_in(phase, cam, md, ma, cfg)
        us = time_steps(c, md, ma, args.repeats)
        results[name] = {
            "median_us": float(np.median(us)),
            "p90_us": float(np.percentile(us, 90)),
            "min_us": float(us.min()),
            "pairs": int(len(md)),
        }
        print(
            f"  {name:<26} median {results[name]['median_us']:7.1f} us   "
            f"p90 {results[name]['p90_us']:7.1f} us"
        )
    still = {k: v for k, v in results.items() if not k.endswith(", run)")}
    worst = max(v["median_us"] for k, v in still.items() if not k.startswith("ALIGN"))
    worst_run = max(v["median_us"] for k, v in results.items() if k.endswith(", run)"))
    print(
        f"worst steady-phase median: {worst:.1f} us (target <= 200 us); ALIGN runs only "
        f"while the heading is beyond {math.degrees(ControllerConfig().align_tolerance_rad):.0f}"
        f" deg; in the run (kappa window full): {worst_run:.1f} us"
    )
    doc = {
        "pairs": args.pairs,
        "repeats": args.repeats,
        "numpy": np.__version__,
        "results": results,
        "worst_steady_median_us": worst,
        "worst_run_median_us": worst_run,
    }
    write_results(args.out, "controller_step.json", "controller_step", doc)


if __name__ == "__main__":
    main()
