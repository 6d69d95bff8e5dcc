"""Tracker messages: the matched pairs of a frame, and the teach request."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

import numpy as np

from .schema import Array, ComputeMs, Message, Seq, Stamp, meta, wire


@wire("episervo.Matches", 1)
class MatchesMsg(Message, frozen=True, kw_only=True):
    """Matched feature pairs of one frame, desired <-> current."""

    MAX_PAIRS: ClassVar[int] = 20_000
    MAX_BYTES: ClassVar[int] = MAX_PAIRS * (8 + 16 + 16 + 4) + 4096

    stamp: Stamp
    seq: Seq
    status: Annotated[Literal["OK", "DEGRADED", "LOST"], meta("tracker state")]
    reason: str
    ids: Annotated[Array, meta("track ids", dtype="int64")]
    desired_px: Annotated[Array, meta("desired-image pixels (u, v)", "px", cols=2)]
    current_px: Annotated[Array, meta("current-image pixels (u, v)", "px", cols=2)]
    quality: Annotated[Array, meta("per pair, (0, 1]", dtype="float32")]
    compute_ms: ComputeMs = None
    desired_stamp: Annotated[
        float | None,
        meta(
            "stamp of the desired image the pairs are against (as tracker/desired announces "
            "it), absent for the one loaded at the tracker's start: a new value is a new "
            "desired image, and the controller restarts on it",
            "s",
        ),
    ] = None

    @classmethod
    def empty(
        cls, stamp: float, seq: int, status: str, reason: str, desired_stamp: float | None = None
    ) -> "MatchesMsg":
        """No pairs, with a status and its reason (e.g. LOST: no camera image)."""
        e = np.zeros((0, 2))
        return cls(
            stamp=stamp,
            seq=seq,
            status=status,
            reason=reason,
            ids=np.zeros(0, np.int64),
            desired_px=e,
            current_px=e,
            quality=np.zeros(0, np.float32),
            desired_stamp=desired_stamp,
        )


@wire("episervo.Teach", 1)
class TeachMsg(Message, frozen=True):
    """Make the next camera image the tracker's desired image."""

    stamp: Stamp
