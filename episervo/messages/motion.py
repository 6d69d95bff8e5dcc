"""Messages of the mobile base: the velocity command, odometry, the simulated
ground-truth pose, and the emergency stop."""

from __future__ import annotations

from typing import Annotated

from .schema import Message, Seq, Stamp, meta, wire


@wire("episervo.Twist", 1)
class TwistMsg(Message, frozen=True):
    """Velocity command in the robot frame."""

    stamp: Stamp
    seq: Seq
    vx: Annotated[float, meta("forward", "m/s")]
    vy: Annotated[float, meta("left", "m/s")]
    omega: Annotated[float, meta("counter-clockwise about +z", "rad/s")]


@wire("episervo.Odometry", 1)
class OdometryMsg(Message, frozen=True, kw_only=True):
    """The base's integrated pose and velocity (odometry frame)."""

    stamp: Stamp
    seq: Seq
    x: Annotated[float, meta(unit="m")]
    y: Annotated[float, meta(unit="m")]
    theta: Annotated[float, meta(unit="rad")]
    vx: Annotated[float, meta(unit="m/s")]
    vy: Annotated[float, meta(unit="m/s")]
    omega: Annotated[float, meta(unit="rad/s")]
    estop: Annotated[bool, meta("e-stop latched")]
    timed_out: Annotated[bool, meta("no command within the command timeout")]
    estop_reason: Annotated[
        str | None,
        meta(
            "why the e-stop is latched (absent when released), e.g. "
            "'e-stop state cannot be saved: ...'"
        ),
    ] = None
    fault: Annotated[
        str | None,
        meta(
            "the device's fault while it has one (absent otherwise): the base outputs zero "
            "and the controller pauses, e.g. 'robot odometry silent for more than 0.5 s "
            "(topic /odom)'"
        ),
    ] = None


@wire("episervo.Pose", 1)
class PoseMsg(Message, frozen=True):
    """Ground-truth robot pose in the world frame (simulation)."""

    stamp: Stamp
    seq: Seq
    x: Annotated[float, meta(unit="m")]
    y: Annotated[float, meta(unit="m")]
    theta: Annotated[float, meta(unit="rad")]


@wire("episervo.Estop", 1)
class EstopMsg(Message, frozen=True):
    """Engage (latched) or release the base's emergency stop."""

    stamp: Stamp
    engage: Annotated[bool, meta("true: stop and latch; false: release")]
    reason: str | None = None
