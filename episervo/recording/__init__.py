"""MCAP recordings of episervo sessions: a crash-tolerant writer and a reader that opens
complete, truncated (writer killed) and damaged files alike.

One concept per module: ``images`` (how camera images are kept), ``writer`` (the writer
and the split writer), ``reader`` (the crash-tolerant reader and its
:class:`RecordedMessage`), ``recover``, ``summary`` (the MCAP summary section and footer,
by name), ``info`` (``info`` and ``--verify``), ``parts`` (a split set read as one),
``clocks``, ``params`` (every node's parameters), ``gaps`` (seq-gap accounting), ``loss``
(what a recorder missed, by why), ``queue_writer`` (a recorder's queue and writer thread).
"""

from .clocks import CLOCKS_METADATA, SIMULATED_BELOW_S, clock_of, clocks_summary
from .errors import RecordingError
from .gaps import NUMBERED_KEYS, SeqGaps, numbered_tail
from .images import IMAGE_FORMATS, ImagePolicy
from .info import recording_info
from .loss import MISSED_METADATA, PUBLISHERS, Missed, missed_line
from .params import PARAMS_METADATA, latest_params
from .parts import iter_parts, recording_parts, set_info, set_name
from .queue_writer import MAX_QUEUE_BYTES, WriteQueue
from .reader import (
    ReadResult,
    RecordedMessage,
    decoded_on,
    iter_recording,
    open_checked,
    read_recording,
)
from .recover import recover_recording
from .writer import CHUNK_BYTES, PARAMS_SCHEMA, McapRecorder, SplitRecorder, split_name

__all__ = [
    "CHUNK_BYTES",
    "CLOCKS_METADATA",
    "IMAGE_FORMATS",
    "MAX_QUEUE_BYTES",
    "MISSED_METADATA",
    "NUMBERED_KEYS",
    "PARAMS_METADATA",
    "PARAMS_SCHEMA",
    "PUBLISHERS",
    "SIMULATED_BELOW_S",
    "ImagePolicy",
    "McapRecorder",
    "Missed",
    "ReadResult",
    "RecordedMessage",
    "RecordingError",
    "SeqGaps",
    "SplitRecorder",
    "WriteQueue",
    "clock_of",
    "clocks_summary",
    "iter_parts",
    "decoded_on",
    "iter_recording",
    "latest_params",
    "missed_line",
    "numbered_tail",
    "open_checked",
    "read_recording",
    "recording_info",
    "recording_parts",
    "recover_recording",
    "set_info",
    "set_name",
    "split_name",
]
