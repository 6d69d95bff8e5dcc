"""Per-frame timings of a node, and the process's CPU use, for its status."""

from __future__ import annotations

import resource
import statistics
import time
from collections import deque
from typing import Callable


class FrameTimes:
    """Per-frame timings over the last ``n`` frames: the algorithm's step and the rest of the
    frame's handling (decoding, encoding, publishing: from the message's arrival,
    ``received_at()``, to the answer, minus the step), and the age of the frames' images."""

    def __init__(self, received_at: Callable[[], float], n: int = 500):
        self.received_at = received_at
        self._step: deque[float] = deque(maxlen=n)
        self._io: deque[float] = deque(maxlen=n)
        self._age: deque[float] = deque(maxlen=n)
        self._done: deque[float] = deque(maxlen=61)  # monotonic times of the last answers

    def step(self, ms: float) -> None:
        self._step.append(ms)

    def age(self, stamp: float) -> None:
        """Record the age of the image a frame came from (epoch-stamped, realtime only)."""
        self._age.append((time.time() - stamp) * 1e3)

    def answered(self, step_ms: float) -> None:
        """Call once the frame's answer is published (``step_ms``: its step)."""
        self._io.append((time.perf_counter() - self.received_at()) * 1e3 - step_ms)
        self._done.append(time.monotonic())

    @staticmethod
    def rate(done: list[float]) -> float | None:
        """Frames a second over the last answers, 0 when the last one is older than two of
        their intervals or 2 s (the node went quiet), None below two answers."""
        if len(done) < 2:
            return None
        span = done[-1] - done[0]
        if span <= 0:
            return None
        r = (len(done) - 1) / span
        quiet = time.monotonic() - done[-1]
        return 0.0 if quiet > max(2.0 / r, 2.0) else r

    def status(self) -> dict:
        # list() copies atomically: the status queryable runs on another thread
        step, io, age, done = list(self._step), list(self._io), sorted(self._age), list(self._done)
        out = {
            "step_ms_p50": statistics.median(step) if step else None,
            "io_ms_p50": statistics.median(io) if io else None,
            "frames_per_s": self.rate(done),
        }
        if age:
            out.update(
                image_age_ms_p50=statistics.median(age),
                image_age_ms_p95=age[min(len(age) - 1, int(0.95 * len(age)))],
            )
        return out


def process_usage(wall_s: float) -> dict:
    """This process's CPU time (user and system, s) over ``wall_s`` seconds of running:
    ``wall_s``, ``cpu_s`` and ``cpu_share`` (None before any wall time), for a status."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    cpu = ru.ru_utime + ru.ru_stime
    return {
        "wall_s": round(wall_s, 3),
        "cpu_s": round(cpu, 3),
        "cpu_share": round(cpu / wall_s, 4) if wall_s > 0 else None,
    }
