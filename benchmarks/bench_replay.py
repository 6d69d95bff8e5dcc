"""Benchmark: how precisely ``episervo replay`` reproduces inter-message gaps.

    python benchmarks/bench_replay.py [--messages 600] [--out DIR]

Writes a recording of small messages with gaps drawn from 2 to 30 ms,
replays it at rate 1 over a loopback router into a subscriber in this process, and reports
the error of every received gap against the recorded one (p50, p99; target p99 <= 2 ms).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_recording import gap_file, replay_into_subscriber  # noqa: E402
from _results import write_results  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=600)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="episervo-replay-"))
    p, _ = gap_file(tmp, n=args.messages)
    res, got, elapsed = replay_into_subscriber(p, args.messages, rate=1.0)
    recv = np.diff([g[0] for g in got])
    orig = np.diff([g[1] for g in got])
    err = np.abs(recv - orig) * 1e3
    out = {
        "messages": len(got),
        "gap_error_ms": {
            "p50": float(np.percentile(err, 50)),
            "p99": float(np.percentile(err, 99)),
            "max": float(err.max()),
        },
    }
    print(
        f"replay of {len(got)} messages at rate 1: gap error p50 "
        f"{out['gap_error_ms']['p50']:.3f} ms, p99 {out['gap_error_ms']['p99']:.3f} ms "
        f"(target p99 <= 2 ms)"
    )
    write_results(args.out, "replay.json", "replay", out)


if __name__ == "__main__":
    main()
