"""Simulated holonomic base: a perfect integrator of the safe velocity command, through the
driver SDK's base node (docs/protocol.md). It publishes odometry and, as simulation ground
truth, its pose on ``sim/pose``.

lockstep: the base owns simulated time (one step per camera frame at ``--rate``); with
``--delay-frames D`` each command is applied D frames late, so the stages work in parallel.
realtime: integrates at ``--integrate-rate`` (100 Hz) and publishes at about ``--rate``.
"""

from __future__ import annotations

from episervo.argtypes import pose_arg
from episervo.drivers import SafetyConfig
from episervo.drivers.base import BaseNode
from episervo.runtime import node_parser, run_node


def make(args, opt, stop) -> BaseNode:
    from episervo_sim.devices import SimBase
    from episervo_sim.scenario import load_scenario

    start = args.start if args.start is not None else load_scenario(args.scenario).start
    if args.clock == "lockstep":
        timing = {
            "rate_hz": args.rate,
            "max_steps": args.max_steps,
            "delay_frames": args.delay_frames,
        }
    else:  # integrate fast, publish at about --rate
        every = max(1, round(args.integrate_rate / args.rate))
        timing = {"rate_hz": args.integrate_rate, "publish_every": every}
    node = BaseNode(
        SimBase(start),
        opt,
        clock=args.clock,
        state_path=args.state,
        latch_path=args.latch,
        safety=SafetyConfig(timeout_s=args.timeout),
        params=args.param,
        stop=stop,
        **timing,
    )
    if node.restored is not None and node.restored.pose is not None:
        node.driver.pose = tuple(node.restored.pose)  # restarted: resume where it was
    return node


def parser():
    p = node_parser("episervo-base", "Simulated holonomic base (integrates cmd_vel).")
    p.add_argument("--scenario", default="paper", help="take the start pose from a scenario")
    p.add_argument(
        "--start",
        type=pose_arg,
        default=None,
        metavar="X,Y,THETA",
        help="start pose: metres and radians, or e.g. -3,2,45deg",
    )
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument(
        "--rate",
        type=float,
        default=30.0,
        help="lockstep steps per simulated second; realtime publish rate, Hz",
    )
    p.add_argument(
        "--integrate-rate", type=float, default=100.0, help="realtime integration rate, Hz"
    )
    p.add_argument("--timeout", type=float, default=0.5, help="command deadman, s")
    p.add_argument(
        "--state",
        default=None,
        metavar="FILE",
        help="restart state: the last pose (and, in lockstep, step and time) survive a restart",
    )
    p.add_argument(
        "--latch",
        default=None,
        metavar="FILE",
        help="the e-stop latch, synced at every change; a base comes up latched if it was "
        "(default <robot>.latch in this checkout's state folder, "
        "$XDG_STATE_HOME/episervo/<checkout>/latch/; 'none': in memory only)",
    )
    p.add_argument("--max-steps", type=int, default=0, help="lockstep: stop after this many")
    p.add_argument(
        "--delay-frames",
        type=int,
        default=0,
        metavar="D",
        help="lockstep: apply the command of frame k - D at step k (D = 1: pipelined, the "
        "camera renders the next frame while the tracker works on this one; default 0)",
    )
    return p


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
