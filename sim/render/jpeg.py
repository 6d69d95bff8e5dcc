"""JPEG compression as a camera's link applies it: encode, then decode, at a given quality.

A grey image is coded as two horizontal bands on two threads (OpenCV releases the GIL). The
bands split at a multiple of 16 rows, so every 8 x 8 block is the same block it is in the
whole image, and a baseline grey JPEG codes each block on its own (only the DC differences
between blocks, which are lossless, change): the result equals the whole image's round
trip bit for bit (tests/test_realism.py). Colour images are coded whole (the decoder's
chroma upsampling reads across the band edge).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()
#: below this many rows a band is not worth a thread
MIN_SPLIT_ROWS = 128


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(1, thread_name_prefix="jpeg")
        return _POOL


def _code(img: np.ndarray, quality: int) -> np.ndarray:
    ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError(f"JPEG encoding of a {img.shape} {img.dtype} image failed")
    return cv2.imdecode(enc, cv2.IMREAD_UNCHANGED)


def jpeg_roundtrip(img: np.ndarray, quality: int, split: bool = True) -> np.ndarray:
    """img: (H, W) or (H, W, 3) uint8; quality 1-100. Returns the decoded image (same shape).
    split: code a grey image as two bands on two threads (the same result, faster)."""
    h = img.shape[0]
    cut = (h // 2) // 16 * 16
    if not split or img.ndim != 2 or cut < MIN_SPLIT_ROWS:
        return _code(img, quality)
    out = np.empty_like(img)

    def lower():
        out[cut:] = _code(img[cut:], quality)

    job = _pool().submit(lower)
    out[:cut] = _code(img[:cut], quality)
    job.result()
    return out
