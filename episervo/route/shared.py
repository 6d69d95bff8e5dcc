"""How many pairs a view shares with a key image, as a repeat will find them.

A teach run follows the view from the last key frame by frame, and the tracker keeps its
pairs by optical flow from one frame to the next. A repeat has no such chain: at the switch
to a key it matches the key image afresh (SIFT against the view near the key before), and
wide-baseline matching finds far fewer pairs than a chain of small steps keeps. In the
building, 2.5 m from a key the chained tracker still held 123-150 of 250 pairs while a fresh
match found 60-81, too few for a true epipole: the repeat ran 6-14 deg off the baseline and
left the taught path by 13 cm on that leg. So the count is the smaller of the two: the chained
tracker every frame (a doorway that hides half the view at once shows at the next frame), and
a fresh match of the key against the view every ``fresh_every_m`` of travel, which is what the
repeat will have.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera


class SharedPairs:
    """The pairs of one key image: :meth:`update` with each later view gives how many of
    them the view still shares, as a repeat will find them.

    camera: the calibration of the images. key_image: (H, W) uint8, the key. config: the
    tracker's (:class:`~episervo.tracking.TrackerConfig`). seed: its RANSAC seed.
    fresh_every_m: travel between two fresh matches, metres (0: every frame). view: the
    camera's frame at the key, if it is not the key image itself (a simulated key is
    rendered in the taught lighting, the frame as the camera delivers it)."""

    def __init__(
        self,
        camera: Camera,
        key_image: np.ndarray,
        config,
        seed: int,
        fresh_every_m: float,
        view: np.ndarray | None = None,
    ):
        from ..tracking import PanoramicTracker

        self.chained = PanoramicTracker(camera, key_image, config, seed=seed)
        self._fresh = PanoramicTracker(camera, key_image, config, seed=seed)
        # what the tracker pairs at the key itself: the count the shared pairs are a fraction
        # of (it keeps a bounded number of tracks, fewer than the key's features)
        self.key_pairs = self.chained.step(key_image if view is None else view).n
        self.every = float(fresh_every_m)
        #: the last fresh match's pairs, and the travel at which the next one is due
        self.fresh = self.key_pairs
        self._due_m = self.every

    def update(self, image: np.ndarray, travelled_m: float) -> int:
        """The pairs ``image`` (the view ``travelled_m`` metres of travel after the key)
        shares with the key: the smaller of the chained tracker's and the last fresh
        match's."""
        chained = self.chained.step(image).n
        if travelled_m >= self._due_m:
            self._fresh.reset()  # the next step matches the key afresh, as a repeat does
            self.fresh = self._fresh.step(image).n
            self._due_m = travelled_m + self.every
        return min(chained, self.fresh)
