"""Counted publishers of :meth:`episervo.runtime.Node.publisher`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import zenoh

from ..messages import Message

if TYPE_CHECKING:
    from .node import Node


class Publisher:
    """A declared publisher; :meth:`put` encodes and counts ``published_<Message>``."""

    def __init__(self, node: "Node", key: str, pub):
        self.node, self.key, self.zpub = node, key, pub

    def put(self, msg: Message, counter: str | None = None) -> None:
        self.zpub.put(msg.encode())
        self.node.counters.inc(counter or "published_" + msg.NAME)

    def put_bytes(self, data: bytes, counter: str = "published_bytes") -> None:
        self.zpub.put(data)
        self.node.counters.inc(counter)

    @property
    def matched(self) -> bool:
        """A subscriber matches now; False once the publisher is undeclared (a matching
        listener's call that comes while the node closes)."""
        try:
            return bool(self.zpub.matching_status.matching)
        except zenoh.ZError:
            return False
