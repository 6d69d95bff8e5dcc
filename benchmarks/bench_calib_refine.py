"""Benchmark: ``episervo calib refine`` on recordings made with a 10 % wrong calibration.

    python benchmarks/bench_calib_refine.py [--seeds 10] [--pct 10] [--noise 0,0.3] [--out DIR]

For each seed and pixel noise: the paper scenario in process with ideal features, the
controller given a calibration ``--pct`` % off the truth (sim/calibration_error.py; its online
refinement off, so the recording's frames are those of a controller that kept the wrong
calibration), written as a launch would record it (episervo_sim.recorded_run); then
``episervo calib refine`` on the recording (its calibration as the start), and the
reprojection error of the given and the refined calibration against the truth
(episervo_sim.reprojection: 864 rays, azimuth every 5 deg, 12 elevations over the field of
view; RMS pixel difference, plainly and at the best scale of tan(elevation)). A recording
with too little rotation in place refines nothing: it is counted, not measured.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from _results import write_results  # noqa: E402

from episervo.camera import load_calibration  # noqa: E402
from episervo.cli.main import main as episervo  # noqa: E402
from episervo_sim.recorded_run import record_scenario  # noqa: E402
from episervo_sim.reprojection import reprojection_error  # noqa: E402
from episervo_sim.scenario import load_scenario  # noqa: E402


def one(seed: int, pct: float, noise: float, tmp: Path) -> dict:
    sc = load_scenario("paper").with_run(
        calib_error_pct=pct, seed=seed, noise_px=noise, max_time_s=60.0
    )
    rec, out = tmp / f"run-{seed}-{noise}.mcap", tmp / f"refined-{seed}-{noise}.toml"
    res = record_scenario(sc, rec)
    status = episervo(["calib", "refine", str(rec), "-o", str(out)])
    row = {"seed": seed, "noise_px": noise, "verdict": res.metrics["verdict"], "status": status}
    row["given"] = reprojection_error(res.camera, res.controller_camera)
    if status == 0:
        row["refined"] = reprojection_error(res.camera, load_calibration(out))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--pct", type=float, default=10.0)
    ap.add_argument("--noise", default="0,0.3")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for noise in (float(v) for v in args.noise.split(",")):
            for seed in range(args.seeds):
                rows.append(one(seed, args.pct, noise, Path(d)))
    print(f"\n{'seed':>4} {'noise':>5} {'run':>7}  {'given px':>9} {'refined px':>10} "
          f"{'given mod k':>11} {'refined mod k':>13} {'ratio':>7}")  # fmt: skip
    summary = {}
    for noise in sorted({r["noise_px"] for r in rows}):
        done = [r for r in rows if r["noise_px"] == noise and "refined" in r]
        for r in (r for r in rows if r["noise_px"] == noise):
            g, f = r["given"], r.get("refined")
            tail = (
                f"{f['rms_px']:>10.4f} {g['rms_modulo_scale_px']:>11.2f} "
                f"{f['rms_modulo_scale_px']:>13.4f} {g['rms_px'] / f['rms_px']:>7.0f}"
                if f
                else "  nothing estimated (exit 1)"
            )
            print(f"{r['seed']:>4} {noise:>5g} {r['verdict']:>7}  {g['rms_px']:>9.2f} {tail}")
        ratios = [r["given"]["rms_px"] / r["refined"]["rms_px"] for r in done]
        ratios_k = [
            r["given"]["rms_modulo_scale_px"] / r["refined"]["rms_modulo_scale_px"] for r in done
        ]
        summary[f"noise_{noise:g}"] = {
            "recordings": sum(r["noise_px"] == noise for r in rows),
            "refined": len(done),
            "median_given_px": float(np.median([r["given"]["rms_px"] for r in done])),
            "median_refined_px": float(np.median([r["refined"]["rms_px"] for r in done])),
            "min_ratio": float(min(ratios)),
            "min_ratio_modulo_scale": float(min(ratios_k)),
        }
        print(f"noise {noise:g} px: {summary[f'noise_{noise:g}']}")
    write_results(
        args.out,
        "calib_refine.json",
        "calib_refine",
        {"pct": args.pct, "summary": summary, "results": rows},
    )


if __name__ == "__main__":
    main()
