"""Where am I on the route: the key images ranked against the current view.

A repeat may start anywhere near its route, and one that lost its key (a person in the way)
looks for the route again once the view clears. Both rank keys against the view by the
pairs it shares with each (the tracker's verified pairs, matched afresh) and, among those
that share nearly the most, by how far apart the pairs' rays are once the best rotation about
the mirror axis is taken out (:func:`derotated_residual`: rotation-invariant, it grows with
the distance to the key). A panorama turns freely in azimuth, so both rank keys whatever
the heading. The in-process repeat (``episervo_sim.route_repeat``) and the route node over
Zenoh (``episervo_services.route``) rank by this module.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera

#: when lost, the keys within this many of the lost one are ranked
RECOVER_WINDOW = 8


def window(n: int, around: int | None) -> range:
    """The keys to rank of a route of ``n``: all (``around`` None), else those within
    :data:`RECOVER_WINDOW` of key ``around``."""
    if around is None:
        return range(n)
    return range(max(0, around - RECOVER_WINDOW), min(n, around + RECOVER_WINDOW + 1))


def pick(pairs: np.ndarray, resid: np.ndarray, min_pairs: int) -> int:
    """The best key from (K,) shared pairs and (K,) residuals (radians, inf where unknown):
    among the keys sharing at least max(min_pairs, 80 % of the most), the one with the least
    residual; the one sharing the most if none does."""
    near = pairs >= max(min_pairs, 0.8 * pairs.max())
    if near.any():
        return int(np.argmin(np.where(near, resid, np.inf)))
    return int(np.argmax(pairs))


def derotated_residual(camera: Camera, desired_px: np.ndarray, current_px: np.ndarray) -> float:
    """Mean angular distance, radians, between the rays of (N, 2) desired and current pixels
    after the rotation about the mirror axis that best aligns their azimuths (the mean
    azimuth difference left plus the mean elevation difference); inf with no ray."""
    rd, ra = camera.back_project(desired_px), camera.back_project(current_px)
    ok = np.isfinite(rd[:, 0]) & np.isfinite(ra[:, 0])
    if not ok.any():
        return float("inf")
    rd, ra = rd[ok], ra[ok]
    dz = np.arctan2(ra[:, 1], ra[:, 0]) - np.arctan2(rd[:, 1], rd[:, 0])
    phi = np.arctan2(np.sin(dz).mean(), np.cos(dz).mean())
    daz = np.abs(np.angle(np.exp(1j * (dz - phi))))
    el = lambda r: np.arctan2(r[:, 2], np.hypot(r[:, 0], r[:, 1]))  # noqa: E731
    return float(daz.mean() + np.abs(el(ra) - el(rd)).mean())


class KeyRanker:
    """Ranks the key images of a route against a camera image by the tracker (OpenCV).

    camera: the calibration of the keys and the view. images: the keys' (H, W) uint8 images,
    in route order. config: the tracker's (:class:`~episervo.tracking.TrackerConfig`; None:
    its defaults). A key's tracker (its SIFT features) is built the first time it is ranked."""

    def __init__(self, camera: Camera, images, config=None):
        self.camera, self.images, self.config = camera, list(images), config
        self._trackers: dict[int, object] = {}

    def _tracker(self, k: int):
        from ..tracking import PanoramicTracker

        if k not in self._trackers:
            self._trackers[k] = PanoramicTracker(self.camera, self.images[k], self.config)
        return self._trackers[k]

    def pairs_of(self, k: int, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (N, 2) key and (N, 2) view pixels of the pairs ``image`` shares with key k,
        matched afresh."""
        t = self._tracker(k)
        t.reset()
        m = t.step(image)
        return m.desired_px, m.current_px

    def scores(self, image: np.ndarray, keys) -> tuple[np.ndarray, np.ndarray]:
        """(K,) pairs each key of ``keys`` (indices) shares with ``image`` and (K,) their
        residual, radians, for the route's K keys: 0 and inf for keys not ranked."""
        n = len(self.images)
        pairs, resid = np.zeros(n, np.int64), np.full(n, np.inf)
        for k in keys:
            d, a = self.pairs_of(k, image)
            pairs[k] = len(d)
            if len(d):
                resid[k] = derotated_residual(self.camera, d, a)
        return pairs, resid
