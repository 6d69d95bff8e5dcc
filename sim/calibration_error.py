"""Perturbed calibrations: what a controller believes when the camera was calibrated badly."""

from __future__ import annotations

import numpy as np

from episervo.camera import Camera, HyperbolicCamera


def perturb_calibration(camera: Camera, pct: float, rng: np.random.Generator) -> Camera:
    """Return ``camera`` with a random calibration error of size ``pct`` percent.

    The mirror's a and b (hyperbolic) or xi and k1 (unified), fx and fy are each scaled by
    (1 + u * pct / 100) and cx, cy each shifted by u * pct pixels, every u drawn uniformly
    in [-1, 1]. pct = 0 returns the camera unchanged.
    """
    if pct == 0:
        return camera
    u = rng.uniform(-1.0, 1.0, 6)
    p = pct / 100.0
    if isinstance(camera, HyperbolicCamera):
        mirror = dict(a=camera.a * (1 + p * u[0]), b=camera.b * (1 + p * u[1]))
    else:
        mirror = dict(xi=camera.xi * (1 + p * u[0]), k1=camera.k1 * (1 + p * u[1]))
    return camera.with_changes(
        **mirror,
        fx=camera.fx * (1 + p * u[2]),
        fy=camera.fy * (1 + p * u[3]),
        cx=camera.cx + pct * u[4],
        cy=camera.cy + pct * u[5],
    )
