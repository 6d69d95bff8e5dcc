"""Benchmark: rendering, tracking and the in-process rendered loop. Prints, writes JSON.

    python benchmarks/bench_render_track.py [--scenario paper] [--repeats 30] [--blocks 5]
                                            [--out DIR]

Figures: rendering one 640 x 640 mono frame, as a ratio to one bare ``cv2.remap`` of the same
size from the same atlas measured in the same run (target 3x); one tracking step (LK on 200
features with the forward-backward check, plus the geometric verification); and the frame
rate of the whole in-process loop (render -> track -> control -> kinematics).
"""

from __future__ import annotations

import argparse
import copy
import math
import time

import cv2
import numpy as np

from episervo.tracking import PanoramicTracker
from episervo.tracking.flow import lk
from episervo_sim.render import CatadioptricRenderer, build_scene
from episervo_sim.runner import run_scenario
from episervo_sim.scenario import load_scenario
from episervo_sim.world import hall_scene
from _results import write_results  # noqa: E402


def median_ms(fn, repeats: int) -> tuple[float, float]:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ts)), float(np.percentile(ts, 90))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="frames per block")
    ap.add_argument("--blocks", type=int, default=5, help="alternating measurement blocks")
    ap.add_argument("--loop-time", type=float, default=10.0, help="simulated seconds of loop")
    ap.add_argument("--scenario", default="paper", help="the world and camera (e.g. warehouse)")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    cam = sc.camera.build()
    scene = build_scene(hall_scene(sc.world))
    rend = CatadioptricRenderer(cam, scene, sc.camera.height)
    res = {}
    n = args.repeats * args.blocks
    # a robot moving from near the start (paper: 10, 7, 0.7 as before)
    x0, y0, th0 = (10.0, 7.0, 0.7) if args.scenario == "paper" else sc.start
    poses = [(x0 - 0.01 * i, y0 - 0.007 * i, th0 - 0.01 * i) for i in range(n)]
    # the yardstick: one bare remap of the same size from the same atlas (random coordinates)
    rng = np.random.default_rng(0)
    h, w = scene.atlas_gray.shape
    mx = (rng.random((cam.height, cam.width)) * (w - 1)).astype(np.float32)
    my = (rng.random((cam.height, cam.width)) * (h - 1)).astype(np.float32)
    # the same with the realistic imperfections (noise, exposure, vignetting, defocus, motion
    # blur, JPEG, the run's lighting, people, body and mast), a frame of a moving robot
    from episervo_sim.render.realism import PRESETS
    from episervo_sim.virtual_camera import VirtualCamera

    vcam = VirtualCamera(sc.with_realism(PRESETS["realistic"]))
    # a shared machine drifts: the three are measured in alternating blocks, each block's
    # ratios from its own medians, and the figure is the median block
    blocks: dict[str, list] = {"render": [], "remap": [], "realistic": []}
    for b in range(args.blocks):
        block = poses[b * args.repeats : (b + 1) * args.repeats]  # a robot moving on
        it = iter(block)
        blocks["render"].append(median_ms(lambda: rend.render(next(it)), args.repeats))
        blocks["remap"].append(
            median_ms(lambda: cv2.remap(scene.atlas_gray, mx, my, cv2.INTER_LINEAR), args.repeats)
        )
        it = iter(block)
        blocks["realistic"].append(median_ms(lambda: vcam.image(next(it)), args.repeats))
    r_render = [a[0] / m[0] for a, m in zip(blocks["render"], blocks["remap"])]
    r_real = [a[0] / m[0] for a, m in zip(blocks["realistic"], blocks["remap"])]
    mid = int(np.argsort(r_render)[len(r_render) // 2])
    res["render_mono_ms"] = blocks["render"][mid]
    res["remap_ms"] = blocks["remap"][mid]
    res["render_over_remap"] = float(np.median(r_render))
    res["render_over_remap_blocks"] = [round(r, 3) for r in r_render]
    res["render_realistic_ms"] = blocks["realistic"][mid]
    res["realistic_over_remap"] = float(np.median(r_real))
    res["realistic_over_remap_blocks"] = [round(r, 3) for r in r_real]
    rend_c = CatadioptricRenderer(cam, scene, sc.camera.height, colour=True)
    it = iter(poses * 2)
    res["render_bgr_ms"] = median_ms(lambda: rend_c.render(next(it)), args.repeats)

    desired = rend.render(sc.goal)
    trk = PanoramicTracker(cam, desired)
    # two frames half way to the goal (paper: 6, -3, 0.4 as before), 3 cm and 0.01 rad apart
    if args.scenario == "paper":
        pa = (6.0, -3.0, 0.4)
    else:
        pa = tuple(0.5 * (s + g) for s, g in zip(sc.start, sc.goal))
    a = rend.render(pa)
    b = rend.render((pa[0] - 0.03, pa[1] + 0.015, pa[2] - 0.01))
    m = trk.step(a)
    # 200 features: the verified pairs, padded to 200 with copies shifted by a third of a pixel
    reps = int(math.ceil(200 / max(1, m.n)))
    pts = np.concatenate([trk.tracks.px + 0.33 * k for k in range(reps)])[:200]
    md = np.concatenate([trk.desired_kp[trk.tracks.ids]] * reps)[:200]

    def lk_step():
        p1, ok, _ = lk(trk.config, a, b, pts, None)
        trk._verify(md[ok], p1[ok])

    res["lk200_fb_verify_ms"] = median_ms(lk_step, args.repeats)

    def tracker_step():
        t2 = copy.copy(trk)
        t2.tracks, t2._prev = trk.tracks.copy(), a
        t2.step(b)

    res["tracker_step_ms"] = median_ms(tracker_step, args.repeats)
    res["tracker_step_pairs"] = int(m.n)
    res["initial_match_ms"] = median_ms(lambda: (trk.reset(), trk.step(a)), 5)

    run = run_scenario(sc.with_run(features="rendered", max_time_s=args.loop_time))
    steps, wall = run.metrics["steps"], run.metrics["wall_time_s"]
    res["rendered_loop_fps"] = steps / wall
    res["rendered_loop_steps"] = steps
    ideal = run_scenario(sc.with_run(max_time_s=args.loop_time))
    res["ideal_loop_fps"] = ideal.metrics["steps"] / ideal.metrics["wall_time_s"]

    print(
        f"render 640x640 mono   median {res['render_mono_ms'][0]:6.2f} ms  "
        f"p90 {res['render_mono_ms'][1]:6.2f} ms   = {res['render_over_remap']:.2f} x one "
        f"cv2.remap ({res['remap_ms'][0]:.2f} ms, same run; target 3x; blocks "
        f"{res['render_over_remap_blocks']})"
    )
    print(f"render 640x640 bgr    median {res['render_bgr_ms'][0]:6.2f} ms")
    print(
        f"render + realistic    median {res['render_realistic_ms'][0]:6.2f} ms  "
        f"= {res['realistic_over_remap']:.2f} x one cv2.remap (target 6x; blocks "
        f"{res['realistic_over_remap_blocks']})"
    )
    print(
        f"LK 200 pts + FB + E   median {res['lk200_fb_verify_ms'][0]:6.2f} ms  "
        f"p90 {res['lk200_fb_verify_ms'][1]:6.2f} ms   (target <= 10 ms)"
    )
    print(
        f"tracker step ({res['tracker_step_pairs']} pairs) median "
        f"{res['tracker_step_ms'][0]:6.2f} ms"
    )
    print(f"initial match (SIFT)  median {res['initial_match_ms'][0]:6.1f} ms")
    print(
        f"in-process loop: rendered {res['rendered_loop_fps']:.1f} frames/s, "
        f"ideal {res['ideal_loop_fps']:.0f} frames/s (simulated rate 30 Hz)"
    )
    name = "render_track.json" if args.scenario == "paper" else f"render_track-{args.scenario}.json"
    res["scenario"] = args.scenario
    write_results(args.out, name, "render_track", {"results": res})


if __name__ == "__main__":
    main()
