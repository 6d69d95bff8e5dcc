"""The ``zenoh-bridge`` transport: the ROS 2 robot's topics on the Zenoh keys that
zenoh-bridge-ros2dds gives them, on a Zenoh session of its own (a runtime node without a
liveliness token), with no ROS installed on episervo's host.

The bridge's mapping (read in its source, ../shared/FIELD-NOTES.md): topic ``/cmd_vel`` is
key ``cmd_vel``; its ``namespace`` prefixes every key, absolute topics included
(``bot1/cmd_vel``, ``bot1/tf``); the payload is the CDR serialisation with its 4-byte
encapsulation header; no attachment, and no type in the key. QoS is the bridge's business
(it holds the DDS side): Zenoh delivers reliably, so the QoS given here is not used.
"""

from __future__ import annotations

from typing import Callable

from ..errors import ConfigError
from ..runtime import Node, ZenohOptions
from .transport import RELIABLE, OnMessage, Qos, Ros2Transport, resolve


def bridge_key(topic: str, namespace: str = "") -> str:
    """The Zenoh key of ROS 2 ``topic`` through a bridge with ``namespace``
    (``/cmd_vel`` or ``cmd_vel``, ``bot1`` -> ``bot1/cmd_vel``)."""
    name = resolve(topic, "").strip("/")  # checked as a ROS 2 name
    ns = namespace.strip("/")
    return f"{ns}/{name}" if ns else name


class BridgeTransport(Ros2Transport):
    """CDR bytes on the keys of a zenoh-bridge-ros2dds with ``namespace``, through a Zenoh
    session connected to ``connect`` (the bridge's router; a launch's router by default)."""

    kind = "zenoh-bridge"

    def __init__(
        self,
        namespace: str = "",
        name: str = "episervo",
        connect: tuple[str, ...] = (),
        robot: str = "sim",
    ):
        super().__init__(namespace, name)
        if not connect:
            raise ConfigError("the zenoh-bridge transport needs the bridge's endpoint")
        self.connect = tuple(connect)
        self.node = Node(
            f"{name}-ros2-bridge", ZenohOptions(connect=self.connect, robot=robot), liveliness=False
        )
        self.node.__enter__()
        self._pubs: dict[str, object] = {}

    def key(self, topic: str) -> str:
        return bridge_key(topic, self.namespace)

    def address(self, topic: str) -> str:
        return self.key(topic)

    def where(self, topic: str) -> str:
        return f"key {self.key(topic)}"

    def publisher(self, topic: str, typename: str, qos: Qos = RELIABLE) -> Callable[[bytes], None]:
        key = self.key(topic)
        pub = self._pubs[key] = self.node.publisher(key)
        counter = "published_" + key

        def put(data: bytes) -> None:
            pub.put_bytes(bytes(data), counter)
            self.counters.inc(counter)

        return put

    def subscribe(
        self, topic: str, typename: str, on_message: OnMessage, qos: Qos = RELIABLE
    ) -> None:
        key = self.key(topic)
        counter = "received_" + key

        def on_bytes(_key: str, payload: bytes, t_ns: int) -> None:
            self.counters.inc(counter)
            on_message(payload, t_ns)

        self.node.subscribe_bytes(key, on_bytes)

    def status(self) -> dict:
        st = super().status()
        st["connect"] = list(self.connect)
        st["matched"] = {k: p.matched for k, p in self._pubs.items()}  # type: ignore[attr-defined]
        return st

    def close(self) -> None:
        node, self.node = self.node, None  # type: ignore[assignment]
        if node is not None:
            node.__exit__(None, None, None)
