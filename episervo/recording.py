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

import io
import json
import math
import os
import threading
import zlib
from dataclasses import dataclass, field
from collections.abc import Iterator, Sequence
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Chunk, MessageIndex, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from .errors import EpiservoError
from .recording_loss import MISSED_METADATA, from_metadata
from .recording_params import PARAMS_METADATA, latest_params, to_metadata
from .recording_params import from_metadata as params_from_metadata
from .messages import (
    BY_SCHEMA,
    CompressedImageMsg,
    CompressedVideoMsg,
    ImageMsg,
    MessageError,
    ParamsMsg,
    peek_header,
)

CHUNK_BYTES = 256 * 1024
PARAMS_SCHEMA = ParamsMsg.SCHEMA


class RecordingError(EpiservoError):
    """A recording cannot be opened or read; ``path`` names it."""

    exit_status = 1  # documented: an unreadable recording exits 1 (docs/recording.md)

    def __init__(self, message: str, path: str | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


IMAGE_FORMATS = ("raw", "png", "jpeg", "h264")

#: a stamp below this (about three years after the epoch) is simulated time, which starts at 0
SIMULATED_BELOW_S = 1e8
#: the MCAP metadata record in which a recorder states each key's clock
CLOCKS_METADATA = "episervo.clocks"


def clock_of(stamp_s: float | None) -> str:
    """ "simulated" (lockstep time from 0), "epoch" (a host's wall clock) or "none"."""
    if stamp_s is None:
        return "none"
    return "simulated" if stamp_s < SIMULATED_BELOW_S else "epoch"


def clocks_summary(clocks: dict[str, str]) -> str:
    """One line: "epoch" or "simulated" when every stamped key agrees, else what each uses."""
    kinds = {c for c in clocks.values() if c != "none"}
    if len(kinds) <= 1:
        return kinds.pop() if kinds else "none"
    by = {k: sorted(key.split("/", 2)[-1] for key, c in clocks.items() if c == k) for k in kinds}
    return "mixed: " + "; ".join(f"{k} on {', '.join(v)}" for k, v in sorted(by.items()))


class ImagePolicy:
    """How a recorder keeps camera images. fmt: "raw" (as on the wire; MCAP's zstd chunks
    compress them losslessly), "png" (lossless), "jpeg" at ``quality``, or "h264": each
    camera's ``camera/image`` frames as one H.264 stream at ``crf`` (:mod:`episervo.video`;
    other images, such as the desired one, as PNG). max_rate_hz: keep at most that many
    ``camera/image`` frames per second of receive time (None: all); the desired image is
    always kept."""

    def __init__(
        self,
        fmt: str = "raw",
        quality: int = 80,
        max_rate_hz: float | None = None,
        crf: int = 28,
    ):
        if fmt not in IMAGE_FORMATS:
            raise ValueError(f"image format must be one of {IMAGE_FORMATS}, got {fmt!r}")
        if not 1 <= int(quality) <= 100:
            raise ValueError(f"JPEG quality must be 1-100, got {quality!r}")
        if max_rate_hz is not None and not (math.isfinite(max_rate_hz) and max_rate_hz > 0):
            raise ValueError(f"image rate must be > 0 Hz, got {max_rate_hz!r}")
        self.fmt, self.quality = fmt, int(quality)
        self.crf = crf
        self.encoders: dict = {}  # key -> VideoEncoder (h264)
        self.no_video: dict[str, str] = {}  # key -> why its frames are kept as PNG instead
        self.not_encoded = 0
        if fmt == "h264":
            from .video import VideoEncoder

            VideoEncoder(crf)  # the settings are checked now, not at the first frame
        self.min_gap_ns = int(1e9 / max_rate_hz) if max_rate_hz else 0
        self._next_ns: int | None = None  # when the next camera frame is due
        self.skipped = 0

    def apply(self, key: str, payload: bytes, receive_ns: int) -> bytes | None:
        """The payload to record (compressed when asked), or None for a frame left out."""
        if self.fmt == "raw" and not self.min_gap_ns:
            return payload
        try:
            if peek_header(payload)[0] != ImageMsg.SCHEMA:
                return payload
            camera = key.endswith("/camera/image")
            if camera and self.min_gap_ns:
                # a frame is due every gap (a tenth of it early still counts: frames jitter)
                due = self._next_ns
                if due is not None and receive_ns < due - self.min_gap_ns // 10:
                    self.skipped += 1
                    return None
                late = due is None or receive_ns > due + self.min_gap_ns
                self._next_ns = (receive_ns if late else due) + self.min_gap_ns
            if self.fmt == "raw":
                return payload
            img = ImageMsg.decode(payload)
            if self.fmt == "h264":
                if camera and key not in self.no_video:
                    return self._video(key, img)
                return CompressedImageMsg.from_image(img, "png").encode()
            return CompressedImageMsg.from_image(img, self.fmt, self.quality).encode()
        except (MessageError, ValueError):
            return payload  # kept as it came

    def _video(self, key: str, img: ImageMsg) -> bytes:
        """The frame in its camera's stream; a camera whose frames cannot be encoded (an odd
        size, an encoder error) is kept as PNG from then on (``not_encoded``), so that one
        key never mixes the two."""
        from .video import VideoEncoder

        enc = self.encoders.get(key)
        try:
            if enc is None or not enc.takes(img):
                enc = self.encoders[key] = VideoEncoder(self.crf)  # a new size: a new stream
            return enc.encode(img).encode()
        except Exception as exc:
            self.no_video[key] = f"{type(exc).__name__}: {exc}"
            self.not_encoded += 1
            return CompressedImageMsg.from_image(img, "png").encode()

    def status(self) -> dict:
        """What the recorder's status says of its images."""
        return {
            "images_left_out": self.skipped,
            "images_not_encoded": self.not_encoded,
            "not_encoded_why": dict(self.no_video),
        }

    def restart(self) -> None:
        """A new file begins: each video stream starts again at a keyframe."""
        for enc in self.encoders.values():
            enc.restart()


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


@dataclass
class ReadResult:
    """messages: (key, schema name, log_time_ns, publish_time_ns, payload) in file order.
    complete: the file had its summary and no damaged chunk; truncated_reason: why not.
    damaged_chunks: one dict per chunk whose data failed its CRC or decompression (index in
    the file, time range of its messages, reason); their messages are not in ``messages``."""

    messages: list[tuple[str, str, int, int, bytes]] = field(default_factory=list)
    complete: bool = True
    truncated_reason: str = ""
    damaged_chunks: list[dict] = field(default_factory=list)
    decode_images: bool = True  # compressed images come back as episervo.Image
    undecodable_images: int = 0
    video_decoders: dict = field(default_factory=dict, repr=False)  # key -> VideoDecoder


def _chunk_records(chunk: Chunk, index: int, res: ReadResult) -> list:
    """The records of ``chunk`` after checking its CRC; [] (and the damage noted) if bad."""
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception as exc:  # CRC mismatch, zstd/lz4 corruption, a garbled inner record
        res.damaged_chunks.append(
            {
                "chunk": index,
                "start_ns": chunk.message_start_time,
                "end_ns": chunk.message_end_time,
                "bytes": len(chunk.data),
                "reason": f"{type(exc).__name__}: {exc}",
            }
        )
        return []


def _video_frame(res: ReadResult, key: str, data: bytes) -> ImageMsg:
    from .video import VideoDecoder

    dec = res.video_decoders.get(key)
    if dec is None:
        dec = res.video_decoders[key] = VideoDecoder()
    return dec.decode(CompressedVideoMsg.decode(data))


def _collect(records, schemas: dict, channels: dict, res: ReadResult) -> Iterator[tuple]:
    """The messages among ``records`` (schemas and channels noted on the way)."""
    decode_images = res.decode_images
    for r in records:
        if isinstance(r, Schema):
            schemas[r.id] = r
        elif isinstance(r, Channel):
            channels[r.id] = r
        elif isinstance(r, McapMessage):
            ch = channels.get(r.channel_id)
            if ch is None:
                continue
            sc = schemas.get(ch.schema_id)
            name, data = (sc.name if sc else ""), bytes(r.data)
            if decode_images and name == CompressedImageMsg.SCHEMA:
                try:  # readers see the camera's Image, as it was on the wire
                    data = CompressedImageMsg.decode(data).to_image().encode()
                    name = ImageMsg.SCHEMA
                except MessageError:
                    res.undecodable_images += 1
                    continue
            elif decode_images and name == CompressedVideoMsg.SCHEMA:
                try:
                    data = _video_frame(res, ch.topic, data).encode()
                    name = ImageMsg.SCHEMA
                except MessageError:
                    res.undecodable_images += 1
                    continue
            yield (ch.topic, name, r.log_time, r.publish_time, data)


def _summary_of(f):
    """The summary section, or None when it cannot be read or indexes no chunk."""
    try:
        summary = make_reader(f).get_summary()
    except Exception:
        return None
    return summary if summary is not None and summary.chunk_indexes else None


def _read_indexed(f, summary, res: ReadResult) -> Iterator[tuple]:
    """Through the summary: every chunk read at its own offset, so one damaged chunk costs
    only its own messages."""
    schemas, channels = dict(summary.schemas), dict(summary.channels)
    for k, idx in enumerate(summary.chunk_indexes):
        try:
            f.seek(idx.chunk_start_offset)
            raw = f.read(idx.chunk_length)
            recs = StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records
            chunk = next(r for r in recs if isinstance(r, Chunk))
        except Exception as exc:
            res.damaged_chunks.append(
                {
                    "chunk": k,
                    "start_ns": idx.message_start_time,
                    "end_ns": idx.message_end_time,
                    "bytes": idx.chunk_length,
                    "reason": f"unreadable record: {type(exc).__name__}",
                }
            )
            continue
        yield from _collect(_chunk_records(chunk, k, res), schemas, channels, res)


def _read_stream(f, res: ReadResult) -> Iterator[tuple]:
    """Front to back (no summary: the writer was killed): up to the first record whose
    framing is broken; a chunk with bad data is skipped and named."""
    schemas: dict = {}
    channels: dict = {}
    k = n = 0
    try:
        for r in StreamReader(f, emit_chunks=True).records:
            if isinstance(r, Chunk):
                for m in _collect(_chunk_records(r, k, res), schemas, channels, res):
                    n += 1
                    yield m
                k += 1
            else:
                for m in _collect([r], schemas, channels, res):
                    n += 1
                    yield m
        res.truncated_reason = "no summary section (written without a clean close)"
    except Exception as exc:  # the truncated or garbled tail: keep what was read before it
        res.truncated_reason = f"truncated after {n} messages ({k} chunks): {type(exc).__name__}"


def iter_recording(
    path: str | Path | Sequence[str | Path],
    decode_images: bool = True,
    status: ReadResult | None = None,
) -> Iterator[tuple[str, str, int, int, bytes]]:
    """The intact messages of a recording, one at a time, in file order: (key, schema name,
    log_time_ns, publish_time_ns, payload); memory stays that of one chunk whatever the
    file's size. ``status`` (a ReadResult) is filled as the file is read: completeness,
    damaged chunks, images that did not decode. Opening problems (missing, empty,
    directory, not MCAP) raise RecordingError at once. A list of paths is the parts of
    one split recording, read in that order (:mod:`episervo.recording_set`)."""
    if isinstance(path, (list, tuple)):
        from .recording_set import iter_parts

        return iter_parts(path, decode_images, status)
    p = Path(path)
    f = open_checked(p)
    res = status if status is not None else ReadResult()
    res.decode_images = decode_images
    return _iterate(f, p, res)


def open_checked(p: Path):
    """``p`` opened for reading, past its MCAP magic; RecordingError (one line) for a
    directory, a missing, unreadable or empty file, or one that is not MCAP."""
    if p.is_dir():
        raise RecordingError("is a directory, not an MCAP recording", str(p))
    try:
        size = p.stat().st_size
        f = open(p, "rb")
    except OSError as exc:
        raise RecordingError(f"cannot open: {exc.strerror}", str(p)) from None
    if size == 0:
        f.close()
        raise RecordingError("empty file (0 bytes): not an MCAP recording", str(p))
    try:
        magic = f.read(8)
    except OSError as exc:
        f.close()
        raise RecordingError(f"cannot read: {exc.strerror or exc}", str(p)) from None
    if magic != b"\x89MCAP0\r\n":
        f.close()
        raise RecordingError("not an MCAP file (bad magic)", str(p))
    return f


def _iterate(f, p: Path, res: ReadResult) -> Iterator[tuple]:
    try:
        f.seek(0)
        summary = _summary_of(f)
        if summary is not None:
            yield from _read_indexed(f, summary, res)
        else:
            res.complete = False
            f.seek(0)
            yield from _read_stream(f, res)
    except OSError as exc:
        raise RecordingError(f"cannot read: {exc.strerror or exc}", str(p)) from None
    finally:
        f.close()
    notes = []
    if res.damaged_chunks:
        res.complete = False
        notes.append(f"{len(res.damaged_chunks)} damaged chunk(s) skipped")
    if res.undecodable_images:
        notes.append(f"{res.undecodable_images} compressed image(s) that do not decode left out")
    if notes:
        res.truncated_reason = "; ".join(
            ([res.truncated_reason] if res.truncated_reason else []) + notes
        )


def read_recording(
    path: str | Path | Sequence[str | Path], decode_images: bool = True
) -> ReadResult:
    """Read every intact message of a complete, truncated (writer killed) or damaged file
    into memory (:func:`iter_recording` reads one at a time). Damaged chunks are skipped
    and listed. Raises RecordingError for a missing, empty, directory or non-MCAP path.
    decode_images: a recording's compressed images come back as ``episervo.Image``
    payloads (False: as stored)."""
    res = ReadResult()
    res.messages = list(iter_recording(path, decode_images, res))
    return res


def recover_recording(src: str | Path, dst: str | Path) -> dict:
    """Copy every intact message of ``src`` into a new, complete recording ``dst``."""
    if Path(dst).exists():
        raise RecordingError("exists; recover writes a new file", str(dst))
    res = ReadResult()
    messages = iter_recording(src, decode_images=False, status=res)  # opening errors first
    out = McapRecorder(dst)
    n = 0
    for key, _, t_log, _, data in messages:
        out.write(key, data, t_log)
        n += 1
    out.close()
    return {
        "messages": n,
        "damaged_chunks": res.damaged_chunks,
        "source_complete": res.complete,
        "source_problem": res.truncated_reason,
    }


def _first_record(raw: bytes):
    """The record ``raw`` begins with, or None when it does not parse."""
    try:
        return next(iter(StreamReader(io.BytesIO(raw), skip_magic=True).records), None)
    except Exception:
        return None


def _message_index(f, offset: int) -> list[tuple[int, int]]:
    """The (log_time, offset) entries of the MessageIndex record at ``offset``."""
    f.seek(offset)
    head = f.read(9)
    if len(head) < 9:
        return []
    length = int.from_bytes(head[1:9], "little")
    r = _first_record(head + f.read(length))
    return list(r.records) if isinstance(r, MessageIndex) else []


def _summary_checks(f, size: int) -> bool:
    """The footer's CRC of the summary section matches (a writer that gives none: True)."""
    if size < 8 + 37:
        return False
    f.seek(size - 37)
    tail = f.read(37)
    if tail[0] != 0x02 or tail[-8:] != b"\x89MCAP0\r\n":  # the Footer, then the magic
        return False
    start = int.from_bytes(tail[9:17], "little")
    crc = int.from_bytes(tail[25:29], "little")
    if crc == 0:
        return True
    if not 8 <= start <= size - 37:
        return False
    f.seek(start)
    body = f.read(size - 37 - start) + tail[:25]
    return zlib.crc32(body) == crc


def _summary_info(path: Path) -> dict | None:
    """What the summary section says (no chunk is read): None without a usable one (none,
    or one whose CRC fails). Each channel's rate comes from its first and last message
    times, read from the message indexes of the first and last chunk that hold it."""
    with open(path, "rb") as f:
        if not _summary_checks(f, path.stat().st_size):
            return None
        f.seek(0)
        try:
            summary = make_reader(f).get_summary()
        except Exception:
            return None
        if summary is None or summary.statistics is None:
            return None
        st = summary.statistics
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
        chans: dict[str, dict] = {}
        for cid, ch in summary.channels.items():
            n = st.channel_message_counts.get(cid, 0)
            sc = summary.schemas.get(ch.schema_id)
            c = chans.setdefault(ch.topic, {"schema": "", "count": 0, "first": None, "last": None})
            c["count"] += n
            if sc is not None and not c["schema"]:
                c["schema"] = sc.name
            holding = [k for k in chunks if cid in k.message_index_offsets]
            if not holding:
                continue
            first = _message_index(f, holding[0].message_index_offsets[cid])
            last = _message_index(f, holding[-1].message_index_offsets[cid])
            if first and last:
                t0, t1 = min(t for t, _ in first), max(t for t, _ in last)
                c["first"] = t0 if c["first"] is None else min(c["first"], t0)
                c["last"] = t1 if c["last"] is None else max(c["last"], t1)
        names = {s.name for s in summary.schemas.values()}
        meta = _metadata(f, summary)
        clocks = meta.get(CLOCKS_METADATA, {})
    for key, c in chans.items():
        c["clock"] = clocks.get(key, "unknown")
    for c in chans.values():
        t0, t1 = c.pop("first"), c.pop("last")
        span = (t1 - t0) / 1e9 if t0 is not None and t1 is not None else 0.0
        c["rate_hz"] = (c["count"] - 1) / span if span > 0 else 0.0
        c["first_ns"], c["last_ns"] = t0, t1
    return {
        "messages": st.message_count,
        "duration_s": (st.message_end_time - st.message_start_time) / 1e9
        if st.message_count
        else 0.0,
        "start_ns": st.message_start_time if st.message_count else None,
        "end_ns": st.message_end_time if st.message_count else None,
        "complete": True,
        "verified": False,
        "truncated": "",
        "damaged_chunks": [],
        "unknown_schemas": sorted(n for n in names if n and n not in BY_SCHEMA),
        "clocks": clocks_summary(clocks) if clocks else "not stated (an older recorder)",
        "missed": from_metadata(meta[MISSED_METADATA]) if MISSED_METADATA in meta else None,
        "params": params_from_metadata(meta.get(PARAMS_METADATA, {})),
        "channels": chans,
    }


def _metadata(f, summary) -> dict[str, dict[str, str]]:
    """The file's metadata records by name, through its summary's metadata index."""
    out = {}
    for mi in summary.metadata_indexes:
        f.seek(mi.offset)
        rec = _first_record(f.read(mi.length))
        if isinstance(rec, Metadata):
            out[mi.name] = dict(rec.metadata)
    return out


def _stated_missed(path: Path) -> dict | None:
    """What the recorder stated it missed (:mod:`episervo.recording_loss`), or None: no
    summary (a killed writer), or no such record."""
    try:
        with open(path, "rb") as f:
            summary = _summary_of(f)
            meta = _metadata(f, summary) if summary is not None else {}
    except (OSError, ValueError):
        return None
    return from_metadata(meta[MISSED_METADATA]) if MISSED_METADATA in meta else None


def recording_info(path: str | Path, verify: bool = False) -> dict:
    """channels (key -> schema, count, rate Hz), duration, size, completeness.

    A file that was closed cleanly is described from its summary section alone (well under
    a second for a gigabyte): ``complete`` then means that, and ``verified`` is False.
    ``verify`` (and any file without a usable summary: a killed writer's) reads every
    chunk and checks its CRC, listing the damaged ones. ``missed``: what the recorder
    stated it missed at its close, by numbered key (None when the file does not say)."""
    p = Path(path)
    info = None if verify else _summary_info(p) if p.is_file() else None
    if info is None:
        info = {**_read_info(p), "missed": _stated_missed(p)}
    return {"path": str(path), "size_bytes": os.path.getsize(path), **info}


def _read_info(path: Path) -> dict:
    """:func:`recording_info` by reading every message (and checking every chunk)."""
    r = read_recording(path, decode_images=False)
    chans: dict[str, dict] = {}
    t_min = min((m[2] for m in r.messages), default=0)
    t_max = max((m[2] for m in r.messages), default=0)
    clocks: dict[str, str] = {}
    for key, schema, t, t_pub, data in r.messages:
        c = chans.setdefault(key, {"schema": schema, "count": 0, "first": t, "last": t})
        c["count"] += 1
        c["last"] = t
        if schema and not c["schema"]:
            c["schema"] = schema
        try:  # publish time is the stamp, unless the message had none
            k = clock_of(peek_header(data)[2])
        except MessageError:
            k = "none"
        clocks[key] = k if clocks.get(key) in (None, k) else "mixed"
    for key, c in chans.items():
        c["clock"] = clocks.get(key, "none")
    for c in chans.values():
        c["first_ns"], c["last_ns"] = c.pop("first"), c.pop("last")
        span = (c["last_ns"] - c["first_ns"]) / 1e9
        c["rate_hz"] = (c["count"] - 1) / span if span > 0 else 0.0
    unknown = sorted({s for _, s, *_ in r.messages if s and s not in BY_SCHEMA})
    return {
        "messages": len(r.messages),
        "duration_s": (t_max - t_min) / 1e9,
        "start_ns": t_min if r.messages else None,
        "end_ns": t_max if r.messages else None,
        "complete": r.complete,
        "verified": True,
        "truncated": r.truncated_reason,
        "damaged_chunks": r.damaged_chunks,
        "unknown_schemas": unknown,
        "clocks": clocks_summary(clocks),
        "params": latest_params((m[1], m[4]) for m in r.messages),
        "channels": chans,
    }
