"""How far the image says the goal is, how well it can say it, and the test DONE must pass.

The controller never sees ground truth. What it can measure at each frame of the translation
(derotated current view, epipole direction c):

- its noise floor: in pure translation every current feature lies on the epipolar great
  circle of its desired feature, so each pair's displacement *across* that circle is noise
  alone (both views' noise). Its robust spread is the per-pair noise, radians, and in pixels at
  the features' median image scale;
- the signed offset Lambda along the baseline: each pair's displacement *along* its circle is
  -lambda sin_i / rho_i (lambda: the distance to the goal along c, rho_i the point's depth),
  so the weighted mean Lambda = -sum(along_i sin_i) / sum(sin_i^2) is lambda times a mean
  inverse depth kappa. It is signed (no absolute value to bias it at the floor), so it falls
  to zero at the goal and its standard error from the floor is known;
- kappa, from the motion: Lambda changes by kappa per metre travelled along c, and the
  commanded travel is known. The distance estimate is Lambda / kappa, metres.

``arrival_test`` is the one place where the verdict DONE is decided.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..biconic import baseline_components, rotate_about_axis
from ..camera.model import Camera
from .planar_fit import PlanarFit, PlanarFits
from .planar_fit import planar_motion as planar_motion  # its home before planar_fit.py

#: E|d| of a 2-D Gaussian offset whose per-axis deviation is 1: sqrt(pi / 2)
RAYLEIGH_MEAN = math.sqrt(math.pi / 2.0)
#: robust standard deviation from the median absolute value of a zero-mean Gaussian
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True, kw_only=True)
class ArrivalEstimate:
    """One frame's estimate of where the goal is, from the image alone.

    noise_rad / noise_px: per-pair noise (across-circle robust deviation), radians and pixels.
    s_floor_px: the s_mean this noise alone gives at the goal, pixels.
    offset_rad, offset_se_rad: Lambda along c and its standard error, radians (positive: the
    robot is on the +c side of the goal). planar_rad: (2,) the same fitted in the floor plane
    with no epipole (x, y of the robot frame, radians; see :func:`planar_motion`) and
    planar_se_rad its largest standard error. kappa: inverse depth in use, 1/m
    (``kappa_measured``: learnt from the robot's own motion, else the prior).
    along_m: offset_rad / kappa, metres, signed; distance_m, distance_se_m: |planar| / kappa
    and its error (the larger axis), metres; planar_var_m2: (2,) variance of each axis, m^2.
    dheading_rad: the residual heading of the planar fit, radians (add it
    to the heading estimate the view was derotated by); heading_se_rad: its standard error.
    n: pairs used.
    """

    noise_rad: float
    noise_px: float
    s_floor_px: float
    offset_rad: float
    offset_se_rad: float
    planar_rad: np.ndarray
    planar_se_rad: float
    kappa: float
    kappa_measured: bool
    along_m: float
    distance_m: float
    distance_se_m: float
    planar_var_m2: np.ndarray
    dheading_rad: float
    heading_se_rad: float
    n: int

    @property
    def planar_m(self) -> np.ndarray:
        """(2,) planar offset of the robot from the goal, metres, robot frame (estimate)."""
        return self.planar_rad / self.kappa


_NAN2 = np.full(2, np.nan)
_NAN2.setflags(write=False)


class ArrivalEstimator:
    """Keeps kappa from the commanded motion and gives an :class:`ArrivalEstimate` per frame.

    MAX_LAG: frames of delay between a command and its image that the kappa fit allows for.

    Call :meth:`update` once per TRANSLATE frame with the derotated unit directions, the epipole
    c in use and the cumulative commanded displacement along c (metres, robot frame).
    """

    MAX_LAG = 8

    def __init__(
        self,
        camera: Camera,
        kappa_prior: float,
        window_frames: int,
        min_travel_m: float,
        kappa_bounds: tuple[float, float],
    ):
        self.camera = camera
        self.kappa = kappa_prior
        self.measured = False
        self.window_len = max(3, int(window_frames))
        self.window: deque[tuple[float, float]] = deque(maxlen=self.window_len)
        self.min_travel = min_travel_m
        self.bounds = kappa_bounds
        # kappa is learnt only where the offset stands far above its noise: near the goal the
        # epipole (hence the direction of the fit) is lost in the noise
        self.learn_above = 50.0
        self.near_m = 0.1  # m; farther, a translation with uneven depths biases the fit
        # what depends on the desired view alone, kept from frame to frame (found again by
        # the exact bytes of the desired pairs)
        self._fits = PlanarFits(2)
        self._px_scale: tuple[tuple[bytes, bytes], float] | None = None

    def update(
        self,
        ud: np.ndarray,
        ua: np.ndarray,
        md: np.ndarray,
        c: np.ndarray,
        displacement_m: float,
        sign_ref: float = 1.0,
    ) -> ArrivalEstimate:
        """ud, ua: (n, 3) desired and derotated current unit directions; md: (n, 2) desired
        pixels; c: (3,) unit epipole in use. displacement_m: cumulative commanded motion along
        a fixed reference direction, metres; sign_ref: sign of c . that direction (so the
        offsets fitted against it keep one sign convention when c turns round).

        Within ``near_m`` of the goal the planar fit's residual heading is taken out of ua
        first, so the across-circle residuals (the noise floor) hold noise, not heading."""
        ua, dpsi0, first = self._near_derotation(ud, ua)
        along, across, sin = baseline_components(ud, ua, c)
        # where finite, along and across are at most |ua - ud| <= 2: their sum is finite
        # exactly when both are
        good = np.isfinite(along + across) & (sin > 1e-3)
        n = int(np.count_nonzero(good))
        if n < len(good):
            along, across, sin = along[good], across[good], sin[good]
            ud, ua, md = ud[good], ua[good], md[good]
        if n < 3:
            return self._no_estimate(n)
        fit = _fit_along_baseline(along, across, sin)
        if fit.keep is None and first is not None and first[0] == n:
            _, dpsi, tau, pf = first  # the same pairs and view as the near test solved
        else:
            udk, uak = (ud, ua) if fit.keep is None else (ud[fit.keep], ua[fit.keep])
            pf = self._fits.of(udk)
            dpsi, tau = pf.solve(uak)
        tau_se = fit.noise * math.sqrt(pf.tau_var_max)
        px_per_rad = self._px_per_rad(ud, md)
        if abs(fit.offset) > self.learn_above * fit.se:
            self._learn_kappa(displacement_m, sign_ref * fit.offset)
        noise, k = fit.noise, self.kappa
        noise_px = noise * px_per_rad
        return ArrivalEstimate(
            noise_rad=noise,
            noise_px=noise_px,
            s_floor_px=RAYLEIGH_MEAN * noise_px,
            offset_rad=fit.offset,
            offset_se_rad=fit.se,
            planar_rad=tau,
            planar_se_rad=tau_se,
            kappa=k,
            kappa_measured=self.measured,
            along_m=fit.offset / k,
            distance_m=float(np.hypot(tau[0], tau[1])) / k,
            distance_se_m=tau_se / k,
            planar_var_m2=noise**2 * pf.var[1:] / k**2,
            dheading_rad=dpsi + dpsi0,
            heading_se_rad=noise * math.sqrt(float(pf.var[0])),
            n=n,
        )

    def _near_derotation(
        self, ud: np.ndarray, ua: np.ndarray
    ) -> tuple[np.ndarray, float, tuple[int, float, np.ndarray, PlanarFit] | None]:
        """(ua, dpsi0, first): within ``near_m`` of the goal (by the planar fit of all finite
        pairs) ua rotated by that fit's residual heading dpsi0, radians, and first None; else
        ua as given, 0 and first = (pairs, dpsi, tau, fit) of that fit, which update reuses
        when it fits the same pairs."""
        ok = np.isfinite(ua[:, 0]) & np.isfinite(ud[:, 0])
        n = int(np.count_nonzero(ok))
        if n < 3:
            return ua, 0.0, None
        udo, uao = (ud, ua) if n == len(ok) else (ud[ok], ua[ok])
        pf = self._fits.of(udo)
        d0, tau0 = pf.solve(uao)
        if math.isfinite(d0) and float(np.hypot(tau0[0], tau0[1])) / self.kappa < self.near_m:
            return rotate_about_axis(ua, d0), d0, None
        return ua, 0.0, (n, d0, tau0, pf)

    def _no_estimate(self, n: int) -> ArrivalEstimate:
        """The estimate of a frame with fewer than 3 usable pairs: NaN but kappa and n."""
        nan = math.nan
        return ArrivalEstimate(
            noise_rad=nan,
            noise_px=nan,
            s_floor_px=nan,
            offset_rad=nan,
            offset_se_rad=nan,
            planar_rad=_NAN2,
            planar_se_rad=nan,
            kappa=self.kappa,
            kappa_measured=self.measured,
            along_m=nan,
            distance_m=nan,
            distance_se_m=nan,
            planar_var_m2=_NAN2,
            dheading_rad=nan,
            heading_se_rad=nan,
            n=n,
        )

    def _px_per_rad(self, ud: np.ndarray, md: np.ndarray) -> float:
        """Median image scale of the features, pixels per radian (along elevation), from the
        first 64 pairs; kept for the next frame (the desired view does not change, so the
        same desired pairs give the same bytes and the same scale)."""
        k = min(len(ud), 64)
        u, m = ud[:k], md[:k]
        key = (np.ascontiguousarray(u).tobytes(), np.ascontiguousarray(m).tobytes())
        if self._px_scale is not None and self._px_scale[0] == key:
            return self._px_scale[1]
        t = np.column_stack([-u[:, 0] * u[:, 2], -u[:, 1] * u[:, 2], u[:, 0] ** 2 + u[:, 1] ** 2])
        eps = 1e-3
        p = self.camera.pixel_from_direction(
            u + eps * t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
        )
        d = np.hypot(p[:, 0] - m[:, 0], p[:, 1] - m[:, 1]) / eps
        d = d[np.isfinite(d)]
        scale = _median(d, own=True) if d.size else self.camera.f_mean
        self._px_scale = (key, scale)
        return scale

    def _learn_kappa(self, displacement_m: float, offset: float) -> None:
        """kappa = d Lambda / d displacement along c, fitted over the last frames once they
        span ``min_travel_m`` of commanded motion (frozen near the goal, where they do not).

        The image shows a command only after the actuation and image delay, so Lambda is
        regressed on the displacement of up to ``MAX_LAG`` frames earlier and the lag that
        fits best is taken (a command ramp seen late would otherwise halve kappa)."""
        self.window.append((displacement_m, offset))
        n = len(self.window)
        if n < self.window_len:
            return
        x_all, y_all = np.array(self.window).T.copy()  # (n,) each, contiguous
        # the travel of each lag's displacements (a prefix of the window): running max - min
        travel = (np.maximum.accumulate(x_all) - np.minimum.accumulate(x_all)).tolist()
        lags = [
            lag
            for lag in range(0, min(self.MAX_LAG, n - 8) + 1)
            if not travel[n - lag - 1] < self.min_travel
        ]
        best = _best_lag(x_all, y_all, lags)
        if best is None or not math.isfinite(best[1]) or best[1] <= 0:
            return
        k = min(max(best[1], self.bounds[0]), self.bounds[1])
        self.kappa = k if not self.measured else 0.8 * self.kappa + 0.2 * k
        self.measured = True


@functools.lru_cache(maxsize=4)
def _shifts(n: int, lags: tuple[int, ...]) -> np.ndarray:
    """(len(lags), n) indices lag + j of a window of n (clipped at its end), read-only."""
    shift = np.minimum(np.array(lags)[:, None] + np.arange(n), n - 1)
    shift.flags.writeable = False
    return shift


def _best_lag(x_all: np.ndarray, y_all: np.ndarray, lags: list[int]) -> tuple[float, float] | None:
    """(mean squared residual, slope) of the least-squares line of y_all[lag:] on
    x_all[:n - lag] for the lag that fits best (the first of equals), None if no lag has
    spread in x. x_all, y_all: (n,) contiguous; lags: the lags to try, ascending.

    Each lag's numbers are those of fitting it alone (the same sums, dot products and
    divisions, element by element); the lags' centred values and residuals are formed
    together, as rows of (len(lags), n) arrays of which each lag reads its first n - lag."""
    if not lags:
        return None
    n = x_all.size
    m = [n - lag for lag in lags]  # each lag's number of pairs
    add = np.add.reduce  # each mean as _mean takes it
    X = x_all - np.array([add(x_all[:k]) / k for k in m])[:, None]  # x - mean(x), per lag
    Y = y_all[_shifts(n, tuple(lags))] - np.array([add(y_all[-k:]) / k for k in m])[:, None]
    fits = []  # (row, pairs, slope) of the lags with spread in x
    for i, k in enumerate(m):
        xc = X[i, :k]
        sxx = float(np.dot(xc, xc))
        if sxx <= 0:
            continue
        fits.append((i, k, float(np.dot(xc, Y[i, :k]) / sxx)))
    if not fits:
        return None
    slopes = np.zeros(len(lags))
    for i, _, slope in fits:
        slopes[i] = slope
    R = Y - slopes[:, None] * X  # residuals y - slope x, per lag
    best = None
    for i, k, slope in fits:
        r = R[i, :k]
        sse = float(np.dot(r, r)) / k
        if best is None or sse < best[0]:
            best = (sse, slope)
    return best


@dataclass(frozen=True)
class _BaselineFit:
    """The fit along the baseline of one frame's pairs. noise: per-pair noise, radians (robust
    deviation across the circles); offset, se: Lambda and its standard error, radians;
    keep: (n,) the pairs the offset was refitted on, or None if it kept them all."""

    noise: float
    offset: float
    se: float
    keep: np.ndarray | None


def _fit_along_baseline(along: np.ndarray, across: np.ndarray, sin: np.ndarray) -> _BaselineFit:
    """Noise floor and signed offset Lambda = -sum(along sin) / sum(sin^2) of (n,) finite
    components (:func:`~episervo.biconic.baseline_components`), refitted without outliers."""
    n = int(along.size)
    noise = MAD_TO_SIGMA * _median(np.abs(across), own=True)
    w = float(np.dot(sin, sin))
    offset = -float(np.dot(along, sin)) / w
    # outliers (mismatched tracks) would drag the means: refit without pairs whose along
    # residual exceeds 5 noise deviations plus the depth spread of the model
    size = np.abs(along + offset * sin)  # |residual|
    scale = max(noise, MAD_TO_SIGMA * _median(size))
    keep = size <= 5.0 * scale + 1e-12
    kept = int(np.count_nonzero(keep))
    refit = 3 <= kept < n
    if refit:
        sk = sin[keep]
        w = float(np.dot(sk, sk))
        offset = -float(np.dot(along[keep], sk)) / w
    se = noise / math.sqrt(w) if w > 0 else math.inf
    return _BaselineFit(noise, offset, se, keep if refit else None)


def _mean(x: np.ndarray) -> np.float64:
    """``x.mean()`` of a (n,) float array, n >= 1, by np.mean's own arithmetic (the pairwise
    sum over the count) without its overhead."""
    return np.add.reduce(x) / x.size


def _median(x: np.ndarray, own: bool = False) -> float:
    """``float(np.median(x))`` of a finite (n,) array, n >= 1, without np.median's overhead:
    the same order statistics and the same mean of the middle two (np.partition's own
    partition, on a copy; in place when the caller gives up ``x``: ``own``)."""
    n = x.size
    k = n // 2
    p = x if own else x.copy()
    if n % 2:
        p.partition(k)
        return float(p[k])
    p.partition((k - 1, k))
    return float((p[k - 1] + p[k]) / 2.0)


@dataclass(frozen=True)
class ArrivalVerdict:
    """ok: the image says the robot is at the goal. reason: why (or why not), for people."""

    ok: bool
    position_ok: bool
    heading_ok: bool
    reason: str


def arrival_test(est: ArrivalEstimate, s_mean: float, heading: float | None, cfg) -> ArrivalVerdict:
    """DONE's test, from the image only (``cfg``: a ControllerConfig).

    Position: s_mean is no more than what the noise floor alone explains
    (``done_floor_factor`` x the floor + ``s_stop_px``); the planar distance estimate is
    consistent with zero (within ``done_z`` standard errors, or ``done_distance_m``); and its
    upper bound (estimate + claim_z errors) is within ``claim_distance_m``. Heading: the
    estimate is within max(heading_done_rad, done_z errors) and its bound (claim_z errors)
    within ``claim_heading_rad``. claim_z (4) exceeds done_z (3): the bound is a claim about
    the ground truth, whose error tails are measured a little heavier than a Gaussian's.
    """
    z = cfg.done_z
    if not math.isfinite(est.offset_rad) or not math.isfinite(s_mean):
        return ArrivalVerdict(False, False, False, "no arrival estimate (too few pairs)")
    s_limit = cfg.done_floor_factor * est.s_floor_px + cfg.s_stop_px
    d, se = est.distance_m, est.distance_se_m
    d_limit = max(z * se, cfg.done_distance_m)
    # the claim's scale: kappa learnt from the motion, else (a robot that never moved, e.g.
    # taught where it stands) the farthest scene allowed, kappa_min, bounds it
    scale = 1.0 if est.kappa_measured else est.kappa / cfg.kappa_min
    why = []
    s_ok = s_mean <= s_limit
    if not s_ok:
        why.append(f"s_mean {s_mean:.3g} px > {s_limit:.3g} (floor {est.s_floor_px:.3g})")
    d_ok = d <= d_limit
    if not d_ok:
        why.append(f"distance estimate {d * 100:.2f} cm beyond {d_limit * 100:.2f}")
    zc = cfg.claim_z
    bound = (d + zc * se) * scale
    resolvable = bound <= cfg.claim_distance_m
    if d_ok and not resolvable:
        why.append(
            f"the image bounds the distance only to {bound * 100:.1f} cm "
            f"(noise {est.noise_px:.2f} px), more than {cfg.claim_distance_m * 100:g}"
        )
    h_ok = True
    if heading is not None:
        h_se = z * est.heading_se_rad
        h_limit = max(cfg.heading_done_rad, h_se)
        h_ok = (
            abs(heading) <= h_limit
            and abs(heading) + zc * est.heading_se_rad <= cfg.claim_heading_rad
        )
        if not h_ok:
            why.append(
                f"heading estimate {math.degrees(heading):+.4f} deg beyond "
                f"{math.degrees(h_limit):.4f} (or its bound beyond "
                f"{math.degrees(cfg.claim_heading_rad):g})"
            )
    pos_ok = s_ok and d_ok and resolvable
    ok = pos_ok and h_ok
    text = (
        f"s_mean {s_mean:.3g} px (floor {est.s_floor_px:.3g}), distance estimate "
        f"{d * 100:.2f} +/- {se * 100:.2f} cm"
    )
    return ArrivalVerdict(ok, pos_ok, h_ok, text if ok else "; ".join(why))
