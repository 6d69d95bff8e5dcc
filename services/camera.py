"""Camera node: the virtual catadioptric camera (the scenario's world rendered at the
simulated base's pose), or a real one with ``--source DEVICE|FILE|URL --calibration FILE``
(OpenCV ``VideoCapture``: a UVC camera, a video file, a network stream), both through the
driver SDK's camera node (docs/protocol.md, deploy/README.md)."""

from __future__ import annotations

from episervo.argtypes import pair_arg
from episervo.drivers.camera import CameraConfig, CameraNode
from episervo.errors import ConfigError
from episervo.runtime import node_parser, run_node
from episervo.runtime.params import configured


def make(args, opt, stop) -> CameraNode:
    if args.source is not None:
        from episervo.camera import load_calibration
        from episervo.drivers.capture import CaptureCamera

        if not args.calibration:
            raise ConfigError("--source needs --calibration FILE (the camera's calibration)")
        if args.clock == "lockstep":
            raise ConfigError("a real camera runs on the realtime clock: give --clock realtime")
        size = tuple(args.size) if args.size else None
        driver = CaptureCamera(
            args.source,
            load_calibration(args.calibration, size=size),
            colour=args.colour,
            mount_height=args.mount_height,
            crop=args.crop,
            loop=args.loop,
        )
    else:
        from episervo_sim.devices import SimCamera
        from episervo_sim.scenario import load_scenario

        driver = SimCamera(load_scenario(args.scenario), colour=args.colour, cover=args.cover)
    cfg = configured(CameraConfig(args.rate, args.latency), args.param)
    return CameraNode(
        driver,
        opt,
        clock=args.clock,
        rate_hz=cfg.rate_hz,
        latency_s=cfg.latency_s,
        stop=stop,
    )


def parser():
    p = node_parser("episervo-camera", "Camera node: the virtual camera, or a real one.")
    p.add_argument("--scenario", default="paper", help="built-in scenario name or .toml path")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--rate", type=float, default=30.0, help="virtual camera: frames per second")
    p.add_argument("--colour", action="store_true", help="publish bgr8 (default mono8)")
    p.add_argument(
        "--latency",
        type=float,
        default=0.0,
        metavar="S",
        help="publish each image this long after its capture (realtime), seconds",
    )
    p.add_argument(
        "--cover",
        type=pair_arg(int, "FRAME,FRAMES"),
        metavar="FRAME,FRAMES",
        help="virtual camera: the lens covered (a person standing in front of it) from frame "
        "FRAME on, for FRAMES frames",
    )
    g = p.add_argument_group("a real camera (OpenCV VideoCapture)")
    g.add_argument(
        "--source",
        metavar="DEVICE|FILE|URL",
        help="device index (0), device path (/dev/video0), video file or stream URL",
    )
    g.add_argument("--calibration", metavar="FILE", help="its calibration (any supported kind)")
    g.add_argument(
        "--size", type=int, nargs=2, metavar=("W", "H"), help="image size, for OpenCV files"
    )
    g.add_argument(
        "--crop",
        type=pair_arg(int, "X,Y pixels"),
        metavar="X,Y",
        help="top-left of the calibrated window",
    )
    g.add_argument("--mount-height", type=float, metavar="M", help="mirror focus above the floor")
    g.add_argument("--loop", action="store_true", help="a video file: play it again at its end")
    return p


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
