"""Example base driver for the episervo driver SDK.

A stand-in for a real motor controller: ``apply()`` is where a real driver would write wheel
velocities to its hardware (serial, CAN, vendor SDK). This one integrates what it is told
(a perfect holonomic base) and, so that the simulated camera can render what it would see,
reports that pose as the simulation's ground truth.

    python deploy/examples/kinematic_base_driver.py --connect tcp/127.0.0.1:7447 \\
        --start 10,7,45deg

Everything else -- the Zenoh session, the deadman, NaN/out-of-range rejection, clamping,
acceleration limits, the latched e-stop (kept on disk, in the robot's latch file, so a
restarted base comes up latched), the ``--param`` safety parameters, odometry, status and
counters -- comes from the SDK's :class:`episervo.drivers.BaseNode`, the same node the
simulated base runs in.
"""

from __future__ import annotations

from episervo.argtypes import pose_arg
from episervo.control import Twist
from episervo.drivers import BaseDriver, BaseNode
from episervo.frames import integrate_body_twist
from episervo.runtime import node_parser, run_node


class KinematicBase(BaseDriver):
    def __init__(self, start):
        self.pose = tuple(start)

    def apply(self, twist: Twist, dt: float) -> None:
        # a real driver: convert to wheel speeds and send them to the motor controller here
        self.pose = integrate_body_twist(self.pose, twist.vx, twist.vy, twist.omega, dt)

    def odometry(self):
        return self.pose  # a real driver: its wheel odometry

    def ground_truth(self):
        return self.pose  # simulation only: a real driver leaves this out


def parser():
    p = node_parser("kinematic_base_driver", __doc__.splitlines()[0])
    p.add_argument(
        "--start",
        type=pose_arg,
        default=(0.0, 0.0, 0.0),
        help="x,y,theta (m, m, rad or e.g. 45deg)",
    )
    p.add_argument("--rate", type=float, default=50.0, help="control rate, Hz")
    p.add_argument(
        "--latch",
        default=None,
        metavar="FILE",
        help="the e-stop latch file (default: the robot's, in this checkout's state folder)",
    )
    return p


def make(a, opt, stop) -> BaseNode:
    # the SDK applies --param (the safety rules) and keeps the latch in the robot's file
    return BaseNode(
        KinematicBase(a.start),
        opt,
        rate_hz=a.rate,
        stop=stop,
        params=a.param,
        latch_path=a.latch,
    )


def main(argv=None) -> int:
    return run_node(make, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
