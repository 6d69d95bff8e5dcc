"""The renderer's per-frame pixel pass, compiled (numba): every pixel's atlas coordinates.

The OpenCV path of the same computation takes a dozen passes over full-image float32 images
(three table lookups, the floor and ceiling coordinates, the masks, the copies); here each
pixel inside the rim is read once and its coordinates computed in registers, from per-pixel
constants packed row by row so that the pass reads memory in order. Sampling the atlas
stays one ``cv2.remap`` (vectorised, faster than a compiled scalar loop).

Compiled once and cached beside this file (``__pycache__``; where that is read-only,
numba's user-wide cache or ``NUMBA_CACHE_DIR``), so a process pays the compilation once per
installation, not once per start; where no cache directory is writable at all (a read-only
install and home), every process compiles it (about 1 s). The renderer loads it when it is
built.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def _compiled(fn):
    """``fn`` compiled (no bounds checks, the GIL released), cached on disk where possible."""
    opts = dict(nogil=True, boundscheck=False)
    try:
        return njit(cache=True, **opts)(fn)
    except RuntimeError:  # numba finds no writable cache directory: compile in each process
        return njit(cache=False, **opts)(fn)


# the packed per-pixel constants: float32 columns of ``consts``
TAN, P, Q, BX, BY, THR = range(6)
N_CONSTS = 6


@_compiled
def atlas_coords(
    index: np.ndarray,
    lookup: np.ndarray,
    consts: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    tc: np.ndarray,
    pose_terms: np.ndarray,
    mx: np.ndarray,
    my: np.ndarray,
) -> None:
    """Write the atlas coordinates of the pixels inside the rim into ``mx``, ``my``.

    index: (N,) int64 flat pixel index; lookup: (N,) int32 entry in the oversampled tables;
    consts: (N, 6) float32 per-pixel constants (tan el, P, Q, base x, base y, the far
    threshold); ta, tb, tc: (K M,) float32 tables of the vertical surfaces (x and y atlas
    offsets, C = D t); pose_terms: (7,) float32 cos theta, sin theta, x0 ft, y0 ft, the low
    and high hit height of the walls' band (texels), the low-passed copy's x offset;
    mx, my: (H W,) float32, left as they are outside the rim.

    A pixel whose hit height D t tan(el) lies in the walls' band reads the tables; else it
    sees the floor or ceiling at base + pose offset + (P c - Q s, P s + Q c). A wall pixel
    covering more than 1.5 texels (C above its threshold) reads the low-passed copy."""
    c, s, gx, gy = pose_terms[0], pose_terms[1], pose_terms[2], pose_terms[3]
    lo, hi, low_x = pose_terms[4], pose_terms[5], pose_terms[6]
    for p in range(index.shape[0]):
        k = lookup[p]
        cc = tc[k]
        dz = cc * consts[p, TAN]
        o = index[p]
        if lo <= dz <= hi:
            x = ta[k]
            if cc > consts[p, THR]:
                x += low_x
            mx[o] = x
            my[o] = tb[k] - dz
        else:
            pp, qq = consts[p, P], consts[p, Q]
            mx[o] = (pp * c - qq * s + gx) + consts[p, BX]
            my[o] = (pp * s + qq * c + gy) + consts[p, BY]
