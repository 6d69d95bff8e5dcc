"""Perturbed calibrations: what a controller believes when the camera was calibrated badly,
and how far a belief is from the truth."""

from __future__ import annotations

import math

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


def calibration_truth(truth: Camera, used: Camera, px: np.ndarray) -> dict:
    """How far the calibration ``used`` is from ``truth``, by what the controller needs of it:
    centre_error_px (image centre, px), aspect_error (fx / fy, relative), and azimuth_rms_deg,
    azimuth_max_deg: the azimuths ``used`` gives the pixels ``px`` ((N, 2), e.g. the scene
    points of the desired image; NaN rows skipped) against those ``truth`` gives, degrees."""
    ok = np.isfinite(px).all(axis=1)
    d = np.degrees(
        np.angle(np.exp(1j * (used.pixel_azimuths(px[ok]) - truth.pixel_azimuths(px[ok]))))
    )
    return {
        "centre_error_px": math.hypot(used.cx - truth.cx, used.cy - truth.cy),
        "aspect_error": (used.fx / used.fy) / (truth.fx / truth.fy) - 1.0,
        "azimuth_rms_deg": float(np.sqrt(np.mean(d**2))) if len(d) else None,
        "azimuth_max_deg": float(np.max(np.abs(d))) if len(d) else None,
    }
