"""A latched value: the last message on a key, published when it changes and served to
every query on the key, so a node that joins later (a recorder or a viewer started mid-run)
gets it by asking. The tracker's desired image is one."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .node import Node


class Latched:
    """The value on ``key`` (bytes as on the wire; None until set), published with
    ``counter`` counted and answered to queries (none while it is None). See
    :meth:`episervo.runtime.Node.latched`."""

    def __init__(self, node: "Node", key: str, counter: str):
        self.node, self.key, self.counter = node, key, counter
        self.data: bytes | None = None
        # blocking congestion control: a large value (an image) under the default (drop)
        # can be lost to a subscriber slow to take it, and it is published only once
        self.pub = node.publisher(key, block=True)
        node.queryable(key, lambda: self.data)

    def set(self, data: bytes, publish: bool = True) -> None:
        """The new value, published unless ``publish`` is False (see :meth:`announce`)."""
        self.data = data
        if publish:
            self.pub.put_bytes(data, self.counter)

    def announce(self, timeout_s: float = 5.0) -> None:
        """Publish the value once a subscriber is known (a new session's routes take a
        moment to reach a recorder), on a node thread: nothing else waits for it."""

        def run() -> None:
            self.node.wait_matched([self.pub], timeout_s)
            if self.data is not None:
                self.pub.put_bytes(self.data, self.counter)

        self.node._thread(run, "announce-" + self.key.rsplit("/", 1)[-1])
