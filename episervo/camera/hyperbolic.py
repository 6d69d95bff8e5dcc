"""Central catadioptric camera: a pinhole looking into a hyperbolic mirror (the paper's Fig. 1).

Mirror frame (the paper's and the classic epipolar toolbox's convention): origin at the mirror
focus f (the single viewpoint), z along the mirror axis, the mirror sheet

    (z + e)^2 / a^2 - (x^2 + y^2) / b^2 = 1,   e = sqrt(a^2 + b^2),   z + e >= a,

and the pinhole at the other focus f' = (0, 0, -2e) looking along +z. A mirror point x projects
to the pixel ``m ~ K (x + (0, 0, 2e))`` with no axis flips: pixel u grows with mirror x, v with
mirror y. On the robot the mirror axis points up, x forward, y to the left (see
:mod:`episervo.frames`).

Points with no image (directions above the mirror's asymptote, or beyond the mirror rim) come
back as NaN rows from :meth:`HyperbolicCamera.project`, :meth:`HyperbolicCamera.to_mirror` and
:meth:`HyperbolicCamera.back_project`; nothing is raised for them, so a batch keeps its shape.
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
from .unified import UnifiedCamera


@dataclass(frozen=True, kw_only=True)
class HyperbolicCamera:
    """Calibration of a hyperbolic catadioptric camera.

    a, b: mirror parameters, metres. fx, fy, cx, cy: pinhole intrinsics, pixels.
    width, height: image size, pixels. rim_px: radius, in pixels about (cx, cy), where the
    mirror ends (measured with the mean focal length when fx != fy); ``inf`` for no rim.
    """

    a: float
    b: float
    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 640
    rim_px: float = math.inf
    inner_px: float = 0.0
    sectors_deg: tuple[tuple[float, float], ...] = ()

    model: ClassVar[str] = "hyperbolic"

    def __post_init__(self):
        for name in ("a", "b", "fx", "fy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise CalibrationError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise CalibrationError(f"{name} must be a finite number, got {v!r}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CalibrationError(f"image size must be positive, got {self.width}x{self.height}")
        sectors = check_mask_fields(self.rim_px, self.inner_px, self.sectors_deg)
        object.__setattr__(self, "sectors_deg", sectors)

    # ------------------------------------------------------------------ derived quantities
    @property
    def e(self) -> float:
        """Half the distance between the two foci, metres."""
        return math.hypot(self.a, self.b)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def f_mean(self) -> float:
        return 0.5 * (self.fx + self.fy)

    @property
    def unified_xi(self) -> float:
        """Mirror parameter of the equivalent unified (Geyer-Daniilidis / Mei) sphere model."""
        e = self.e
        return 2.0 * self.a * e / (self.a**2 + e**2)

    @property
    def unified_gamma(self) -> tuple[float, float]:
        """Generalised focal lengths (gamma_x, gamma_y) of the unified model, pixels."""
        e = self.e
        k = self.b**2 / (self.a**2 + e**2)
        return self.fx * k, self.fy * k

    def with_changes(self, **kw) -> "HyperbolicCamera":
        return dataclasses.replace(self, **kw)

    def to_unified(self) -> UnifiedCamera:
        """The same camera in the unified model: xi, gamma, no distortion (exactly equal
        projections; back-projection gives unit rays instead of mirror points)."""
        gx, gy = self.unified_gamma
        return UnifiedCamera(
            xi=self.unified_xi,
            fx=gx,
            fy=gy,
            cx=self.cx,
            cy=self.cy,
            width=self.width,
            height=self.height,
            rim_px=self.rim_px,
            inner_px=self.inner_px,
            sectors_deg=self.sectors_deg,
        )

    @property
    def area(self) -> ImageArea:
        """The image area that sees the scene: rim, dead zone and hidden sectors."""
        return ImageArea.of(self)

    def mask_image(self) -> np.ndarray:
        """(height, width) uint8: 255 where a pixel sees the scene (rim, dead zone, mast)."""
        return self.area.image(int(self.width), int(self.height))

    def pixel_azimuths(self, m: np.ndarray) -> np.ndarray:
        """(N,) azimuths of the rays seen at pixels (N, 2), radians, about the mirror axis
        (the pixel's own angle about the principal point, in normalised coordinates)."""
        return np.arctan2((m[:, 1] - self.cy) / self.fy, (m[:, 0] - self.cx) / self.fx)

    # ------------------------------------------------------------------ projections
    def to_mirror(self, P) -> np.ndarray:
        """(N, 3) scene points in the mirror frame, metres -> (N, 3) points on the mirror sheet.

        x = lambda P with lambda = b^2 / (a |P| - e z), the root on the sheet z + e >= a.
        Rows whose direction has no mirror point (at or above the asymptote) or whose mirror
        point lies beyond the rim are NaN.
        """
        P = check_points3(P, "P", allow_nan=True)
        return self._to_mirror(P)

    def _to_mirror(self, P: np.ndarray) -> np.ndarray:
        a, b, e = self.a, self.b, self.e
        n = np.linalg.norm(P, axis=1)
        den = a * n - e * P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (b * b) / den
        ok = (den > 1e-12 * np.maximum(n, 1e-300)) & (n > 0)
        lam = np.where(ok, lam, np.nan)
        x = P * lam[:, None]
        x[~self._inside_rim_mirror(x)] = np.nan
        return x

    def pixel_from_mirror(self, x) -> np.ndarray:
        """(N, 3) mirror points, metres -> (N, 2) pixels (u, v). NaN rows stay NaN."""
        x = check_points3(x, "x", allow_nan=True)
        return self._pixel_from_mirror(x)

    def _pixel_from_mirror(self, x: np.ndarray) -> np.ndarray:
        zc = x[:, 2] + 2.0 * self.e
        m = np.empty((x.shape[0], 2))
        m[:, 0] = self.fx * x[:, 0] / zc + self.cx
        m[:, 1] = self.fy * x[:, 1] / zc + self.cy
        return m

    def project(self, P) -> np.ndarray:
        """(N, 3) scene points in the mirror frame, metres -> (N, 2) pixels; NaN where no image."""
        P = check_points3(P, "P", allow_nan=True)
        return self._pixel_from_mirror(self._to_mirror(P))

    def back_project(self, m) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) mirror points in the mirror frame, metres.

        Closed form: v = K^-1 (u, v, 1), x = s v - (0, 0, 2e) with s = b^2 / (e - a |v|), the
        intersection with the mirror sheet. Pixels outside the rim, or outside the image of
        the whole sheet, give NaN rows.
        """
        m = check_pixels(m, "m", allow_nan=True)
        return self._back_project(m)

    def _back_project(self, m: np.ndarray) -> np.ndarray:
        a, b, e = self.a, self.b, self.e
        vx = (m[:, 0] - self.cx) / self.fx
        vy = (m[:, 1] - self.cy) / self.fy
        r2 = vx * vx + vy * vy
        den = e - a * np.sqrt(r2 + 1.0)
        ok = den > 0  # False for NaN pixels too
        if not math.isinf(self.rim_px):  # the rim, in normalised coordinates
            ok &= r2 <= (self.rim_px / self.f_mean) ** 2 * (1.0 + 1e-12)
        s = (b * b) / np.where(ok, den, np.nan)
        x = np.empty((m.shape[0], 3))
        x[:, 0] = s * vx
        x[:, 1] = s * vy
        x[:, 2] = s - 2.0 * e
        return x

    #: each row of :meth:`_back_project` is computed on its own (closed form)
    _rowwise_back_project: ClassVar[bool] = True

    def mirror_from_direction(self, d: np.ndarray) -> np.ndarray:
        """(N, 3) directions from the focus (any norm > 0) -> (N, 3) mirror points; no rim test."""
        a, b, e = self.a, self.b, self.e
        n = np.sqrt(np.einsum("ij,ij->i", d, d))
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(a * n - e * d[:, 2] > 0, (b * b) / (a * n - e * d[:, 2]), np.nan)
        return d * lam[:, None]

    def pixel_from_direction(self, d: np.ndarray) -> np.ndarray:
        """(..., 3) directions from the focus (any norm > 0) -> (..., 2) pixels; no rim test.

        Closed form (mirror point and pinhole folded together, the unified-model shape):
        ``u = cx + fx b^2 d_x / (2 a e |d| - (a^2 + e^2) d_z)``, likewise v; NaN where the
        direction has no mirror point (a |d| <= e d_z).
        """
        a, b, e = self.a, self.b, self.e
        if d.ndim == 1:  # one direction: scalar arithmetic, no temporaries
            x, y, z = float(d[0]), float(d[1]), float(d[2])
            n = math.sqrt(x * x + y * y + z * z)
            if not a * n - e * z > 0:
                return np.array([math.nan, math.nan])
            k = (b * b) / ((2.0 * a * e) * n - (a * a + e * e) * z)
            return np.array([self.cx + self.fx * k * x, self.cy + self.fy * k * y])
        out = np.empty(d.shape[:-1] + (2,))
        out[..., 0], out[..., 1] = self._pixel_components(d[..., 0], d[..., 1], d[..., 2])
        return out

    def _pixel_components(
        self, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) pixels of the directions whose components are dx, dy, dz (arrays of one
        shape): :meth:`pixel_from_direction`'s arithmetic, on components (contiguous ones
        are the fastest to take)."""
        a, b, e = self.a, self.b, self.e
        n = np.sqrt(dx * dx + dy * dy + dz * dz)
        den = (2.0 * a * e) * n - (a * a + e * e) * dz
        kv = np.where(a * n - e * dz > 0, (b * b) / den, np.nan)
        return self.cx + self.fx * kv * dx, self.cy + self.fy * kv * dy

    # ------------------------------------------------------------------ field of view
    def _inside_rim_pixels(self, m: np.ndarray) -> np.ndarray:
        if math.isinf(self.rim_px):
            return np.isfinite(m[:, 0])
        f = self.f_mean
        du = (m[:, 0] - self.cx) * (f / self.fx)
        dv = (m[:, 1] - self.cy) * (f / self.fy)
        with np.errstate(invalid="ignore"):
            return du * du + dv * dv <= self.rim_px**2 * (1.0 + 1e-12)

    def _inside_rim_mirror(self, x: np.ndarray) -> np.ndarray:
        if math.isinf(self.rim_px):
            return np.isfinite(x[:, 0])
        f = self.f_mean
        zc = x[:, 2] + 2.0 * self.e
        with np.errstate(invalid="ignore", divide="ignore"):
            du = f * x[:, 0] / zc
            dv = f * x[:, 1] / zc
            return du * du + dv * dv <= self.rim_px**2 * (1.0 + 1e-12)

    def elevation_at_radius(self, r_px: float) -> float:
        """Elevation (radians above the mirror's xy plane) of the ray seen at pixel radius r_px."""
        x = self._back_project(np.array([[self.cx + r_px * self.fx / self.f_mean, self.cy]]))
        return float(math.atan2(x[0, 2], math.hypot(x[0, 0], x[0, 1])))


def default_camera(
    width: int = 640,
    height: int = 640,
    margin_px: float = 4.0,
    a: float = 0.04,
    b: float = 0.02,
    rim_elevation_deg: float = 15.0,
) -> HyperbolicCamera:
    """A camera whose mirror rim fills the image.

    The mirror (a, b metres) is cut at the rim where rays ``rim_elevation_deg`` above the
    horizontal plane of the focus arrive; the focal length is chosen so the rim lands
    ``margin_px`` inside the shorter image side.
    """
    e = math.hypot(a, b)
    el = math.radians(rim_elevation_deg)
    d = np.array([[math.cos(el), 0.0, math.sin(el)]])
    lam = b * b / (a - e * d[0, 2])
    x = d[0] * lam
    r_rim_px = 0.5 * min(width, height) - margin_px
    f = float(r_rim_px * (x[2] + 2 * e) / x[0])
    return HyperbolicCamera(
        a=a,
        b=b,
        fx=f,
        fy=f,
        cx=(width - 1) / 2.0,
        cy=(height - 1) / 2.0,
        width=width,
        height=height,
        rim_px=r_rim_px,
    )
