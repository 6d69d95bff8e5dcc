"""Newest-message (or every-message) receiver of :meth:`episervo.runtime.Node.latest`."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import zenoh

from ..messages import Message

if TYPE_CHECKING:
    from .node import Node


class Latest:
    """Samples wait in a Zenoh FIFO channel (no Python callback or thread hand-off per
    sample); :meth:`recv` decodes every queued one, so malformed payloads are all counted,
    and returns the newest valid message. The valid ones it passes over are the caller's to
    count (e.g. from gaps in ``seq``). ``every``: return each valid message in turn, oldest
    first (a lockstep simulation, where every frame counts and none may be passed over)."""

    CAPACITY = 32  # samples queued inside Zenoh; when full, Zenoh's thread waits for us

    def __init__(
        self,
        node: "Node",
        key: str,
        cls: type[Message],
        max_bytes: int | None = None,
        every: bool = False,
    ):
        self.node, self.key, self.cls, self.max_bytes = node, key, cls, max_bytes
        self.every = every
        self.counter = node.malformed_counter(key)
        self.sub = node.session.declare_subscriber(key, zenoh.handlers.FifoChannel(self.CAPACITY))

    def recv(self) -> Message | None:
        """Block until a valid message has arrived and return the newest one queued (with
        ``every``: the oldest; malformed ones are counted and skipped); None once the node
        is stopping."""
        node = self.node
        newest = None
        while newest is None and not node.stop.is_set():
            try:
                sample = self.sub.recv()
            except zenoh.ZError:  # the subscriber was undeclared: the node is closing
                return None
            while sample is not None and not node.stop.is_set():
                t = time.perf_counter()
                msg = node.decode(
                    sample.payload.to_bytes(), self.key, self.cls, self.counter, self.max_bytes
                )
                if msg is not None:
                    newest, node._rx.t = msg, t
                    if self.every:
                        break
                sample = self.sub.try_recv()
        return None if node.stop.is_set() else newest

    def wake(self) -> None:
        try:
            self.node.session.put(self.key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)
        except Exception:  # the session is closing
            pass
