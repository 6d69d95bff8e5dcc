"""Planar frames and conversions (SE(2) poses on the floor, rotations about the vertical axis).

Conventions: world and robot frames are right-handed, z up; the robot frame has x forward and
y to the left. A pose ``pose_world_robot = (x, y, theta)`` gives the robot frame in the world
frame: position in metres, heading in radians, counter-clockwise from world x.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """Wrap radians to (-pi, pi]; works on scalars and arrays."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def parse_pose(value, what: str = "pose") -> tuple[float, float, float]:
    """The one pose grammar: ``(x m, y m, theta rad)`` from ``"x,y,theta"`` (theta in radians,
    or in degrees with a ``deg`` suffix: ``"-3,2,45deg"``) or a sequence of three numbers.
    Raises InputError naming ``what`` and the value."""
    from .errors import InputError

    parts = value.split(",") if isinstance(value, str) else value
    try:
        if len(parts) != 3:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
        th = parts[2].strip() if isinstance(parts[2], str) else parts[2]
        theta = (
            math.radians(float(th[:-3]))
            if isinstance(th, str) and th.endswith("deg")
            else float(th)
        )
    except (TypeError, ValueError):
        raise InputError(
            what, "x,y,theta (metres, metres, radians or e.g. 45deg)", repr(value)
        ) from None
    if not all(math.isfinite(c) for c in (x, y, theta)):
        raise InputError(what, "finite numbers", repr(value))
    return (x, y, theta)


def rot_z(theta: float) -> np.ndarray:
    """(3, 3) rotation by ``theta`` radians about +z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(v) -> np.ndarray:
    """(3, 3) matrix ``v^`` with ``v^ @ w == cross(v, w)``."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def axis_rotation(axis, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the (3,) unit ``axis`` (Rodrigues)."""
    k = skew(axis)
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def relative_motion(pose_world_desired, pose_world_actual, height: float = 0.0):
    """Relative camera motion between two robot poses whose mirror frames sit ``height`` above.

    Returns ``(R, t)`` with ``X_desired = R @ X_actual + t`` for a point expressed in the two
    mirror frames: R (3, 3) = rotation of the actual frame in the desired frame, t (3,) =
    position of the actual mirror focus in the desired mirror frame, metres. Heights cancel
    for planar motion; ``height`` is accepted for symmetry with :func:`world_to_mirror`.
    """
    xd, yd, td = pose_world_desired
    xa, ya, ta = pose_world_actual
    R = rot_z(ta - td)
    c, s = math.cos(td), math.sin(td)
    dx, dy = xa - xd, ya - yd
    t = np.array([c * dx + s * dy, -s * dx + c * dy, 0.0])
    return R, t


def world_to_mirror(points_world: np.ndarray, pose_world_robot, height: float) -> np.ndarray:
    """(N, 3) world points, metres -> (N, 3) the same points in the mirror frame of a robot at
    ``pose_world_robot`` whose mirror focus is ``height`` metres above the floor, axes aligned
    with the robot frame."""
    x, y, th = pose_world_robot
    c, s = math.cos(th), math.sin(th)
    d = points_world - np.array([x, y, height])
    out = np.empty_like(d)
    out[:, 0] = c * d[:, 0] + s * d[:, 1]
    out[:, 1] = -s * d[:, 0] + c * d[:, 1]
    out[:, 2] = d[:, 2]
    return out


def integrate_body_twist(pose, vx: float, vy: float, omega: float, dt: float):
    """Exact SE(2) integration of a constant body-frame twist over ``dt`` seconds.

    pose (x, y, theta) in the world frame; vx, vy in m/s along the robot's x and y; omega rad/s.
    This is the paper's eq. (6) with the velocity expressed in the robot frame.
    """
    x, y, th = pose
    dth = omega * dt
    if abs(dth) < 1e-9:
        # second-order expansion avoids 0/0
        a, b = 1.0 - dth * dth / 6.0, dth / 2.0
    else:
        a, b = math.sin(dth) / dth, (1.0 - math.cos(dth)) / dth
    # displacement in the frame at the start of the step
    lx = (a * vx - b * vy) * dt
    ly = (b * vx + a * vy) * dt
    c, s = math.cos(th), math.sin(th)
    return (x + c * lx - s * ly, y + s * lx + c * ly, float(wrap_angle(th + dth)))
