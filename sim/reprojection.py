"""How far a calibration is from the truth, in pixels: a fixed set of rays projected with
each, and the RMS of the difference; plainly, and modulo the scale of tan(elevation) that
planar motion never shows (``calib refine`` and the online refiner leave it as given).
A simulation's measure of a belief (it needs the truth), not the core's."""

from __future__ import annotations

import math

import numpy as np

from episervo.camera import Camera
from episervo.camera.view import field_of_view
from episervo.selfcal.radial import golden_min

AZIMUTH_STEP_DEG = 5.0
ELEVATIONS = 12
#: the best scale of tan(elevation) is searched in [1 / SCALE_SPAN, SCALE_SPAN]
SCALE_SPAN = 1.5


def ray_set(truth: Camera, inset_deg: float = 1.0) -> np.ndarray:
    """(M, 3) unit rays in the mirror frame: azimuth 0..360 deg every AZIMUTH_STEP_DEG,
    ELEVATIONS elevations spread over the field of view ``truth`` sees (inset by
    ``inset_deg`` at both ends)."""
    fov = field_of_view(truth)
    if fov["elevation_min_deg"] is None:
        raise ValueError("the true camera sees nothing: no rays to project")
    lo, hi = fov["elevation_min_deg"] + inset_deg, fov["elevation_max_deg"] - inset_deg
    az = np.radians(np.arange(0.0, 360.0, AZIMUTH_STEP_DEG))
    el = np.radians(np.linspace(lo, hi, ELEVATIONS))
    a, e = np.meshgrid(az, el)
    a, e = a.ravel(), e.ravel()
    return np.column_stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def reprojection_rms_px(truth: Camera, cam: Camera, rays: np.ndarray, k: float = 1.0) -> float:
    """RMS pixel distance between ``truth``'s images of ``rays`` ((M, 3)) and ``cam``'s
    images of the same rays with tan(elevation) scaled by ``k``; rows either camera cannot
    image are left out (NaN if none is left)."""
    h = np.hypot(rays[:, 0], rays[:, 1])
    scaled = np.column_stack([rays[:, 0] / h, rays[:, 1] / h, k * rays[:, 2] / h])
    p0 = truth.pixel_from_direction(rays)
    p1 = cam.pixel_from_direction(scaled)
    ok = np.isfinite(p0).all(axis=1) & np.isfinite(p1).all(axis=1)
    if not ok.any():
        return math.nan
    return float(np.sqrt(np.mean(np.sum((p1[ok] - p0[ok]) ** 2, axis=1))))


def best_scale(truth: Camera, cam: Camera, rays: np.ndarray, steps: int = 60) -> float:
    """The scale k of tan(elevation) that minimises :func:`reprojection_rms_px` (a log grid
    over [1 / SCALE_SPAN, SCALE_SPAN], then a golden-section search about its best)."""
    grid = np.exp(np.linspace(-math.log(SCALE_SPAN), math.log(SCALE_SPAN), 41))
    vals = [reprojection_rms_px(truth, cam, rays, float(k)) for k in grid]
    i = int(np.nanargmin(vals))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]

    k, _ = golden_min(lambda k: reprojection_rms_px(truth, cam, rays, k), lo, hi, steps)
    return float(k)


def reprojection_error(truth: Camera, cam: Camera) -> dict:
    """``cam`` against ``truth`` on :func:`ray_set`: rms_px (as it is), scale (the best k of
    tan(elevation)) and rms_modulo_scale_px (at that k), rays (how many)."""
    rays = ray_set(truth)
    k = best_scale(truth, cam, rays)
    return {
        "rms_px": reprojection_rms_px(truth, cam, rays),
        "scale": k,
        "rms_modulo_scale_px": reprojection_rms_px(truth, cam, rays, k),
        "rays": int(len(rays)),
    }


__all__ = ["best_scale", "ray_set", "reprojection_error", "reprojection_rms_px"]
