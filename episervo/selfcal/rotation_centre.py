"""The image centre and aspect from features swept by a rotation in place.

Planar motion, mirror axis vertical: a scene point at azimuth phi and elevation theta (mirror
frame) images at ``(cx + fx r(theta) cos phi, cy + fy r(theta) sin phi)``, r the radial
profile of the mirror and pinhole. While the robot turns about the mirror axis, theta stays
and phi turns: each feature moves on an axis-aligned ellipse about (cx, cy) whose axes have
the ratio fx / fy, whatever the mirror. With ``A = (fx / fy)^2``, ``B = cx``, ``C = A cy``
every point of track k satisfies the linear equation

    u^2 + A v^2 - 2 B u - 2 C v - D_k = 0,

one D_k per track. :func:`fit_rotation_centre` solves it by weighted least squares (each
equation divided by its gradient's norm, so its residual is the pixel distance to the
ellipse), with Huber weights re-computed a few times (IRLS), and gives the 1-sigma of the
estimate from the residuals. The D_k are eliminated by taking each track's weighted mean out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: IRLS iterations (the weights settle in three or four)
IRLS_STEPS = 6
#: below this median turn of the tracks (about the prior centre), degrees, nothing is fitted
MIN_ARC_DEG = 0.01


@dataclass(frozen=True, kw_only=True)
class CentreFit:
    """What a rotation-centre fit found.

    cx, cy: image centre, px; aspect: fx / fy. sigma_cx, sigma_cy (px), sigma_aspect: their
    1-sigma. n_tracks, n_points: what it was fitted on; arc_deg: the median angle the tracks
    swept about the fitted centre, degrees. rms_px: RMS distance of the points to their
    ellipse, px (Huber-weighted points count fully here). ok: whether there was anything to
    fit (else the numbers are NaN and ``reason`` says why).
    """

    cx: float
    cy: float
    aspect: float
    sigma_cx: float
    sigma_cy: float
    sigma_aspect: float
    n_tracks: int
    n_points: int
    arc_deg: float
    rms_px: float
    ok: bool = True
    reason: str = ""


def _refused(reason: str, n_tracks: int = 0, n_points: int = 0) -> CentreFit:
    nan = math.nan
    return CentreFit(
        cx=nan,
        cy=nan,
        aspect=nan,
        sigma_cx=nan,
        sigma_cy=nan,
        sigma_aspect=nan,
        n_tracks=n_tracks,
        n_points=n_points,
        arc_deg=nan,
        rms_px=nan,
        ok=False,
        reason=reason,
    )


def _track_index(track: np.ndarray, min_points: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(keep (N,) bool, index (N,) of each kept point's track 0..K-1, K) for tracks of at
    least ``min_points`` points."""
    labels, inverse, counts = np.unique(track, return_inverse=True, return_counts=True)
    good = counts >= min_points
    keep = good[inverse]
    remap = np.cumsum(good) - 1
    return keep, remap[inverse[keep]], int(np.count_nonzero(good))


def _centred(x: np.ndarray, k: np.ndarray, w: np.ndarray, K: int) -> np.ndarray:
    """(N, m) x minus the w-weighted mean of its track (k (N,) in 0..K-1)."""
    sw = np.bincount(k, weights=w, minlength=K)
    out = np.empty_like(x)
    for j in range(x.shape[1]):
        mean = np.bincount(k, weights=w * x[:, j], minlength=K) / sw
        out[:, j] = x[:, j] - mean[k]
    return out


def _residuals(
    u: np.ndarray, v: np.ndarray, k: np.ndarray, w: np.ndarray, K: int, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(pixel residuals (N,), gradient norms (N,)) of the points for (A, B, C) = p, the D_k
    at their weighted best."""
    A, B, C = p
    g = np.hypot(2.0 * (u - B), 2.0 * (A * v - C))
    alg = u * u + A * v * v - 2.0 * B * u - 2.0 * C * v
    alg = _centred(alg[:, None], k, w, K)[:, 0]
    return alg / np.maximum(g, 1e-9), g


def _huber(r: np.ndarray, c: float) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= c, 1.0, c / np.maximum(a, 1e-300))


def fit_rotation_centre(
    track,
    px,
    *,
    prior: tuple[float, float, float],
    min_points: int = 8,
    min_tracks: int = 20,
    huber_px: float = 1.0,
) -> CentreFit:
    """Centre and aspect from the points of tracks swept by a rotation in place.

    track: (N,) integer track of each point (a feature within one rotation segment). px:
    (N, 2) pixels (u, v). prior: (cx, cy, aspect) to start the weights from (the belief).
    Tracks of fewer than ``min_points`` points are left out; fewer than ``min_tracks``
    tracks: refused (``ok`` False, with the reason). huber_px: the Huber threshold, px.
    """
    track = np.asarray(track)
    px = np.asarray(px, dtype=np.float64)
    fin = np.isfinite(px).all(axis=1)
    track, px = track[fin], px[fin]
    keep, k, K = _track_index(track, min_points)
    if K < min_tracks:
        return _refused(
            f"{K} tracks of >= {min_points} points (need >= {min_tracks})", K, int(keep.sum())
        )
    u, v = px[keep, 0], px[keep, 1]
    cx0, cy0, asp0 = prior
    # work about the prior centre: better conditioned sums
    u0, v0 = u - cx0, v - cy0
    if not _median_arc_deg(u0, v0 * asp0, k, K) > MIN_ARC_DEG:
        return _refused("the tracks did not move (no turn)", K, len(u0))
    p = np.array([asp0 * asp0, 0.0, 0.0])
    w = np.ones(len(u0))
    for _ in range(IRLS_STEPS):
        r, g = _residuals(u0, v0, k, w, K, p)
        w = _huber(r, huber_px) / np.maximum(g, 1e-9) ** 2
        X = _centred(np.column_stack([v0 * v0, -2.0 * u0, -2.0 * v0]), k, w, K)
        y = -_centred((u0 * u0)[:, None], k, w, K)[:, 0]
        N = X.T @ (w[:, None] * X)
        try:
            p = np.linalg.solve(N, X.T @ (w * y))
        except np.linalg.LinAlgError:  # the tracks did not move: nothing to fit
            return _refused("the tracks did not move (a singular fit)", K, len(u0))
    r, g = _residuals(u0, v0, k, w, K, p)
    rw = r * np.sqrt(_huber(r, huber_px))
    dof = max(len(u0) - K - 3, 1)
    s2 = float(rw @ rw) / dof
    # covariance of p: the normal matrix in pixel units (w holds 1/g^2)
    cov = np.linalg.pinv(N) * s2
    A, B, C = p
    var = np.diag(cov)
    if not (A > 0 and np.all(np.isfinite(cov)) and np.all(var >= 0)):
        return _refused(f"degenerate fit (A = (fx/fy)^2 = {A:.3g})", K, len(u0))
    # cx = B + cx0, cy = C / A + cy0, aspect = sqrt(A)
    Jc = np.array([[0.0, 1.0, 0.0], [-C / A**2, 0.0, 1.0 / A], [0.5 / math.sqrt(A), 0.0, 0.0]])
    cj = Jc @ cov @ Jc.T
    cx, cy, asp = B + cx0, C / A + cy0, math.sqrt(A)
    return CentreFit(
        cx=float(cx),
        cy=float(cy),
        aspect=float(asp),
        sigma_cx=float(math.sqrt(max(cj[0, 0], 0.0))),
        sigma_cy=float(math.sqrt(max(cj[1, 1], 0.0))),
        sigma_aspect=float(math.sqrt(max(cj[2, 2], 0.0))),
        n_tracks=K,
        n_points=len(u0),
        arc_deg=_median_arc_deg(u - cx, (v - cy) * asp, k, K),
        rms_px=float(math.sqrt(np.mean(r * r))),
    )


def ellipse_residual_px(track, px, *, cx: float, cy: float, aspect: float, min_points: int = 8):
    """RMS distance, px, of the points to the best ellipses about a given centre and aspect
    (each track's size fitted, nothing else): the residual a calibration is judged by."""
    track = np.asarray(track)
    px = np.asarray(px, dtype=np.float64)
    fin = np.isfinite(px).all(axis=1)
    keep, k, K = _track_index(track[fin], min_points)
    if K == 0:
        return math.nan
    u, v = px[fin][keep, 0] - cx, px[fin][keep, 1] - cy
    p = np.array([aspect * aspect, 0.0, 0.0])
    _, g = _residuals(u, v, k, np.ones(len(u)), K, p)
    r, _ = _residuals(u, v, k, 1.0 / np.maximum(g, 1e-9) ** 2, K, p)
    return float(math.sqrt(np.mean(r * r)))


def _median_arc_deg(du: np.ndarray, dv: np.ndarray, k: np.ndarray, K: int) -> float:
    """Median over the tracks of the angle each swept about the centre, degrees (the span of
    its angles about their circular mean; at most 360)."""
    ang = np.arctan2(dv, du)
    c = np.bincount(k, weights=np.cos(ang), minlength=K)
    s = np.bincount(k, weights=np.sin(ang), minlength=K)
    mean = np.arctan2(s, c)
    d = np.angle(np.exp(1j * (ang - mean[k])))
    lo = np.full(K, np.inf)
    hi = np.full(K, -np.inf)
    np.minimum.at(lo, k, d)
    np.maximum.at(hi, k, d)
    return float(math.degrees(np.median(hi - lo)))


__all__ = ["CentreFit", "ellipse_residual_px", "fit_rotation_centre"]
