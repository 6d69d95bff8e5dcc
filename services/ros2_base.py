"""ROS 2 base node: a ROS 2 robot's base (``cmd_vel`` in, ``odom`` out) behind the driver
SDK's base node and every safety rule of it (deadman, limits, the latched e-stop), over DDS
(``--transport dds``, rclpy) or the Zenoh keys of zenoh-bridge-ros2dds
(``--transport zenoh-bridge``, no ROS installed); docs/ros2.md.

It publishes ``cmd_vel`` at ``--rate`` (the safety rules' output: zero when commands stop)
and episervo's odometry from the robot's; a robot whose odometry falls silent, or whose QoS
cannot match, is a fault: zero, said in the status and odometry, the controller pauses.
"""

from __future__ import annotations

from episervo.drivers import SafetyConfig
from episervo.drivers.base import BaseNode
from episervo.ros2.base import CMD_VEL_TYPES, Ros2Base
from episervo.ros2.transport import add_transport_args, transport_of
from episervo.runtime import node_parser, run_node, zenoh_config


class Ros2BaseNode(BaseNode):
    """A :class:`BaseNode` of a :class:`Ros2Base`: at start it waits (``ready_timeout_s``,
    bounded) for the robot's first odometry and ground truth; its status says the ROS 2
    side (transport, topics, their age, problems)."""

    driver: Ros2Base

    def __init__(self, driver: Ros2Base, opt, *, ready_timeout_s: float = 10.0, **kw):
        super().__init__(driver, opt, **kw)
        self.ready_timeout_s = ready_timeout_s

    def setup(self) -> None:
        for topic in self.driver.wait_ready(self.ready_timeout_s, self.stop):
            self.warn_counted(
                "silent_at_start", "nothing on %s within %g s", topic, self.ready_timeout_s
            )
        super().setup()

    def status(self) -> dict:
        return {**super().status(), "ros2": self.driver.status()}


def make(args, opt, stop) -> Ros2BaseNode:
    zenoh_config(opt)  # a bad Zenoh configuration is said before any DDS thread starts
    transport = transport_of(args, opt, "episervo-base")
    try:
        driver = Ros2Base(
            transport,
            cmd_vel_topic=args.cmd_vel_topic,
            cmd_vel_type=args.cmd_vel_type,
            frame_id=args.frame_id,
            odom_topic=args.odom_topic,
            ground_truth_topic=args.ground_truth_topic or None,
            odom_timeout_s=args.odom_timeout,
        )
        return Ros2BaseNode(
            driver,
            opt,
            rate_hz=args.rate,
            safety=SafetyConfig(timeout_s=args.timeout),
            latch_path=args.latch,
            params=args.param,
            stop=stop,
            ready_timeout_s=args.ready_timeout,
        )
    except BaseException:
        transport.close()
        raise


def parser():
    p = node_parser("episervo-base", "A ROS 2 robot's base behind episervo's safety rules.")
    add_transport_args(p)
    g = p.add_argument_group("the robot's topics")
    g.add_argument("--cmd-vel-topic", default="cmd_vel", metavar="TOPIC")
    g.add_argument(
        "--cmd-vel-type",
        choices=sorted(CMD_VEL_TYPES),
        default="twist",
        help="geometry_msgs/Twist, or TwistStamped (Jazzy's ros2_controllers); default twist",
    )
    g.add_argument("--frame-id", default="base_link", help="the TwistStamped's frame id")
    g.add_argument("--odom-topic", default="odom", metavar="TOPIC", help="nav_msgs/Odometry")
    g.add_argument(
        "--ground-truth-topic",
        default=None,
        metavar="TOPIC",
        help="nav_msgs/Odometry in the world frame (a simulator's; published as sim/pose)",
    )
    g.add_argument(
        "--odom-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="the robot's odometry silent this long is a fault: zero, the controller pauses",
    )
    g.add_argument(
        "--ready-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="at start, wait this long at most for the first odometry and ground truth",
    )
    p.add_argument("--rate", type=float, default=30.0, help="cmd_vel and odometry rate, Hz")
    p.add_argument("--timeout", type=float, default=0.5, help="command deadman, s")
    p.add_argument(
        "--latch",
        default=None,
        metavar="FILE",
        help="the e-stop latch, synced at every change; a base comes up latched if it was "
        "(default <robot>.latch in this checkout's state folder; 'none': in memory only)",
    )
    return p


def entry(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(entry())
