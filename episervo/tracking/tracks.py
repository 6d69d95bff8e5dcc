"""The tracker's pairs as one record, and what a frame gives out.

:class:`Tracks` holds every per-track field as an equally long array; filtering, adding and
moving tracks are one operation each, so the fields cannot fall out of step.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np

#: quality of a pair just matched, or moved onto a fresh match (no forward-backward error yet)
MATCHED_QUALITY = 0.5


class TrackerStatus(str, enum.Enum):
    OK = "OK"
    DEGRADED = "DEGRADED"
    LOST = "LOST"


@dataclass(frozen=True)
class Tracks:
    """N pairs between the desired image and the current one, one row each.

    ids: (N,) int64 index into the desired image's features (``desired_kp``); px: (N, 2)
    float64 current-image pixels; quality: (N,) float64 in (0, 1], this frame's confidence
    (1: forward-backward error 0; :data:`MATCHED_QUALITY` for a pair just matched or moved);
    added: (N,) bool, matched against the desired image this frame. The record is frozen,
    its arrays are not: a drift correction moves one track in place."""

    ids: np.ndarray
    px: np.ndarray
    quality: np.ndarray
    added: np.ndarray

    def __post_init__(self):
        n = len(self.ids)
        if not (len(self.px) == len(self.quality) == len(self.added) == n):
            raise ValueError(
                f"track fields of unequal length: ids {n}, px {len(self.px)}, "
                f"quality {len(self.quality)}, added {len(self.added)}"
            )

    @classmethod
    def empty(cls) -> Tracks:
        return cls(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool))

    @classmethod
    def matched(cls, ids: np.ndarray, px: np.ndarray) -> Tracks:
        """Pairs just matched against the desired image: (N,) ids, (N, 2) pixels."""
        n = len(ids)
        return cls(ids, px, np.full(n, MATCHED_QUALITY), np.ones(n, bool))

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, keep: np.ndarray) -> Tracks:
        """The tracks where ``keep`` ((N,) bool, or indexes) holds, every field alike."""
        return Tracks(self.ids[keep], self.px[keep], self.quality[keep], self.added[keep])

    def copy(self) -> Tracks:
        """The same tracks in arrays of their own."""
        return Tracks(self.ids.copy(), self.px.copy(), self.quality.copy(), self.added.copy())

    def append(self, more: Tracks) -> Tracks:
        """These tracks, then ``more``."""
        return Tracks(
            np.concatenate([self.ids, more.ids]),
            np.concatenate([self.px, more.px]),
            np.concatenate([self.quality, more.quality]),
            np.concatenate([self.added, more.added]),
        )

    def moved(self, px: np.ndarray, quality: np.ndarray) -> Tracks:
        """The same tracks at new (N, 2) pixels with (N,) new qualities."""
        return replace(self, px=px, quality=quality)

    def next_frame(self) -> Tracks:
        """The same tracks at the start of a frame: quality 1, none added yet."""
        n = len(self.ids)
        return Tracks(self.ids, self.px, np.ones(n), np.zeros(n, bool))


@dataclass(kw_only=True)
class Matches:
    """One frame's output. ids (N,) int track ids; desired_px, current_px (N, 2) pixels;
    quality (N,) in (0, 1] (1 = forward-backward error 0); status and a reason; counts:
    what the frame dropped, added and matched, by name."""

    ids: np.ndarray
    desired_px: np.ndarray
    current_px: np.ndarray
    quality: np.ndarray
    status: TrackerStatus
    reason: str = ""
    counts: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls, status: TrackerStatus, reason: str) -> Matches:
        z = np.zeros((0, 2))
        return cls(
            ids=np.zeros(0, np.int64),
            desired_px=z,
            current_px=z.copy(),
            quality=np.zeros(0),
            status=status,
            reason=reason,
        )
