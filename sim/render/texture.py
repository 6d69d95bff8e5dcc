"""Procedural textures with corners and blobs at several scales (deterministic from a seed)."""

from __future__ import annotations

import cv2
import numpy as np


def blob_texture(
    width: int,
    height: int,
    texels_per_m: float,
    rng: np.random.Generator,
    density: float = 1.0,
    colour: bool = True,
    min_size_m: float = 0.04,
    max_size_m: float = 1.0,
) -> np.ndarray:
    """(height, width, 3) uint8 BGR texture: a "dead leaves" pattern of rectangles, discs and
    triangles, sizes log-uniform in [min_size_m, max_size_m], on a mid-grey base, lightly
    blurred (one texel) so the pattern is band-limited for the renderer's bilinear sampling.

    density scales the number of shapes per square metre.
    """
    img = np.empty((height, width, 3), np.uint8)
    img[:] = rng.integers(90, 160, 3, dtype=np.uint8)
    area_m2 = width * height / texels_per_m**2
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
            pts = np.array(
                [[x, y], [x + s, y + rng.uniform(-s, s) / 2], [x + rng.uniform(0, s), y + s]],
                np.int32,
            )
            cv2.fillConvexPoly(img, pts, c, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def panel_texture(
    width: int, height: int, texels_per_m: float, rng: np.random.Generator, colour: bool = True
) -> np.ndarray:
    """(height, width, 3) uint8 BGR texture of another kind than :func:`blob_texture`: a
    wall of panels 0.6-2.4 m wide (shelving, posters, doors), each filled with one of
    stripes, a checker, a grid of labels or a plain tone with a few marks, lightly blurred.
    A second world to test against is not the first one re-seeded."""
    img = np.empty((height, width, 3), np.uint8)
    img[:] = rng.integers(60, 200, 3, dtype=np.uint8)
    x = 0
    t = texels_per_m
    while x < width:
        w = int(rng.uniform(0.6, 2.4) * t)
        y0 = int(rng.uniform(0.0, 0.4) * height)
        y1 = height - int(rng.uniform(0.0, 0.3) * height)
        base = rng.integers(0, 256, 3)
        other = rng.integers(0, 256, 3)
        if not colour:
            base[:], other[:] = base[0], other[0]
        b, o = tuple(int(v) for v in base), tuple(int(v) for v in other)
        cv2.rectangle(img, (x, y0), (x + w, y1), b, -1)
        kind = int(rng.integers(0, 4))
        if kind == 0:  # stripes, either way
            step = max(3, int(rng.uniform(0.05, 0.3) * t))
            horizontal = bool(rng.integers(0, 2))
            for k in range(0, (y1 - y0) if horizontal else w, 2 * step):
                if horizontal:
                    cv2.rectangle(img, (x, y0 + k), (x + w, y0 + k + step), o, -1)
                else:
                    cv2.rectangle(img, (x + k, y0), (x + k + step, y1), o, -1)
        elif kind == 1:  # checker
            cell = max(4, int(rng.uniform(0.1, 0.4) * t))
            for i, yy in enumerate(range(y0, y1, cell)):
                for j, xx in enumerate(range(x, x + w, cell)):
                    if (i + j) % 2:
                        cv2.rectangle(img, (xx, yy), (xx + cell, yy + cell), o, -1)
        elif kind == 2:  # labels on shelves
            for yy in range(y0, y1, max(6, int(0.45 * t))):
                cv2.line(img, (x, yy), (x + w, yy), o, max(1, int(0.04 * t)))
                for _ in range(int(rng.integers(1, 5))):
                    lx = x + int(rng.uniform(0, max(1, w - 0.3 * t)))
                    c = tuple(int(v) for v in rng.integers(0, 256, 3))
                    cv2.rectangle(
                        img,
                        (lx, yy + 3),
                        (lx + int(0.2 * t), yy + int(0.15 * t)),
                        c if colour else (c[0],) * 3,
                        -1,
                    )
        else:  # plain, a few marks
            for _ in range(int(rng.integers(2, 8))):
                cx_, cy_ = x + int(rng.uniform(0, w)), int(rng.uniform(y0, y1))
                cv2.circle(img, (cx_, cy_), int(rng.uniform(0.03, 0.2) * t), o, -1, cv2.LINE_AA)
        x += w + int(rng.uniform(0.0, 0.3) * t)
    return cv2.GaussianBlur(img, (0, 0), 1.0)
