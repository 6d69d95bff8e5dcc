"""Benchmark: `make demo`'s launch, secure by default beside `--insecure`, in one run.

    python benchmarks/bench_demo.py [--rounds 2] [--out DIR]

Each round runs ``episervo launch deploy/sim.toml --record RUN/session.mcap`` (what `make
demo` runs) twice, secure then plain, alternating the order from one round to the next so
both see the same machine. Prints and writes (``demo_secure_vs_plain.json``) the wall time
of each launch, the verdict and the ground-truth error, and the median ratio secure/plain.
Figures move on a shared machine: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _results import write_results  # noqa: E402


def one(kind: str, tmp: Path, i: int) -> dict:
    run = tmp / f"{kind}-{i}"
    argv = [sys.executable, "-m", "episervo.cli", "launch", str(ROOT / "deploy" / "sim.toml")]
    argv += ["--out", str(run), "--record", str(run / "session.mcap"), "--quiet"]
    argv += ["--insecure"] if kind == "plain" else []
    t0 = time.monotonic()
    r = subprocess.run(argv, capture_output=True, text=True, cwd=tmp)
    wall = time.monotonic() - t0
    m = json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").exists() else {}
    row = {
        "kind": kind,
        "round": i,
        "rc": r.returncode,
        "wall_s": round(wall, 2),
        "verdict": m.get("verdict"),
        "position_error_m": m.get("position_error_m"),
        "secure_folder": (run / "secure").is_dir(),
    }
    print(
        f"round {i} {kind:<6} {wall:6.1f} s  rc {r.returncode}  verdict {row['verdict']}  "
        f"error {row['position_error_m']}",
        flush=True,
    )
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-demo-") as d:
        for i in range(a.rounds):
            order = ("secure", "plain") if i % 2 == 0 else ("plain", "secure")
            rows += [one(k, Path(d), i) for k in order]
    wall = {k: [r["wall_s"] for r in rows if r["kind"] == k] for k in ("secure", "plain")}
    ratio = statistics.median(wall["secure"]) / statistics.median(wall["plain"])
    print(
        f"median wall: secure {statistics.median(wall['secure']):.1f} s, plain "
        f"{statistics.median(wall['plain']):.1f} s; secure / plain = {ratio:.3f}"
    )
    doc = {"results": rows, "ratio_secure_over_plain": ratio}
    write_results(a.out, "demo_secure_vs_plain.json", "demo_secure_vs_plain", doc)
    return 0 if all(r["rc"] == 0 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
