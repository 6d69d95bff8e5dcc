"""What a real camera does to the rendered image: a body hiding the nadir, blur, sensor noise.

Applied after rendering, in the order light meets them (body, optics, sensor). The same
mask tells the ideal-feature camera which features the body hides.
"""

from __future__ import annotations

import cv2
import numpy as np

from episervo.camera import Camera

from .noise import PixelNoise


class CameraOptics:
    """body_radius_px: pixels within this radius of the principal point are black (a camera
    body or mast seen in the mirror). blur_sigma_px: Gaussian optical blur. read_noise: sensor
    noise, grey levels (standard deviation), drawn from ``rng``."""

    def __init__(
        self,
        camera: Camera,
        body_radius_px: float = 0.0,
        blur_sigma_px: float = 0.0,
        read_noise: float = 0.0,
        rng: np.random.Generator | None = None,
    ):
        self.camera = camera
        self.body_radius_px = float(body_radius_px)
        self.blur = float(blur_sigma_px)
        self.noise = float(read_noise)
        self.rng = rng or np.random.default_rng(0)
        self._mask = None
        self._pixel_noise = PixelNoise(self.rng)
        if self.body_radius_px > 0:
            mask = np.zeros((camera.height, camera.width), np.uint8)
            cv2.circle(
                mask,
                (int(round(camera.cx)), int(round(camera.cy))),
                int(round(self.body_radius_px)),
                255,
                -1,
            )
            self._mask = mask.astype(bool)

    @property
    def active(self) -> bool:
        return self._mask is not None or self.blur > 0 or self.noise > 0

    def hidden(self, px: np.ndarray) -> np.ndarray:
        """(N,) True where the body hides pixel (N, 2) (NaN rows: False)."""
        if self.body_radius_px <= 0:
            return np.zeros(len(px), bool)
        r = np.hypot(px[:, 0] - self.camera.cx, px[:, 1] - self.camera.cy)
        with np.errstate(invalid="ignore"):
            return r <= self.body_radius_px

    def apply(self, img: np.ndarray) -> np.ndarray:
        """The image as the sensor delivers it (uint8, same shape)."""
        if not self.active:
            return img
        out = img
        if self._mask is not None:
            out = out.copy()
            out[self._mask] = 8  # the dark underside of the body
        if self.blur > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.blur)
        if self.noise > 0:
            out = self._pixel_noise.add_u8(out.astype(np.float32), self.noise)
        return out


def optics_for(spec, camera: Camera, rng: np.random.Generator) -> CameraOptics:
    """The optics of a scenario's CameraSpec."""
    return CameraOptics(camera, spec.body_radius_px, spec.blur_sigma_px, spec.read_noise, rng)
