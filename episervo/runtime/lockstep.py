"""Lockstep answers: a stage of the simulated pipeline answers each frame exactly once.

In lockstep the base asks again for a step whose command did not come (a lost message, a
restarted node). With a pipelined base (``--delay-frames D``) the frame asked again is one
the stages have already passed. :class:`Answers` keeps a stage's last answers by frame
``seq``; :class:`AnswerCache`, what the tracker and the controller answer through
(:meth:`episervo.runtime.stage.Stage.answer`), gives a frame seen again the same answer, so
no stage's state changes twice. :class:`IdlePace` holds a stage with nothing to do to the
control period."""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Callable, Generic, TypeVar

from .counters import Counters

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


class AnswerCache(Generic[T]):
    """A stage's answers to its last ``size`` frames, by seq and stamp. A frame seen again
    (the same seq and stamp: a lockstep retry) gets the answer it got, counted in
    ``duplicate_frames``; any other frame is computed and its answer kept.

    retries: False for a realtime stage that looks nothing up (every frame is computed).
    reuse_last: a frame no newer than the newest seen and not kept (older than the cache
    holds, or with another stamp: from before a restart) gets the newest answer, counted the
    same way, instead of being computed (the controller in lockstep: its state must not step
    on an old frame); computed when no answer was given yet. Without it such a frame is
    computed as a new one (the tracker).
    ``newest``: the newest frame seq seen (-1: none), also through :meth:`seen`."""

    def __init__(
        self, counters: Counters, size: int = 8, *, retries: bool = True, reuse_last: bool = False
    ):
        self.counters, self.retries, self.reuse_last = counters, retries, reuse_last
        self._kept: Answers[tuple[float, T]] = Answers(size)
        self._last: T | None = None
        self.newest = -1

    def seen(self, seq: int) -> None:
        """Frame ``seq`` was handled outside the cache (the controller paused by an e-stop)."""
        self.newest = max(self.newest, seq)

    def answer(
        self, seq: int, stamp: float, compute: Callable[[], T | None]
    ) -> tuple[T | None, bool]:
        """(answer, fresh) for frame ``seq`` stamped ``stamp``: the answer given before to a
        retry (fresh False), or ``compute()``'s (fresh True), kept unless None (no answer:
        nothing kept, the frame is computed again should it come again)."""
        older = seq <= self.newest
        self.seen(seq)
        if self.retries:
            kept = self._kept.get(seq)
            if kept is not None and kept[0] == stamp:
                self.counters.inc("duplicate_frames")
                return kept[1], False
            if self.reuse_last and older:
                self.counters.inc("duplicate_frames")
                if self._last is not None:
                    return self._last, False
        out = compute()
        if out is not None:
            self._kept.put(seq, (stamp, out))
            self._last = out
        return out, True

    def clear(self) -> None:
        """Forget every answer (a new desired image: old answers no longer hold)."""
        self._kept.clear()
        self._last = None

    def __len__(self) -> int:
        return len(self._kept)


class IdlePace:
    """Lockstep with nothing to do (a controller at its terminal phase and kept alive, or
    paused by the e-stop): the loop goes on at ``period_s``, as the simulated clock would in
    real time, not as fast as the machine can (a kept-alive simulation standing at its goal
    spun 1.2 cores of a 2-core machine). The frames and their order are those of a loop
    running at full speed: only wall time changes."""

    def __init__(self, period_s: float):
        if not period_s > 0:
            raise ValueError(f"IdlePace needs a period > 0 s, got {period_s!r}")
        self.period_s = period_s
        self.frames = 0  # idle frames paced so far
        self._due = 0.0  # the next idle frame no sooner than this, monotonic s

    def wait(self, stop: threading.Event) -> float:
        """Wait until one period after the last idle frame (at once if that is past, or when
        ``stop`` is set). Returns the seconds waited."""
        now = time.monotonic()
        waited = 0.0
        if now < self._due:
            stop.wait(self._due - now)
            waited = self._due - now
        self._due = max(now, self._due) + self.period_s
        self.frames += 1
        return waited
