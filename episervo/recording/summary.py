"""An MCAP file's summary section, read by the layout mcap's own reader uses (no chunk read).

The file ends with a Footer record (:class:`mcap.records.Footer`: ``summary_start``,
``summary_offset_start``, ``summary_crc``) and the magic; the footer says where the summary
section begins and gives the CRC of everything from there up to its own CRC field. The
summary indexes the chunks, each chunk's message index per channel, and the metadata
records, by offset. mcap's reader gives the summary itself (:func:`read_summary`); what it
does not check (the footer's CRC) or read (a message index, a metadata record at its
offset) is read here with mcap's record types.
"""

from __future__ import annotations

import io
import struct
import zlib

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import FOOTER_SIZE, make_reader
from mcap.records import Footer, MessageIndex, Metadata
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC as MAGIC

#: what every record begins with: its opcode (uint8), then the length of its body (uint64)
RECORD_PREFIX = struct.Struct("<BQ")
#: the footer's last field, the summary section's CRC (uint32; 0: the writer gave none)
SUMMARY_CRC = struct.Struct("<I")
#: the end of every file: the Footer record, then the magic
TAIL_SIZE = FOOTER_SIZE + MAGIC_SIZE


def read_summary(f) -> Summary | None:
    """The summary section as mcap's reader gives it; None without one, or when it cannot
    be read."""
    try:
        return make_reader(f).get_summary()
    except Exception:
        return None


def summary_of(f) -> Summary | None:
    """The summary section, or None when it cannot be read or indexes no chunk."""
    summary = read_summary(f)
    return summary if summary is not None and summary.chunk_indexes else None


def footer_of(tail: bytes) -> Footer | None:
    """The Footer record of a file whose last :data:`TAIL_SIZE` bytes are ``tail``; None
    when they are not a footer and the magic."""
    if len(tail) != TAIL_SIZE or tail[-MAGIC_SIZE:] != MAGIC:
        return None
    if tail[0] != Opcode.FOOTER:
        return None
    body = io.BytesIO(tail[RECORD_PREFIX.size : FOOTER_SIZE])
    return Footer.read(ReadDataStream(body))


def summary_intact(f, size: int) -> bool:
    """The footer's CRC of the summary section matches (a writer that gives none: True).
    size: the file's length in bytes."""
    if size < MAGIC_SIZE + TAIL_SIZE:
        return False
    f.seek(size - TAIL_SIZE)
    tail = f.read(TAIL_SIZE)
    footer = footer_of(tail)
    if footer is None:
        return False
    if footer.summary_crc == 0:
        return True
    if not MAGIC_SIZE <= footer.summary_start <= size - TAIL_SIZE:
        return False
    f.seek(footer.summary_start)
    # the summary section, then the footer up to its CRC field
    body = f.read(size - TAIL_SIZE - footer.summary_start) + tail[: FOOTER_SIZE - SUMMARY_CRC.size]
    return zlib.crc32(body) == footer.summary_crc


def first_record(raw: bytes):
    """The record ``raw`` begins with, or None when it does not parse."""
    try:
        return next(iter(StreamReader(io.BytesIO(raw), skip_magic=True).records), None)
    except Exception:
        return None


def message_index(f, offset: int) -> list[tuple[int, int]]:
    """The (log_time, offset) entries of the MessageIndex record at ``offset``."""
    f.seek(offset)
    head = f.read(RECORD_PREFIX.size)
    if len(head) < RECORD_PREFIX.size:
        return []
    _, length = RECORD_PREFIX.unpack(head)
    r = first_record(head + f.read(length))
    return list(r.records) if isinstance(r, MessageIndex) else []


def metadata(f, summary: Summary) -> dict[str, dict[str, str]]:
    """The file's metadata records by name, through its summary's metadata index."""
    out = {}
    for mi in summary.metadata_indexes:
        f.seek(mi.offset)
        rec = first_record(f.read(mi.length))
        if isinstance(rec, Metadata):
            out[mi.name] = dict(rec.metadata)
    return out
