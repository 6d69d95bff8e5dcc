"""When the tracker matches the current image against the desired one again (step 4 of the
pipeline in :mod:`episervo.tracking.tracker`): few pairs, a sudden loss, or a refresh."""

from __future__ import annotations

import collections

import numpy as np


class Redetection:
    """The re-matching rules and what they remember: the pairs of the last
    ``redetect_window`` frames, the frame of the last matching, and after a sudden loss the
    desired features it took (``lost_ids``) and the tries left. ``cfg``: the tracker's
    :class:`~episervo.tracking.tracker.TrackerConfig`."""

    def __init__(self, cfg):
        self.cfg = cfg
        #: (N,) desired ids of the pairs of each of the last frames
        self.recent: collections.deque[np.ndarray] = collections.deque(maxlen=cfg.redetect_window)
        self.matched_at = 0  # the frame of the last matching against the desired image
        self.lost_ids, self.lost_tries = np.zeros(0, np.int64), 0

    def reason(self, ids: np.ndarray, frame: int, anchored: bool) -> str:
        """Why frame number ``frame``, with the (N,) desired ids ``ids`` tracked into it,
        matches against the desired image again: "few_pairs", "tracks_lost", "refresh", or
        "" for not. anchored: tracked from the desired image (no drift to refresh)."""
        cfg, n = self.cfg, len(ids)
        since = frame - self.matched_at
        if n < 8 or (n < cfg.replenish_below and since >= cfg.replenish_every):
            return "few_pairs"
        top = max(self.recent, key=len, default=np.zeros(0, np.int64))  # the most pairs
        if not self.lost_tries and n < cfg.redetect_share * len(top):
            # a sudden loss: something hides part of the view (a person walking by)
            self.lost_ids = np.setdiff1d(top, ids)
            self.lost_tries = cfg.redetect_tries
        elif self.lost_tries and np.isin(self.lost_ids, ids).mean() >= 0.5:
            # back: half the features it took are tracked again (not merely as many pairs
            # found elsewhere while the hidden part stays hidden)
            self.lost_ids, self.lost_tries = np.zeros(0, np.int64), 0
        if self.lost_tries and since >= cfg.redetect_every:
            self.lost_tries -= 1
            return "tracks_lost"
        if cfg.refresh_every and since >= cfg.refresh_every and not anchored:
            return "refresh"
        return ""

    def recovering(self, why: str) -> bool:
        """A sudden loss is being recovered this frame (its last try included)."""
        return why == "tracks_lost" or self.lost_tries > 0
