"""Procedural textures with corners and blobs at several scales (deterministic from a seed)."""

from __future__ import annotations

import cv2
import numpy as np


def blob_texture(width: int, height: int, texels_per_m: float, rng: np.random.Generator,
                 density: float = 1.0, colour: bool = True, min_size_m: float = 0.04,
                 max_size_m: float = 1.0) -> np.ndarray:
    """(height, width, 3) uint8 BGR texture: a "dead leaves" pattern of rectangles, discs and
    triangles, sizes log-uniform in [min_size_m, max_size_m], on a mid-grey base, lightly
    blurred (one texel) so the pattern is band-limited for the renderer's bilinear sampling.

    density scales the number of shapes per square metre.
    """
    img = np.empty((height, width, 3), np.uint8)
    img[:] = rng.integers(90, 160, 3, dtype=np.uint8)
    area_m2 = width * height / texels_per_m ** 2
    n = int(density * 6.0 * area_m2) + 1
    sizes = np.exp(rng.uniform(np.log(min_size_m), np.log(max_size_m), n)) * texels_per_m
    # big shapes first, small ones on top: every scale stays visible
    order = np.argsort(-sizes)
    xs = rng.uniform(0, width, n)
    ys = rng.uniform(0, height, n)
    kinds = rng.integers(0, 3, n)
    cols = rng.integers(0, 256, (n, 3))
    if not colour:
        cols[:] = cols[:, :1]
    for i in order:
        s = max(2.0, float(sizes[i]))
        x, y = float(xs[i]), float(ys[i])
        c = tuple(int(v) for v in cols[i])
        if kinds[i] == 0:
            w, h = s * rng.uniform(0.5, 1.5), s * rng.uniform(0.5, 1.5)
            cv2.rectangle(img, (int(x), int(y)), (int(x + w), int(y + h)), c, -1, cv2.LINE_AA)
        elif kinds[i] == 1:
            cv2.circle(img, (int(x), int(y)), int(s / 2), c, -1, cv2.LINE_AA)
        else:
            pts = np.array([[x, y], [x + s, y + rng.uniform(-s, s) / 2],
                            [x + rng.uniform(0, s), y + s]], np.int32)
            cv2.fillConvexPoly(img, pts, c, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 1.0)
