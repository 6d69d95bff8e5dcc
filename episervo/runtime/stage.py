"""A stage of the servo pipeline: the base of the tracker and the controller nodes.

A stage runs in the camera's calibration, fetched at start and followed for changes
(:mod:`.calibration`); it answers each frame once, a lockstep retry with the answer it gave
(:class:`.lockstep.AnswerCache`); and it times its frames for its status
(:class:`.timing.FrameTimes`: the step, the rest of the handling, the rate). A subclass calls
:meth:`Stage.follow_calibration` in its ``setup()``, answers each frame with
:meth:`Stage.answer` (its step timed by :meth:`Stage.timed`), and adds its own status fields
in :meth:`Stage.stage_status`."""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, TypeVar

from ..camera import Camera
from .calibration import CalibrationWatch, follow_calibration
from .lockstep import AnswerCache
from .node import Node
from .options import ZenohOptions
from .timing import FrameTimes

T = TypeVar("T")


class Stage(Node):
    """A pipeline stage named ``name`` (see the module docstring). calibration_timeout_s:
    how long setup waits for the camera's calibration. ``answers``: the cache frames are
    answered through (by default every frame is looked up and what is not kept computed; a
    subclass may set its own)."""

    def __init__(
        self,
        name: str,
        opt: ZenohOptions,
        stop: threading.Event | None = None,
        *,
        calibration_timeout_s: float = 30.0,
    ):
        super().__init__(name, opt, stop)
        self.calibration_timeout_s = calibration_timeout_s
        self.calibration: CalibrationWatch | None = None
        self.times = FrameTimes(self.received_at)
        self.answers: AnswerCache[Any] = AnswerCache(self.counters)
        self.step_ms: float | None = None  # the step of the frame being answered, ms

    def follow_calibration(self) -> Camera:
        """The camera's calibration (a query until it answers, TimeoutError after
        calibration_timeout_s), then followed: a changed one is rejected and counted."""
        self.calibration = follow_calibration(self, self.calibration_timeout_s)
        return self.calibration.camera

    def timed(self, step: Callable[..., T], *args, **kw) -> tuple[T, float]:
        """(``step(*args, **kw)``, its time in ms): the frame's step, for the status and the
        answer's timing."""
        t0 = time.perf_counter()
        out = step(*args, **kw)
        self.step_ms = (time.perf_counter() - t0) * 1e3
        self.times.step(self.step_ms)
        return out, self.step_ms

    def answer(
        self,
        seq: int,
        stamp: float,
        compute: Callable[[], T | None],
        publish: Callable[[T, float | None], None],
    ) -> T | None:
        """Answer frame ``seq`` stamped ``stamp`` once: a retry gets its answer again,
        ``publish(answer, None)``; a new frame ``compute()``'s (None: no answer, nothing
        published), kept, then ``publish(answer, step_ms)`` with the step :meth:`timed`
        measured, and its time to answer noted. Returns the answer."""
        self.step_ms = None
        out, fresh = self.answers.answer(seq, stamp, compute)
        if out is None:
            return None
        step = self.step_ms if fresh else None
        publish(out, step)
        if step is not None:
            self.times.answered(step)
        return out

    def stage_status(self) -> dict:
        """The stage's own status fields (before the calibration's and the timings')."""
        return {}

    def status(self) -> dict:
        cal = self.calibration.status() if self.calibration is not None else {}
        return {**self.stage_status(), **cal, **self.times.status()}
