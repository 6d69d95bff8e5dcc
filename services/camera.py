"""Virtual catadioptric camera: renders the hall at the simulated base's pose, publishes
images and serves the calibration (queryable and, once a second, a publication).

lockstep: one image per pose message, with the pose's seq and stamp.
realtime: ``rate_hz`` images of the latest pose, stamped with the time of capture (when the
render started). With ``latency_s`` each image is published that long after its capture, as a
camera with a slow link or a busy driver delivers it; the stamp stays the capture time.
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass

from episervo.messages import CalibrationMsg, ImageMsg, PoseMsg

from episervo.transport import Service, ZenohOptions, base_parser, log, run_entry


@dataclass(frozen=True)
class CameraConfig:
    scenario: str = "paper"
    clock: str = "lockstep"
    rate_hz: float = 30.0
    colour: bool = False
    latency_s: float = 0.0


class DelayLine:
    """Publishes each image ``delay`` seconds after its capture, in order, from its own thread
    (the render loop keeps its rate). Bounded: at most ``limit`` images wait; beyond that the
    oldest is dropped and counted, as a driver's full buffer would."""

    def __init__(self, svc, pub, delay: float, limit: int = 64):
        self.svc, self.pub, self.delay, self.limit = svc, pub, delay, limit
        self.queue: list[tuple[float, ImageMsg]] = []
        self.cond = threading.Condition()
        self.thread = threading.Thread(target=self._run, name="camera-delay", daemon=True)
        self.thread.start()

    def put(self, t_capture: float, msg: ImageMsg) -> None:
        with self.cond:
            if len(self.queue) >= self.limit:
                self.queue.pop(0)
                self.svc.counters.inc("latency_queue_dropped")
            self.queue.append((t_capture + self.delay, msg))
            self.cond.notify()

    def _run(self) -> None:
        while not self.svc.stop.is_set():
            with self.cond:
                if not self.queue:
                    self.cond.wait(0.1)
                    continue
                due, msg = self.queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self.cond.wait(min(wait, 0.1))
                    continue
                self.queue.pop(0)
            self.svc.put(self.pub, msg)


def main(cfg: CameraConfig, opt: ZenohOptions, stop: threading.Event | None = None) -> int:
    from sim.scenario import load_scenario
    from sim.virtual_camera import VirtualCamera

    sc = load_scenario(cfg.scenario)
    vcam = VirtualCamera(sc, colour=cfg.colour)
    cam = vcam.camera
    calib = CalibrationMsg.from_camera(cam, 0.0, sc.camera.height)
    with Service("camera", opt, stop) as svc:
        pub_img, pub_cal = svc.publisher(svc.keys.image), svc.publisher(svc.keys.calibration)
        latest: dict = {}
        cond = threading.Condition()

        def on_pose(m: PoseMsg) -> None:
            with cond:
                latest["pose"] = m
                cond.notify_all()

        def on_calib_query(query) -> None:
            query.reply(svc.keys.calibration, calib.encode())

        svc._decls.append(svc.session.declare_queryable(svc.keys.calibration, on_calib_query))
        svc.subscribe(svc.keys.pose, PoseMsg, on_pose)
        last_cal = 0.0
        log.info("camera: %s, %dx%d", cfg.clock, cam.width, cam.height)
        svc.wait_for_subscribers([pub_cal])      # so the first calibration is not lost
        last_msg, frame_seq = None, 0
        delay = DelayLine(svc, pub_img, cfg.latency_s) if cfg.latency_s > 0 else None
        nxt = time.monotonic()
        while not svc.stop.is_set():
            if time.monotonic() - last_cal > 1.0:
                svc.put(pub_cal, calib)
                last_cal = time.monotonic()
            if cfg.clock == "lockstep":
                with cond:
                    cond.wait_for(lambda: svc.stop.is_set() or (
                        latest.get("pose") is not None and latest["pose"] is not last_msg), 0.2)
                    m = latest.get("pose")
                if m is None or m is last_msg or svc.stop.is_set():
                    continue
                last_msg = m                     # one image per pose message
                stamp, seq = m.stamp, m.seq
            else:
                nxt += 1.0 / cfg.rate_hz
                svc.stop.wait(max(0.0, nxt - time.monotonic()))
                m = latest.get("pose")
                if m is None:
                    continue
                frame_seq += 1
                stamp, seq = time.time(), frame_seq
            t_capture = time.monotonic()
            try:
                img = vcam.image((m.x, m.y, m.theta))
            except Exception as exc:  # e.g. a pose inside a pillar
                svc.counters.inc("render_errors")
                log.error("camera: cannot render pose %s: %s", (m.x, m.y, m.theta), exc)
                continue
            msg = ImageMsg.from_array(img, stamp, seq)
            if delay is not None:
                delay.put(t_capture, msg)
            else:
                svc.put(pub_img, msg)
    return 0


def build(args: argparse.Namespace) -> CameraConfig:
    if args.latency < 0 or (args.latency > 0 and args.clock != "realtime"):
        raise SystemExit("episervo-camera: --latency must be >= 0 and needs --clock realtime "
                         f"(got {args.latency} with --clock {args.clock})")
    return CameraConfig(scenario=args.scenario, clock=args.clock, rate_hz=args.rate,
                        colour=args.colour, latency_s=args.latency)


def parser() -> argparse.ArgumentParser:
    p = base_parser("episervo-camera", "Virtual catadioptric camera (renders the hall).")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--rate", type=float, default=30.0, help="realtime frames per second")
    p.add_argument("--colour", action="store_true")
    p.add_argument("--latency", type=float, default=0.0, metavar="S",
                   help="publish each image this long after its capture (realtime), seconds")
    return p


def entry(argv=None) -> int:
    return run_entry(main, build, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
