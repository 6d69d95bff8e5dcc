"""Geometric verification: the pairs that agree with one planar essential matrix."""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..epipolar import ransac_essential


def verify(
    camera: Camera,
    md: np.ndarray,
    ma: np.ndarray,
    *,
    threshold_rad: float,
    iterations: int,
    rng: np.random.Generator,
    R_robot_mirror: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) bool: the pairs of (N, 2) desired pixels ``md`` and current pixels ``ma`` that
    back-project inside the rim and are consistent with one planar essential matrix (RANSAC
    on the mirror points, :func:`episervo.epipolar.ransac_essential`, tolerance
    ``threshold_rad``); when it finds none, those that did not move (a still view). All
    False with fewer than 8 such pairs. R_robot_mirror: (3, 3)
    rotation from the mirror frame to the robot's axes (a leaning head,
    :mod:`episervo.tracking.levelling`): the rays are verified in the robot's axes, where
    the motion is planar; None: the mirror's axis is the robot's vertical."""
    xd = camera.back_project(md)
    xa = camera.back_project(ma)
    if R_robot_mirror is not None:
        xd, xa = xd @ R_robot_mirror.T, xa @ R_robot_mirror.T
    ok = np.isfinite(xd[:, 0]) & np.isfinite(xa[:, 0])
    keep = np.zeros(len(md), bool)
    if ok.sum() < 8:
        return keep
    _, inl = ransac_essential(
        xd[ok], xa[ok], threshold_rad=threshold_rad, iterations=iterations, rng=rng
    )
    if inl.sum() < 8:
        # a view that has not moved (a still robot and a noise-free camera: the same image
        # bit for bit) is consistent with every planar essential matrix, and the minimal
        # solver, given identical rays, finds none: the pairs that did not move are kept
        d, a = xd[ok], xa[ok]
        cos = np.einsum("ij,ij->i", d, a) / (np.linalg.norm(d, axis=1) * np.linalg.norm(a, axis=1))
        cos = np.clip(cos, -1.0, 1.0)
        still = np.arccos(cos) < threshold_rad
        if still.sum() >= 8:
            inl = still
    keep[np.flatnonzero(ok)[inl]] = True
    return keep
