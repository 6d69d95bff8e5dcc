"""Simulated holonomic base: integrates velocity commands, publishes odometry and, as
simulation ground truth, its pose. Safety rules from :mod:`episervo.drivers.safety`.

Clocks:
- lockstep: the base owns simulated time. It publishes the pose of step k, waits for the
  command of step k (seq == k), integrates one period and publishes step k + 1. If the
  command does not come within ``retry_s`` of wall time it publishes step k again, so a
  restarted pipeline picks the run up where it was.
- realtime: integrates at ``integrate_hz`` with the latest accepted command (deadman
  ``timeout_s`` of wall time) and publishes pose and odometry at ``publish_hz``.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import dataclass

from episervo.control import Twist, TwistLimits
from episervo.drivers import BaseSafety, SafetyConfig
from episervo.drivers.sdk import subscribe_safety
from episervo.frames import integrate_body_twist
from episervo.messages import OdometryMsg, PoseMsg, TwistMsg

from episervo.transport import Service, ZenohOptions, base_parser, log, run_entry


@dataclass(frozen=True)
class BaseConfig:
    """start: initial pose (x m, y m, theta rad). clock: lockstep or realtime. rate_hz: the
    lockstep period (one camera frame). integrate_hz / publish_hz: realtime rates.
    timeout_s: deadman. max_steps: lockstep stops after this many steps (0 = never)."""

    start: tuple[float, float, float] = (10.0, 7.0, math.pi / 4)
    clock: str = "lockstep"
    rate_hz: float = 30.0
    integrate_hz: float = 100.0
    publish_hz: float = 30.0
    timeout_s: float = 0.5
    retry_s: float = 0.5
    max_steps: int = 0
    limits: TwistLimits = TwistLimits()


def main(cfg: BaseConfig, opt: ZenohOptions, stop: threading.Event | None = None) -> int:
    with Service("base", opt, stop) as svc:
        safety = BaseSafety(SafetyConfig(timeout_s=cfg.timeout_s, limits=cfg.limits))
        lock = threading.Lock()
        cmds: dict[int, TwistMsg] = {}
        got = threading.Condition(lock)
        state = {"pose": tuple(cfg.start), "seq": 0, "t": 0.0}
        pub_pose, pub_odom = svc.publisher(svc.keys.pose), svc.publisher(svc.keys.odom)
        t_wall0 = time.monotonic()

        def now() -> float:
            return state["t"] if cfg.clock == "lockstep" else time.monotonic() - t_wall0

        def on_command(m: TwistMsg, ok: bool) -> None:    # runs under ``got``
            cmds[m.seq] = m if ok else TwistMsg(m.stamp, m.seq, 0.0, 0.0, 0.0)
            got.notify_all()

        subscribe_safety(svc, safety, got, now, on_command)
        svc.extra_status = lambda: {"seq": state["seq"], "t": state["t"],
                                    "pose": list(state["pose"]), "estop": safety.estopped,
                                    "safety": dict(safety.counters)}

        def publish(out: Twist) -> None:
            x, y, th = state["pose"]
            svc.put(pub_pose, PoseMsg(state["t"], state["seq"], x, y, th))
            svc.put(pub_odom, OdometryMsg(state["t"], state["seq"], x, y, th, out.vx, out.vy,
                                          out.omega, safety.estopped, safety.timed_out(now())))

        log.info("base: %s clock, start %s", cfg.clock, cfg.start)
        # a new session learns the routes to existing subscribers (a recorder started first)
        # shortly after it opens: publishing at once could lose the first pose and odometry
        svc.wait_for_subscribers([pub_pose, pub_odom])
        if cfg.clock == "lockstep":
            dt = 1.0 / cfg.rate_hz
            publish(Twist())
            while not svc.stop.is_set():
                k = state["seq"]
                with got:
                    ok = got.wait_for(lambda: k in cmds or svc.stop.is_set(), cfg.retry_s)
                    cmd = cmds.pop(k, None)
                    for old in [s for s in cmds if s < k]:
                        del cmds[old]
                if svc.stop.is_set():
                    break
                if not ok or cmd is None:
                    svc.counters.inc("lockstep_retries")
                    publish(Twist())           # ask again for step k
                    continue
                with lock:
                    out = safety.output(state["t"], dt)
                state["pose"] = integrate_body_twist(state["pose"], out.vx, out.vy, out.omega, dt)
                state["seq"] = k + 1
                state["t"] = state["seq"] * dt
                publish(out)
                if cfg.max_steps and state["seq"] >= cfg.max_steps:
                    break
        else:
            period = 1.0 / cfg.integrate_hz
            pub_every = max(1, int(round(cfg.integrate_hz / cfg.publish_hz)))
            tick, nxt = 0, time.monotonic()
            while not svc.stop.is_set():
                with lock:
                    out = safety.output(now(), period)
                state["pose"] = integrate_body_twist(state["pose"], out.vx, out.vy, out.omega,
                                                     period)
                state["t"] = now()
                tick += 1
                if tick % pub_every == 0:
                    state["seq"] += 1
                    publish(out)
                nxt += period
                svc.stop.wait(max(0.0, nxt - time.monotonic()))
    return 0


def _pose(text: str):
    from episervo.cli.main import _pose_arg

    return _pose_arg(text)


def build(args: argparse.Namespace) -> BaseConfig:
    start = args.start
    if start is None and args.scenario:
        from sim.scenario import load_scenario

        start = load_scenario(args.scenario).start
    return BaseConfig(start=start or BaseConfig.start, clock=args.clock, rate_hz=args.rate,
                      timeout_s=args.timeout, max_steps=args.max_steps)


def parser() -> argparse.ArgumentParser:
    p = base_parser("episervo-base", "Simulated holonomic base (integrates cmd_vel).")
    p.add_argument("--scenario", default="paper", help="take the start pose from a scenario")
    p.add_argument("--start", type=_pose, default=None, metavar="X,Y,THETA")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--rate", type=float, default=30.0, help="lockstep frames per simulated s")
    p.add_argument("--timeout", type=float, default=0.5, help="command deadman, s")
    p.add_argument("--max-steps", type=int, default=0)
    return p


def entry(argv=None) -> int:
    return run_entry(main, build, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
