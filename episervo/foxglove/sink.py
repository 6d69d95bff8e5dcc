"""Log ``(topic, message)`` pairs to a Foxglove SDK context: its MCAP writer, its WebSocket
server, or both. A channel is made on a topic's first message: a Foxglove message gets the
SDK's typed channel (protobuf, the schema the SDK ships), a dict gets a JSON channel whose
JSON Schema is given by the caller."""

from __future__ import annotations

import json
from typing import Any

import foxglove
from foxglove import channels as fgc


class ChannelSink:
    """context: the SDK context the channels belong to. json_schemas: ``topic -> schema``, or
    a callable ``topic -> schema`` for JSON channels (a JSON topic without one is an error)."""

    def __init__(self, context: foxglove.Context, json_schemas):
        self.context = context
        self._schema = json_schemas if callable(json_schemas) else json_schemas.__getitem__
        self.channels: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.kinds: dict[str, type] = {}

    def declare(self, topic: str, kind) -> None:
        """Make a topic's channel before its first message (clients see it at once): ``kind``
        is a Foxglove message class, or ``dict`` for a JSON channel."""
        if topic not in self.channels:
            self.channels[topic] = self._make(topic, kind)
            self.kinds[topic] = kind

    def _make(self, topic: str, kind):
        if kind is dict:
            return foxglove.Channel(topic, schema=self._schema(topic), context=self.context)
        return getattr(fgc, kind.__name__ + "Channel")(topic, context=self.context)

    def _channel(self, topic: str, msg):
        kind = dict if isinstance(msg, dict) else type(msg)
        ch = self.channels.get(topic)
        if ch is None:
            ch = self.channels[topic] = self._make(topic, kind)
            self.kinds[topic] = kind
        elif self.kinds.get(topic, kind) is not kind:
            raise TypeError(
                f"a {kind.__name__} on {topic}, a channel of {self.kinds[topic].__name__}"
            )
        return ch

    def log(self, pairs, log_time_ns: int) -> None:
        for topic, msg in pairs:
            ch = self._channel(topic, msg)
            if isinstance(msg, dict):
                ch.log(json.dumps(msg, allow_nan=False).encode(), log_time=log_time_ns)
            else:
                ch.log(msg, log_time=log_time_ns)
            self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        for ch in self.channels.values():
            ch.close()
        self.channels.clear()
