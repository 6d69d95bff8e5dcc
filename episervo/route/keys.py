"""When a teach run takes a key image.

The criterion is the tracked pairs lost: a key is taken when fewer than
``min_shared_fraction`` of the last key's features are still matched in the current image (or
fewer than ``min_pairs``), because the epipolar controller needs pairs, and the pairs it can
use towards a key are exactly those the current view still shares with it; a key taken before
the shared fraction falls stays in reach from where the previous one was reached. Rotation
alone loses no pairs of a panorama, so it takes no key. A repeat drives straight from key to
key (the controller translates along the baseline), so a key is also taken where the path
travelled since the last key leaves the straight chord to here by more than
``max_chord_deviation_m``: that bounds the repeat's lateral deviation at the turns. Travel
since the last key bounds the spacing both ways: ``max_spacing_m`` so a key is never farther
than the controller's basin (and its distance estimate's prior) trusts, ``min_spacing_m`` so
a doorway that hides half the view at once does not take a burst of keys in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import check_positive


@dataclass(frozen=True, kw_only=True)
class KeyPolicy:
    """min_shared_fraction: take a key when fewer of the last key's features than this
    fraction are still matched (0..1). min_pairs: or fewer pairs than this.
    max_chord_deviation_m: or when the path since the last key leaves the chord to here by
    more than this, metres. max_spacing_m, min_spacing_m: odometry travel since the last key,
    metres, above which a key is taken anyway and below which none is."""

    min_shared_fraction: float = 0.4
    min_pairs: int = 60
    max_chord_deviation_m: float = 0.04
    max_spacing_m: float = 3.0
    min_spacing_m: float = 0.25

    def __post_init__(self):
        if not 0.0 < self.min_shared_fraction < 1.0:
            raise ValueError(
                f"min_shared_fraction must be in (0, 1), got {self.min_shared_fraction!r}"
            )
        check_positive(self.max_spacing_m, "max_spacing_m")
        check_positive(self.max_chord_deviation_m, "max_chord_deviation_m")
        if not 0.0 <= self.min_spacing_m < self.max_spacing_m:
            raise ValueError(
                f"min_spacing_m must be in [0, max_spacing_m={self.max_spacing_m}), got "
                f"{self.min_spacing_m!r}"
            )


def chord_deviation(xy: np.ndarray) -> float:
    """Largest distance of a (T, 2) path (odometry positions since the last key, the key
    first, here last; metres) from the straight chord between its ends, metres."""
    a, b = xy[0], xy[-1]
    ab = b - a
    L = float(np.hypot(ab[0], ab[1]))
    if L < 1e-9:
        return float(np.hypot(*(xy - a).T).max()) if len(xy) else 0.0
    cross = (xy[:, 0] - a[0]) * ab[1] - (xy[:, 1] - a[1]) * ab[0]
    return float(np.abs(cross).max() / L)


def key_due(
    shared: int, key_features: int, travelled_m: float, policy: KeyPolicy, chord_m: float = 0.0
) -> str | None:
    """Whether to take a key now, and why (None: not yet).

    shared: the last key's features matched in the current image. key_features: how many the
    last key has. travelled_m: odometry path length since the last key, metres. chord_m: the
    path's :func:`chord_deviation` since the last key, metres."""
    if travelled_m < policy.min_spacing_m:
        return None
    if chord_m > policy.max_chord_deviation_m:
        return (
            f"turn: the path left the chord from the last key by {100 * chord_m:.1f} cm "
            f"(> {100 * policy.max_chord_deviation_m:.0f} cm) after {travelled_m:.2f} m"
        )
    frac = shared / key_features if key_features > 0 else 0.0
    if frac < policy.min_shared_fraction:
        return (
            f"pairs: {shared} of the last key's {key_features} features still matched "
            f"({100 * frac:.0f} % < {100 * policy.min_shared_fraction:.0f} %) after "
            f"{travelled_m:.2f} m"
        )
    if shared < policy.min_pairs:
        return f"pairs: {shared} matched < {policy.min_pairs} after {travelled_m:.2f} m"
    if travelled_m >= policy.max_spacing_m:
        return f"spacing: {travelled_m:.2f} m travelled (max {policy.max_spacing_m:g} m)"
    return None
