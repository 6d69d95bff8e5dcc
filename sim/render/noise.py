"""Gaussian pixel noise, fast and from the caller's own seeded generator.

numpy's ``standard_normal`` takes about 4 ms for a 640 x 640 float32 field here, OpenCV's
``randn`` under 1 ms. Each field is drawn by OpenCV's generator seeded from the caller's
numpy generator, so a run's noise depends on its own seed only, whatever else uses
OpenCV's (thread-local) generator in between.
"""

from __future__ import annotations

import cv2
import numpy as np


def gaussian_field(out: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Fill ``out`` (float32 array, any shape) with N(0, 1) samples; returns it."""
    cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))
    cv2.randn(out, 0.0, 1.0)
    return out


def add_noise_u8(signal: np.ndarray, std, rng: np.random.Generator, buf: np.ndarray | None = None):
    """uint8 image = round(signal + N(0, std^2)), saturated to 0..255.

    signal: float32 image, grey levels. std: a number or a float32 image of the same shape.
    buf: a float32 scratch array of that shape (allocated when None)."""
    n = buf if buf is not None and buf.shape == signal.shape else np.empty_like(signal)
    gaussian_field(n, rng)
    if isinstance(std, np.ndarray):
        cv2.multiply(n, std, dst=n)
    else:
        n *= np.float32(std)
    return cv2.add(signal, n, dtype=cv2.CV_8U)
