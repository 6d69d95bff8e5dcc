"""Feature tracker service: desired image + camera images -> matched pairs.

The desired image comes from a file (``--desired``) or is taught: a message on
``.../tracker/teach`` makes the next camera image the desired one (``episervo teach``).
Images arrive through a newest-message receiver (``Service.latest``): when tracking
is slower than the camera, the older queued frames are passed over and counted from the gaps in
``seq``; in lockstep every frame is the newest.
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

from episervo.transport import (FrameTimes, Service, ZenohOptions, base_parser,
                                fetch_calibration, log, run_entry)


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
        teach = threading.Event()
        times = FrameTimes(svc)
        frames = svc.latest(svc.keys.image, ImageMsg)
        svc.subscribe(svc.keys.teach, TeachMsg, lambda m: teach.set())
        pub = svc.publisher(svc.keys.matches)
        pub_desired = svc.publisher(svc.keys.desired)

        def announce(img) -> None:
            # the desired image goes on the wire too, so a recording can be re-run offline
            svc.put(pub_desired, ImageMsg.from_array(img, time.time(), -1))

        if tracker is not None:
            announce(tracker.desired)
        svc.extra_status = lambda: {
            "has_desired": tracker is not None, **times.status()}
        last_out: MatchesMsg | None = None
        last_seq = None
        while (m := frames.recv()) is not None:
            if last_seq is not None and m.seq > last_seq + 1:
                # newer frames replaced these while the tracker was busy (or they were lost)
                svc.counters.inc("frames_skipped", m.seq - last_seq - 1)
            last_seq = m.seq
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
            times.step(step)
            last_out = MatchesMsg(m.stamp, m.seq, r.status.value, r.reason,
                                  r.ids.astype(np.int64), r.desired_px, r.current_px,
                                  r.quality.astype(np.float32), compute_ms=step)
            svc.put(pub, last_out)
            times.answered(step)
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
