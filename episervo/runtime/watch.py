"""A watch on a node's input: how long it has been silent, for a stage that must say so
when its input stops (the tracker's LOST after ``--image-timeout`` without a camera image).
The time the node spends busy on a frame is not silence: a slow frame is not a silent
camera."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import TYPE_CHECKING, Callable, Iterator

if TYPE_CHECKING:
    from .node import Node


class InputWatch:
    """Heard from now on (:meth:`heard`); :meth:`watch` calls ``on_silent(seconds)`` on a
    node timer every ``timeout_s / 2`` while nothing was heard for ``timeout_s`` and the node
    is not :meth:`busy` (``timeout_s`` 0: no timer, never silent; lockstep)."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.last = time.monotonic()
        self.working = False
        self.on_silent: Callable[[float], None] | None = None

    def watch(self, node: "Node", on_silent: Callable[[float], None], name: str) -> None:
        """Start watching on a timer of ``node`` named ``name`` (its counters)."""
        self.on_silent = on_silent
        if self.timeout_s > 0:
            node.timer(self.timeout_s / 2, self._check, name)

    def heard(self) -> None:
        """Input came now."""
        self.last = time.monotonic()

    @contextmanager
    def busy(self) -> Iterator[None]:
        """Working on a frame: not silent meanwhile, and heard once done."""
        self.working = True
        try:
            yield
        finally:
            self.working = False
            self.last = time.monotonic()

    def _check(self) -> None:
        silent = time.monotonic() - self.last
        if self.on_silent is not None and not self.working and silent >= self.timeout_s:
            self.on_silent(silent)
