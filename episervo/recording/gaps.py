"""Seq-gap accounting: the messages missing on a key, from the gaps in the ``seq`` of those
received (:class:`SeqGaps`), and the keys whose publisher numbers every message it sends
(:data:`NUMBERED_KEYS`), on which a gap is a loss."""

from __future__ import annotations

from ..messages import peek_seq

#: keys whose publisher numbers every message it sends (seq + 1 each time): a gap on them
#: is a message lost on the way
NUMBERED_KEYS = ("camera/image", "base/odom", "sim/pose")


def numbered_tail(key: str) -> str | None:
    """ "camera/image" for "episervo/r/camera/image"; None for a key not numbered."""
    return next((t for t in NUMBERED_KEYS if key.endswith("/" + t) or key == t), None)


class SeqGaps:
    """Messages missing by key, from the gaps in their ``seq``: a receiver that saw seq 4
    then 7 on a key missed two. On :data:`NUMBERED_KEYS` that is a loss (on the way, or
    under congestion): ``missed``. Other keys answer camera frames with the frame's seq
    (tracker/matches, base/cmd_vel, controller/state), so a gap there is also a frame the
    tracker passed over while busy: ``answer_gaps``, not a loss by itself.

    A seq at most ``RETRY_SPAN`` behind the newest is a frame again (a pipelined lockstep
    base asks again for a frame before the newest): it fills its gap if it left one, and is
    no new start. One further back is a publisher that restarted: its earlier gaps stay
    counted, and counting starts from there again (``restarts``). ``received`` counts every
    message with a seq. A gap still open ``RETRY_SPAN`` frames later is counted for good."""

    RETRY_SPAN = 8

    def __init__(self):
        self.top: dict[str, int] = {}  # the newest seq by key
        self.holes: dict[str, set[int]] = {}  # recent seqs not seen (yet), by key
        self.closed: dict[str, int] = {}  # gaps counted for good, by key
        self.received: dict[str, int] = {}  # messages with a seq, by key
        self.restarts: dict[str, int] = {}

    def add(self, key: str, payload: bytes) -> None:
        seq = peek_seq(payload)
        if seq is None:
            return
        top = self.top.get(key)
        holes = self.holes.setdefault(key, set())
        self.received[key] = self.received.get(key, 0) + 1
        if top is not None and top - self.RETRY_SPAN <= seq <= top:
            holes.discard(seq)  # a frame again, or late: its gap is filled
            return
        if top is not None and seq < top - self.RETRY_SPAN:  # the publisher started again
            self.closed[key] = self.closed.get(key, 0) + len(holes)
            holes.clear()
            self.restarts[key] = self.restarts.get(key, 0) + 1
        elif top is not None and seq > top + 1:
            holes.update(range(top + 1, seq))
        self.top[key] = seq
        old = [h for h in holes if h < seq - self.RETRY_SPAN]
        if old:
            holes.difference_update(old)
            self.closed[key] = self.closed.get(key, 0) + len(old)

    def gaps(self, key: str) -> int:
        """The messages missing on ``key``."""
        return self.closed.get(key, 0) + len(self.holes.get(key, ()))

    def _count(self, numbered: bool) -> dict[str, int]:
        out = {}
        for key in set(self.holes) | set(self.closed):
            if (numbered_tail(key) is not None) != numbered:
                continue
            n = self.gaps(key)
            if n:
                out[key] = n
        return out

    @property
    def missed(self) -> dict[str, int]:
        """Lost messages by numbered key (see the class docstring)."""
        return self._count(True)

    @property
    def answer_gaps(self) -> dict[str, int]:
        """Frames without an answer by answering key (passed over or lost)."""
        return self._count(False)
