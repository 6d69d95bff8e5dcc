"""Velocity and acceleration limits of a holonomic base, shared by the controller and the base."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import check_fields, param
from .types import Twist

#: the highest limits a configuration may give: beyond what a mobile base can plausibly do,
#: so a typo or a huge value (``--set base.limits.v_max=1e9``) cannot turn a limit off
V_MAX_BOUND = 5.0  # m/s
OMEGA_MAX_BOUND = 2 * math.pi  # rad/s
A_MAX_BOUND = 20.0  # m/s^2
ALPHA_MAX_BOUND = 20.0  # rad/s^2


@dataclass(frozen=True)
class TwistLimits:
    """Velocity and acceleration limits (each parameter's meaning is declared with it)."""

    v_max: float = param(
        0.8,
        f"speed limit: the norm of (vx, vy); at most {V_MAX_BOUND:g} m/s, more than a mobile "
        "base does",
        "m/s",
        gt=0,
        le=V_MAX_BOUND,
        live=True,
    )
    omega_max: float = param(
        1.0,
        "rotation rate limit; at most 2*pi rad/s (a turn a second)",
        "rad/s",
        gt=0,
        le=OMEGA_MAX_BOUND,
        live=True,
    )
    a_max: float = param(
        1.0,
        f"acceleration limit (of the vector (vx, vy)); at most {A_MAX_BOUND:g} m/s^2",
        "m/s^2",
        gt=0,
        le=A_MAX_BOUND,
        live=True,
    )
    alpha_max: float = param(
        2.0,
        f"rotational acceleration limit; at most {ALPHA_MAX_BOUND:g} rad/s^2",
        "rad/s^2",
        gt=0,
        le=ALPHA_MAX_BOUND,
        live=True,
    )

    def __post_init__(self):
        check_fields(self)


def clamp_twist(cmd: Twist, limits: TwistLimits) -> Twist:
    """Scale (vx, vy) to at most v_max (keeping its direction) and clip omega."""
    v = math.hypot(cmd.vx, cmd.vy)
    k = limits.v_max / v if v > limits.v_max else 1.0
    w = max(-limits.omega_max, min(limits.omega_max, cmd.omega))
    if k == 1.0 and w == cmd.omega:
        return cmd  # within the limits: the same floats
    return Twist(cmd.vx * k, cmd.vy * k, w)


def limit_rate(cmd: Twist, prev: Twist, limits: TwistLimits, dt: float) -> Twist:
    """Move from ``prev`` toward ``cmd`` by at most a_max*dt (as a vector) and alpha_max*dt."""
    dvx, dvy = cmd.vx - prev.vx, cmd.vy - prev.vy
    dv = math.hypot(dvx, dvy)
    dv_max = limits.a_max * dt
    dw = cmd.omega - prev.omega
    dw_max = limits.alpha_max * dt
    # a command already within the limits passes bit for bit (a base applying the same limits
    # to a controller's output must not change it)
    if dv <= dv_max and abs(dw) <= dw_max:
        return cmd
    vx, vy = (
        (cmd.vx, cmd.vy)
        if dv <= dv_max
        else (prev.vx + dv_max / dv * dvx, prev.vy + dv_max / dv * dvy)
    )
    omega = cmd.omega if abs(dw) <= dw_max else prev.omega + math.copysign(dw_max, dw)
    return Twist(vx, vy, omega)


def apply_limits(cmd: Twist, prev: Twist, limits: TwistLimits, dt: float) -> Twist:
    """Velocity clamp, then acceleration limit from the previous command."""
    return limit_rate(clamp_twist(cmd, limits), prev, limits, dt)
