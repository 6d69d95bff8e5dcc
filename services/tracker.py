"""Feature tracker service: desired image + camera images -> matched pairs.

The desired image comes from a file (``--desired``) or is taught: a message on
``.../tracker/teach`` makes the next camera image the desired one (``episervo teach``).
Heavy work runs on a worker thread that always takes the newest frame (Zenoh callbacks
must stay short); in lockstep every frame is the newest.
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

from episervo.messages import ImageMsg, MatchesMsg, TeachMsg
from episervo.tracking import PanoramicTracker

from episervo.transport import (Service, ZenohOptions, base_parser, fetch_calibration, log,
                                run_entry)


@dataclass(frozen=True)
class TrackerServiceConfig:
    desired: str | None = None
    seed: int = 0
    calibration_timeout_s: float = 30.0


def main(cfg: TrackerServiceConfig, opt: ZenohOptions,
         stop: threading.Event | None = None) -> int:
    with Service("tracker", opt, stop) as svc:
        cam = fetch_calibration(svc, cfg.calibration_timeout_s)
        if cam is None:
            log.error("tracker: no calibration on %s", svc.keys.calibration)
            return 1
        tracker = None
        if cfg.desired:
            img = cv2.imread(cfg.desired, cv2.IMREAD_GRAYSCALE)
            if img is None:
                log.error("tracker: cannot read desired image %s", cfg.desired)
                return 2
            tracker = PanoramicTracker(cam, img, seed=cfg.seed)
            log.info("tracker: desired image %s, %d features", cfg.desired,
                     len(tracker.desired_kp))
        slot: dict = {}
        cond = threading.Condition()
        teach = threading.Event()

        work_ms: list[float] = []
        wait_ms: list[float] = []
        m_received: dict[int, float] = {}

        def on_image(m: ImageMsg) -> None:
            m_received[m.seq] = time.perf_counter()
            if len(m_received) > 64:
                m_received.pop(next(iter(m_received)))
            with cond:
                if "img" in slot:
                    svc.counters.inc("frames_skipped")   # the worker was busy: keep newest
                slot["img"] = m
                cond.notify()

        svc.subscribe(svc.keys.image, ImageMsg, on_image)
        svc.subscribe(svc.keys.teach, TeachMsg, lambda m: teach.set())
        pub = svc.publisher(svc.keys.matches)
        pub_desired = svc.publisher(svc.keys.desired)

        def announce(img) -> None:
            # the desired image goes on the wire too, so a recording can be re-run offline
            svc.put(pub_desired, ImageMsg.from_array(img, time.time(), -1))

        if tracker is not None:
            announce(tracker.desired)
        svc.extra_status = lambda: {
            "has_desired": tracker is not None,
            "step_ms_p50": float(np.median(work_ms)) if work_ms else None,
            "queue_ms_p50": float(np.median(wait_ms)) if wait_ms else None}
        last_out: MatchesMsg | None = None
        while not svc.stop.is_set():
            with cond:
                cond.wait_for(lambda: "img" in slot or svc.stop.is_set(), 0.2)
                m = slot.pop("img", None)
            if m is None:
                continue
            frame = m.to_array()
            if teach.is_set():
                teach.clear()
                tracker, last_out = PanoramicTracker(cam, frame, seed=cfg.seed), None
                announce(tracker.desired)
                log.info("tracker: taught a new desired image (%d features)",
                         len(tracker.desired_kp))
                continue
            if tracker is None:
                svc.counters.inc("frames_without_desired")
                continue
            if last_out is not None and m.seq == last_out.seq and m.seq >= 0:
                # the same frame again (a lockstep retry): answer as before, so every frame
                # changes the tracker's state exactly once
                svc.counters.inc("duplicate_frames")
                svc.put(pub, last_out)
                continue
            t_work = time.perf_counter()
            r = tracker.step(frame)
            step = (time.perf_counter() - t_work) * 1e3
            work_ms.append(step)
            wait_ms.append((t_work - m_received.get(m.seq, t_work)) * 1e3)
            del work_ms[:-500], wait_ms[:-500]
            last_out = MatchesMsg(m.stamp, m.seq, r.status.value, r.reason,
                                  r.ids.astype(np.int64), r.desired_px, r.current_px,
                                  r.quality.astype(np.float32), compute_ms=step)
            svc.put(pub, last_out)
    return 0


def build(args: argparse.Namespace) -> TrackerServiceConfig:
    return TrackerServiceConfig(desired=args.desired, seed=args.seed)


def parser() -> argparse.ArgumentParser:
    p = base_parser("episervo-tracker", "Feature tracker: images -> matched pairs.")
    p.add_argument("--desired", default=None, help="desired image file (else: teach)")
    p.add_argument("--seed", type=int, default=0, help="RANSAC seed")
    return p


def entry(argv=None) -> int:
    return run_entry(main, build, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
