"""Benchmark: recordings at scale. Prints, writes JSON.

    python benchmarks/bench_recording.py [--size-mb 1000] [--out DIR]

Writes a recording of about ``--size-mb`` megabytes (640 x 640 noise images, which zstd
cannot shrink, with odometry between them, as a 30 Hz run would), then measures:
- `episervo info` on it (from the summary), and `info --verify` (every chunk read), in
  seconds;
- the peak memory (max RSS) of `episervo export foxglove` on it, in a child process, next
  to the peak of a child that only imports the project (the baseline).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from episervo.messages import ImageMsg, OdometryMsg  # noqa: E402
from episervo.recording import McapRecorder, recording_info  # noqa: E402
from _results import write_results  # noqa: E402


def child_peak_mb(code: str) -> tuple[float, float]:
    """(seconds, peak RSS in MB) of a fresh Python child running ``code``: its own VmHWM at
    exit (ru_maxrss would include the parent's memory at the fork)."""
    t0 = time.perf_counter()
    tail = "; print(open('/proc/self/status').read().split('VmHWM:')[1].split()[0])"
    out = subprocess.run(
        [sys.executable, "-c", code + tail], check=True, cwd=ROOT, capture_output=True, text=True
    )
    return time.perf_counter() - t0, int(out.stdout.split()[-1]) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-mb", type=float, default=1000.0)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="episervo-bench-rec-"))
    src = tmp / "big.mcap"
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (640, 640), dtype=np.uint8) for _ in range(8)]
    n = int(args.size_mb * 1e6 / (640 * 640))
    t0 = time.perf_counter()
    r = McapRecorder(src)
    for i in range(n):
        t = 1_800_000_000_000_000_000 + i * 33_333_333
        r.write(
            "episervo/b/camera/image", ImageMsg.from_array(frames[i % 8], t / 1e9, i).encode(), t
        )
        r.write(
            "episervo/b/base/odom",
            OdometryMsg(
                stamp=t / 1e9,
                seq=i,
                x=0,
                y=0,
                theta=0,
                vx=0,
                vy=0,
                omega=0,
                estop=False,
                timed_out=False,
            ).encode(),
            t + 1,
        )
        if i % 500 == 0:
            print(f"\rwriting {i}/{n} images", end="", flush=True)
    r.close()
    size_mb = src.stat().st_size / 1e6
    print(f"\rwrote {size_mb:.0f} MB ({n} images) in {time.perf_counter() - t0:.1f} s")
    res: dict = {"size_mb": size_mb, "images": n}
    t0 = time.perf_counter()
    info = recording_info(src)
    res["info_s"] = time.perf_counter() - t0
    assert info["messages"] == 2 * n, info["messages"]
    t0 = time.perf_counter()
    recording_info(src, verify=True)
    res["info_verify_s"] = time.perf_counter() - t0
    _, base = child_peak_mb("import episervo.foxglove, episervo.recording")
    dst = tmp / "fox.mcap"
    code = (
        "from episervo.foxglove import export_foxglove; "
        f"export_foxglove({str(src)!r}, {str(dst)!r})"
    )
    res["export_s"], res["export_peak_rss_mb"] = child_peak_mb(code)
    res["import_peak_rss_mb"] = base
    print(f"info (summary)   {res['info_s']:.3f} s for {size_mb:.0f} MB (target < 1 s)")
    print(f"info --verify    {res['info_verify_s']:.1f} s")
    print(
        f"export foxglove  {res['export_s']:.1f} s, peak RSS {res['export_peak_rss_mb']:.0f} MB "
        f"(importing alone: {base:.0f} MB; target < 300 MB)"
    )
    for p in (src, dst):
        p.unlink(missing_ok=True)
    write_results(args.out, "recording.json", "recording", {"results": res})


if __name__ == "__main__":
    main()
