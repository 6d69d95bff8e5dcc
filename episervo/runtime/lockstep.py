"""Lockstep answers: a stage of the simulated pipeline answers each frame exactly once.

In lockstep the base asks again for a step whose command did not come (a lost message, a
restarted node). With a pipelined base (``--delay-frames D``) the frame asked again is one
the stages have already passed. :class:`Answers` keeps each stage's last answers by frame
``seq``, so a frame seen again gets the same answer and no stage's state changes twice."""

from __future__ import annotations

from collections import OrderedDict
from typing import Generic, TypeVar

T = TypeVar("T")


class Answers(Generic[T]):
    """The answers to the last ``size`` frames, by seq (>= 0; seq < 0 is never kept: a frame
    outside lockstep)."""

    def __init__(self, size: int = 8):
        if size < 1:
            raise ValueError(f"Answers needs size >= 1, got {size}")
        self.size = size
        self._by_seq: OrderedDict[int, T] = OrderedDict()

    def get(self, seq: int) -> T | None:
        """The answer given to frame ``seq``, or None."""
        return self._by_seq.get(seq) if seq >= 0 else None

    def put(self, seq: int, answer: T) -> None:
        if seq < 0:
            return
        self._by_seq[seq] = answer
        self._by_seq.move_to_end(seq)
        while len(self._by_seq) > self.size:
            self._by_seq.popitem(last=False)

    def clear(self) -> None:
        """Forget every answer (a new desired image: old answers no longer hold)."""
        self._by_seq.clear()

    def __len__(self) -> int:
        return len(self._by_seq)
