"""The ``max_pairs`` cap: which of a frame's new pairs fit, spread over the view's azimuth."""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from .tracks import Tracks


def spread_pick(bins: np.ndarray, taken: np.ndarray, room: int) -> np.ndarray:
    """Indexes of at most ``room`` candidates, filling the emptiest sectors first.

    bins: (N,) int sector of each candidate; taken: (S,) int pairs each sector already
    holds. A candidate's level is its rank among its sector's candidates (in their order)
    plus the sector's taken count; the lowest levels win, ties in candidate order (water
    filling: the sectors end as even as the candidates allow)."""
    order = np.lexsort((np.arange(len(bins)), bins))
    sb = bins[order]
    first = np.searchsorted(sb, sb)  # each one's sector's first place in the sorted order
    level = np.empty(len(bins), np.int64)
    level[order] = np.arange(len(bins)) - first + taken[sb]
    return np.sort(np.argsort(level, kind="stable")[:room])


def spread_keep(
    tracks: Tracks, camera: Camera, cfg, lost_ids: np.ndarray, recovering: bool
) -> np.ndarray:
    """(N,) bool: the pairs kept under ``cfg.max_pairs``: every tracked one, and of those
    ``tracks.added`` (just matched) the ones that fill the emptiest of ``cfg.spread_bins``
    azimuth sectors (about the image centre) first.

    After a sudden loss, the features it took (``lost_ids``, desired indexes) come back
    first, and room stays kept for those still hidden (at most down to ``cfg.wanted``
    pairs), so that features found elsewhere meanwhile do not fill the cap and shut them
    out. recovering: a sudden loss is being recovered (its last try included, when no tries
    are left)."""
    c, ids, added = camera, tracks.ids, tracks.added
    az = np.arctan2(tracks.px[:, 1] - c.cy, tracks.px[:, 0] - c.cx)
    nb = cfg.spread_bins
    b = np.minimum(((az + np.pi) * (nb / (2 * np.pi))).astype(np.int64), nb - 1)
    keep = ~added
    room = cfg.max_pairs - int(np.count_nonzero(keep))
    new = np.flatnonzero(added)
    lost = np.isin(ids[new], lost_ids) if recovering else np.zeros(len(new), bool)
    reserve = len(np.setdiff1d(lost_ids, ids[keep])) if recovering else 0

    def take(group: np.ndarray, room: int) -> int:
        if room > 0 and len(group):
            pick = group[spread_pick(b[group], np.bincount(b[keep], minlength=nb), room)]
            keep[pick] = True
            return len(pick)
        return 0

    back = take(new[lost], room)
    # the others: the room left, but what the still-hidden ones keep
    n = int(np.count_nonzero(keep))
    floor = min(cfg.wanted, cfg.max_pairs) - n
    take(new[~lost], max(room - back - max(reserve - back, 0), floor, 0))
    return keep
