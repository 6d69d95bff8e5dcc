"""The shape of the radial profile from pairs of views related by a planar translation.

With the image centre and aspect known, what is left of the calibration is the radial
profile: the elevation a pixel radius stands for. One direction of its error is never seen
under planar motion and does no harm: scaling the tangent of every elevation by k scales
``det[d1, d2, t]`` (t horizontal) by k, so every epipolar test reads the same. What is left,
the profile's *shape* (xi of the unified model, b / a of the hyperbolic one; the focal length
kept), shows in translation: with the headings aligned and the baseline at azimuth alpha,
``tan(theta_d) sin(phi_a - alpha) = tan(theta_a) sin(phi_d - alpha)`` for every pair (the
law of sines in the floor plane, the point at one height); with a heading offset psi, the
same with the current view turned by psi.

:func:`fit_radial_shape` searches the one shape parameter that minimises that residual over
a few frames of pairs, each frame with its own baseline azimuth and heading offset (any,
unless bounded: a grid over the circle, then a golden-section search), by a golden-section
search. Rays are
taken as (cos phi, sin phi, tan theta) and the residual divided by the RMS of tan theta, so
it does not change with the unobservable scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..camera.hyperbolic import HyperbolicCamera
from ..camera.model import Camera

#: golden-section iterations: the outer search's bracket (two grid steps) shrinks by
#: 0.618 ** 30 ~ 5e-7
OUTER_STEPS = 30
INNER_STEPS = 30
#: the shape values tried before the search (over prior * (1 -/+ rel_range))
SHAPE_GRID = 17
#: the heading offsets searched per frame: a grid over the circle, refined about its best
PSI_GRID = 73
_GOLD = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True, kw_only=True)
class ShapeFit:
    """What a radial-shape fit found.

    name: the parameter ("xi" or "b/a"); value, sigma: its estimate and 1-sigma; prior: its
    value in the camera the fit started from. residual, residual_prior: the normalised
    epipolar residual (RMS, dimensionless) at the estimate and at the prior. n_pairs,
    n_frames: what it was fitted on. ok False: nothing fitted, ``reason`` says why.
    """

    name: str
    value: float
    sigma: float
    prior: float
    residual: float
    residual_prior: float
    n_pairs: int
    n_frames: int
    ok: bool = True
    reason: str = ""


def shape_name(camera: Camera) -> str:
    return "b/a" if isinstance(camera, HyperbolicCamera) else "xi"


def shape_of(camera: Camera) -> float:
    """The camera's shape parameter: b / a (hyperbolic) or xi (unified)."""
    if isinstance(camera, HyperbolicCamera):
        return camera.b / camera.a
    return camera.xi


def with_shape(camera: Camera, value: float) -> Camera:
    """``camera`` with its shape parameter set to ``value`` (a and the focal lengths kept)."""
    if isinstance(camera, HyperbolicCamera):
        return camera.with_changes(b=camera.a * value)
    return camera.with_changes(xi=value)


def _cylinder_rays(camera: Camera, m: np.ndarray) -> np.ndarray:
    """(N, 3) rays (cos phi, sin phi, tan theta) of pixels (N, 2); NaN rows where none."""
    x = camera._back_project(m)
    h = np.hypot(x[:, 0], x[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return x / h[:, None]


def golden_min(
    f: Callable[[float], float], lo: float, hi: float, steps: int
) -> tuple[float, float]:
    """(argmin, min) of f on [lo, hi] by golden-section search."""
    a, b = lo, hi
    c, d = b - _GOLD * (b - a), a + _GOLD * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(steps):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _GOLD * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLD * (b - a)
            fd = f(d)
    return (c, fc) if fc < fd else (d, fd)


def _frame_costs(dd: np.ndarray, da: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(M,) sums of squared det[d_d, R(psi) d_a, t] over the pairs at the best horizontal
    unit t, for each of the (M,) heading offsets psi (the smaller eigenvalue of the 2 x 2
    scatter of the cross products' xy parts)."""
    c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
    ax = c * da[:, 0] - s * da[:, 1]
    ay = s * da[:, 0] + c * da[:, 1]
    az = da[:, 2]
    wx = dd[:, 1] * az - dd[:, 2] * ay
    wy = dd[:, 2] * ax - dd[:, 0] * az
    sxx, syy, sxy = (wx * wx).sum(1), (wy * wy).sum(1), (wx * wy).sum(1)
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    # (>= 0: rounding can take an exact fit's eigenvalue a hair below zero)
    return np.maximum(0.5 * tr - np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0)), 0.0)


def _best_psi(dd: np.ndarray, da: np.ndarray, psi_max: float) -> float:
    """The smallest of :func:`_frame_costs` over heading offsets within +/- psi_max: a grid
    of PSI_GRID steps, then a golden-section search about its best point."""
    grid = np.linspace(-psi_max, psi_max, PSI_GRID)
    costs = _frame_costs(dd, da, grid)
    i = int(np.argmin(costs))
    step = grid[1] - grid[0]

    def f(p: float) -> float:
        return float(_frame_costs(dd, da, np.array([p]))[0])

    return golden_min(f, grid[i] - step, grid[i] + step, INNER_STEPS)[1]


def _cost(
    camera: Camera, frames: list[tuple[np.ndarray, np.ndarray]], psi_max: float
) -> tuple[float, int]:
    """(summed normalised squared residual, pairs) of the frames under ``camera``, each frame
    at its best psi and baseline azimuth."""
    total, n = 0.0, 0
    for md, ma in frames:
        dd, da = _cylinder_rays(camera, md), _cylinder_rays(camera, ma)
        ok = np.isfinite(dd).all(axis=1) & np.isfinite(da).all(axis=1)
        dd, da = dd[ok], da[ok]
        if len(dd) < 3:
            continue
        scale = float(np.mean(dd[:, 2] ** 2 + da[:, 2] ** 2)) / 2.0
        total += _best_psi(dd, da, psi_max) / max(scale, 1e-300)
        n += len(dd)
    return total, n


def fit_radial_shape(
    camera: Camera,
    frames: list[tuple[np.ndarray, np.ndarray]],
    *,
    rel_range: float = 0.4,
    min_pairs: int = 30,
    psi_max: float = math.pi,
) -> ShapeFit:
    """The shape parameter that best explains aligned-translation pairs.

    camera: the calibration to refine (its centre and aspect taken as right). frames: a few
    (md, ma) pairs of (n, 2) desired and current pixels of views related by a planar motion:
    a translation and a rotation about the axis of at most psi_max radians (any, by default:
    the heading need not be known). The search spans the prior value times (1 -/+
    rel_range). Fewer than ``min_pairs`` usable pairs: refused.
    """
    name, prior = shape_name(camera), shape_of(camera)
    r0, n = _cost(camera, frames, psi_max)
    if n < min_pairs:
        nan = math.nan
        return ShapeFit(
            name=name,
            value=nan,
            sigma=nan,
            prior=prior,
            residual=nan,
            residual_prior=nan,
            n_pairs=n,
            n_frames=len(frames),
            ok=False,
            reason=f"{n} usable pairs (need >= {min_pairs})",
        )

    def cost(v: float) -> float:
        return _cost(with_shape(camera, v), frames, psi_max)[0]

    # the cost need not have one minimum over the range (a heading offset of half a turn
    # may fit a wrong shape better): a grid first, then a search about its best point
    grid = prior * (1.0 + np.linspace(-rel_range, rel_range, SHAPE_GRID))
    i = int(np.argmin([cost(float(v)) for v in grid]))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, SHAPE_GRID - 1)]
    best, r1 = golden_min(cost, float(lo), float(hi), OUTER_STEPS)
    # 1-sigma from the curvature: r(v) ~ r1 + (v - best)^2 / (2 var) * 2 * s2 / ...
    h = 1e-3 * abs(best)
    curv = (cost(best + h) - 2.0 * r1 + cost(best - h)) / (h * h)
    dof = max(n - 1 - 2 * len(frames), 1)
    s2 = r1 / dof
    sigma = math.sqrt(2.0 * s2 / curv) if curv > 0 else math.inf
    return ShapeFit(
        name=name,
        value=float(best),
        sigma=float(sigma),
        prior=prior,
        residual=math.sqrt(r1 / n),
        residual_prior=math.sqrt(r0 / n),
        n_pairs=n,
        n_frames=len(frames),
    )


__all__ = ["ShapeFit", "fit_radial_shape", "shape_name", "shape_of", "with_shape"]
