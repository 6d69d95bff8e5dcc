"""What a calibrated camera sees: elevation rings in the image and the field of view."""

from __future__ import annotations

import math

import numpy as np


def elevation_ring(camera, elevation_rad: float, samples: int = 720) -> np.ndarray:
    """(samples, 2) pixels of the directions at ``elevation_rad`` above the mirror's xy plane,
    all azimuths; NaN rows where the camera does not see them (beyond the rim, in the dead
    zone or a hidden sector)."""
    az = np.linspace(-math.pi, math.pi, samples)
    c = math.cos(elevation_rad)
    d = np.column_stack([c * np.cos(az), c * np.sin(az), np.full(samples, math.sin(elevation_rad))])
    m = camera.pixel_from_direction(d)
    m[~camera.area.contains(m)] = np.nan
    return m


def field_of_view(camera, step_px: float = 2.0) -> dict:
    """Elevation range (degrees above the horizontal plane of the viewpoint) and azimuth
    coverage of the image area that sees the scene, sampled every ``step_px`` pixels."""
    vv, uu = np.mgrid[0 : camera.height : step_px, 0 : camera.width : step_px]
    m = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
    m = m[camera.area.contains(m)]
    x = camera.back_project(m)
    x = x[np.isfinite(x[:, 0])]
    if not len(x):
        return {"elevation_min_deg": None, "elevation_max_deg": None, "azimuth_deg": 0.0}
    el = np.degrees(np.arctan2(x[:, 2], np.hypot(x[:, 0], x[:, 1])))
    az = np.degrees(np.arctan2(x[:, 1], x[:, 0]))
    seen = np.unique(np.floor(az).astype(int))  # one-degree bins with at least one pixel
    return {
        "elevation_min_deg": float(el.min()),
        "elevation_max_deg": float(el.max()),
        "azimuth_deg": float(len(seen)),
        "pixels": int(len(x)),
    }
