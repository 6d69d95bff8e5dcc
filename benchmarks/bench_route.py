"""Benchmark: how much faster than real time a building route repeats over Zenoh in lockstep.

    python benchmarks/bench_route.py [--rounds 2] [--via-points 5] [--out DIR]

A route is taught in process (rendered features) along the first ``--via-points`` via points
of the building's tour (``sim/scenarios/building.toml``: 5 points, about 11 m through the
south-east room into the corridor and the north-east room). Each round, on the same machine:

1. over Zenoh: ``deploy/route.toml`` in the building (router, base, camera, tracker,
   controller, judge and the route node, each its own process; lockstep, pipelined);
2. in process: ``route repeat`` of the same route (one process, no Zenoh).

Figures per run: simulated time over the loop's wall time (``loop_speed_x``, from the first
step to the end, start-up left out; in process the whole repeat), and over the whole wall
time with start-up; the CPU each node used per step (from /proc); the end at the last key.
The figure is the median round (issue 27 asks for at least 2 x real time over Zenoh).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._results import write_results  # noqa: E402
from benchmarks.bench_lockstep import launched  # noqa: E402

ROUTE_TOML = ROOT / "deploy" / "route.toml"


def building_launch(tmp: Path) -> Path:
    """deploy/route.toml with the building in place of the warehouse."""
    text = ROUTE_TOML.read_text()
    assert '"--scenario", "warehouse"' in text, "deploy/route.toml no longer names its world"
    path = tmp / "route-building.toml"
    path.write_text(text.replace('"--scenario", "warehouse"', '"--scenario", "building"'))
    return path


def teach(out: Path, via_points: int) -> dict:
    from episervo_sim.route_run import teach_route
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("building").with_run(features="rendered")
    t0 = time.perf_counter()
    route = teach_route(sc, sc.route[:via_points], out, features="rendered")
    return {
        "keys": len(route.keys),
        "length_m": route.length_m,
        "teach_time_s": route.teach_time_s,
        "teach_wall_s": time.perf_counter() - t0,
    }


def in_process(route_dir: Path) -> dict:
    from episervo.route.folder import load_route
    from episervo_sim.route_repeat import repeat_route
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("building").with_run(features="rendered")
    t0 = time.perf_counter()
    m = repeat_route(sc, load_route(route_dir)).metrics
    wall = time.perf_counter() - t0
    return {
        "verdict": m["verdict"],
        "position_error_mm": m["position_error_m"] * 1e3,
        "keys_reached": m["route"]["keys_reached"],
        "sim_time_s": m["sim_time_s"],
        "wall_time_s": wall,
        "speed_x": m["sim_time_s"] / wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--via-points", type=int, default=5, help="of the building's tour")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {"zenoh": [], "in_process": []}
    with tempfile.TemporaryDirectory(prefix="bench-route-") as d:
        tmp = Path(d)
        route_dir = tmp / "route"
        taught = teach(route_dir, args.via_points)
        print(
            f"taught {taught['keys']} keys over {taught['length_m']:.1f} m "
            f"({taught['teach_time_s']:.1f} s at the teach speed)",
            flush=True,
        )
        launch_file = building_launch(tmp)
        for i in range(args.rounds):
            run = tmp / f"zenoh-{i}"
            run.mkdir()
            shutil.copytree(route_dir, run / "route")
            r = launched(launch_file, run)
            runs["zenoh"].append(r)
            print(
                f"round {i + 1} over Zenoh: {r['verdict']} {r['position_error_mm']:.2f} mm, "
                f"{r['sim_time_s']:.1f} s simulated; loop {r['loop_wall_s']:.1f} s = "
                f"{r['loop_speed_x']:.2f} x real time; with start-up {r['speed_x']:.2f} x; "
                f"CPU ms/step {r['cpu_ms_per_step']}",
                flush=True,
            )
            r = in_process(route_dir)
            runs["in_process"].append(r)
            print(
                f"round {i + 1} in process: {r['verdict']} {r['position_error_mm']:.2f} mm, "
                f"{r['sim_time_s']:.1f} s simulated in {r['wall_time_s']:.1f} s = "
                f"{r['speed_x']:.2f} x real time",
                flush=True,
            )
    summary = {
        "route": taught,
        "zenoh_loop_speed_x": statistics.median(r["loop_speed_x"] for r in runs["zenoh"]),
        "zenoh_speed_x": statistics.median(r["speed_x"] for r in runs["zenoh"]),
        "in_process_speed_x": statistics.median(r["speed_x"] for r in runs["in_process"]),
        "all_done": all(r["verdict"] == "DONE" for k in runs for r in runs[k]),
    }
    print(
        f"median of {args.rounds}: over Zenoh {summary['zenoh_loop_speed_x']:.2f} x real time "
        f"(with start-up {summary['zenoh_speed_x']:.2f} x; issue 27 asks 2 x), in process "
        f"{summary['in_process_speed_x']:.2f} x"
    )
    write_results(args.out, "route.json", "route", {"summary": summary, "runs": runs})


if __name__ == "__main__":
    main()
