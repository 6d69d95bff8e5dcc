"""The MCAP writer of a recording (:class:`McapRecorder`) and the one that splits it into
parts (:class:`SplitRecorder`).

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
import threading
from pathlib import Path

from mcap.writer import CompressionType, Writer

from ..messages import BY_SCHEMA, MessageError, ParamsMsg, peek_header
from .clocks import CLOCKS_METADATA, clock_of
from .errors import RecordingError
from .images import ImagePolicy
from .params import PARAMS_METADATA, latest_params, to_metadata

CHUNK_BYTES = 256 * 1024
PARAMS_SCHEMA = ParamsMsg.SCHEMA


class McapRecorder:
    """Thread-safe MCAP writer: ``write(key, payload, receive_time_ns)``; ``close()``.
    images: how camera images are kept (:class:`ImagePolicy`; default as they came)."""

    def __init__(
        self,
        path: str | Path,
        compression: str = "zstd",
        chunk_bytes: int = CHUNK_BYTES,
        images: ImagePolicy | None = None,
    ):
        self.path = Path(path)
        self.images = images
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
        self.clocks: dict[str, str] = {}  # key -> the clock of its stamps (clock_of)
        self.params: dict[str, dict] = {}  # node -> the parameters it last published
        self.bytes_in = 0
        self.closed = False

    def _schema_id(self, name: str) -> int:
        if name not in self._schemas:
            cls = BY_SCHEMA.get(name)
            data = json.dumps(cls.json_schema()).encode() if cls else b"{}"
            self._schemas[name] = self._w.register_schema(name, "jsonschema", data)
        return self._schemas[name]

    @property
    def file_bytes(self) -> int:
        """Bytes handed to the file so far (the open chunk not included)."""
        return self._f.tell() if not self._f.closed else self.path.stat().st_size

    def write(self, key: str, payload: bytes, receive_ns: int) -> bool:
        """Record one message; False when the image policy left it out. RecordingError once
        the file is closed."""
        with self._lock:  # the image policy too: its video streams hold state
            if self.closed:
                raise RecordingError("closed: nothing more can be written", str(self.path))
            if self.images is not None:
                kept = self.images.apply(key, payload, receive_ns)
                if kept is None:
                    return False
                payload = kept
            try:
                name, _, t = peek_header(payload)
                stamp = int(t * 1e9) if t is not None and t >= 0 else None
            except MessageError:
                name, stamp = "", receive_ns  # recorded as it came, without a schema
            ch = self._channels.get((key, name))
            if ch is None:
                sid = self._schema_id(name) if name else 0
                ch = self._w.register_channel(key, "msgpack", sid)
                self._channels[(key, name)] = ch
            if name == PARAMS_SCHEMA:  # what a node runs with: stated again at the close
                self.params.update(latest_params([(name, payload)]))
            c = clock_of(t if name else None)
            seen = self.clocks.get(key)
            self.clocks[key] = c if seen in (None, c) else "mixed"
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
            return True

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Finish the file (summary and footer). metadata: more named records for its
        summary (a recorder's account of what it missed)."""
        with self._lock:
            if not self.closed:
                self.closed = True
                # each key's clock, in the summary: lockstep stamps are simulated time, a
                # host's are its wall clock; a reader is told which without reading a message
                self._w.add_metadata(CLOCKS_METADATA, dict(self.clocks))
                if self.params:  # every node's parameters, as last published
                    self._w.add_metadata(PARAMS_METADATA, to_metadata(self.params))
                for name, record in (metadata or {}).items():
                    self._w.add_metadata(name, record)
                self._w.finish()
                self._f.close()


def split_name(base: str | Path, i: int) -> Path:
    """Part ``i`` of a split recording: part 0 is ``session.mcap`` itself (a short run is
    one file of the name asked for), then ``session_001.mcap``, ``session_002.mcap``, ..."""
    base = Path(base)
    return base if i == 0 else base.with_name(f"{base.stem}_{i:03d}{base.suffix or '.mcap'}")


class SplitRecorder:
    """A recorder that starts a new file every ``split_s`` seconds of receive time (the first
    message of a part opens its window) and/or once a part holds ``split_bytes`` bytes;
    each part is a complete MCAP file on its own. ``paths``: the parts so far; ``counts``:
    messages per key over all parts."""

    def __init__(
        self,
        base: str | Path,
        split_s: float | None = None,
        compression: str = "zstd",
        chunk_bytes: int = CHUNK_BYTES,
        split_bytes: int | None = None,
        images: ImagePolicy | None = None,
    ):
        if split_s is not None and not (math.isfinite(split_s) and split_s > 0):
            raise ValueError(f"split duration must be > 0 s, got {split_s!r}")
        if split_bytes is not None and not split_bytes > 0:
            raise ValueError(f"split size must be > 0 bytes, got {split_bytes!r}")
        if split_s is None and split_bytes is None:
            raise ValueError("give a split duration, a split size, or both")
        self.base = Path(base)
        self.split_ns = int(split_s * 1e9) if split_s else None
        self.split_bytes = split_bytes
        self._args = (compression, chunk_bytes)
        self.images = images
        self.paths: list[Path] = []
        self._done: dict[str, int] = {}
        self._rec = self._next()
        self._t0: int | None = None
        self.closed = False

    def _next(self) -> McapRecorder:
        if self.images is not None:
            self.images.restart()  # each part decodes alone
        self.paths.append(split_name(self.base, len(self.paths)))
        rec = McapRecorder(self.paths[-1], *self._args, images=self.images)
        if len(self.paths) > 1:  # each part states the parameters in force
            rec.params.update(self._rec.params)
        return rec

    def write(self, key: str, payload: bytes, receive_ns: int) -> bool:
        if self._t0 is None:
            self._t0 = receive_ns
        elif (self.split_ns is not None and receive_ns - self._t0 >= self.split_ns) or (
            self.split_bytes is not None and self._rec.file_bytes >= self.split_bytes
        ):
            for k, n in self._rec.counts.items():
                self._done[k] = self._done.get(k, 0) + n
            self._rec.close()
            self._rec, self._t0 = self._next(), receive_ns
        return self._rec.write(key, payload, receive_ns)

    @property
    def counts(self) -> dict[str, int]:
        out = dict(self._done)
        for k, n in self._rec.counts.items():
            out[k] = out.get(k, 0) + n
        return out

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Close the last part; ``metadata`` goes into its summary."""
        self._rec.close(metadata)
        self.closed = True
