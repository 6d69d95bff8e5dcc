"""Matching the current image against the desired one: the detection mask, SIFT on a chosen
number of threads, and mutual-best descriptor pairs under Lowe's ratio test."""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import Camera


def ring_mask(camera: Camera, margin_px: float, inner_radius_px: float) -> np.ndarray:
    """(H, W) uint8 detection mask, 255 where features are looked for: ``margin_px`` inside
    the mirror rim (half the smaller image side for a camera without one), outside
    ``inner_radius_px`` (radii in px, made round for unequal fx, fy), and inside the
    calibration's own mask (dead zone, hidden sectors)."""
    c = camera
    vv, uu = np.mgrid[0 : c.height, 0 : c.width]
    r = np.hypot((uu - c.cx) * c.f_mean / c.fx, (vv - c.cy) * c.f_mean / c.fy)
    rim = c.rim_px if np.isfinite(c.rim_px) else 0.5 * min(c.width, c.height)
    m = (r < rim - margin_px) & (r > inner_radius_px)
    m &= c.mask_image() > 0  # the calibration's dead zone and hidden sectors
    return (m * 255).astype(np.uint8)


def detect(sift, gray: np.ndarray, mask: np.ndarray, threads: int = 0):
    """SIFT keypoints and descriptors of (H, W) uint8 ``gray`` inside ``mask``, on
    ``threads`` OpenCV threads (0: the process's setting, left as it is)."""
    if not threads:
        return sift.detectAndCompute(gray, mask)
    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        return sift.detectAndCompute(gray, mask)
    finally:
        cv2.setNumThreads(before)


def mutual_ratio_matches(
    a: np.ndarray, b: np.ndarray, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """Descriptor pairs (i, j) where b[j] is a[i]'s nearest neighbour, nearer than ``ratio``
    times the second nearest (Lowe's test), and a[i] is b[j]'s nearest too (mutual best).

    a: (N, D), b: (M, D) float32 descriptors, M >= 2. Returns ((K,) indexes into a, (K,)
    into b), in a's order. All squared L2 distances come from one matrix product (both
    directions share it): about a sixth of the time of OpenCV's brute-force matcher run
    once each way, and the same pairs up to float32 rounding of near ties. b's nearest a
    is read with an argmin down only the columns some a reaches at their least distance (an
    argmin down every column of a row-major matrix costs twenty times a min): the same
    answer, the first of exactly equal a included."""
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    d = a @ b.T
    d *= -2.0
    d += np.einsum("ij,ij->i", a, a)[:, None]
    d += np.einsum("ij,ij->i", b, b)[None, :]
    rows = np.arange(len(a))
    j1 = np.argmin(d, axis=1)
    d1 = d[rows, j1]  # a copy (fancy indexing)
    # a[i] can be b[j1]'s nearest only at that column's least distance; of those columns,
    # the argmin down each (the first a of equals) decides
    reach = d1 <= d.min(axis=0)[j1]
    cols = np.unique(j1[reach])
    back = np.full(len(b), -1)
    back[cols] = np.argmin(d[:, cols], axis=0)
    d[rows, j1] = np.inf
    d2 = d.min(axis=1)
    ok = (np.maximum(d1, 0.0) < (ratio * ratio) * d2) & (back[j1] == rows)
    return rows[ok], j1[ok]


def match_desired(
    desired_des: np.ndarray, kp, des, exclude: np.ndarray, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """The current image's features (``kp``, ``des`` as SIFT gives them) matched to the
    desired image's (D, 128) descriptors: ((K,) int64 desired indexes, (K, 2) current
    pixels), leaving out the desired features in ``exclude`` (none when it is empty)."""
    if des is None or len(kp) < 2 or len(desired_des) < 2:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    di, dj = mutual_ratio_matches(desired_des, des, ratio)
    keep = ~np.isin(di, exclude)
    di, dj = di[keep], dj[keep]
    pts = np.array([k.pt for k in kp], np.float64).reshape(-1, 2)
    return di.astype(np.int64), pts[dj]
