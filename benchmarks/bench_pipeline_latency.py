"""Benchmark: end-to-end latency of the Zenoh pipeline vs bare Zenoh, and the lockstep run.

    python benchmarks/bench_pipeline_latency.py [--frames 300] [--out DIR]

1. Pipeline, realtime: this process acts as the camera -- it serves the calibration and
   publishes 640 x 640 mono images of the paper run at 30 Hz; the tracker and controller run
   as separate processes. Latency = time from an image's publication to the arrival of the
   command with the same seq (both read on this process's monotonic clock).
2. Compute: the same tracker and controller steps on the same images, in this process.
3. Bare Zenoh, same run: the same topology with minimal forwarding processes -- image-size
   payload to hop 1, a matches-size payload to hop 2, a command-size payload back.
Transport overhead = pipeline latency - compute (the services' own step timings, reported in
their status); target <= 1.5 x the bare chain.
4. The lockstep paper run (deploy/sim.toml): wall time and its ratio to simulated time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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
from episervo.messages import CalibrationMsg, ImageMsg, MatchesMsg, TwistMsg  # noqa: E402
from episervo.tracking import PanoramicTracker  # noqa: E402
from episervo.transport import Keys, ZenohOptions, zenoh_config  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_alive(session, pattern: str, n: int, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        found = [r for r in session.liveliness().get(pattern, timeout=1.0) if r.ok is not None]
        if len(found) >= n:
            return
        time.sleep(0.1)
    raise RuntimeError(f"only {len(found)} of {n} processes alive on {pattern}")


def stats(ms: list[float]) -> dict:
    a = np.array(ms)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "n": int(len(a))}


def paper_images(n: int):
    from sim.render import CatadioptricRenderer, build_scene
    from sim.runner import run_scenario
    from sim.scenario import load_scenario
    from sim.world import hall_scene

    sc = load_scenario("paper")
    cam = sc.camera.build()
    rend = CatadioptricRenderer(cam, build_scene(hall_scene(sc.world)), sc.camera.height)
    run = run_scenario(sc.with_run(max_time_s=n / 30.0 + 1))    # a realistic path (ideal run)
    poses = [(r[1], r[2], r[3]) for r in run.rows][:n]
    return cam, rend.render(sc.goal), [rend.render(p) for p in poses]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--skip-lockstep", action="store_true")
    args = ap.parse_args()
    cam, desired, images = paper_images(args.frames)
    tmp = Path(tempfile.mkdtemp(prefix="episervo-bench-"))
    cv2.imwrite(str(tmp / "desired.png"), desired)
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    router = zenoh.open(zenoh_config(ZenohOptions(connect=(), listen=(ep,), mode="router")))
    res: dict = {"frames": args.frames, "payload_bytes": int(images[0].size)}
    procs = []
    try:
        me = zenoh.open(zenoh_config(ZenohOptions(connect=(ep,))))
        keys = Keys("bench")
        calib = CalibrationMsg.from_camera(cam, 0.0, 1.0)
        q = me.declare_queryable(keys.calibration, lambda qq: qq.reply(keys.calibration,
                                                                       calib.encode()))
        common = ["--connect", ep, "--robot", "bench", "--log-level", "warning"]
        procs += [subprocess.Popen([sys.executable, "-m", "services.tracker", "--desired",
                                    str(tmp / "desired.png"), *common], env=env),
                  subprocess.Popen([sys.executable, "-m", "services.controller", *common],
                                   env=env)]
        wait_alive(me, "episervo/bench/alive/*", 2)
        # 1. the pipeline, realtime at 30 Hz
        sent: dict[int, float] = {}
        lat: list[float] = []
        lock = threading.Lock()

        def on_cmd(smp):
            m = TwistMsg.decode(smp.payload.to_bytes())
            t = time.monotonic()
            with lock:
                if m.seq in sent:
                    lat.append((t - sent.pop(m.seq)) * 1e3)

        sub = me.declare_subscriber(keys.cmd_vel, on_cmd)
        pub = me.declare_publisher(keys.image)
        time.sleep(1.0)        # let the tracker fetch the calibration (it polls 0.2 s)
        nxt = time.monotonic()
        for k, img in enumerate(images, 1):
            msg = ImageMsg.from_array(img, time.time(), k).encode()
            with lock:
                sent[k] = time.monotonic()
            pub.put(msg)
            nxt += 1 / 30
            time.sleep(max(0.0, nxt - time.monotonic()))
        end = time.monotonic() + 2.0
        while time.monotonic() < end and sent:
            time.sleep(0.01)
        sub.undeclare()
        res["pipeline"] = stats(lat) | {"answered": len(lat)}
        from services.tools import status

        st = status(ZenohOptions(connect=(ep,), robot="bench"))
        res["in_service"] = {"tracker_step_ms_p50": st.get("tracker", {}).get("step_ms_p50"),
                             "tracker_queue_ms_p50": st.get("tracker", {}).get("queue_ms_p50"),
                             "controller_step_ms_p50": st.get("controller", {}).get(
                                 "step_ms_p50")}
        # 2. compute of the same steps in this process
        trk = PanoramicTracker(cam, desired)
        ctrl = EpipolarController(cam, ControllerConfig())
        comp = []
        for img in images:
            t0 = time.perf_counter()
            m = trk.step(img)
            order = np.argsort(m.ids)
            ctrl.step(m.desired_px[order], m.current_px[order], 1 / 30, ids=m.ids[order])
            MatchesMsg(0.0, 0, m.status.value, m.reason, m.ids, m.desired_px, m.current_px,
                       m.quality.astype(np.float32)).encode()
            comp.append((time.perf_counter() - t0) * 1e3)
        res["compute"] = stats(comp)
        # 3. bare Zenoh, same topology: big -> hop1 -> small -> hop2 -> small -> back
        for a, b, pad in (("bare/img", "bare/matches", 4000), ("bare/matches", "bare/cmd", 80)):
            procs.append(subprocess.Popen([sys.executable, str(ROOT / "benchmarks" / "_echo.py"),
                                           ep, a, b, str(pad)], env=env))
        wait_alive(me, "bench/alive/*", 2)
        bare: list[float] = []
        got = {}

        def on_bare(smp):
            k = int.from_bytes(smp.payload.to_bytes()[:8], "little")
            t = time.monotonic()
            with lock:
                if k in got:
                    bare.append((t - got.pop(k)) * 1e3)

        sub = me.declare_subscriber("bare/cmd", on_bare)
        pub2 = me.declare_publisher("bare/img")
        time.sleep(0.5)
        payload = bytearray(images[0].size + 100)
        nxt = time.monotonic()
        for k in range(1, args.frames + 1):
            payload[:8] = k.to_bytes(8, "little")
            with lock:
                got[k] = time.monotonic()
            pub2.put(bytes(payload))
            nxt += 1 / 30
            time.sleep(max(0.0, nxt - time.monotonic()))
        time.sleep(0.5)
        sub.undeclare()
        res["bare_zenoh_chain"] = stats(bare)
        ins = res["in_service"]
        in_service = (ins["tracker_step_ms_p50"] or 0.0) + (ins["controller_step_ms_p50"] or 0.0)
        # compute = what the services themselves measured around their steps (the same code
        # on the same machine, but under the services' real contention); the in-process
        # figure is kept beside it
        overhead = res["pipeline"]["p50_ms"] - in_service
        res["compute_in_service_p50_ms"] = in_service
        res["transport_overhead_p50_ms"] = overhead
        res["overhead_vs_bare_p50"] = overhead / res["bare_zenoh_chain"]["p50_ms"]
        res["overhead_vs_bare_p50_inprocess_compute"] = (
            (res["pipeline"]["p50_ms"] - res["compute"]["p50_ms"])
            / res["bare_zenoh_chain"]["p50_ms"])
        q.undeclare()
        me.close()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        router.close()
    if not args.skip_lockstep:
        from services.launcher import launch

        text = (ROOT / "deploy" / "sim.toml").read_text().replace("7447", str(free_port()))
        lf = tmp / "sim.toml"
        lf.write_text(text)
        launch(str(lf), out=str(tmp / "lockstep"), quiet=True)
        m = json.loads((tmp / "lockstep" / "metrics.json").read_text())
        res["lockstep"] = {"converged": m["converged"], "sim_time_s": m["sim_time_s"],
                           "wall_time_s": m["wall_time_s"],
                           "wall_per_sim": m["wall_time_s"] / m["sim_time_s"]}
    p, c, b = res["pipeline"], res["compute"], res["bare_zenoh_chain"]
    print(f"pipeline image -> command: p50 {p['p50_ms']:.2f} ms, p99 {p['p99_ms']:.2f} ms "
          f"({p['answered']}/{args.frames} answered)")
    print(f"compute (tracker + controller + encode): p50 {c['p50_ms']:.2f} ms, "
          f"p99 {c['p99_ms']:.2f} ms")
    ins = res["in_service"]
    print(f"inside the services: tracker step p50 {ins['tracker_step_ms_p50']:.2f} ms, "
          f"waiting for the worker p50 {ins['tracker_queue_ms_p50']:.2f} ms, controller step "
          f"p50 {ins['controller_step_ms_p50']:.2f} ms")
    print(f"bare Zenoh, same 3 hops and payloads: p50 {b['p50_ms']:.2f} ms, "
          f"p99 {b['p99_ms']:.2f} ms")
    print(f"transport overhead p50 (latency - in-service compute) "
          f"{res['transport_overhead_p50_ms']:.2f} ms = {res['overhead_vs_bare_p50']:.2f} x bare "
          f"(target <= 1.5); with the in-process compute instead: "
          f"{res['overhead_vs_bare_p50_inprocess_compute']:.2f} x")
    if "lockstep" in res:
        ls = res["lockstep"]
        print(f"lockstep paper run: {ls['sim_time_s']:.1f} s simulated in {ls['wall_time_s']:.1f}"
              f" s wall ({ls['wall_per_sim']:.2f} wall s per simulated s)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"benchmark": "pipeline_latency", "machine": platform.machine(), "results": res}
    (out / "pipeline_latency.json").write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out / 'pipeline_latency.json'}")


if __name__ == "__main__":
    main()
