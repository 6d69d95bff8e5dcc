"""Key expressions of one robot (docs/protocol.md)."""

from __future__ import annotations

import re

from ..errors import ConfigError

_ROBOT = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,62}")


def check_robot_name(name: str) -> str:
    """A robot name is one key chunk: letters, digits, '_', '-', '.' (no '/', no wildcard),
    1-63 characters; ConfigError otherwise."""
    if not isinstance(name, str) or not _ROBOT.fullmatch(name):
        raise ConfigError(
            f"robot name {name!r}: expected 1-63 letters, digits, '_', '-' or '.', "
            "starting with a letter or digit (it is a part of every key)"
        )
    return name


class Keys:
    """``episervo/<robot>/...`` for every topic, the liveliness prefix and status keys."""

    def __init__(self, robot: str):
        r = f"episervo/{robot}"
        self.robot = robot
        self.root = r
        self.image = f"{r}/camera/image"
        self.calibration = f"{r}/camera/calibration"
        self.matches = f"{r}/tracker/matches"
        self.desired = f"{r}/tracker/desired"
        self.teach = f"{r}/tracker/teach"
        # a desired image given (the route node's key images): its own key, so that access
        # control can give this right alone
        self.desired_set = f"{r}/tracker/desired/set"
        self.state = f"{r}/controller/state"
        self.cmd_vel = f"{r}/base/cmd_vel"
        # a person's commands (`episervo teleop`): priority over cmd_vel while they flow
        self.teleop = f"{r}/base/teleop"
        self.odom = f"{r}/base/odom"
        # engage and release on separate keys, so that access control can tell them apart:
        # anyone on the robot may engage, only an operator may release
        self.estop_engage = f"{r}/base/estop/engage"
        self.estop_release = f"{r}/base/estop/release"
        self.pose = f"{r}/sim/pose"
        self.route_state = f"{r}/route/state"
        self.alive = f"{r}/alive"

    def status(self, node: str) -> str:
        return f"{self.root}/{node}/status"

    def token(self, node: str) -> str:
        return f"{self.alive}/{node}"

    def params(self, node: str) -> str:
        """A node's parameters: its queryable, and where it publishes them."""
        return f"{self.root}/{node}/params"

    def params_set(self, node: str) -> str:
        """Where a node takes changes of its parameters (a query with a ParamsMsg)."""
        return f"{self.root}/{node}/params/set"
