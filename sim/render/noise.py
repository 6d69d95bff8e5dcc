"""Gaussian pixel noise, fast and from the caller's own seeded generator.

numpy's ``standard_normal`` takes about 4 ms for a 640 x 640 float32 field here, OpenCV's
``randn`` about 0.8 ms. :class:`NoiseSource` draws a larger bank once and serves each frame
a window of it, with a sixteenth of the bank drawn anew per frame: about 0.05 ms a frame.
Every draw is OpenCV's generator seeded from the caller's numpy generator, so a run's noise
depends on its own seed only, whatever else uses OpenCV's (thread-local) generator.
"""

from __future__ import annotations

import cv2
import numpy as np


def gaussian_field(out: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Fill ``out`` (float32 array, any shape) with N(0, 1) samples; returns it."""
    cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))
    cv2.randn(out, 0.0, 1.0)
    return out


class NoiseSource:
    """N(0, 1) float32 fields of one ``shape`` ((H, W) or (H, W, C)), one per :meth:`next`.

    A bank ``pad`` pixels larger than the field in each direction is drawn once. Each field
    is a window of it whose offset moves by pad/3 to 2 pad/3 (circularly) in both directions
    from the previous field's, so two consecutive fields are never shifted copies within a
    tracker's search range (at least ``pad``/3 px apart on each axis). Each call also draws
    one sixteenth of the bank's rows anew, so the whole bank is new every 16 fields. Within
    a field the samples are independent; a pixel's samples in consecutive fields are too."""

    REFRESH_PARTS = 16

    def __init__(self, shape: tuple[int, ...], rng: np.random.Generator, pad: int = 192):
        if pad < 3:
            raise ValueError(f"NoiseSource pad must be >= 3 px, got {pad}")
        self.shape, self.rng, self.pad = tuple(shape), rng, int(pad)
        H, W = self.shape[:2]
        self.bank = gaussian_field(np.empty((H + pad, W + pad, *self.shape[2:]), np.float32), rng)
        self._oy, self._ox = (int(v) for v in rng.integers(0, pad, 2))
        self._part = 0

    def next(self) -> np.ndarray:
        """A view of ``shape`` holding this frame's field (valid until the next call)."""
        p, n = self.pad, self.REFRESH_PARTS
        rows = self.bank.shape[0]
        a, b = self._part * rows // n, (self._part + 1) * rows // n
        gaussian_field(self.bank[a:b], self.rng)
        self._part = (self._part + 1) % n
        jy, jx = (int(v) for v in self.rng.integers(p // 3, 2 * p // 3 + 1, 2))
        self._oy, self._ox = (self._oy + jy) % p, (self._ox + jx) % p
        H, W = self.shape[:2]
        return self.bank[self._oy : self._oy + H, self._ox : self._ox + W]


class PixelNoise:
    """Adds Gaussian noise to images and quantises them to uint8, for one seeded generator.

    Keeps a :class:`NoiseSource` and a scratch buffer per image shape, made at the first
    image of that shape (a camera's frames all have one)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._by_shape: dict[tuple[int, ...], tuple[NoiseSource, np.ndarray]] = {}

    def add_u8(self, signal: np.ndarray, std) -> np.ndarray:
        """uint8 image = round(signal + N(0, std^2)), saturated to 0..255.

        signal: float32 image, grey levels. std: a number or a float32 image of its shape."""
        if signal.shape not in self._by_shape:
            self._by_shape[signal.shape] = (
                NoiseSource(signal.shape, self.rng),
                np.empty_like(signal),
            )
        source, n = self._by_shape[signal.shape]
        field = source.next()
        if isinstance(std, np.ndarray):
            cv2.multiply(field, std, dst=n)
        else:
            np.multiply(field, np.float32(std), out=n)
        return cv2.add(signal, n, dtype=cv2.CV_8U)
