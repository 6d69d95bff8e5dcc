"""Which pixels of a panoramic image see the scene: inside the mirror rim, outside the dead
zone of the camera body at the centre, and outside the sectors a mast hides.

The rim is a circle of ``rim_px`` about the principal point in the camera's normalised image
scaled by its mean focal length (so an ellipse in pixels when fx != fy), as the calibration
files state it. ``inner_px`` is the radius of the dead zone, measured the same way.
``sectors_deg`` are ranges ``(from, to)`` of image azimuth, in degrees from +u towards +v
(the image's own angle, v down), that a mast or a cable hides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError


@dataclass(frozen=True, kw_only=True)
class ImageArea:
    """The seeing part of the image. cx, cy: principal point, px; sx, sy: f_mean / fx and
    f_mean / fy (pixels to the isotropic radius); rim_px, inner_px: radii, px (rim inf: no
    rim); sectors_deg: hidden azimuth ranges, degrees."""

    cx: float
    cy: float
    sx: float
    sy: float
    rim_px: float = math.inf
    inner_px: float = 0.0
    sectors_deg: tuple[tuple[float, float], ...] = ()

    @classmethod
    def of(cls, camera) -> ImageArea:
        """The area of a camera model (its principal point, focal lengths, rim, dead zone and
        hidden sectors), whichever the model: both have these fields."""
        f = camera.f_mean
        return cls(
            cx=camera.cx,
            cy=camera.cy,
            sx=f / camera.fx,
            sy=f / camera.fy,
            rim_px=camera.rim_px,
            inner_px=camera.inner_px,
            sectors_deg=camera.sectors_deg,
        )

    def contains(self, m: np.ndarray) -> np.ndarray:
        """(N,) bool: pixels (N, 2) that see the scene (NaN rows: False)."""
        du = (m[:, 0] - self.cx) * self.sx
        dv = (m[:, 1] - self.cy) * self.sy
        r2 = du * du + dv * dv
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(r2)
            if not math.isinf(self.rim_px):
                ok &= r2 <= self.rim_px**2 * (1.0 + 1e-12)
            if self.inner_px > 0:
                ok &= r2 > self.inner_px**2
        if self.sectors_deg:
            az = np.degrees(np.arctan2(m[:, 1] - self.cy, m[:, 0] - self.cx))
            for a0, a1 in self.sectors_deg:
                ok &= ~in_sector(az, a0, a1)
        return ok

    def image(self, width: int, height: int) -> np.ndarray:
        """(height, width) uint8: 255 where a pixel centre sees the scene, else 0."""
        vv, uu = np.mgrid[0:height, 0:width]
        m = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
        return (self.contains(m).reshape(height, width) * 255).astype(np.uint8)


def in_sector(az_deg: np.ndarray, a0: float, a1: float) -> np.ndarray:
    """(N,) bool: azimuths (degrees, any range) within the range from a0 to a1 going
    counter-clockwise in degrees (a0 > a1 wraps through 180)."""
    width = (a1 - a0) % 360.0
    return ((az_deg - a0) % 360.0) <= width


def check_mask_fields(
    rim_px: float, inner_px: float, sectors_deg
) -> tuple[tuple[float, float], ...]:
    """Validate the mask fields of a calibration; returns the sectors as a tuple of pairs."""
    if not rim_px > 0:
        raise CalibrationError(f"rim_px must be > 0, got {rim_px!r}")
    if not (math.isfinite(inner_px) and inner_px >= 0):
        raise CalibrationError(f"inner_px must be a finite number >= 0, got {inner_px!r}")
    if inner_px >= rim_px:
        raise CalibrationError(f"inner_px ({inner_px}) must be below rim_px ({rim_px})")
    out = []
    for s in sectors_deg or ():
        try:
            a0, a1 = (float(v) for v in s)
        except (TypeError, ValueError):
            raise CalibrationError(
                f"sectors_deg: expected pairs [from, to] in degrees, got {s!r}"
            ) from None
        if not (math.isfinite(a0) and math.isfinite(a1)):
            raise CalibrationError(f"sectors_deg: non-finite sector {s!r}")
        out.append((a0, a1))
    return tuple(out)
