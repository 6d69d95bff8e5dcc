"""Benchmark: end-to-end latency of the Zenoh pipeline vs bare Zenoh, and the lockstep run.

    python benchmarks/bench_pipeline_latency.py [--frames 300] [--repeat 3] [--out DIR]

1. Pipeline, realtime: this process acts as the camera -- it serves the calibration and
   publishes 640 x 640 mono images of the paper run at 30 Hz; the tracker and controller run
   as separate processes. Latency = time from an image's publication to the arrival of the
   command with the same seq (both read on this process's monotonic clock).
2. Bare Zenoh, interleaved in the same run: half a period after each image, the same topology
   with minimal forwarding processes -- an image-size payload to hop 1, a matches-size payload
   to hop 2, a command-size payload back -- so both chains see the same machine load.
3. Transport overhead, per frame = that frame's latency - the compute the two services report
   for that frame (``compute_ms`` of its Matches and ControllerState messages); target: its
   p50 within 1.5 x the bare chain's p50. The same steps run in this process, for reference.
4. The lockstep paper run (deploy/sim.toml): wall time and its ratio to simulated time.

Steps 1-3 run ``--repeat`` times, each with fresh processes and router (one run's p50 moves by
10-20 % on a shared machine); the summary gives the median, min and max over the runs.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from episervo.control import ControllerConfig, EpipolarController  # noqa: E402
from episervo.messages import (
    CalibrationMsg,
    ControllerStateMsg,
    ImageMsg,  # noqa: E402
    MatchesMsg,
    TwistMsg,
)
from episervo.tracking import PanoramicTracker  # noqa: E402
from episervo.runtime import Keys, ZenohOptions, zenoh_config  # noqa: E402
from _results import write_results  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def check_running(procs) -> None:
    dead = [(" ".join(map(str, p.args[1:3])), p.returncode) for p in procs if p.poll() is not None]
    if dead:
        raise RuntimeError(f"a benchmark process exited early: {dead}")


def wait_alive(session, pattern: str, n: int, procs, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        check_running(procs)
        found = [r for r in session.liveliness().get(pattern, timeout=1.0) if r.ok is not None]
        if len(found) >= n:
            return
        time.sleep(0.1)
    raise RuntimeError(f"only {len(found)} of {n} processes alive on {pattern}")


def wait_calibrated(ep: str, procs, timeout: float = 30.0) -> None:
    """Until the tracker and the controller have fetched the calibration (their status then
    carries their own fields)."""
    from episervo_services.tools import status

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        check_running(procs)
        st = status(ZenohOptions(connect=(ep,), robot="bench"))
        if "has_desired" in st.get("tracker", {}) and "phase" in st.get("controller", {}):
            return
        time.sleep(0.1)
    raise RuntimeError("tracker or controller never got the calibration")


def stats(ms: list[float]) -> dict:
    a = np.array(ms)
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "n": int(len(a)),
    }


def paper_images(n: int):
    from episervo_sim.render import CatadioptricRenderer, build_scene
    from episervo_sim.runner import run_scenario
    from episervo_sim.scenario import load_scenario
    from episervo_sim.world import hall_scene

    sc = load_scenario("paper")
    cam = sc.camera.build()
    rend = CatadioptricRenderer(cam, build_scene(hall_scene(sc.world)), sc.camera.height)
    run = run_scenario(sc.with_run(max_time_s=n / 30.0 + 1))  # a realistic path (ideal run)
    poses = [(r[1], r[2], r[3]) for r in run.rows][:n]
    return cam, rend.render(sc.goal), [rend.render(p) for p in poses]


def measure_pipeline(cam, desired, images, tmp: Path) -> dict:
    """Steps 1-3 once, with a fresh router, services and bare forwarders."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    router = zenoh.open(zenoh_config(ZenohOptions(connect=(), listen=(ep,), mode="router")))
    res: dict = {}
    procs: list = []
    opened: list = []  # sessions to close on any exit (else the interpreter can hang)
    echo_stats = {hop: tmp / f"echo_{port}_{hop}.json" for hop in ("hop1", "hop2")}
    try:
        me = zenoh.open(zenoh_config(ZenohOptions(connect=(ep,))))
        opened.append(me)
        keys = Keys("bench")
        calib = CalibrationMsg.from_camera(cam, 0.0, 1.0)
        q = me.declare_queryable(
            keys.calibration, lambda qq: qq.reply(keys.calibration, calib.encode())
        )
        common = ["--connect", ep, "--robot", "bench", "--log-level", "warning"]
        procs += [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "episervo_services.tracker",
                    "--desired",
                    str(tmp / "desired.png"),
                    *common,
                ],
                env=env,
            ),
            subprocess.Popen(
                [sys.executable, "-m", "episervo_services.controller", *common], env=env
            ),
        ]
        for hop, a, b, pad in (
            ("hop1", "bare/img", "bare/matches", 4000),
            ("hop2", "bare/matches", "bare/cmd", 80),
        ):
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        str(ROOT / "benchmarks" / "_echo.py"),
                        ep,
                        a,
                        b,
                        str(pad),
                        str(echo_stats[hop]),
                    ],
                    env=env,
                )
            )
        wait_alive(me, "episervo/bench/alive/*", 2, procs)
        wait_alive(me, "bench/alive/*", 2, procs)
        # per seq: publication time, command arrival, the two services' own compute
        sent: dict[int, float] = {}
        lat: dict[int, float] = {}
        trk_ms: dict[int, float] = {}
        ctl_ms: dict[int, float] = {}
        bare_sent: dict[int, float] = {}
        bare: dict[int, float] = {}
        lock = threading.Lock()

        def on_cmd(smp):
            t = time.monotonic()
            m = TwistMsg.decode(smp.payload.to_bytes())
            with lock:
                if m.seq in sent:
                    lat[m.seq] = (t - sent[m.seq]) * 1e3

        def on_bare(smp):
            t = time.monotonic()
            k = int.from_bytes(smp.payload.to_bytes()[:8], "little")
            with lock:
                if k in bare_sent:
                    bare[k] = (t - bare_sent[k]) * 1e3

        # the middle hop of both chains has the same passive observer: it keeps the payload
        # and decodes it after the run (the router then fans out to two subscribers in both)
        raw_matches: list[bytes] = []
        raw_states: list[bytes] = []
        raw_bare_mid: list[bytes] = []
        subs = [
            me.declare_subscriber(keys.cmd_vel, on_cmd),
            me.declare_subscriber(
                keys.matches, lambda smp: raw_matches.append(smp.payload.to_bytes())
            ),
            me.declare_subscriber(
                "bare/matches", lambda smp: raw_bare_mid.append(smp.payload.to_bytes())
            ),
            me.declare_subscriber(
                keys.state, lambda smp: raw_states.append(smp.payload.to_bytes())
            ),
            me.declare_subscriber("bare/cmd", on_bare),
        ]
        pub = me.declare_publisher(keys.image)
        pub_bare = me.declare_publisher("bare/img")
        wait_calibrated(ep, procs)
        # the pipeline at 30 Hz; the bare chain half a period after each image, so both see
        # the same machine load (the pipeline answers in well under half a period)
        bare_payload = bytearray(images[0].size + 100)
        period = 1 / 30
        nxt = time.monotonic()
        for k, img in enumerate(images, 1):
            msg = ImageMsg.from_array(img, time.time(), k).encode()
            with lock:
                sent[k] = time.monotonic()
            pub.put(msg)
            bare_payload[:8] = k.to_bytes(8, "little")
            b = bytes(bare_payload)
            time.sleep(max(0.0, nxt + period / 2 - time.monotonic()))
            with lock:
                bare_sent[k] = time.monotonic()
            pub_bare.put(b)
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        end = time.monotonic() + 2.0
        while time.monotonic() < end and (len(lat) < len(sent) or len(bare) < len(bare_sent)):
            time.sleep(0.01)
        for sub in subs:
            sub.undeclare()
        for raw, cls, into in (
            (raw_matches, MatchesMsg, trk_ms),
            (raw_states, ControllerStateMsg, ctl_ms),
        ):
            for b in raw:
                m = cls.decode(b)
                if m.compute_ms is not None:
                    into[m.seq] = m.compute_ms
        both = [k for k in lat if k in trk_ms and k in ctl_ms]
        res["pipeline"] = stats(list(lat.values())) | {"answered": len(lat), "sent": len(sent)}
        res["compute_in_service"] = stats([trk_ms[k] + ctl_ms[k] for k in both]) | {
            "tracker_p50_ms": float(np.median([trk_ms[k] for k in both])),
            "controller_p50_ms": float(np.median([ctl_ms[k] for k in both])),
        }
        res["transport_overhead"] = stats([lat[k] - trk_ms[k] - ctl_ms[k] for k in both])
        res["bare_zenoh_chain"] = stats(list(bare.values()))
        res["overhead_vs_bare_p50"] = (
            res["transport_overhead"]["p50_ms"] / res["bare_zenoh_chain"]["p50_ms"]
        )
        res["overhead_vs_bare_p99"] = (
            res["transport_overhead"]["p99_ms"] / res["bare_zenoh_chain"]["p99_ms"]
        )
        # where the overhead goes: the services' own time outside their steps (decoding,
        # validation, encoding, publishing; p50 per frame from their status) and the rest,
        # the Zenoh hops themselves
        from episervo_services.tools import status

        st = status(ZenohOptions(connect=(ep,), robot="bench"))
        io = {n: st.get(n, {}).get("io_ms_p50") for n in ("tracker", "controller")}
        res["services_io_p50_ms"] = io
        # frames without a command: passed over by the tracker while it was busy, or lost
        res["tracker_counters"] = st.get("tracker", {}).get("counters", {})
        if None not in io.values():
            hops = res["transport_overhead"]["p50_ms"] - sum(io.values())
            res["hops_p50_ms"] = hops
            res["hops_vs_bare_p50"] = hops / res["bare_zenoh_chain"]["p50_ms"]
        q.undeclare()
    finally:
        for sess in opened:
            sess.close()
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        router.close()
    # the bare forwarders' own time per message (payload read + put), beside the services'
    res["bare_forwarders_p50_ms"] = {
        hop: json.loads(f.read_text())["p50_ms"] for hop, f in echo_stats.items() if f.exists()
    }
    return res


def compute_in_process(cam, desired, images) -> dict:
    """The same tracker and controller steps in this process, for reference."""
    trk = PanoramicTracker(cam, desired)
    ctrl = EpipolarController(cam, ControllerConfig())
    comp = []
    for img in images:
        t0 = time.perf_counter()
        m = trk.step(img)
        order = np.argsort(m.ids)
        ctrl.step(m.desired_px[order], m.current_px[order], 1 / 30, ids=m.ids[order])
        comp.append((time.perf_counter() - t0) * 1e3)
    return stats(comp)


def lockstep_run(tmp: Path) -> dict:
    """Step 4: the paper scenario of deploy/sim.toml in lockstep, on a free port."""
    from episervo.launch import launch

    launch(str(ROOT / "deploy" / "sim.toml"), out=str(tmp / "lockstep"), quiet=True, insecure=True)
    m = json.loads((tmp / "lockstep" / "metrics.json").read_text())
    return {
        "converged": m["converged"],
        "sim_time_s": m["sim_time_s"],
        "wall_time_s": m["wall_time_s"],
        "wall_per_sim": m["wall_time_s"] / m["sim_time_s"],
    }


def print_run(i: int, r: dict) -> None:
    p, o, b, c = (
        r["pipeline"],
        r["transport_overhead"],
        r["bare_zenoh_chain"],
        r["compute_in_service"],
    )
    skipped = r["tracker_counters"].get("frames_skipped", 0)
    print(
        f"run {i}: image -> command p50 {p['p50_ms']:.2f} ms, p99 {p['p99_ms']:.2f} ms "
        f"({p['answered']}/{p['sent']} answered; the tracker passed over {skipped} frames "
        f"that came while it was busy)"
    )
    print(
        f"  compute in the services per frame: p50 {c['p50_ms']:.2f} ms (tracker "
        f"{c['tracker_p50_ms']:.2f}, controller {c['controller_p50_ms']:.2f})"
    )
    print(
        f"  transport overhead (latency - that frame's compute): p50 {o['p50_ms']:.2f} ms, "
        f"p99 {o['p99_ms']:.2f} ms; bare Zenoh chain: p50 {b['p50_ms']:.2f} ms, p99 "
        f"{b['p99_ms']:.2f} ms -> {r['overhead_vs_bare_p50']:.2f} x bare (p99 "
        f"{r['overhead_vs_bare_p99']:.2f} x)"
    )
    if "hops_p50_ms" in r:
        io, bf = r["services_io_p50_ms"], r["bare_forwarders_p50_ms"]
        print(
            f"  the services' own decode/encode/publish: tracker {io['tracker']:.2f} ms, "
            f"controller {io['controller']:.2f} ms (the bare forwarders' read + put: "
            f"{bf.get('hop1', float('nan')):.2f}, {bf.get('hop2', float('nan')):.2f} ms); "
            f"the rest, the Zenoh hops: {r['hops_p50_ms']:.2f} ms"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3, help="pipeline runs (fresh processes)")
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--skip-lockstep", action="store_true")
    args = ap.parse_args()
    if args.frames < 10 or args.repeat < 1:
        ap.error("need --frames >= 10 and --repeat >= 1")
    cam, desired, images = paper_images(args.frames)
    tmp = Path(tempfile.mkdtemp(prefix="episervo-bench-"))
    cv2.imwrite(str(tmp / "desired.png"), desired)
    res: dict = {"frames": args.frames, "payload_bytes": int(images[0].size), "runs": []}
    for i in range(1, args.repeat + 1):
        r = measure_pipeline(cam, desired, images, tmp)
        res["runs"].append(r)
        print_run(i, r)
    ratios = [r["overhead_vs_bare_p50"] for r in res["runs"]]
    res["overhead_vs_bare_p50"] = {
        "median": float(np.median(ratios)),
        "min": min(ratios),
        "max": max(ratios),
        "target": 1.5,
    }
    res["compute_in_process"] = compute_in_process(cam, desired, images)
    ov = res["overhead_vs_bare_p50"]
    print(
        f"overhead / bare, p50, over {args.repeat} runs: median {ov['median']:.2f} x, "
        f"min {ov['min']:.2f}, max {ov['max']:.2f} (target <= 1.5); the same steps in one "
        f"process: p50 {res['compute_in_process']['p50_ms']:.2f} ms"
    )
    if not args.skip_lockstep:
        ls = res["lockstep"] = lockstep_run(tmp)
        print(
            f"lockstep paper run: {ls['sim_time_s']:.1f} s simulated in {ls['wall_time_s']:.1f}"
            f" s wall ({ls['wall_per_sim']:.2f} wall s per simulated s)"
        )
    write_results(args.out, "pipeline_latency.json", "pipeline_latency", {"results": res})


if __name__ == "__main__":
    main()
