"""Benchmark: the secure deployment (TLS, mutual authentication, access control) beside the
plain loopback setup, both measured in one run.

    python benchmarks/bench_secure.py [--pings 300] [--images 100] [--rounds 3] [--no-run]
                                      [--out DIR]

1. Round trip through the router. This process (camera role) publishes on camera/image and
   an echo process (tracker role) answers each message on tracker/matches; both are Zenoh
   clients of one router. Payloads: 64 bytes (a command) and 409,600 bytes (a 640 x 640 mono
   image). Rounds alternate plain / secure on fresh routers, so both see the same load.
2. The paper run in realtime over Zenoh: deploy/sim-realtime.toml (plain) and the launch file
   of `episervo deploy init --sim` (secure): verdict, ground-truth error, wall time, image age.

Writes ``secure_vs_plain.json``. Figures move on a shared machine: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from episervo.deploy import init_deployment  # noqa: E402
from episervo.launch.isolation import free_port, tcp_host_port, wait_listening  # noqa: E402
from episervo.runtime import Node, ZenohOptions, install_signal_handlers  # noqa: E402
from _results import write_results  # noqa: E402


def echo_main(config: str | None, connect: str, robot: str) -> int:
    """The echo process: every camera/image payload back on tracker/matches."""
    stop = threading.Event()
    install_signal_handlers(stop)
    opt = ZenohOptions(connect=(connect,), config=config, robot=robot, mode="client")
    with Node("tracker", opt, stop) as node:
        pub = node.publisher(node.keys.matches)
        node.subscribe_bytes(node.keys.image, lambda k, data, t: pub.put_bytes(data))
        stop.wait()
    return 0


def round_trip(opt: ZenohOptions, echo_cmd: list[str], sizes: dict[str, int]) -> dict:
    """p50/p99 round-trip ms per payload size, one message in flight at a time."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    echo = subprocess.Popen(echo_cmd, env=env)
    got = threading.Event()
    out: dict[str, dict] = {}
    try:
        with Node("camera", opt, liveliness=False) as me:
            me.subscribe_bytes(me.keys.matches, lambda k, d, t: got.set())
            pub = me.publisher(me.keys.image)
            end = time.monotonic() + 60
            while "tracker" not in me.alive("tracker", 1.0):
                if echo.poll() is not None or time.monotonic() > end:
                    raise RuntimeError("the echo process did not come up")
            if not me.wait_matched([pub], 10):
                raise RuntimeError("no route to the echo process")
            for name, (size, n) in sizes.items():
                payload = os.urandom(size)
                ms = []
                for _ in range(n + 5):
                    got.clear()
                    t0 = time.perf_counter()
                    pub.put_bytes(payload)
                    if not got.wait(5.0):
                        raise RuntimeError(f"no echo of a {size}-byte message within 5 s")
                    ms.append((time.perf_counter() - t0) * 1e3)
                a = np.array(ms[5:])  # the first few warm the routes up
                out[name] = {
                    "bytes": size,
                    "n": n,
                    "p50_ms": float(np.percentile(a, 50)),
                    "p99_ms": float(np.percentile(a, 99)),
                }
    finally:
        echo.terminate()
        try:
            echo.wait(10)
        except subprocess.TimeoutExpired:
            echo.kill()
    return out


def measure_round(kind: str, tmp: Path, sizes: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    port = free_port()
    if kind == "secure":
        dep = init_deployment(tmp / f"deploy-{port}", "bench", sim=False, port=port)
        router_cmd = [
            sys.executable,
            "-m",
            "episervo_services.router",
            "--config",
            str(dep.node_config("router")),
        ]
        ep = dep.endpoints[0]
        me = ZenohOptions(connect=(ep,), config=str(dep.node_config("camera")), robot="bench")
        echo_cfg = ["--config", str(dep.node_config("tracker"))]
    else:
        ep = f"tcp/127.0.0.1:{port}"
        router_cmd = [sys.executable, "-m", "episervo_services.router", "--listen", ep]
        me = ZenohOptions(connect=(ep,), robot="bench", mode="client")
        echo_cfg = []
    router = subprocess.Popen(router_cmd, env=env)
    try:
        host, p = tcp_host_port(ep)
        if not wait_listening(host, p, 30, lambda: router.poll() is None):
            raise RuntimeError(f"the {kind} router did not listen")
        echo_cmd = [sys.executable, __file__, "--echo", "--connect", ep, *echo_cfg]
        return round_trip(me, echo_cmd, sizes)
    finally:
        router.terminate()
        router.wait(10)


def paper_run(kind: str, tmp: Path) -> dict:
    from episervo.launch import launch

    if kind == "secure":
        dep = init_deployment(tmp / "deploy-run", "sim", sim=True, port=free_port())
        path = dep.launch_file
    else:
        path = ROOT / "deploy" / "sim-realtime.toml"
    run = tmp / f"run-{kind}"
    t0 = time.monotonic()
    rc = launch(str(path), out=str(run), quiet=True, insecure=kind != "secure")
    wall = time.monotonic() - t0
    m = json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").exists() else {}
    return {
        "exit_status": rc,
        "verdict": m.get("verdict"),
        "converged": m.get("converged"),
        "position_error_mm": 1000 * m["position_error_m"] if m else None,
        "heading_error_deg": m.get("heading_error_deg"),
        "sim_time_s": m.get("sim_time_s"),
        "wall_s": wall,
        "timing": m.get("timing"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    ap.add_argument("--config", help=argparse.SUPPRESS)
    ap.add_argument("--pings", type=int, default=300, help="64-byte round trips per round")
    ap.add_argument("--images", type=int, default=100, help="image round trips per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-run", action="store_true", help="skip the two paper runs")
    ap.add_argument("--out", default="benchmarks/results")
    a = ap.parse_args()
    if a.echo:
        return echo_main(a.config, a.connect, "bench")
    sizes = {"command": (64, a.pings), "image": (640 * 640, a.images)}
    rounds: dict[str, list] = {"plain": [], "secure": []}
    with tempfile.TemporaryDirectory(prefix="bench-secure-") as td:
        tmp = Path(td)
        for i in range(a.rounds):
            for kind in ("plain", "secure"):
                r = measure_round(kind, tmp, sizes)
                rounds[kind].append(r)
                print(
                    f"round {i + 1} {kind:<6}: "
                    + ", ".join(
                        f"{k} p50 {v['p50_ms']:.3f} ms p99 {v['p99_ms']:.3f}" for k, v in r.items()
                    )
                )
        runs = {} if a.no_run else {k: paper_run(k, tmp) for k in ("plain", "secure")}
    summary = {}
    for name in sizes:
        p50 = {k: float(np.median([r[name]["p50_ms"] for r in rounds[k]])) for k in rounds}
        p99 = {k: float(np.median([r[name]["p99_ms"] for r in rounds[k]])) for k in rounds}
        summary[name] = {
            "plain_p50_ms": p50["plain"],
            "secure_p50_ms": p50["secure"],
            "ratio_p50": p50["secure"] / p50["plain"],
            "plain_p99_ms": p99["plain"],
            "secure_p99_ms": p99["secure"],
        }
        print(
            f"{name:<8} round trip p50: plain {p50['plain']:.3f} ms, secure {p50['secure']:.3f} "
            f"ms (x{p50['secure'] / p50['plain']:.2f}); p99 {p99['plain']:.3f} / "
            f"{p99['secure']:.3f} ms"
        )
    for k, r in runs.items():
        t = r.get("timing") or {}
        print(
            f"paper run {k:<6}: {r['verdict']}, converged {r['converged']}, "
            f"{r['position_error_mm']:.2f} mm, wall {r['wall_s']:.1f} s for "
            f"{r['sim_time_s']:.1f} s simulated; image age p50/p95 "
            f"{t.get('image_age_ms_p50')}/{t.get('image_age_ms_p95')} ms"
        )
    doc = {
        "platform": platform.platform(),
        "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "rounds": rounds,
        "round_trip": summary,
        "paper_runs": runs,
    }
    write_results(a.out, "secure_vs_plain.json", "secure_vs_plain", doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
