"""MCAP recordings of episervo sessions: a crash-tolerant writer and a reader that opens
complete, truncated (writer killed) and damaged files alike.

Messages are stored exactly as they were on the wire: message encoding ``msgpack``, one
channel per key, one schema per message type (its JSON Schema, encoding ``jsonschema``), log
time = receive time, publish time = the message's own ``stamp``. The writer flushes
its file after every message and chunks are small (256 KiB
target; a chunk always holds at least one message,
so one 640 x 640 image makes a chunk of its own), so a recorder killed with SIGKILL loses at
most the chunk it was filling.
"""

from __future__ import annotations

import json
import math
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

from .errors import EpiservoError
from .messages import BY_SCHEMA, MessageError, peek_header

CHUNK_BYTES = 256 * 1024


class RecordingError(EpiservoError):
    """A recording cannot be opened or read; ``path`` names it."""

    def __init__(self, message: str, path: str | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


class McapRecorder:
    """Thread-safe MCAP writer: ``write(key, payload, receive_time_ns)``; ``close()``."""

    def __init__(self, path: str | Path, compression: str = "zstd", chunk_bytes: int = CHUNK_BYTES):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self._w = Writer(self._f, chunk_size=chunk_bytes, compression=comp)
        self._w.start(profile="", library="episervo")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.bytes_in = 0
        self.closed = False

    def _schema_id(self, name: str) -> int:
        if name not in self._schemas:
            cls = BY_SCHEMA.get(name)
            data = json.dumps(cls.json_schema()).encode() if cls else b"{}"
            self._schemas[name] = self._w.register_schema(name, "jsonschema", data)
        return self._schemas[name]

    def write(self, key: str, payload: bytes, receive_ns: int) -> None:
        try:
            name, _, t = peek_header(payload)
            stamp = int(t * 1e9) if t is not None and t >= 0 else None
        except MessageError:
            name, stamp = "", receive_ns  # recorded as it came, without a schema
        with self._lock:
            if self.closed:
                return
            ch = self._channels.get((key, name))
            if ch is None:
                sid = self._schema_id(name) if name else 0
                ch = self._w.register_channel(key, "msgpack", sid)
                self._channels[(key, name)] = ch
            self._w.add_message(
                ch,
                log_time=receive_ns,
                data=payload,
                publish_time=stamp if stamp is not None else receive_ns,
                sequence=self.counts.get(key, 0),
            )
            self.counts[key] = self.counts.get(key, 0) + 1
            self.bytes_in += len(payload)
            # the writer keeps the open chunk in memory; whatever it has handed to the file (a
            # completed chunk) goes to the OS now, so SIGKILL loses at most the open chunk
            self._f.flush()

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self.closed = True
                self._w.finish()
                self._f.close()


def split_name(base: str | Path, i: int) -> Path:
    """Part ``i`` of a split recording: ``session.mcap`` -> ``session_000.mcap``, ..."""
    base = Path(base)
    return base.with_name(f"{base.stem}_{i:03d}{base.suffix or '.mcap'}")


class SplitRecorder:
    """A recorder that starts a new file every ``split_s`` seconds of receive time (the first
    message of a part opens its window); each part is a complete MCAP file on its own.
    ``paths``: the parts so far; ``counts``: messages per key over all parts."""

    def __init__(
        self,
        base: str | Path,
        split_s: float,
        compression: str = "zstd",
        chunk_bytes: int = CHUNK_BYTES,
    ):
        if not (math.isfinite(split_s) and split_s > 0):
            raise ValueError(f"split duration must be > 0 s, got {split_s!r}")
        self.base, self.split_ns = Path(base), int(split_s * 1e9)
        self._args = (compression, chunk_bytes)
        self.paths: list[Path] = []
        self._done: dict[str, int] = {}
        self._rec = self._next()
        self._t0: int | None = None
        self.closed = False

    def _next(self) -> McapRecorder:
        self.paths.append(split_name(self.base, len(self.paths)))
        return McapRecorder(self.paths[-1], *self._args)

    def write(self, key: str, payload: bytes, receive_ns: int) -> None:
        if self._t0 is None:
            self._t0 = receive_ns
        elif receive_ns - self._t0 >= self.split_ns:
            for k, n in self._rec.counts.items():
                self._done[k] = self._done.get(k, 0) + n
            self._rec.close()
            self._rec, self._t0 = self._next(), receive_ns
        self._rec.write(key, payload, receive_ns)

    @property
    def counts(self) -> dict[str, int]:
        out = dict(self._done)
        for k, n in self._rec.counts.items():
            out[k] = out.get(k, 0) + n
        return out

    def close(self) -> None:
        self._rec.close()
        self.closed = True


@dataclass
class ReadResult:
    """messages: (key, schema name, log_time_ns, publish_time_ns, payload) in file order.
    complete: the file had its summary; truncated_reason: why reading stopped early."""

    messages: list[tuple[str, str, int, int, bytes]] = field(default_factory=list)
    complete: bool = True
    truncated_reason: str = ""


def read_recording(path: str | Path) -> ReadResult:
    """Read every message; a file without footer (writer killed) is read up to its last
    complete chunk and reported as truncated. Raises RecordingError for a missing, empty or
    non-MCAP file."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise RecordingError(f"cannot open: {exc.strerror}", str(p)) from None
    if size == 0:
        raise RecordingError("empty file (0 bytes): not an MCAP recording", str(p))
    with open(p, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise RecordingError("not an MCAP file (bad magic)", str(p))
    res = ReadResult()
    with open(p, "rb") as f:
        try:
            reader = make_reader(f)
            if reader.get_summary() is not None:
                for schema, ch, msg in reader.iter_messages(log_time_order=False):
                    res.messages.append(
                        (
                            ch.topic,
                            schema.name if schema else "",
                            msg.log_time,
                            msg.publish_time,
                            msg.data,
                        )
                    )
                return res
        except (McapError, EOFError, ValueError, OSError, AssertionError):
            pass
    res.complete = False
    with open(p, "rb") as f:
        try:
            for schema, ch, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                res.messages.append(
                    (
                        ch.topic,
                        schema.name if schema else "",
                        msg.log_time,
                        msg.publish_time,
                        msg.data,
                    )
                )
            res.truncated_reason = "no summary section (written without a clean close)"
        except Exception as exc:  # the truncated tail: keep what was read before it
            res.truncated_reason = (
                f"truncated after {len(res.messages)} messages: {type(exc).__name__}"
            )
    return res


def recording_info(path: str | Path) -> dict:
    """channels (key -> schema, count, rate Hz), duration, size, completeness."""
    r = read_recording(path)
    chans: dict[str, dict] = {}
    t_min = min((m[2] for m in r.messages), default=0)
    t_max = max((m[2] for m in r.messages), default=0)
    for key, schema, t, _, _ in r.messages:
        c = chans.setdefault(key, {"schema": schema, "count": 0, "first": t, "last": t})
        c["count"] += 1
        c["last"] = t
        if schema and not c["schema"]:
            c["schema"] = schema
    for c in chans.values():
        span = (c.pop("last") - c.pop("first")) / 1e9
        c["rate_hz"] = (c["count"] - 1) / span if span > 0 else 0.0
    unknown = sorted({s for _, s, *_ in r.messages if s and s not in BY_SCHEMA})
    return {
        "path": str(path),
        "size_bytes": os.path.getsize(path),
        "messages": len(r.messages),
        "duration_s": (t_max - t_min) / 1e9,
        "complete": r.complete,
        "truncated": r.truncated_reason,
        "unknown_schemas": unknown,
        "channels": chans,
    }
