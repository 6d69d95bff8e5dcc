"""ROS 2 camera node: a panoramic camera publishing sensor_msgs/Image (mono8, rgb8, bgr8)
or CompressedImage on a ROS 2 topic, through the driver SDK's camera node, with its
catadioptric calibration from a file (docs/ros2.md). Over DDS (``--transport dds``) or the
Zenoh keys of zenoh-bridge-ros2dds (``--transport zenoh-bridge``)."""

from __future__ import annotations

from episervo.drivers.camera import CameraConfig, CameraNode
from episervo.ros2.camera import IMAGE_TYPES, Ros2Camera
from episervo.ros2.transport import add_transport_args, transport_of
from episervo.runtime import node_parser, run_node, zenoh_config
from episervo.runtime.params import configured


def make(args, opt, stop) -> CameraNode:
    from episervo.camera import load_calibration

    calib = load_calibration(args.calibration, size=tuple(args.size) if args.size else None)
    zenoh_config(opt)  # a bad Zenoh configuration is said before any DDS thread starts
    transport = transport_of(args, opt, "episervo-camera")
    try:
        driver = Ros2Camera(
            transport,
            calib,
            image_topic=args.image_topic,
            image_type=args.image_type,
            mount_height=args.mount_height,
        )
        cfg = configured(CameraConfig(), args.param)  # latency_s; the robot sets the rate
        return CameraNode(driver, opt, clock="realtime", latency_s=cfg.latency_s, stop=stop)
    except BaseException:
        transport.close()
        raise


def parser():
    p = node_parser("episervo-camera", "A ROS 2 panoramic camera as episervo's camera.")
    add_transport_args(p)
    g = p.add_argument_group("the camera")
    g.add_argument("--image-topic", default="camera/image", metavar="TOPIC")
    g.add_argument(
        "--image-type",
        choices=sorted(IMAGE_TYPES),
        default="image",
        help="sensor_msgs/Image or sensor_msgs/CompressedImage (default image)",
    )
    g.add_argument(
        "--calibration", required=True, metavar="FILE", help="its calibration (any kind)"
    )
    g.add_argument(
        "--size", type=int, nargs=2, metavar=("W", "H"), help="image size, for OpenCV files"
    )
    g.add_argument("--mount-height", type=float, metavar="M", help="mirror focus above the floor")
    return p


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
