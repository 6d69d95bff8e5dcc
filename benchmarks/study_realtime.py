"""Study: the realtime launch over Zenoh under load and under image latency, in both worlds.

    python benchmarks/study_realtime.py [--worlds paper,warehouse] [--runs 10]
                                        [--conditions hogs,latency] [--out DIR]

Each run is a fresh launch of the services (router, simulated base, rendering camera at
30 Hz, tracker, controller) on a free loopback port, from a random start clear of obstacles,
in one of the conditions:

- ``hogs``: four CPU hogs (twice this machine's cores), busy loops bounded by the run;
- ``latency``: every image reaches the tracker 100 ms after its capture
  (``episervo_services.camera --latency 0.1``);
- ``plain``: neither (a reference).

For each run it reports the controller's verdict next to the ground truth (within 2 cm and
0.3 deg counts as a success), and the timing the services saw: the camera's effective rate,
the image age at the controller and the frames the tracker skipped. Prints a table and writes
JSON. It is a study, not a test: it takes about a minute per run.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TOL_M, TOL_DEG = 0.02, 0.3


def _hog(deadline: float) -> None:
    x = 0
    while time.monotonic() < deadline:  # bounded: stops by itself
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF


def launch_file(world: str, start, latency: float, path: Path, max_wall_s: float) -> None:
    """deploy/sim-realtime.toml for ``world``, from ``start``, with camera ``latency`` s (the
    launch picks its own free port)."""
    text = (ROOT / "deploy" / "sim-realtime.toml").read_text()
    base = '["--scenario", "paper", "--clock", "realtime"]'
    cam = '["--scenario", "paper", "--clock", "realtime", "--rate", "30"]'
    assert base in text and cam in text
    start_arg = "--start=" + ",".join(f"{v:.6f}" for v in start)
    text = text.replace(base, json.dumps(["--scenario", world, "--clock", "realtime", start_arg]))
    text = text.replace(
        cam,
        json.dumps(
            ["--scenario", world, "--clock", "realtime", "--rate", "30"]
            + (["--latency", str(latency)] if latency else [])
        ),
    )
    text = text.replace('"paper"', json.dumps(world)).replace('robot = "sim"', 'robot = "study"')
    path.write_text(text.replace("max_wall_s = 300", f"max_wall_s = {max_wall_s}"))


def one_run(world: str, start, condition: str, out: Path, max_wall_s: float) -> dict:
    from episervo.launch import launch

    out.mkdir(parents=True, exist_ok=True)
    lf = out / "launch.toml"
    launch_file(world, start, 0.1 if condition == "latency" else 0.0, lf, max_wall_s)
    hogs = []
    if condition == "hogs":
        deadline = time.monotonic() + max_wall_s + 30
        hogs = [mp.Process(target=_hog, args=(deadline,), daemon=True) for _ in range(4)]
        for h in hogs:
            h.start()
    t0 = time.monotonic()
    try:
        rc = launch(str(lf), out=str(out), quiet=True, insecure=True)
    finally:
        for h in hogs:
            h.terminate()
            h.join(5)
    wall = time.monotonic() - t0
    mpath = out / "metrics.json"
    if not mpath.exists():
        return {
            "world": world,
            "condition": condition,
            "start": list(start),
            "rc": rc,
            "verdict": "NO METRICS",
            "wall_s": wall,
        }
    m = json.loads(mpath.read_text())
    ok = m["position_error_m"] <= TOL_M and abs(m["heading_error_deg"]) <= TOL_DEG
    return {
        "world": world,
        "condition": condition,
        "start": list(start),
        "rc": rc,
        "verdict": m["verdict"],
        "success": ok,
        "false_done": m["verdict"] == "DONE" and not ok,
        "position_error_m": m["position_error_m"],
        "heading_error_deg": m["heading_error_deg"],
        "distance_estimate_m": m.get("distance_estimate_m"),
        "reason": m["reason"],
        "run_s": m["sim_time_s"],
        "wall_s": wall,
        **m.get("timing", {}),
    }


def starts_for(world: str, n: int, seed: int) -> list:
    from episervo_sim.render.hall import SceneAtlas
    from episervo_sim.scenario import load_scenario
    from episervo_sim.track_eval import random_clear_starts
    from episervo_sim.world import hall_scene

    sc = load_scenario(world)
    geo = SceneAtlas(
        scene=hall_scene(sc.world),
        atlas_bgr=None,
        atlas_gray=None,
        vertical_offsets=None,
        floor_offset=(0, 0),
        ceiling_offset=(0, 0),
        pillar_xyr=np.array(sc.world.pillars, dtype=float).reshape(-1, 3),
    )
    half = min(8.0, sc.world.half_x - 2, sc.world.half_y - 2)
    starts = random_clear_starts(geo, sc.goal, n, half, np.random.default_rng(seed))
    return [tuple(float(v) for v in s) for s in starts]


def fmt(r: dict) -> str:
    def f(v, spec):
        return format(v, spec) if isinstance(v, (int, float)) and v is not None else "-"

    return (
        f"{r['world']:10} {r['condition']:8} {r['verdict']:8} "
        f"{f(r.get('position_error_m', math.nan) * 100, '7.2f')} cm "
        f"{f(r.get('heading_error_deg'), '+7.3f')} deg  "
        f"{'ok ' if r.get('success') else 'BAD'} "
        f"cam {f(r.get('camera_rate_hz'), '5.1f')} Hz  age p50 "
        f"{f(r.get('image_age_ms_p50'), '5.0f')} ms p95 {f(r.get('image_age_ms_p95'), '5.0f')}"
        f" ms  skipped {r.get('tracker_frames_skipped', '-')}/{r.get('tracker_frames', '-')}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", default="paper,warehouse")
    ap.add_argument("--conditions", default="hogs,latency")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--max-wall", type=float, default=240.0, help="per run, seconds")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="episervo-study-"))
    results = []
    for world in a.worlds.split(","):
        starts = starts_for(world, a.runs, a.seed)
        for cond in a.conditions.split(","):
            for i, st in enumerate(starts):
                r = one_run(world, st, cond, out / f"{world}-{cond}-{i:02d}", a.max_wall)
                results.append(r)
                print(fmt(r), flush=True)
    summary = []
    for world in a.worlds.split(","):
        for cond in a.conditions.split(","):
            rs = [r for r in results if r["world"] == world and r["condition"] == cond]
            summary.append(
                {
                    "world": world,
                    "condition": cond,
                    "runs": len(rs),
                    "success": sum(bool(r.get("success")) for r in rs),
                    "false_done": sum(bool(r.get("false_done")) for r in rs),
                    "verdicts": {
                        v: sum(r["verdict"] == v for r in rs)
                        for v in sorted({r["verdict"] for r in rs})
                    },
                }
            )
    print(f"\nsuccess = within {TOL_M * 100:g} cm and {TOL_DEG:g} deg (ground truth)")
    for s in summary:
        print(
            f"{s['world']:10} {s['condition']:8} {s['success']}/{s['runs']} within tolerance, "
            f"false DONE {s['false_done']}, verdicts {s['verdicts']}"
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / "study_realtime.json").write_text(
        json.dumps(
            {
                "machine_cpus": os.cpu_count(),
                "tolerance": {"position_m": TOL_M, "heading_deg": TOL_DEG},
                "summary": summary,
                "runs": results,
            },
            indent=2,
            default=float,
        )
        + "\n"
    )
    print(f"wrote {out / 'study_realtime.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
