"""The unified (Geyer-Daniilidis / Mei) central camera with radial-tangential distortion: any
central catadioptric camera as OpenCV's omnidir module, Kalibr (``omni`` + ``radtan``) and
camodocal (``MEI``) calibrate it.

Camera frame of the calibration tools: a scene point X is put on the unit sphere,
``X_s = X / |X|``, then on the normalised plane ``m = (x_s, y_s) / (z_s + xi)``, distorted
(k1, k2 radial; p1, p2 tangential, OpenCV's convention), and mapped by
``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``.

episervo works in the **mirror frame** (docs/camera.md): the calibration's camera frame with z
flipped, ``(x, y, z)_mirror = (x, y, -z)_camera``. Its z is the mirror axis pointing up, and
u grows with mirror x, v with mirror y. A hyperbolic mirror (a, b) seen by a pinhole (fx,
fy, cx, cy) is exactly the case ``xi = 2ae / (a^2 + e^2)``, ``gamma = f b^2 / (a^2 + e^2)``,
no distortion (:meth:`episervo.camera.HyperbolicCamera.to_unified`).

Points with no image come back as NaN rows, as from the hyperbolic camera. These are
directions with ``z_s + xi <= 0``, and pixels outside the rim or not on the lifted sphere.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..checks import check_pixels, check_points3
from ..errors import CalibrationError
from .mask import ImageArea, check_mask_fields

#: back-projection: Newton steps on the distortion, and the residual at which to stop
#: (normalised image units; 1e-14 is far below 1e-6 px at any focal length here)
UNDISTORT_STEPS = 20
UNDISTORT_TOL = 1e-14


@dataclass(frozen=True, kw_only=True)
class UnifiedCamera:
    """Calibration of a central camera in the unified model with radtan distortion.

    xi: mirror parameter (0 a pinhole, 1 a parabolic mirror, between 0 and 1 a hyperbolic
    one). fx, fy: generalised focal lengths, px. cx, cy: principal point, px. skew: K[0, 1],
    px. k1, k2, p1, p2: distortion. width, height: image size, px. rim_px, inner_px,
    sectors_deg: the image area that sees the scene (:mod:`episervo.camera.mask`).
    """

    xi: float
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    width: int = 640
    height: int = 640
    rim_px: float = math.inf
    inner_px: float = 0.0
    sectors_deg: tuple[tuple[float, float], ...] = ()

    model: ClassVar[str] = "unified"

    def __post_init__(self):
        for name in ("xi", "fx", "fy", "cx", "cy", "skew", "k1", "k2", "p1", "p2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise CalibrationError(f"{name} must be a finite number, got {v!r}")
        if self.xi < 0:
            raise CalibrationError(f"xi must be >= 0, got {self.xi}")
        if not (self.fx > 0 and self.fy > 0):
            raise CalibrationError(f"fx and fy must be > 0, got {self.fx}, {self.fy}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CalibrationError(f"image size must be positive, got {self.width}x{self.height}")
        sectors = check_mask_fields(self.rim_px, self.inner_px, self.sectors_deg)
        object.__setattr__(self, "sectors_deg", sectors)

    # ------------------------------------------------------------------ derived quantities
    @property
    def K(self) -> np.ndarray:
        """(3, 3) generalised intrinsic matrix."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def f_mean(self) -> float:
        return 0.5 * (self.fx + self.fy)

    @property
    def distorted(self) -> bool:
        return any((self.k1, self.k2, self.p1, self.p2))

    @property
    def _rowwise_back_project(self) -> bool:
        """Whether each row of :meth:`_back_project` is computed on its own: not with
        distortion, whose Newton steps run until the whole batch has converged (so a row's
        last bits depend on the rows back-projected with it)."""
        return not self.distorted

    @property
    def area(self) -> ImageArea:
        """The image area that sees the scene: rim, dead zone and hidden sectors."""
        return ImageArea.of(self)

    @property
    def _rim(self) -> ImageArea:
        """The rim alone: the geometry (projection, back-projection) ends there; the dead
        zone and the sectors only hide features (:meth:`mask_image`)."""
        f = self.f_mean
        return ImageArea(cx=self.cx, cy=self.cy, sx=f / self.fx, sy=f / self.fy, rim_px=self.rim_px)

    def with_changes(self, **kw) -> "UnifiedCamera":
        return dataclasses.replace(self, **kw)

    # ------------------------------------------------------------------ distortion
    def _distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r2 = x * x + y * y
        rad = 1.0 + r2 * (self.k1 + self.k2 * r2)
        xd = x * rad + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * rad + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return xd, yd

    def _undistort(self, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Invert the distortion by Newton's method from the distorted point (the distortion
        of a calibrated lens is a small perturbation of the identity over the image)."""
        if not self.distorted:
            return xd, yd
        k1, k2, p1, p2 = self.k1, self.k2, self.p1, self.p2
        x, y = xd.copy(), yd.copy()
        for _ in range(UNDISTORT_STEPS):
            r2 = x * x + y * y
            rad = 1.0 + r2 * (k1 + k2 * r2)
            drad = 2.0 * k1 + 4.0 * k2 * r2  # d rad / d x = drad * x
            fx_, fy_ = self._distort(x, y)
            ex, ey = fx_ - xd, fy_ - yd
            a = rad + drad * x * x + 2.0 * p1 * y + 6.0 * p2 * x
            b = drad * x * y + 2.0 * p1 * x + 2.0 * p2 * y
            c = drad * x * y + 2.0 * p1 * x + 2.0 * p2 * y
            d = rad + drad * y * y + 6.0 * p1 * y + 2.0 * p2 * x
            det = a * d - b * c
            with np.errstate(invalid="ignore", divide="ignore"):
                x = x - (d * ex - b * ey) / det
                y = y - (a * ey - c * ex) / det
            with np.errstate(invalid="ignore"):
                if not np.nanmax(np.abs(ex) + np.abs(ey), initial=0.0) > UNDISTORT_TOL:
                    break
        # a point the distortion cannot reach (beyond its fold) does not converge: no image
        rx, ry = self._distort(x, y)
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(rx - xd) + np.abs(ry - yd) <= 1e-9)
        x[bad] = np.nan
        y[bad] = np.nan
        return x, y

    # ------------------------------------------------------------------ projections
    def pixel_from_direction(self, d: np.ndarray) -> np.ndarray:
        """(..., 3) directions from the viewpoint, mirror frame (any norm > 0) -> (..., 2)
        pixels; no rim test; NaN where the direction has no image (z_s + xi <= 0)."""
        d = np.asarray(d, dtype=np.float64)
        out = np.empty(d.shape[:-1] + (2,))
        out[..., 0], out[..., 1] = self._pixel_components(d[..., 0], d[..., 1], d[..., 2])
        return out

    def _pixel_components(
        self, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) pixels of the directions whose components are dx, dy, dz (float arrays of
        one shape): :meth:`pixel_from_direction`'s arithmetic, on components."""
        n = np.sqrt(dx * dx + dy * dy + dz * dz)
        den = self.xi * n - dz  # (z_s + xi) |d| with z_s = -dz / |d|
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = den > 1e-12 * n
            inv = np.where(ok, 1.0 / np.where(ok, den, 1.0), np.nan)
        xd, yd = self._distort(dx * inv, dy * inv)
        return self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy

    def project(self, P) -> np.ndarray:
        """(N, 3) scene points in the mirror frame, metres -> (N, 2) pixels; NaN where no image
        (no projection, or outside the rim)."""
        P = check_points3(P, "P", allow_nan=True)
        m = self.pixel_from_direction(P)
        m[~self._inside_rim_pixels(m)] = np.nan
        return m

    def back_project(self, m) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) unit rays in the mirror frame; NaN rows outside the rim or
        where the pixel lifts to no ray."""
        m = check_pixels(m, "m", allow_nan=True)
        return self._back_project(m)

    def _back_project(self, m: np.ndarray) -> np.ndarray:
        yd = (m[:, 1] - self.cy) / self.fy
        xd = (m[:, 0] - self.cx - self.skew * yd) / self.fx
        x, y = self._undistort(xd, yd)
        r2 = x * x + y * y
        xi = self.xi
        disc = 1.0 + (1.0 - xi * xi) * r2
        with np.errstate(invalid="ignore"):
            f = (xi + np.sqrt(np.where(disc >= 0, disc, np.nan))) / (r2 + 1.0)
        out = np.empty((m.shape[0], 3))
        out[:, 0] = f * x
        out[:, 1] = f * y
        out[:, 2] = xi - f  # mirror z = -(camera z) = -(f - xi)
        with np.errstate(invalid="ignore"):
            out[~((f > 0) & self._inside_rim_pixels(m))] = np.nan
        return out

    # the mirror-point vocabulary of the hyperbolic camera: here the points on the unit sphere
    def to_mirror(self, P) -> np.ndarray:
        """(N, 3) scene points, mirror frame, metres -> (N, 3) unit directions (the model's
        sphere points); NaN rows where there is no image (beyond the rim included)."""
        P = check_points3(P, "P", allow_nan=True)
        x = self.mirror_from_direction(P)
        x[~self._inside_rim_mirror(x)] = np.nan
        return x

    def mirror_from_direction(self, d: np.ndarray) -> np.ndarray:
        """(N, 3) directions -> (N, 3) unit directions (the model's sphere); NaN where the
        direction has no image; no rim test."""
        n = np.linalg.norm(d, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = d / n
        u[~(self.xi - u[:, 2] > 1e-12)] = np.nan
        return u

    def pixel_from_mirror(self, x) -> np.ndarray:
        """(N, 3) sphere points (or any directions) -> (N, 2) pixels; NaN rows stay NaN."""
        x = check_points3(x, "x", allow_nan=True)
        return self.pixel_from_direction(x)

    def pixel_azimuths(self, m: np.ndarray) -> np.ndarray:
        """(N,) azimuths of the rays seen at pixels (N, 2), radians, about the mirror axis."""
        x = self._back_project(m)
        return np.arctan2(x[:, 1], x[:, 0])

    # ------------------------------------------------------------------ field of view
    def _inside_rim_pixels(self, m: np.ndarray) -> np.ndarray:
        return self._rim.contains(m)

    def _inside_rim_mirror(self, x: np.ndarray) -> np.ndarray:
        return self._inside_rim_pixels(self.pixel_from_direction(x))

    def mask_image(self) -> np.ndarray:
        """(height, width) uint8: 255 where a pixel sees the scene (rim, dead zone, mast)."""
        return self.area.image(int(self.width), int(self.height))

    def elevation_at_radius(self, r_px: float) -> float:
        """Elevation (radians above the mirror's xy plane) of the ray seen at pixel radius
        r_px to the right of the principal point."""
        m = np.array([[self.cx + r_px * self.fx / self.f_mean, self.cy]])
        x = self.with_changes(rim_px=math.inf)._back_project(m)
        return float(math.atan2(x[0, 2], math.hypot(x[0, 0], x[0, 1])))
