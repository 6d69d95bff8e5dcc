"""Virtual catadioptric camera: the scenario's world rendered at the simulated base's pose,
through the driver SDK's camera node (docs/protocol.md)."""

from __future__ import annotations

from episervo.drivers.camera import CameraNode
from episervo.runtime import node_parser, run_node


def make(args, opt, stop) -> CameraNode:
    from sim.devices import SimCamera
    from sim.scenario import load_scenario

    return CameraNode(
        SimCamera(load_scenario(args.scenario), colour=args.colour),
        opt,
        clock=args.clock,
        rate_hz=args.rate,
        latency_s=args.latency,
        stop=stop,
    )


def parser():
    p = node_parser("episervo-camera", "Virtual catadioptric camera (renders the scenario).")
    p.add_argument("--scenario", default="paper", help="built-in scenario name or .toml path")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--rate", type=float, default=30.0, help="realtime frames per second")
    p.add_argument("--colour", action="store_true")
    p.add_argument(
        "--latency",
        type=float,
        default=0.0,
        metavar="S",
        help="publish each image this long after its capture (realtime), seconds",
    )
    return p


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
