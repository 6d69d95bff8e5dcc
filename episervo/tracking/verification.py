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
) -> np.ndarray:
    """(N,) bool: the pairs of (N, 2) desired pixels ``md`` and current pixels ``ma`` that
    back-project inside the rim and are consistent with one planar essential matrix (RANSAC
    on the mirror points, :func:`episervo.epipolar.ransac_essential`, tolerance
    ``threshold_rad``). All False with fewer than 8 such pairs."""
    xd = camera.back_project(md)
    xa = camera.back_project(ma)
    ok = np.isfinite(xd[:, 0]) & np.isfinite(xa[:, 0])
    keep = np.zeros(len(md), bool)
    if ok.sum() < 8:
        return keep
    _, inl = ransac_essential(
        xd[ok], xa[ok], threshold_rad=threshold_rad, iterations=iterations, rng=rng
    )
    keep[np.flatnonzero(ok)[inl]] = True
    return keep
