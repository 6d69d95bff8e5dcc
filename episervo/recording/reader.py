"""The crash-tolerant reader: the intact messages of a complete, truncated (writer killed)
or damaged recording, one at a time (:func:`iter_recording`) or all (:func:`read_recording`),
each a :class:`RecordedMessage`.

A file with its summary section is read chunk by chunk at the offsets it indexes, so one
damaged chunk costs only its own messages; one without (a killed writer's) is read front to
back up to the first record whose framing is broken.
"""

from __future__ import annotations

import io
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from mcap.records import Channel, Chunk, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from ..messages import CompressedImageMsg, CompressedVideoMsg, ImageMsg, MessageError, decode
from .errors import RecordingError
from .summary import MAGIC, summary_of


class RecordedMessage(NamedTuple):
    """One message of a recording, as it was on the wire. key: the Zenoh key it came on;
    schema: its schema name ("" for a payload without one); log_time_ns: when the recorder
    received it (ns, the recorder's clock); publish_time_ns: its own ``stamp`` (ns; the
    receive time when it had none); payload: its bytes. A tuple, so ``key, schema, t, _,
    data = m`` unpacks it."""

    key: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    payload: bytes


@dataclass(kw_only=True)
class ReadResult:
    """messages: the :class:`RecordedMessage` records in file order.
    complete: the file had its summary and no damaged chunk; truncated_reason: why not.
    damaged_chunks: one dict per chunk whose data failed its CRC or decompression (index in
    the file, time range of its messages, reason); their messages are not in ``messages``."""

    messages: list[RecordedMessage] = field(default_factory=list)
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
    from ..video import VideoDecoder

    dec = res.video_decoders.get(key)
    if dec is None:
        dec = res.video_decoders[key] = VideoDecoder()
    return dec.decode(CompressedVideoMsg.decode(data))


def _collect(records, schemas: dict, channels: dict, res: ReadResult) -> Iterator[RecordedMessage]:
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
            yield RecordedMessage(ch.topic, name, r.log_time, r.publish_time, data)


def _read_indexed(f, summary, res: ReadResult) -> Iterator[RecordedMessage]:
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


def _read_stream(f, res: ReadResult) -> Iterator[RecordedMessage]:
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
) -> Iterator[RecordedMessage]:
    """The intact messages of a recording, one at a time, in file order, each a
    :class:`RecordedMessage` (key, schema, log_time_ns, publish_time_ns, payload); memory
    stays that of one chunk whatever the file's size. ``status`` (a ReadResult) is filled
    as the file is read: completeness, damaged chunks, images that did not decode. Opening
    problems (missing, empty, directory, not MCAP) raise RecordingError at once. A list of
    paths is the parts of one split recording, read in that order
    (:mod:`episervo.recording.parts`)."""
    if isinstance(path, (list, tuple)):
        from .parts import iter_parts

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
        magic = f.read(MAGIC_SIZE)
    except OSError as exc:
        f.close()
        raise RecordingError(f"cannot read: {exc.strerror or exc}", str(p)) from None
    if magic != MAGIC:
        f.close()
        raise RecordingError("not an MCAP file (bad magic)", str(p))
    return f


def _iterate(f, p: Path, res: ReadResult) -> Iterator[RecordedMessage]:
    try:
        f.seek(0)
        summary = summary_of(f)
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


def decoded_on(messages, suffix: str, cls) -> list:
    """The messages of schema ``cls`` recorded on keys ending with ``suffix``
    (``"/tracker/matches"``), decoded, in order; ``messages``: RecordedMessage tuples. One
    that does not decode is left out (the reader already counted what it could not read)."""
    out = []
    for key, schema, _, _, data in messages:
        if key.endswith(suffix) and schema == cls.SCHEMA:
            try:
                out.append(decode(data, cls))
            except MessageError:
                pass
    return out
