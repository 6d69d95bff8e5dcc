"""A Foxglove WebSocket protocol client for the tests, written from the protocol's spec (not
the SDK): it reads the server's advertisements, subscribes to every channel and decodes each
message with the schema the channel advertised (protobuf from its descriptor set, JSON)."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def protobuf_class(schema_name: str, descriptor_set: bytes):
    """The message class of ``schema_name`` from a serialized FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decoder(channel: dict):
    """bytes -> decoded message for one advertised channel (protobuf or JSON)."""
    if channel["encoding"] == "protobuf":
        cls = protobuf_class(channel["schemaName"], base64.b64decode(channel["schema"]))
        return cls.FromString
    if channel["encoding"] == "json":
        return lambda b: json.loads(b)
    raise AssertionError(f"unexpected encoding {channel['encoding']!r}")


class FoxgloveClient:
    """Connects in its own thread; ``received[topic]`` holds the decoded messages (at most
    ``keep`` per topic, the newest), ``channels[topic]`` the advertisement."""

    def __init__(self, url: str, keep: int = 50):
        self.url, self.keep = url, keep
        self.channels: dict[str, dict] = {}
        self.received: dict[str, list] = {}
        self.counts: dict[str, int] = {}
        self.errors: list[str] = []
        self.server_info: dict | None = None
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(10)

    def snapshot(self) -> dict[str, list]:
        with self.lock:
            return {t: list(v) for t, v in self.received.items()}

    async def _run(self) -> None:
        end = time.monotonic() + 60
        while True:  # the server may not listen yet
            try:
                ws = await websockets.connect(self.url, subprotocols=[SUBPROTOCOL])
                break
            except OSError:
                if time.monotonic() > end or self._stop.is_set():
                    self.errors.append("could not connect")
                    return
                await asyncio.sleep(0.1)
        subs: dict[int, tuple[str, object]] = {}
        async with ws:
            while not self._stop.is_set():
                try:
                    raw = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(raw, str):
                    msg = json.loads(raw)
                    if msg["op"] == "serverInfo":
                        self.server_info = msg
                    elif msg["op"] == "advertise":
                        new = []
                        for ch in msg["channels"]:
                            sid = len(subs) + 1
                            subs[sid] = (ch["topic"], decoder(ch))
                            self.channels[ch["topic"]] = ch
                            new.append({"id": sid, "channelId": ch["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    continue
                if raw[0] != MESSAGE_DATA:
                    continue
                sid, _log_time = struct.unpack_from("<IQ", raw, 1)
                topic, decode = subs[sid]
                try:
                    m = decode(raw[13:])
                except Exception as exc:
                    self.errors.append(f"{topic}: {exc}")
                    continue
                with self.lock:
                    lst = self.received.setdefault(topic, [])
                    lst.append(m)
                    del lst[: -self.keep]
                    self.counts[topic] = self.counts.get(topic, 0) + 1
