"""A delay line: delivers each item a fixed time after its capture, in order, from its own
thread (the producer keeps its rate). Used for a camera with a slow link (``--latency``)."""

from __future__ import annotations

import threading
import time
from typing import Any, Callable


class DelayLine:
    """``send(item)`` runs ``delay`` seconds after the item's capture. Bounded: at most
    ``limit`` items wait; beyond that the oldest is dropped and ``on_drop()`` called, as a
    driver's full buffer would."""

    def __init__(
        self,
        send: Callable[[Any], None],
        delay: float,
        stop: threading.Event,
        on_drop: Callable[[], None] = lambda: None,
        limit: int = 64,
    ):
        self.send, self.delay, self.stop, self.on_drop, self.limit = (
            send,
            delay,
            stop,
            on_drop,
            limit,
        )
        self.queue: list[tuple[float, Any]] = []
        self.cond = threading.Condition()
        self.thread = threading.Thread(target=self._run, name="delay-line", daemon=True)
        self.thread.start()

    def put(self, t_capture: float, item: Any) -> None:
        """``t_capture``: time.monotonic() of the capture."""
        with self.cond:
            if len(self.queue) >= self.limit:
                self.queue.pop(0)
                self.on_drop()
            self.queue.append((t_capture + self.delay, item))
            self.cond.notify()

    def _run(self) -> None:
        while not self.stop.is_set():
            with self.cond:
                if not self.queue:
                    self.cond.wait(0.1)
                    continue
                due, item = self.queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self.cond.wait(min(wait, 0.1))
                    continue
                self.queue.pop(0)
            self.send(item)
