"""Epipolar controller service: matched pairs + calibration -> velocity commands and state.

Never imports ``sim``. Pairs are sorted by track id before each step, so the result does not
depend on the tracker's internal order. With ``--dt`` the controller uses that fixed period
(lockstep); otherwise the difference of the frames' stamps (at most 1 s: after a longer gap
the command restarts from a 1 s step, whose capped gain is small). When no pairs arrive for
``stale_s`` -- or for three of the recent frame intervals, if frames come slower than that
on a loaded machine -- it publishes zero commands (10 Hz) until they come back. While the base's odometry
reports its e-stop latched, the controller pauses: it answers each frame with a zero command
and a state whose reason says so, without stepping, so that the stopped robot is not taken
for a stalled run; it resumes where it was once the e-stop is released.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from episervo.control import ControllerConfig, EpipolarController, Phase, Twist
from episervo.messages import ControllerStateMsg, MatchesMsg, OdometryMsg, TwistMsg

from episervo.transport import (FrameTimes, Service, ZenohOptions, base_parser,
                                fetch_calibration, log, run_entry)


@dataclass(frozen=True)
class ControllerServiceConfig:
    controller: str = "default"
    dt_s: float | None = None
    stale_s: float = 0.3


def main(cfg: ControllerServiceConfig, opt: ZenohOptions,
         stop: threading.Event | None = None) -> int:
    with Service("controller", opt, stop) as svc:
        cam = fetch_calibration(svc, 30.0)
        if cam is None:
            log.error("controller: no calibration on %s", svc.keys.calibration)
            return 1
        ctrl = EpipolarController(cam, ControllerConfig.preset(cfg.controller))
        pub_cmd, pub_state = svc.publisher(svc.keys.cmd_vel), svc.publisher(svc.keys.state)
        lock = threading.Lock()
        last = {"stamp": None, "wall": time.monotonic(), "seq": -1}
        base = {"estop": False}
        times = FrameTimes(svc)
        intervals: deque[float] = deque(maxlen=30)      # recent frame intervals, s

        def stale_after() -> float:
            """Seconds without pairs after which the controller commands zero: stale_s, or
            three recent frame intervals when frames come slower (a loaded machine), at most
            1 s; the base's own deadman stops it sooner whatever this says."""
            return min(1.0, max(cfg.stale_s, 3.0 * statistics.median(intervals))) if intervals \
                else cfg.stale_s

        def on_odom(m: OdometryMsg) -> None:
            if m.estop != base["estop"]:
                log.warning("controller: base e-stop %s", "engaged: pausing" if m.estop
                            else "released: resuming")
            base["estop"] = m.estop

        def on_matches(m: MatchesMsg) -> None:
            if base["estop"]:
                pause(m)
                return
            with lock:
                if m.seq <= last["seq"] and cfg.dt_s is not None:
                    svc.counters.inc("duplicate_frames")   # a lockstep retry: answer again
                dt = cfg.dt_s
                if dt is None:
                    times.age(m.stamp)
                    dt = (m.stamp - last["stamp"]) if last["stamp"] is not None else 1 / 30
                    dt = min(dt, 1.0) if dt > 0 else 1 / 30
                    intervals.append(dt)
                order = np.argsort(m.ids, kind="stable")
                if m.seq <= last["seq"] and cfg.dt_s is not None and "cmd" in last:
                    cmd, step = last["cmd"], None            # same frame: same answer
                else:
                    t_step = time.perf_counter()
                    cmd = ctrl.step(m.desired_px[order], m.current_px[order], dt,
                                    ids=m.ids[order])
                    step = (time.perf_counter() - t_step) * 1e3
                    times.step(step)
                    last["cmd"] = cmd
                last.update(stamp=m.stamp, wall=time.monotonic(), seq=max(m.seq, last["seq"]))
                st = ctrl.state
            answer(m, cmd, st, st.reason, step)
            if st.phase.terminal:
                svc.counters.inc("terminal_" + st.phase.value)

        def pause(m: MatchesMsg) -> None:
            with lock:
                last.update(stamp=m.stamp, wall=time.monotonic(), seq=max(m.seq, last["seq"]))
                st = ctrl.state
            svc.counters.inc("paused_frames")
            answer(m, Twist(), st, "paused: base e-stop engaged", None)

        def answer(m: MatchesMsg, cmd: Twist, st, reason: str, step: float | None) -> None:
            """Publish the command for frame ``m``, then the state (``step``: compute, ms)."""
            svc.put(pub_cmd, TwistMsg(m.stamp, m.seq, cmd.vx, cmd.vy, cmd.omega))
            if step is not None:
                times.answered(step)
            a = st.arrival
            svc.put(pub_state, ControllerStateMsg(
                m.stamp, m.seq, st.phase.value, reason, float(st.xi), float(st.s),
                int(st.n_pairs), cmd.vx, cmd.vy, cmd.omega,
                None if st.heading_estimate is None else float(st.heading_estimate), step,
                None if a is None else float(a.distance_m),
                None if a is None else float(a.noise_px)))

        svc.subscribe(svc.keys.odom, OdometryMsg, on_odom)
        svc.subscribe(svc.keys.matches, MatchesMsg, on_matches)
        svc.extra_status = lambda: {"phase": ctrl.state.phase.value,
                                    "reason": ctrl.state.reason,
                                    **times.status()}
        log.info("controller: %s law, waiting for pairs on %s", cfg.controller, svc.keys.matches)
        while not svc.stop.wait(0.1):
            if cfg.dt_s is None and time.monotonic() - last["wall"] > stale_after():
                svc.counters.inc("stale_zero_commands")
                svc.put(pub_cmd, TwistMsg(time.time(), -1, 0.0, 0.0, 0.0))
        if ctrl.state.phase.terminal:
            log.info("controller: %s (%s)", ctrl.state.phase.value, ctrl.state.reason)
    return 0


def build(args: argparse.Namespace) -> ControllerServiceConfig:
    return ControllerServiceConfig(controller=args.controller, dt_s=args.dt,
                                   stale_s=args.stale)


def parser() -> argparse.ArgumentParser:
    p = base_parser("episervo-controller", "Epipolar visual servoing controller.")
    p.add_argument("--controller", choices=("default", "paper"), default="default")
    p.add_argument("--dt", type=float, default=None, help="fixed control period (lockstep), s")
    p.add_argument("--stale", type=float, default=0.3, help="pairs older than this: zero, s")
    return p


def entry(argv=None) -> int:
    return run_entry(main, build, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
