"""Example base driver for the episervo driver SDK.

A stand-in for a real motor controller: ``apply()`` is where a real driver would write wheel
velocities to its hardware (serial, CAN, vendor SDK). This one integrates what it is told
(a perfect holonomic base) and, so the simulated camera can render what it would see, also
publishes that pose on the simulation ground-truth key.

    python deploy/examples/kinematic_base_driver.py --connect tcp/127.0.0.1:7447 \\
        --start 10,7,0.785

Everything else -- the Zenoh session, the deadman, NaN/out-of-range rejection, clamping,
acceleration limits, the latched e-stop, odometry -- comes from ``episervo.drivers.run_base``.
"""

from __future__ import annotations

import argparse
import threading

from episervo.control import Twist
from episervo.drivers import BaseDriver, run_base
from episervo.frames import integrate_body_twist
from episervo.messages import PoseMsg
from episervo.transport import add_zenoh_args, install_signal_handlers, zenoh_options


class KinematicBase(BaseDriver):
    def __init__(self, start, rate_hz: float, publish_pose=None):
        self.pose, self.dt = tuple(start), 1.0 / rate_hz
        self.publish_pose = publish_pose
        self.applied = 0

    def apply(self, twist: Twist) -> None:
        # a real driver: convert to wheel speeds and send them to the motor controller here
        self.pose = integrate_body_twist(self.pose, twist.vx, twist.vy, twist.omega, self.dt)
        self.applied += 1
        if self.publish_pose:
            self.publish_pose(self.pose, self.applied)

    def odometry(self):
        return self.pose


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_zenoh_args(p)
    p.add_argument("--start", default="0,0,0", help="x,y,theta (m, m, rad)")
    p.add_argument("--rate", type=float, default=50.0)
    args = p.parse_args(argv)
    opt = zenoh_options(args)
    stop = threading.Event()
    install_signal_handlers(stop)
    start = tuple(float(v) for v in args.start.split(","))

    import zenoh

    from episervo.transport import Keys, zenoh_config

    with zenoh.open(zenoh_config(opt)) as s:
        pub = s.declare_publisher(Keys(opt.robot).pose)
        base = KinematicBase(start, args.rate, lambda pose, k: pub.put(
            PoseMsg(k * (1.0 / args.rate), k, *pose).encode()))
        return run_base(base, opt, rate_hz=args.rate, stop=stop)


if __name__ == "__main__":
    raise SystemExit(main())
