"""Benchmark: how much faster than real time the paper run goes over Zenoh in lockstep.

    python benchmarks/bench_lockstep.py [--rounds 3] [--out DIR]

Each round, alternating on the same machine:
1. pipelined: ``deploy/sim.toml`` as it is (the base applies each frame's command D steps
   late, so the camera renders while the tracker tracks; two image nodes on one OpenCV
   thread each);
2. strict: the same file without ``--delay-frames D`` and ``--every-frame`` (the paper's
   lockstep: each stage waits for the one before);
3. the in-process rendered loop of the same run, commands D frames late (one process, no
   Zenoh), for reference.

Figures per run: simulated time over the loop's wall time (``loop_speed_x``: from the first
step to the terminal state, start-up left out), and over the judge's whole wall time
(process start-up included); the CPU each node used per step, read from /proc. The figure is
the median round; a shared machine moves single runs by 10-30 %.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._results import write_results  # noqa: E402

SIM_TOML = ROOT / "deploy" / "sim.toml"
STRICT = (r'"--delay-frames", "\d+", ', r'"--every-frame", ')


def delay_frames() -> int:
    """The pipeline depth of deploy/sim.toml: its base's --delay-frames."""
    from episervo.launch import load_launch

    return load_launch(SIM_TOML).pipeline_depth()


def strict_launch_file(tmp: Path) -> Path:
    text = SIM_TOML.read_text()
    for pattern in STRICT:
        text, n = re.subn(pattern, "", text)
        assert n, f"deploy/sim.toml no longer matches {pattern}"
    path = tmp / "strict.toml"
    path.write_text(text)
    return path


class CpuSampler:
    """Per-node CPU seconds (user + system) from /proc, sampled until stopped; a node's last
    reading before it exits is what it used."""

    def __init__(self, run: Path):
        self.run, self.cpu = run, {}
        self.stop = threading.Event()
        self.tck = os.sysconf("SC_CLK_TCK")
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while not self.stop.wait(0.1):
            try:
                pids = json.loads((self.run / "pids.json").read_text())
            except (OSError, ValueError):
                continue
            for name, pid in pids.items():
                try:
                    st = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                self.cpu[name] = (int(st[11]) + int(st[12])) / self.tck

    def close(self) -> dict:
        self.stop.set()
        self.thread.join(5)
        return self.cpu


def launched(path: Path, run: Path) -> dict:
    from episervo.launch import launch

    sampler = CpuSampler(run)
    rc = launch(str(path), out=str(run), quiet=True, insecure=True)  # as in earlier rounds
    cpu = sampler.close()
    m = json.loads((run / "metrics.json").read_text())
    steps = max(1, m["steps"])
    return {
        "rc": rc,
        "verdict": m["verdict"],
        "converged": m["converged"],
        "position_error_mm": m["position_error_m"] * 1e3,
        "steps": m["steps"],
        "sim_time_s": m["sim_time_s"],
        "wall_time_s": m["wall_time_s"],
        "loop_wall_s": m["loop_wall_s"],
        "loop_speed_x": m["loop_speed_x"],
        "speed_x": m["sim_time_s"] / m["wall_time_s"],
        "cpu_ms_per_step": {k: round(1e3 * v / steps, 2) for k, v in sorted(cpu.items())},
    }


def in_process() -> dict:
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario

    sc = load_scenario("paper").with_run(features="rendered", delay_frames=delay_frames())
    t0 = time.perf_counter()
    r = run_scenario(sc)
    wall = time.perf_counter() - t0
    m = r.metrics
    return {
        "verdict": m["verdict"],
        "steps": len(r.rows),
        "sim_time_s": m["sim_time_s"],
        "wall_time_s": wall,
        "frames_per_s": len(r.rows) / wall,
        "speed_x": m["sim_time_s"] / wall,
        "final_pose": [float(v) for v in m["final_pose"]],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {"pipelined": [], "strict": [], "in_process": []}
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as d:
        tmp = Path(d)
        strict = strict_launch_file(tmp)
        for i in range(args.rounds):
            for kind, path in (("pipelined", ROOT / "deploy" / "sim.toml"), ("strict", strict)):
                r = launched(path, tmp / f"{kind}-{i}")
                runs[kind].append(r)
                print(
                    f"round {i + 1} {kind:9s}: {r['verdict']} {r['position_error_mm']:.2f} mm, "
                    f"{r['sim_time_s']:.2f} s simulated; loop {r['loop_wall_s']:.2f} s = "
                    f"{r['loop_speed_x']:.2f} x real time; with start-up "
                    f"{r['speed_x']:.2f} x; CPU ms/step {r['cpu_ms_per_step']}",
                    flush=True,
                )
            r = in_process()
            runs["in_process"].append(r)
            print(
                f"round {i + 1} in process: {r['frames_per_s']:.1f} frames/s = "
                f"{r['speed_x']:.2f} x real time",
                flush=True,
            )
    summary = {
        "pipelined_loop_speed_x": statistics.median(r["loop_speed_x"] for r in runs["pipelined"]),
        "pipelined_speed_x": statistics.median(r["speed_x"] for r in runs["pipelined"]),
        "strict_loop_speed_x": statistics.median(r["loop_speed_x"] for r in runs["strict"]),
        "strict_speed_x": statistics.median(r["speed_x"] for r in runs["strict"]),
        "in_process_speed_x": statistics.median(r["speed_x"] for r in runs["in_process"]),
        "in_process_frames_per_s": statistics.median(r["frames_per_s"] for r in runs["in_process"]),
        "all_converged": all(r["converged"] for k in ("pipelined", "strict") for r in runs[k]),
    }
    print(
        f"median of {args.rounds}: pipelined {summary['pipelined_loop_speed_x']:.2f} x real time "
        f"(with start-up {summary['pipelined_speed_x']:.2f} x; target 3 x), strict "
        f"{summary['strict_loop_speed_x']:.2f} x ({summary['strict_speed_x']:.2f} x), in "
        f"process {summary['in_process_frames_per_s']:.1f} frames/s = "
        f"{summary['in_process_speed_x']:.2f} x"
    )
    write_results(args.out, "lockstep.json", "lockstep", {"summary": summary, "runs": runs})


if __name__ == "__main__":
    main()
